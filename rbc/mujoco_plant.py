"""MuJoCo as an independent plant, compiled from the same URDF as the controller's model.

Every other plant of the framework is the controller's own Pinocchio model. :class:`MujocoPlant`
is a second engine: MuJoCo compiles the robot's URDF file itself (``mujoco.MjSpec.from_file``),
and the plant steps MuJoCo's own integrator over each hold interval
(:class:`rbc.hold.SelfSteppingPlant`: :class:`rbc.hold.HoldIntegrator` hands it the interval and
the effort profile). Pinocchio stays the controller's and the estimator's model and the default
plant (:class:`rbc.plant.RigidBodyPlant`).

**Joint map** (:class:`JointMap`, by joint name). The framework's coordinates are the driving
joints of :class:`rbc.model.RobotModel` (one per joint; a continuous joint is its unwrapped
angle, as MuJoCo's unlimited hinge is). MuJoCo keeps a mimic joint as a joint of its own,
coupled by the equality constraint its URDF parser makes (q_mimic = k q_driver + c);
:data:`EQUALITY_SOLREF_STEPS` and :data:`STIFF_SOLIMP` make it stiff. A state maps as
q_mj = G q + c, v_mj = G v (G the coupling, shape (nv_mj, n)); back by reading the drivers.

**From the URDF** (read by MuJoCo's parser, checked against the RobotModel by the tests):
damping → ``dof_damping`` (applied by MuJoCo, implicitly under ``implicitfast``), friction →
``dof_frictionloss``, effort limits → ``jnt_actfrcrange`` (replaced by the RobotModel's
``effort_limit``, which a tuning may have changed; one motor per driving joint carries τ).
Armature is not a URDF tag: the RobotModel's ``armature`` goes to the driver's
``dof_armature``. Position limits are off by default (the Pinocchio plant has no end stops;
``joint_limits=True`` keeps MuJoCo's).

**Friction** (:data:`FRICTION_LAWS`): ``"smooth"`` (default) is the framework's law
f · tanh(q̇) per MuJoCo joint (a mimic joint's on its own velocity, as
:meth:`rbc.model.RobotModel.joint_friction`), a generalized force MuJoCo evaluates at every
stage of its integrator (MuJoCo's passive-force callback); ``"dry"`` is MuJoCo's
``frictionloss``, a dry-friction constraint (stiction), which is not the framework's law.

**Contact** (:data:`CONTACT_MODES`) with a :class:`rbc.contact.PlaneContact` (the belt):

* ``"force"``: the framework's belt spring, F_Z = k_b d, F_X = β F_Z at the contact frame
  (a site), applied as J_siteᵀ f at every integrator stage. Only the integrator differs.
* ``"mujoco"``: MuJoCo's own soft contact. A sphere of radius :data:`FOOT_RADIUS` at the
  contact frame touches a belt box whose top is at ``height − FOOT_RADIUS`` (the sphere's
  penetration r is the frame's depth below the plane). The belt is a heavy body
  (:data:`BELT_MASS`) on a slide joint along the belt direction at ``belt_speed``.
  Friction: Coulomb, μ = β (condim 3, elliptic cone), on the slip between foot and belt.
  solimp d = dmin = dmax (``impedance``, constant over the sink) and the direct solref of
  :func:`belt_solref` make MuJoCo's normal force f = k_b r + b_b ṙ − a₀ / (A + R) (A the
  contact's exact inverse mass, R = (1 − d) / d · D MuJoCo's regulariser, D its
  approximation of A, a₀ the unconstrained acceleration): at d = :data:`SPRING_IMPEDANCE`
  R ≫ A and the load term is ≤ 0.2 % of the weight — the belt's spring (a standing leg
  sinks F / k_b); at d = 0.9999 R ≈ 0 and the constraint cancels the load (no sink). Table 1
  gives no belt damping; MuJoCo's friction needs the damping (its frictional reference
  is −b_b v_slip), so b_b = 2 ζ √(k_b m_eff) with ζ = ``damping_ratio`` (1 by default,
  MuJoCo's default), m_eff = 1 / A at each interval's start. docs/plants.md has the
  measured consequences.

**Integrator and step** (:class:`MujocoOptions`): ``RK4`` at 1e-4 s by default, the choice
of the cross-check (tests/rbc/test_mujoco_plant.py): over 1 s of open-loop motion it agrees
with the Pinocchio plant to ≤ 1.5e-10 rad on every fixture without mimic joints
(``implicitfast``, first order, is 8e-6 to 13 rad apart on the tumbling arms); ten steps per
1 ms tick resolve the belt. **Cost**: a held command through the actuators' lag
(:class:`rbc.hold.HeldEffort`) is MuJoCo's own (filter actuators, ``act`` = τ₀); the smooth
friction and the spring are a compiled callback (:mod:`rbc.mujoco_native`), so an interval
is one ``mj_step(nstep)`` without Python per stage; any other τ(t, x) is a Python control
callback at each stage.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import mujoco
import numpy as np

from rbc.contact import ContactForce, PlaneContact
from rbc.device import ActuatorHold
from rbc.exceptions import ChoiceError, JointNotFoundError, NonFiniteError, ParameterError
from rbc.hold import HeldEffort
from rbc.model import RobotModel
from rbc.mujoco_native import SITE, PassiveBlock, Stepping
from rbc.tick import check_finite

__all__ = [
    "BOUND_INERTIA",
    "BOUND_MASS",
    "CONTACT_MODES",
    "FOOT_RADIUS",
    "FRICTION_LAWS",
    "IMPEDANCE_RANGE",
    "INTEGRATORS",
    "SPRING_IMPEDANCE",
    "JointMap",
    "MujocoOptions",
    "MujocoPlant",
    "belt_solref",
    "build_model",
    "joint_map",
]

#: An effort profile over an interval: τ(t, x) [N or N m], shape (n,) (as rbc.hold's).
Effort = Callable[[float, np.ndarray], np.ndarray]

#: MuJoCo integrators by name.
INTEGRATORS = {
    "Euler": mujoco.mjtIntegrator.mjINT_EULER,
    "RK4": mujoco.mjtIntegrator.mjINT_RK4,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
}

#: Joint friction laws of the plant (module docstring).
FRICTION_LAWS = ("smooth", "dry")

#: Contact modes with a plane contact (module docstring).
CONTACT_MODES = ("force", "mujoco")

#: Radius of the contact sphere of mode ``"mujoco"`` [m].
FOOT_RADIUS = 0.01

#: solimp of the mimic equality constraints: d = 0.9999 (MuJoCo's largest), constant.
STIFF_SOLIMP = (0.9999, 0.9999, 0.001, 0.5, 2.0)

#: solimp d of the belt contact by default (MuJoCo's least impedance, 1e-4): MuJoCo's
#: regulariser then dominates its contact's inverse mass and the normal force is the belt's
#: spring k_b r + b_b ṙ to within d A / ((1 − d) D) ≈ 0.15 % (module docstring).
SPRING_IMPEDANCE = 1e-4

#: The range of a solimp impedance (MuJoCo's mjMINIMP, mjMAXIMP).
IMPEDANCE_RANGE = (1e-4, 0.9999)

#: Time constant of the mimic equality constraints, in MuJoCo steps (MuJoCo asks ≥ 2).
EQUALITY_SOLREF_STEPS = 2.0

#: Half extents of the belt box [m] (length along and across the belt, thickness).
BELT_BOX = (50.0, 5.0, 0.05)

#: MuJoCo's warnings of an unstable state (bad qpos, qvel, qacc, ctrl), as indices.
UNSTABLE = np.array(
    [int(getattr(mujoco.mjtWarning, f"mjWARN_BAD{k}")) for k in ("QPOS", "QVEL", "QACC", "CTRL")]
)

#: MuJoCo's ``boundmass`` under ``repair_inertia`` [kg]: the least mass of a moving body.
BOUND_MASS = 1e-6

#: MuJoCo's ``boundinertia`` under ``repair_inertia`` [kg m²]: the least principal inertia.
BOUND_INERTIA = 1e-9

#: Mass of the belt body [kg]. Its velocity is re-set at each hold interval's start; this
#: mass keeps the contact's reaction on it (β F_Z ≈ 320 N on the leg) below 1e-6 m/s of
#: change over a 1 ms interval.
BELT_MASS = 1.0e6


@dataclass(frozen=True)
class MujocoOptions:
    """How MuJoCo integrates the plant.

    Attributes:
        integrator: One of :data:`INTEGRATORS`.
        timestep: MuJoCo's step [s], > 0 (a hold interval takes whole steps; the last one
            is shortened to end on the interval).
        friction: One of :data:`FRICTION_LAWS`.
        joint_limits: Keep the URDF's position limits as MuJoCo limit constraints.
        repair_inertia: Let MuJoCo's compiler repair inertias it refuses (``balanceinertia``,
            ``boundmass`` :data:`BOUND_MASS`, ``boundinertia`` :data:`BOUND_INERTIA`): the
            plant then differs from the URDF's (and the controller's) model by the repair.
            False: such a URDF is refused in one line.
    """

    integrator: str = "RK4"
    timestep: float = 1e-4
    friction: str = "smooth"
    joint_limits: bool = False
    repair_inertia: bool = False

    def __post_init__(self) -> None:
        if self.integrator not in INTEGRATORS:
            raise ChoiceError("MuJoCo integrator", self.integrator, list(INTEGRATORS))
        if self.friction not in FRICTION_LAWS:
            raise ChoiceError("joint friction law", self.friction, list(FRICTION_LAWS))
        if not (np.isfinite(self.timestep) and self.timestep > 0.0):
            raise ParameterError(f"MuJoCo timestep must be > 0 s, got {self.timestep}")


class JointMap(NamedTuple):
    """The framework's coordinates q (n,) in MuJoCo's qpos/qvel (mimic joints coupled).

    Attributes:
        names: The driving joints, in the RobotModel's order.
        qpos: Index in MuJoCo's qpos of each driving joint, shape (n,).
        dof: Index in MuJoCo's qvel of each driving joint, shape (n,).
        coupling: G, shape (nv_mj, n): v_mj = G v (1 for a driver, k for its mimics).
        offset: c, shape (nq_mj,): q_mj = G q + c (a mimic's offset; 0 elsewhere).
    """

    names: tuple[str, ...]
    qpos: np.ndarray
    dof: np.ndarray
    coupling: np.ndarray
    offset: np.ndarray

    def to_mujoco(self, q: np.ndarray, v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(qpos, qvel) of MuJoCo's robot joints from the framework's (q, v)."""
        return self.coupling @ q + self.offset, self.coupling @ v

    def from_mujoco(self, qpos: np.ndarray, qvel: np.ndarray) -> np.ndarray:
        """The framework's state x = (q, v), shape (2n,), from MuJoCo's qpos, qvel."""
        return np.concatenate([qpos[self.qpos], qvel[self.dof]])


def joint_map(robot: RobotModel, model: mujoco.MjModel) -> JointMap:
    """The map of ``robot``'s driving joints (and mimic joints) onto MuJoCo's ``model``.

    Raises:
        JointNotFoundError: A joint of the robot that MuJoCo's model does not have.
        ParameterError: A MuJoCo joint that is not a hinge or a slide (one coordinate).
    """
    names = [model.joint(j).name for j in range(model.njnt)]

    def index(name: str) -> int:
        if name not in names:
            raise JointNotFoundError(name, names)
        j = names.index(name)
        if int(model.jnt_type[j]) not in (
            int(mujoco.mjtJoint.mjJNT_HINGE),
            int(mujoco.mjtJoint.mjJNT_SLIDE),
        ):
            raise ParameterError(f"MuJoCo joint {name!r} is not a hinge or slide joint")
        return j

    G = np.zeros((model.nv, robot.n))
    offset = np.zeros(model.nq)
    qpos, dof = [], []
    for k, name in enumerate(robot.joint_names):
        j = index(name)
        qpos.append(int(model.jnt_qposadr[j]))
        dof.append(int(model.jnt_dofadr[j]))
        G[dof[-1], k] = 1.0
    for mimic in robot.mimics:  # the driver is a coordinate (RobotModel keeps its name)
        j = index(mimic.name)
        G[model.jnt_dofadr[j], robot.joint_index(mimic.driver)] = mimic.multiplier
        offset[model.jnt_qposadr[j]] = mimic.offset
    return JointMap(tuple(robot.joint_names), np.array(qpos), np.array(dof), G, offset)


def belt_solref(
    stiffness: float,
    damping: float,
    effective_mass: float,
    impedance: float = SPRING_IMPEDANCE,
    diag_approx: float = 0.0,
) -> tuple[float, float]:
    """MuJoCo's direct solref of a belt k_b [N/m], b_b [N s/m] at impedance d (module docstring).

    solref = −(k_b, b_b) · (d A + (1 − d) D), A = 1 / m_eff [1/kg] the contact's exact
    inverse mass, D [1/kg] MuJoCo's approximation of it (``efc_diagApprox``, from the bodies'
    ``body_invweight0``): with MuJoCo's regulariser R = (1 − d) / d · D, the normal force is
    f = (k_b r + b_b ṙ) − a₀ / (A + R) for a penetration r, a₀ the unconstrained
    acceleration along the normal.

    Args:
        stiffness: k_b [N/m].
        damping: b_b [N s/m].
        effective_mass: m_eff [kg], > 0.
        impedance: d = dmin = dmax of solimp, in [1e-4, 0.9999].
        diag_approx: D [1/kg], ≥ 0.
    """
    if not effective_mass > 0.0:
        raise ParameterError(f"contact effective mass must be > 0 kg, got {effective_mass}")
    scale = impedance / effective_mass + (1.0 - impedance) * diag_approx
    return -stiffness * scale, -damping * scale


def _spec(robot: RobotModel, options: MujocoOptions) -> mujoco.MjSpec:
    """The URDF compiled by MuJoCo's parser, with the options, armature and effort limits."""
    if robot.path is None:
        raise ParameterError("a MuJoCo plant needs a RobotModel loaded from a URDF file")
    spec = mujoco.MjSpec.from_file(str(robot.path))
    if options.repair_inertia:
        spec.compiler.balanceinertia = True
        spec.compiler.boundmass = BOUND_MASS
        spec.compiler.boundinertia = BOUND_INERTIA
    spec.option.timestep = options.timestep
    spec.option.integrator = INTEGRATORS[options.integrator]
    joints = {j.name: j for j in spec.joints}
    for k, name in enumerate(robot.joint_names):
        joint = joints[name]
        joint.armature = float(robot.armature[k])
        limit = float(robot.effort_limit[k])
        bounded = np.isfinite(limit) and limit > 0.0
        joint.actfrclimited = (
            mujoco.mjtLimited.mjLIMITED_TRUE if bounded else mujoco.mjtLimited.mjLIMITED_FALSE
        )
        if bounded:
            joint.actfrcrange = [-limit, limit]
        motor = spec.add_actuator(name=f"motor_{name}", target=name)
        motor.trntype = mujoco.mjtTrn.mjTRN_JOINT
    for name in robot.joint_names:  # the held command through the actuator's lag
        lag = spec.add_actuator(name=f"lag_{name}", target=name)
        lag.trntype = mujoco.mjtTrn.mjTRN_JOINT
        lag.dyntype = mujoco.mjtDyn.mjDYN_FILTER
        lag.dynprm[0] = 1.0
    for joint in spec.joints:
        if not options.joint_limits:
            joint.limited = mujoco.mjtLimited.mjLIMITED_FALSE
    step = EQUALITY_SOLREF_STEPS * options.timestep
    for eq in spec.equalities:
        eq.solref = [step, 1.0]
        eq.solimp = list(STIFF_SOLIMP)
    return spec


def _add_site(spec: mujoco.MjSpec, robot: RobotModel, contact: PlaneContact):
    """The site ``rbc_foot`` at the contact frame; returns its body and position."""
    frame = robot.model.frames[contact.frame_id]
    parent = robot.model.names[frame.parentJoint]
    if frame.parentJoint == 0:
        raise ParameterError(f"contact frame {contact.frame!r} does not move with a joint")
    body = next(j.parent for j in spec.joints if j.name == parent)
    pos = np.array(frame.placement.translation)
    body.add_site(name="rbc_foot", pos=pos)
    return body, pos


def _add_belt(
    spec: mujoco.MjSpec, robot: RobotModel, contact: PlaneContact, impedance: float
) -> None:
    """The foot sphere at the contact frame and the belt box on its slide joint (mode b)."""
    body, pos = _add_site(spec, robot, contact)
    friction = [contact.friction_coefficient, 0.0, 0.0]
    solimp = [impedance, impedance, 0.001, 0.5, 2.0]
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    body.add_geom(
        name="rbc_foot", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[FOOT_RADIUS, 0, 0], pos=pos,
        contype=2, conaffinity=0, condim=3, friction=friction, solimp=solimp, mass=0.0,
    )  # fmt: skip
    half = BELT_BOX
    top = contact.height - FOOT_RADIUS
    belt = spec.worldbody.add_body(name="rbc_belt", pos=[0.0, 0.0, top - half[2]])
    d = contact.belt_direction
    belt.add_joint(name="rbc_belt", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=list(d))
    angle = np.arctan2(d[1], d[0])  # the box's long side along the belt
    belt.add_geom(
        name="rbc_belt", type=mujoco.mjtGeom.mjGEOM_BOX, size=list(half),
        quat=[np.cos(angle / 2), 0.0, 0.0, np.sin(angle / 2)], contype=0, conaffinity=2,
        condim=3, friction=friction, solimp=solimp, mass=BELT_MASS,
    )  # fmt: skip


def build_model(
    robot: RobotModel,
    options: MujocoOptions | None = None,
    contact: PlaneContact | None = None,
    mode: str = "force",
    impedance: float = SPRING_IMPEDANCE,
) -> mujoco.MjModel:
    """MuJoCo's model of ``robot`` from its URDF file (module docstring).

    Args:
        robot: The robot (its ``path``, armature and effort limits are used).
        options: Integrator, step, friction law, joint limits (default :class:`MujocoOptions`).
        contact: The belt; it enters the MuJoCo model in mode ``"mujoco"`` only.
        mode: One of :data:`CONTACT_MODES`.
        impedance: solimp d of the belt contact (mode ``"mujoco"``), in :data:`IMPEDANCE_RANGE`.

    Raises:
        ChoiceError: For an unknown mode.
        ParameterError: A robot without a URDF path, or a contact frame fixed to the world.
    """
    options = options or MujocoOptions()
    if mode not in CONTACT_MODES:
        raise ChoiceError("contact mode", mode, list(CONTACT_MODES))
    spec = _spec(robot, options)
    if contact is not None and mode == "mujoco":
        _add_belt(spec, robot, contact, impedance)
    elif contact is not None:
        _add_site(spec, robot, contact)
    try:
        return spec.compile()
    except ValueError as exc:  # MuJoCo's compiler: one message, e.g. an inertia it refuses
        reason = str(exc).strip().splitlines()[0].removeprefix("Error: ")
        hint = ""
        if ("inertia" in reason or "mass" in reason) and not options.repair_inertia:
            hint = (
                "; MujocoOptions(repair_inertia=True) lets MuJoCo repair it (balanceinertia, "
                f"boundmass {BOUND_MASS:g} kg, boundinertia {BOUND_INERTIA:g} kg m²)"
            )
        raise ParameterError(f"MuJoCo cannot compile {robot.path}: {reason}{hint}") from None


class MujocoPlant:
    """A URDF robot integrated by MuJoCo, with an optional belt (module docstring).

    Args:
        robot: The robot (the MuJoCo model is compiled from ``robot.path``).
        contact: The belt (a :class:`rbc.contact.PlaneContact` of ``robot``), or None.
        mode: How the belt acts, one of :data:`CONTACT_MODES`.
        belt_speed: Speed of the belt along its direction [m/s] (mode ``"mujoco"``).
        damping_ratio: ζ of the belt contact (mode ``"mujoco"``): b_b = 2 ζ √(k_b m_eff)
            [N s/m] (Table 1 gives no damping; 1 is MuJoCo's default damping ratio).
        impedance: solimp d of the belt contact (mode ``"mujoco"``), in
            :data:`IMPEDANCE_RANGE`: :data:`SPRING_IMPEDANCE` makes MuJoCo's normal force
            the belt's spring, 0.9999 a stiff constraint that cancels the load.
        options: Integrator, step, friction law and joint limits.

    Attributes:
        model, data: MuJoCo's ``MjModel`` and ``MjData``.
        map: The :class:`JointMap`.
        n: Degrees of freedom of the framework's coordinates.
        friction: Smooth-friction coefficients f per MuJoCo dof (the URDF's), shape (nv_mj,).
    """

    def __init__(
        self,
        robot: RobotModel,
        contact: PlaneContact | None = None,
        *,
        mode: str = "force",
        belt_speed: float = 0.0,
        damping_ratio: float = 1.0,
        impedance: float = SPRING_IMPEDANCE,
        options: MujocoOptions | None = None,
    ) -> None:
        self.options = options or MujocoOptions()
        self.robot = robot
        self.contact = contact
        self.mode = mode
        self.belt_speed = float(belt_speed)
        self.damping_ratio = float(damping_ratio)
        if not (np.isfinite(self.damping_ratio) and self.damping_ratio >= 0.0):
            raise ParameterError(f"damping_ratio must be >= 0, got {damping_ratio}")
        low, high = IMPEDANCE_RANGE
        self.impedance = float(impedance)
        if not low <= self.impedance <= high:
            raise ParameterError(f"impedance must be in [{low:g}, {high:g}], got {impedance}")
        self._compile()

    def _compile(self) -> None:
        """MuJoCo's model and data, the joint map and the buffers of the callbacks."""
        self.model = build_model(self.robot, self.options, self.contact, self.mode, self.impedance)
        self.data = mujoco.MjData(self.model)
        self.map = joint_map(self.robot, self.model)
        self.n = self.robot.n
        self.friction = np.zeros(self.model.nv)
        if self.options.friction == "smooth":  # the plant applies f tanh(q̇) itself
            self.friction[:] = self.model.dof_frictionloss
            self.model.dof_frictionloss[:] = 0.0
        self._jacobian = np.zeros((3, self.model.nv))
        self._warning_counts = self.data.warning.number  # a view of MuJoCo's counters
        spring = None
        if self.mode == "force" and self.contact is not None:
            c = self.contact
            spring = (c.height, c.stiffness, c.friction_coefficient, c.belt_direction)
        self._passive = None
        if spring is not None or self.friction.any():
            self._passive = PassiveBlock(self.data, self.friction, self._jacobian, spring)
        self._stepping = Stepping(self._passive)
        d, n = self.data, self.n  # views of MuJoCo's arrays, taken once (each access makes one)
        self._qpos, self._qvel, self._act, self._ctrl = d.qpos, d.qvel, d.act, d.ctrl
        self._opt, self._lag_omega = self.model.opt, None
        m = self.map
        self._identity = bool(np.array_equal(m.qpos, np.arange(n)) and not m.offset.any()
            and np.array_equal(m.coupling, np.eye(self.model.nv, n)))  # fmt: skip
        self._belt = None
        self._site = self._foot_geom = self._belt_geom = -1
        self._ends: dict[bytes, tuple] = {}
        if self.contact is not None:
            self._site = self.model.site("rbc_foot").id
            if self._passive is not None:
                self._passive.ints[SITE] = self._site if self.mode == "force" else -1
        if self.contact is not None and self.mode == "mujoco":
            self._belt = int(self.model.jnt_dofadr[self.model.joint("rbc_belt").id])
            self._belt_qpos = int(self.model.jnt_qposadr[self.model.joint("rbc_belt").id])
            self._foot_geom = self.model.geom("rbc_foot").id
            self._belt_geom = self.model.geom("rbc_belt").id
            bodies = self.model.geom_bodyid[[self._foot_geom, self._belt_geom]]
            self.diag_approx = float(self.model.body_invweight0[bodies, 0].sum())

    def __getstate__(self) -> dict:
        """What pickles (e.g. to the simulated device's process): MuJoCo's model is rebuilt."""
        keep = ("options", "robot", "contact", "mode", "belt_speed", "damping_ratio", "impedance")
        return {name: getattr(self, name) for name in keep}

    def __setstate__(self, state: dict) -> None:
        self.__dict__.update(state)
        self._compile()

    # ------------------------------------------------------------------ state
    def set_state(self, x: np.ndarray) -> None:
        """Put the framework's state x = (q, v), shape (2n,), into MuJoCo's data (τ = 0)."""
        n = self.n
        qpos, qvel = (x[:n], x[n:]) if self._identity else self.map.to_mujoco(x[:n], x[n:])
        rq, rv = self._robot_sizes()
        self._qpos[:rq] = qpos[:rq]
        self._qvel[:rv] = qvel[:rv]
        self._act[:] = 0.0
        self._ctrl[:] = 0.0
        if self._belt is not None:
            self._qpos[self._belt_qpos] = 0.0
            self._qvel[self._belt] = self.belt_speed

    def _robot_sizes(self) -> tuple[int, int]:
        """The qpos and qvel entries of the robot (the belt's joint comes after them)."""
        if self._belt is None:
            return self.model.nq, self.model.nv
        return self._belt_qpos, self._belt

    def state(self) -> np.ndarray:
        """The framework's state x = (q, v), shape (2n,), from MuJoCo's data."""
        if self._identity:
            return np.concatenate((self._qpos[: self.n], self._qvel[: self.n]))
        return self.map.from_mujoco(self._qpos, self._qvel)

    # ------------------------------------------------------------- the plant
    @contextlib.contextmanager
    def _forces(self, effort: Effort | None):
        """MuJoCo's callbacks for the block: τ (a Python control callback), friction, spring.

        The smooth friction −f tanh(q̇_mj) and, in mode ``"force"``, the spring's J_siteᵀ f
        go into ``qfrc_passive`` by the compiled callback
        (:func:`rbc.mujoco_native.passive_callback`). τ(t, x) goes into the direct motors'
        ``ctrl`` by a Python control callback; ``effort=None``: no control callback, the
        caller has set the lag motors' ``ctrl`` and ``act`` (:meth:`_hold_natively`).
        MuJoCo calls both at every evaluation of the dynamics (each RK4 stage), so these
        forces are integrated at the integrator's order (global callbacks:
        :class:`rbc.mujoco_native.Stepping`). MuJoCo drops a callback's exception, so it is
        kept and raised when the block ends (:meth:`_check`); so is a non-finite τ.
        """
        n, state = self.n, self.map.from_mujoco
        self._failure = None

        def control(m, d) -> None:
            try:
                tau = np.asarray(effort(d.time, state(d.qpos, d.qvel)), dtype=float)
                if not np.isfinite(tau).all():  # (the cheap test first: each RK4 stage)
                    check_finite("command", d.time, tau)
                d.ctrl[:n] = tau
            except Exception as exc:  # re-raised by _check
                self._failure = self._failure or exc
                d.ctrl[:n] = 0.0

        warnings = self._warnings()
        with self._stepping(control if effort is not None else None):
            yield
        self._check(warnings)

    def _warnings(self) -> np.ndarray:
        """MuJoCo's counts of its instability warnings (bad qpos, qvel, qacc, ctrl)."""
        return self._warning_counts[UNSTABLE]

    def _check(self, before: np.ndarray) -> None:
        """Raise a callback's exception, or NonFiniteError when MuJoCo warned of instability."""
        if self._failure is not None:
            failure, self._failure = self._failure, None
            raise failure
        if np.any(self._warnings() > before):
            raise NonFiniteError(
                "MuJoCo state", f"t = {self.data.time:.6f} s (MuJoCo reset an unstable state)"
            )

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """MuJoCo's q̈ of the driving joints at (q, v) under ``tau``, shape (n,) (mj_forward)."""
        self.set_state(np.concatenate([q, v]))
        tau = np.asarray(tau, dtype=float)
        with self._forces(lambda t, x: tau):
            mujoco.mj_forward(self.model, self.data)
        return self.data.qacc[self.map.dof].copy()

    def _hold_natively(self, hold: ActuatorHold) -> None:
        """The lag motors carry the held command: ctrl = u, act = τ₀, time constant 1/ω.

        MuJoCo's filter dynamics τ̇ = (u − τ) / T with T = 1/ω is the actuator's lag
        (:meth:`rbc.device.ActuatorHold.torque`), integrated by MuJoCo's integrator with the
        state; without a lag τ₀ = u and τ stays u.
        """
        n, ctrl, act = self.n, self._ctrl, self._act
        ctrl[:n] = 0.0
        ctrl[n:] = hold.u
        if hold.omega is None:
            act[:] = hold.u
        else:
            act[:] = hold.tau0
            if hold.omega is not self._lag_omega:  # (the same bandwidths tick after tick)
                self.model.actuator_dynprm[n:, 0] = 1.0 / np.asarray(hold.omega, dtype=float)
                self._lag_omega = hold.omega
        if not np.isfinite(ctrl).all():
            check_finite("command", self.data.time, np.asarray(hold.u, dtype=float))

    def hold_interval(self, t0: float, t1: float, x: np.ndarray, effort: Effort) -> np.ndarray:
        """The state at ``t1`` from ``x`` at ``t0`` [s]: MuJoCo steps under τ(t, x).

        Whole steps of ``options.timestep``, the last one shortened to end at ``t1``. A
        :class:`rbc.hold.HeldEffort` (the held command through the actuators' lag) is
        MuJoCo's own (:meth:`_hold_natively`): the steps but the last run in one
        ``mj_step(nstep)`` with no Python callback; any other τ(t, x) is a Python control
        callback at every stage (:meth:`_forces`). The smooth friction and the spring are
        compiled. In mode ``"mujoco"`` the belt's solref is set from the effective mass at
        ``t0`` and its velocity re-set to ``belt_speed`` (its mass, :data:`BELT_MASS`, keeps
        it within 1e-6 m/s over an interval).
        """
        model, data = self.model, self.data
        native = isinstance(effort, HeldEffort)
        self.set_state(x)
        data.time = t0
        if self._belt is not None:
            self._set_belt_solref()
        if native:
            self._hold_natively(effort.hold)
        h, opt = self.options.timestep, self._opt
        steps = max(math.ceil((t1 - t0) / h - 1e-9), 1)
        warnings, self._failure = self._warnings(), None
        with self._stepping(None) if native else self._forces(effort):
            if steps > 1:
                mujoco.mj_step(model, data, nstep=steps - 1)
            opt.timestep = t1 - (t0 + (steps - 1) * h)
            try:
                mujoco.mj_step(model, data)
            finally:
                opt.timestep = h
        self._check(warnings)
        x1 = self.state()
        check_finite("state", t1, x1)
        if self._belt is not None:
            self._remember_end(t1, x1, None if native else effort)
        return x1

    def contact_force(self, q: np.ndarray) -> ContactForce | None:
        """The contact at ``q``: the spring (mode ``"force"``), MuJoCo's (mode ``"mujoco"``).

        In mode ``"mujoco"`` the force is MuJoCo's at the end of the hold interval that
        reached ``q`` (its velocity, effort and solref, forwarded again here); at any other
        ``q`` (e.g. the initial state) MuJoCo's contact at rest (v = 0, τ = 0) there.
        """
        if self.contact is None:
            return None
        if self.mode == "force":
            return self.contact.force(q)
        q = np.asarray(q, dtype=float)
        end = self._ends.get(q.tobytes())
        model, data = self.model, self.data
        if end is None:
            self.set_state(np.concatenate([q, np.zeros(self.n)]))
            self._set_belt_solref()
            effort = lambda t, x: np.zeros(self.n)  # noqa: E731
        else:
            data.time, data.qpos[:], data.qvel[:], data.act[:], data.ctrl[:], solref, effort = end
            model.geom_solref[[self._foot_geom, self._belt_geom]] = solref
        with self._forces(effort):
            mujoco.mj_forward(model, data)
        return self._mujoco_contact()

    # ----------------------------------------------------------- MuJoCo contact
    def effective_mass(self) -> float:
        """m_eff = 1 / (J_z M⁻¹ J_zᵀ) of the foot site in MuJoCo's data [kg] (after forward)."""
        model, data = self.model, self.data
        jacp = np.zeros((3, model.nv))
        mujoco.mj_jacSite(model, data, jacp, None, self._site)
        Jz = jacp[2:3].copy()
        out = np.zeros_like(Jz)
        mujoco.mj_solveM(model, data, out, Jz)
        return 1.0 / float((Jz @ out.T)[0, 0])

    def _set_belt_solref(self) -> None:
        mujoco.mj_kinematics(self.model, self.data)
        mujoco.mj_comPos(self.model, self.data)
        mujoco.mj_makeM(self.model, self.data)
        mujoco.mj_factorM(self.model, self.data)
        m = self.effective_mass()
        damping = 2.0 * self.damping_ratio * np.sqrt(self.contact.stiffness * m)
        solref = belt_solref(self.contact.stiffness, damping, m, self.impedance, self.diag_approx)
        self.model.geom_solref[self._foot_geom] = solref
        self.model.geom_solref[self._belt_geom] = solref

    def _remember_end(self, t1: float, x: np.ndarray, effort: Effort | None) -> None:
        """Keep MuJoCo's state at an interval's end (for :meth:`contact_force` at its q)."""
        if len(self._ends) > 200_000:
            self._ends.clear()
        d = self.data
        solref = self.model.geom_solref[self._foot_geom].copy()
        end = (t1, d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), solref, effort)
        self._ends[x[: self.n].tobytes()] = end

    def _mujoco_contact(self) -> ContactForce:
        """The foot–belt contact in MuJoCo's data (after forward), as a ContactForce."""
        model, data = self.model, self.data
        f = np.zeros(3)
        depth = 0.0
        wrench = np.zeros(6)
        for i in range(data.ncon):
            con = data.contact[i]
            if {con.geom1, con.geom2} != {self._foot_geom, self._belt_geom}:
                continue
            mujoco.mj_contactForce(model, data, i, wrench)
            frame = con.frame.reshape(3, 3)  # rows: normal, tangents (world)
            world = frame.T @ wrench[:3]  # along the normal from geom1 to geom2: on geom2
            f += world if con.geom2 == self._foot_geom else -world
            depth = max(depth, -float(con.dist))
        position = data.site_xpos[self._site].copy()
        mujoco.mj_jacSite(model, data, self._jacobian, None, self._site)
        J = self._jacobian @ self.map.coupling  # (3, n): the framework's coordinates
        tangential = float(np.hypot(f[0], f[1]))
        return ContactForce(depth, float(f[2]), tangential, f, J.T @ f, position)
