"""Rigid-body model of a fixed-base URDF robot, backed by Pinocchio.

The model is built in three modules, one concept each: :mod:`rbc.urdf_ingest` (URDF file
→ Pinocchio models), :mod:`rbc.dynamics` (the terms of the equation of motion) and
:mod:`rbc.sdc` (the SDC pair of equation (7)); :class:`RobotModel` is their one face and
the names of all three stay importable from here.

:class:`RobotModel` wraps a ``pinocchio.Model`` and its ``Data`` and exposes the
terms of the joint-space equation of motion

    M(q) q̈ + C(q, q̇) q̇ + G(q) + R(q̇) = τ + τ_ext,

where R(q̇) = f · tanh(q̇) + b · q̇ collects the URDF's ``<dynamics friction
damping>`` (Pinocchio reads them into ``model.friction`` / ``model.damping`` but
its algorithms do not apply them, so :mod:`rbc.dynamics` does). Everything the
controllers and estimators need of the dynamics is a method here (forward dynamics and
its derivatives included), in the robot's own coordinates: no caller needs Pinocchio's
algorithms, which do not all handle mimic joints.

Joints (top-level ``<joint>`` elements only; a ``<joint>`` inside ``<gazebo>`` or
``<transmission>`` is not a joint of the robot, as for urdfdom):

* ``revolute`` and ``prismatic``: one coordinate each, within ``<limit lower upper>``.
* ``continuous``: an **unbounded revolute** joint. Its coordinate is the unwrapped angle
  [rad] (any real number, no wrap at ±π) and its limits are ±inf, so nq = nv = n for
  every robot. Pinocchio's own continuous joint (``JointModelRUB``) stores (cos θ, sin θ),
  nq = 2 for nv = 1; the unwrapped angle instead keeps every controller, the SDC form and
  the ILC in one coordinate per joint, and a reference for such a joint is simply its
  angle in radians, turns included. Position-limit, divergence and feasibility checks
  skip it (its limits are infinite).
* ``mimic`` joints (``<mimic joint=J multiplier=k offset=c>`` on a moving joint) are
  **coupled, not actuated**: q_mimic = k q_J + c. The model's coordinates are the driving
  joints only (Pinocchio's mimic support, ``JointModelMimic``): M = Gᵀ M_full G,
  C = Gᵀ C_full G, G(q) = Gᵀ G_full, with q_full = G q + c. A mimic joint's own effort
  and position limits are not used (they are the driver's business); its friction and
  damping act through the coupling.
* ``fixed`` joints merge their links.
* ``floating`` and ``planar`` joints are welded: a URDF describes a robot fixed to the
  world unless it says otherwise, and ``base="fixed"`` (the default) also welds a floating
  joint's child, with a notice (:attr:`RobotModel.notices`) when the robot looks meant to
  float (a floating joint, or legs hanging from its root). ``base="auto"`` refuses such a
  robot (:class:`~rbc.exceptions.FloatingBaseError`).

:meth:`RobotModel.from_urdf` refuses a robot without a moving joint, a joint whose limits
leave it no motion (``joint_limits="bullet"`` reads lower > upper, or none, as unlimited),
a body inertia that is not positive semi-definite beyond a tolerance relative to the
robot's own inertias, and a mass matrix that is not positive definite (a joint moving no
inertia, named; ``armature=`` adds rotor inertia instead): every problem in one error.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET

import numpy as np
import pinocchio as pin

from rbc.dynamics import DynamicsTerms, ForwardDerivatives, JointSpaceDynamics, MimicCoupling
from rbc.exceptions import (
    FloatingBaseError,
    FrameNotFoundError,
    JointNotFoundError,
    MasslessJointError,
    ParameterError,
    RbcError,
    SingularMotionError,
    StateShapeError,
)
from rbc.sdc import sdc_from_terms
from rbc.urdf_ingest import (
    BASE_CHOICES,
    FLOATING_JOINT_TYPES,
    JOINT_LIMIT_CHOICES,
    MOVING_JOINT_TYPES,
    SUPPORTED_JOINT_TYPES,
    LoadedUrdf,
    MimicJoint,
    check_urdf,
    coupled_model,
    load_urdf,
    mimic_joints,
    prepare_urdf,
    raise_problems,
)

__all__ = [
    "BASE_CHOICES",
    "FLOATING_JOINT_TYPES",
    "JOINT_LIMIT_CHOICES",
    "LEG_DROP_FRACTION",
    "MASSLESS_FRACTION",
    "MOVING_JOINT_TYPES",
    "SINGULAR_FRACTION",
    "SUPPORTED_JOINT_TYPES",
    "DynamicsTerms",
    "ForwardDerivatives",
    "LoadedUrdf",
    "MimicJoint",
    "RobotModel",
    "check_urdf",
    "coupled_model",
    "joint_kinds",
    "load_urdf",
    "mimic_joints",
    "prepare_urdf",
    "sdc_from_terms",
]

#: A limb "hangs" (is a leg) when it reaches this fraction of the robot's extent below
#: its root joint at the check pose.
LEG_DROP_FRACTION = 0.3

#: A diagonal entry of M below this fraction of the largest one moves "no inertia".
MASSLESS_FRACTION = 1e-10

#: M is singular (to rounding) when its smallest eigenvalue is below this fraction of its
#: largest: a motion of several joints moves no inertia. The public robots that track have
#: at least 2e-7 at the check pose; a head that is a point mass on a three-axis neck, 6e-18.
SINGULAR_FRACTION = 1e-12

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


class RobotModel(JointSpaceDynamics):
    """A fixed-base robot: Pinocchio model and data plus the URDF's joint limits.

    The dynamics (M, C, G, R, forward and inverse dynamics and their derivatives) are
    :class:`~rbc.dynamics.JointSpaceDynamics`'; this class adds the joints, limits,
    checks, kinematics and the SDC pair.

    Every method takes joint positions ``q`` [m or rad], shape (n,), and where
    relevant velocities ``v`` [m/s or rad/s], shape (n,), of the driving joints (mimic
    joints follow them). Methods raise :class:`~rbc.exceptions.StateShapeError` on a
    wrong length, except the ``*_unchecked`` ones (``forward_dynamics_unchecked``,
    ``forward_derivatives_unchecked``, ``frame_jacobian_unchecked``): the same numbers for a
    per-tick caller that passes float arrays of shape (n,) it built itself.

    Attributes:
        model: The ``pinocchio.Model`` (nq = nv = n; mimic joints as ``JointModelMimic``).
        data: Its ``pinocchio.Data`` (scratch space; not thread-safe).
        n: Number of degrees of freedom (nq = nv).
        joint_names: Names of the driving joints, in configuration order.
        joint_types: ``"revolute"``, ``"continuous"`` or ``"prismatic"`` per joint.
        mimics: The mimic joints, coupled to ``joint_names`` (empty for most robots).
        effort_limit: Symmetric effort limits from the URDF, shape (n,) [N or N m]; see
            :meth:`set_effort_limit`.
        friction: Coulomb-like coefficients f, used as f · tanh(q̇), shape (n,) (for a
            robot with mimic joints, the driver's own plus |k| f of its mimics).
        damping: Viscous coefficients b, used as b · q̇, shape (n,) (plus k² b of mimics).
        lower, upper: Position limits, shape (n,) [m or rad]; ±inf for continuous joints.
        armature: Rotor inertia added to M's diagonal, shape (n,) [kg m² or kg].
        path: The URDF path the model was built from, or ``None``.
        notices: One line each: what the loader tolerated or changed in the description
            (a welded floating base, a clipped inertia); empty for most robots.
    """

    def __init__(
        self,
        model: pin.Model,
        path: str | None = None,
        *,
        full_model: pin.Model | None = None,
        mimics: list[MimicJoint] | tuple[MimicJoint, ...] = (),
        continuous: list[str] | tuple[str, ...] = (),
    ) -> None:
        """Wrap an existing Pinocchio model (see :meth:`from_urdf` to load a file).

        Args:
            model: The model; mimic joints (if any) as ``JointModelMimic``.
            path: The URDF it came from.
            full_model: The same robot with every mimic joint as an independent joint
                (needed, with ``mimics``, for the Coriolis matrix and R(q̇)).
            mimics: The couplings of ``full_model``'s extra joints.
            continuous: Names of the joints that are unbounded (their limits become ±inf):
                revolute ones are ``"continuous"`` in :attr:`joint_types`.
        """
        if model.nq != model.nv:
            raise StateShapeError("configuration (nq vs nv)", model.nv, (model.nq,))
        self.path = path
        moving = [
            j for j in range(1, model.njoints) if model.joints[j].shortname() != "JointModelMimic"
        ]
        self.mimics = list(mimics)
        self.joint_names = [model.names[j] for j in moving]
        self.notices: list[str] = []
        self._model_joint = dict(zip(self.joint_names, moving, strict=True))
        if self.mimics and full_model is None:
            raise ParameterError("a model with mimic joints needs full_model=")
        coupling = None
        if self.mimics:  # q_full = G q + offset
            coupling = MimicCoupling.build(full_model, self.joint_names, self.mimics)
        super().__init__(model, coupling)
        source = model if full_model is None else full_model
        ids = [source.getJointId(name) for name in self.joint_names]
        rows = [source.joints[j].idx_v for j in ids]
        unbounded = set(continuous)
        self.joint_types = []
        for name, j in zip(self.joint_names, ids, strict=True):
            if source.joints[j].shortname().startswith("JointModelP"):
                self.joint_types.append("prismatic")  # unbounded ones too (Bullet limits)
            elif name in unbounded:
                self.joint_types.append("continuous")
            else:
                self.joint_types.append("revolute")
        self.effort_limit = np.array(source.effortLimit, dtype=float)[rows]
        self.lower = np.array(source.lowerPositionLimit, dtype=float)[rows]
        self.upper = np.array(source.upperPositionLimit, dtype=float)[rows]
        for k, name in enumerate(self.joint_names):
            if name in unbounded:
                self.lower[k], self.upper[k] = -np.inf, np.inf
        model.effortLimit = self.effort_limit.copy()
        model.lowerPositionLimit = self.lower.copy()
        model.upperPositionLimit = self.upper.copy()
        self.armature = np.array(model.armature, dtype=float)
        self.frame_names = [f.name for f in model.frames]
        self._frame_ids: dict[str, int] = {}  # frame_id's answers, by name

    @classmethod
    def from_urdf(
        cls,
        path: str | os.PathLike,
        *,
        base: str = "fixed",
        armature: float | np.ndarray | None = None,
        joint_limits: str = "urdf",
    ) -> RobotModel:
        """Build the model of a URDF robot fixed to the world and check it.

        Args:
            path: URDF file (see the module docstring for the joints it may have).
            base: ``"fixed"``: the root link (or the child of a floating joint) is welded
                to the world, with a notice when the robot looks meant to float;
                ``"auto"``: such a robot is refused.
            armature: Rotor inertia added to each driving joint's diagonal of M
                [kg m² or kg], scalar or shape (n,); default none.
            joint_limits: ``"urdf"`` or ``"bullet"`` (lower > upper, or no lower/upper:
                unlimited), :data:`JOINT_LIMIT_CHOICES`.

        Raises:
            RobotDescriptionError: Every problem of the description at once, each with its
                fix; a single problem is raised as itself: URDFNotFoundError,
                URDFParseError, UnsupportedJointError, FloatingBaseError,
                NoMovingJointError, LockedJointError (see
                :func:`rbc.urdf_ingest.inspect_urdf`), MasslessJointError (M not positive
                definite at the check pose).
            ParameterError: On a negative or non-finite armature, or a wrong length.
        """
        robot, problems = cls.inspect_urdf(
            path, base=base, armature=armature, joint_limits=joint_limits
        )
        raise_problems(robot.path, problems)
        return robot

    @classmethod
    def inspect_urdf(
        cls,
        path: str | os.PathLike,
        *,
        base: str = "fixed",
        armature: float | np.ndarray | None = None,
        joint_limits: str = "urdf",
    ) -> tuple[RobotModel, list[RbcError]]:
        """:meth:`from_urdf` that returns the problems it would raise with the model.

        For a caller with checks of its own to report with these (the effort limits after
        a tuning file's override: :meth:`app.definition.RobotDefinition.load`). Problems
        that leave no model to build (no moving joint, a malformed file) are raised.

        Returns:
            (the model, its problems: empty when :meth:`from_urdf` would accept it).
        """
        path = os.fspath(path)
        loaded = load_urdf(path, base, armature, joint_limits)
        robot = cls(
            loaded.model,
            path=path,
            full_model=loaded.full,
            mimics=loaded.mimics,
            continuous=loaded.continuous,
        )
        robot.notices = list(loaded.notices)
        problems = list(loaded.problems)
        q = robot.check_pose()
        floating = robot.floating_base_reason(q, loaded.root)
        if base == "auto" and any(isinstance(p, FloatingBaseError) for p in problems):
            pass  # the floating joint is already named
        elif floating is not None and base == "auto":
            problems.append(FloatingBaseError(path, *floating))
        elif floating is not None:
            robot.notices.insert(
                0,
                f"{path}: {floating[0]}; simulated with {floating[1]!r} fixed to the world "
                "as a robot on a stand (base 'auto', --base auto, refuses it instead)",
            )
        massless = robot.massless_joint(q)
        if massless is not None:
            links = robot.subtree_links(massless)
            problems.append(
                MasslessJointError(path, massless, links, _massless_reason(loaded.root, links))
            )
        else:
            singular = robot.singular_motion(q, "q = 0 (clipped into the limits)")
            if singular is not None:
                problems.append(singular)
        return robot, problems

    # ------------------------------------------------------------------ checks
    def check_pose(self) -> np.ndarray:
        """The pose where the loader checks the robot: q = 0 clipped into the limits, (n,)."""
        return np.clip(np.zeros(self.n), self.lower, self.upper)

    def subtree_links(self, joint: str) -> list[str]:
        """Names of the links moved by ``joint`` (and its mimic joints), ordered as the model."""
        k = self.joint_index(joint)
        model = self.model
        moved = {j for j in range(1, model.njoints) if model.joints[j].idx_v == k}
        for j in range(1, model.njoints):
            if model.parents[j] in moved:
                moved.add(j)
        return [
            f.name
            for f in self.model.frames
            if f.type == pin.FrameType.BODY and f.parentJoint in moved
        ]

    def massless_joint(self, q: np.ndarray | None = None) -> str | None:
        """The joint that moves no inertia when M(q) is not positive definite, else None.

        A joint whose diagonal entry of M is below :data:`MASSLESS_FRACTION` of the largest
        one is named (its subtree has no inertia); otherwise, if a Cholesky factorisation
        fails, the joint with the largest share of the null direction is named.

        Args:
            q: Configuration, shape (n,); default :meth:`check_pose`.
        """
        q = self.check_pose() if q is None else self.check_vector(q)
        M = self.mass_matrix(q)
        d = np.diag(M)
        scale = max(float(np.max(np.abs(d))), np.finfo(float).tiny)
        light = np.flatnonzero(d <= MASSLESS_FRACTION * scale)
        if light.size == 0:
            try:
                np.linalg.cholesky(M)
                return None
            except np.linalg.LinAlgError:
                _, vectors = np.linalg.eigh(M)
                light = np.array([int(np.argmax(np.abs(vectors[:, 0])))])
        return self.joint_names[int(light[0])]

    def check_mass_matrix(self, q: np.ndarray | None = None) -> None:
        """Raise :class:`~rbc.exceptions.MasslessJointError` unless M(q) is positive definite.

        Args:
            q: Configuration, shape (n,); default :meth:`check_pose`.
        """
        joint = self.massless_joint(q)
        if joint is not None:
            raise MasslessJointError(self.path, joint, self.subtree_links(joint))
        singular = self.singular_motion(q)
        if singular is not None:
            raise singular

    def singular_motion(
        self, q: np.ndarray | None = None, where: str | None = None
    ) -> SingularMotionError | None:
        """The error naming a motion of several joints that moves no inertia, or None.

        M(q) is positive definite yet singular to rounding (smallest eigenvalue below
        :data:`SINGULAR_FRACTION` of the largest) when a combination of joint velocities
        moves no mass and no rotational inertia: e.g. two intersecting axes turning a point
        mass (a link whose ``<inertia>`` is 0) about the line through its centre of mass.
        The error names the motion (the eigenvector's entries of at least 5 % of its
        largest, in joint names) and the point-mass links it turns.

        Args:
            q: Configuration, shape (n,); default :meth:`check_pose`.
            where: How the message names the pose; default the values of ``q``.
        """
        q = self.check_pose() if q is None else self.check_vector(q)
        values, vectors = np.linalg.eigh(self.mass_matrix(q))
        if self.n == 0 or values[0] > SINGULAR_FRACTION * values[-1]:
            return None
        v = vectors[:, 0] * np.sign(vectors[np.argmax(np.abs(vectors[:, 0])), 0])
        order = [int(k) for k in np.argsort(-np.abs(v)) if abs(v[k]) >= 0.05 * np.abs(v).max()]
        weights = [(self.joint_names[k], float(v[k])) for k in order]
        model = self.model
        scale = max(
            (float(np.abs(model.inertias[j].inertia).max()) for j in range(1, model.njoints)),
            default=0.0,
        )
        moved = {j for j in range(1, model.njoints) if model.joints[j].idx_v in order}
        for j in range(1, model.njoints):
            if model.parents[j] in moved:
                moved.add(j)
        point = {
            j
            for j in moved
            if model.inertias[j].mass > 0.0
            and float(np.abs(model.inertias[j].inertia).max()) <= MASSLESS_FRACTION * scale
        }
        links = [
            f.name for f in model.frames if f.type == pin.FrameType.BODY and f.parentJoint in point
        ]
        if where is None:
            where = "q = (" + ", ".join(f"{x:.4g}" for x in q) + ")"
        return SingularMotionError(
            self.path, weights, links, float(values[0]), float(values[-1]), where
        )

    def floating_base_reason(
        self, q: np.ndarray, root: ET.Element | None = None
    ) -> tuple[str, str] | None:
        """Why the robot looks meant to float, and its root link; None if it does not.

        It does with a floating or planar joint in ``root``, or when its root link has mass
        and at least two legs hang from it. A leg is a limb (a moving joint attached to the
        root) that reaches more than :data:`LEG_DROP_FRACTION` of the robot's extent below
        its first joint at ``q``: the shape of quadrupeds and humanoids, which URDF
        describes without their floating base (and of arms hanging from a torso on a
        stand, which is why it is only a notice by default). Hands and fixed torsos pass.

        Args:
            q: Configuration, shape (n,).
            root: The URDF's ``<robot>`` element (names the root link and the floating
                joints), or None.
        """
        base = self.model.frames[1].name if len(self.model.frames) > 1 else "root"
        if root is not None:
            children = {j.find("child").get("link") for j in root.findall("joint")}
            roots = [x.get("name") for x in root.findall("link") if x.get("name") not in children]
            base = roots[0] if roots else base
            for joint in root.findall("joint"):
                if joint.get("type") in FLOATING_JOINT_TYPES:
                    kind = joint.get("type")
                    return f"joint {joint.get('name')!r} is of type {kind!r} (a floating base)", (
                        joint.find("child").get("link")
                    )
        legs = self._legs(q)
        if len(legs) < 2:
            return None
        mass = self.model.inertias[0].mass
        return (
            f"looks like a floating-base robot ({len(legs)} legs {legs} hang from its root "
            f"link {base!r}, {mass:.3g} kg)",
            base,
        )

    def _legs(self, q: np.ndarray) -> list[str]:
        model, data = self.model, self.model.createData()
        if model.inertias[0].mass <= 0.0:
            return []
        pin.framesForwardKinematics(model, data, self.check_vector(q))
        points = np.array([f.translation for f in data.oMf])  # (frames, 3) [m]
        extent = float(np.ptp(points, axis=0).max())
        legs = []
        for j in range(1, model.njoints):
            if model.parents[j] != 0:
                continue
            below = [
                data.oMf[i].translation[2]
                for i, f in enumerate(model.frames)
                if f.parentJoint > 0 and j in list(model.supports[f.parentJoint])
            ]
            drop = data.oMi[j].translation[2] - min(below)
            if extent > 0.0 and drop > LEG_DROP_FRACTION * extent:
                legs.append(model.names[j])
        return legs

    def check_fixed_base(self, q: np.ndarray, root: ET.Element | None = None) -> None:
        """Raise :class:`~rbc.exceptions.FloatingBaseError` if :meth:`floating_base_reason`."""
        reason = self.floating_base_reason(q, root)
        if reason is not None:
            raise FloatingBaseError(self.path or "robot", *reason)

    def set_effort_limit(self, limits, source: str = "effort_limit") -> None:
        """Replace the URDF's effort limits (e.g. from a tuning file).

        Args:
            limits: Shape (n,) [N or N m], each finite and > 0.
            source: How to name the values in an error.

        Raises:
            ParameterError: On a wrong length or a value that is not finite and > 0.
        """
        values = np.asarray(limits, dtype=float)
        if values.shape != (self.n,):
            raise ParameterError(f"{source} has {values.size} values, expected {self.n}")
        if not np.all(np.isfinite(values)) or np.any(values <= 0.0):
            raise ParameterError(f"{source} must be finite and > 0, got {values.tolist()}")
        self.effort_limit = values.copy()
        self.model.effortLimit = values.copy()

    def frame_id(self, name: str) -> int:
        """Index of the frame called ``name``; raises FrameNotFoundError listing the frames.

        A link and its parent joint may share a name (the leg's "thigh"); the link's BODY
        frame is then preferred (it has the same placement as the joint frame).
        """
        fid = self._frame_ids.get(name)
        if fid is not None:
            return fid
        matches = [i for i, f in enumerate(self.model.frames) if f.name == name]
        if not matches:
            raise FrameNotFoundError(name, sorted(set(self.frame_names)))
        fid = matches[0]
        for i in matches:
            if self.model.frames[i].type == pin.FrameType.BODY:
                fid = i
                break
        self._frame_ids[name] = fid
        return fid

    def joint_index(self, name: str) -> int:
        """Index (0 … n−1) in q of the driving joint called ``name``."""
        j = self._model_joint.get(name)
        if j is None:
            raise JointNotFoundError(name, self.joint_names)
        return self.model.joints[j].idx_q

    # -------------------------------------------------------------- kinematics
    def frame_placement(self, q: np.ndarray, frame: str) -> pin.SE3:
        """Placement of ``frame`` in the world, as a ``pinocchio.SE3`` (translation in m)."""
        q = self.check_vector(q)
        fid = self.frame_id(frame)
        pin.framesForwardKinematics(self.model, self.data, q)
        return self.data.oMf[fid].copy()

    def frame_jacobian(self, q: np.ndarray, frame: str) -> np.ndarray:
        """Jacobian of ``frame`` in LOCAL_WORLD_ALIGNED axes, shape (6, n): [linear; angular]."""
        return self.frame_jacobian_unchecked(self.check_vector(q), self.frame_id(frame))

    def frame_jacobian_unchecked(self, q: np.ndarray, frame_id: int) -> np.ndarray:
        """:meth:`frame_jacobian` of a float array q (n,) and a :meth:`frame_id`, not checked.

        For a per-tick caller that looked the frame up once; a new array (6, n).
        """
        return pin.computeFrameJacobian(  # a new array (Pinocchio returns it by value)
            self.model, self.data, q, frame_id, _WORLD_ALIGNED
        )

    # ---------------------------------------------------------------- SDC form
    def sdc_pair(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """State-dependent coefficients of equation (7): ẋ = A(x) x + B(x) u.

        Returns:
            A: [[0, I], [0, −M⁻¹C]], shape (2n, 2n).
            B: [[0], [M⁻¹]], shape (2n, n).
        """
        t = self.terms(q, v)
        return sdc_from_terms(t.M, t.C)


def _massless_reason(root: ET.Element, links: list[str]) -> str:
    """How the links moved by a massless joint lack mass: no ``<inertial>``, or mass 0."""
    given = {x.get("name"): x.find("inertial") for x in root.findall("link")}
    absent = [name for name in links if given.get(name) is None]
    if len(absent) == len(links):
        return "have no <inertial>"
    if not absent:
        return "have mass 0"
    return "have no <inertial> or mass 0"


def joint_kinds(robot: RobotModel) -> list[str]:
    """``"prismatic"`` or ``"revolute"`` per joint, in configuration order."""
    # continuous joints are unbounded revolute joints (unwrapped angle); mimic joints are
    # not coordinates (RobotModel.joint_types lists the driving joints only)
    return ["prismatic" if kind == "prismatic" else "revolute" for kind in robot.joint_types]
