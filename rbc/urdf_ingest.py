"""URDF ingestion: check a URDF file and build the Pinocchio models of a fixed-base robot.

:func:`load_urdf` reads the file (:func:`inspect_urdf`: the joints, limits and masses
urdfdom would silently accept or drop, every problem collected), rewrites what Pinocchio
should not see (:func:`prepare_urdf`: continuous and unlimited joints as unbounded revolute
or prismatic ones, a welded floating base; :func:`mimic_order`: joint names that put every
mimic joint after its driver), has Pinocchio parse it (urdfdom's complaints on stderr
become one :class:`~rbc.exceptions.URDFParseError`), checks the inertia of the bodies the
dynamics use (:func:`check_body_inertias`: fixed-joint subtrees merged, a tolerance
relative to the robot's own inertias) and couples the mimic joints to their drivers
(:func:`coupled_model`). :class:`rbc.model.RobotModel` wraps the result; see
:mod:`rbc.model` for the joints a robot may have.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
import xml.etree.ElementTree as ET
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from rbc.exceptions import (
    ChoiceError,
    FloatingBaseError,
    LockedJointError,
    NoMovingJointError,
    ParameterError,
    RbcError,
    UnsupportedJointError,
    URDFNotFoundError,
    URDFParseError,
)
from rbc.urdf_mimic import (
    MOVING_JOINT_TYPES,
    MimicJoint,
    coupled_model,
    mimic_joints,
    mimic_order,
    rename_joints,
    restore_names,
)

__all__ = [
    "BASE_CHOICES",
    "FLOATING_JOINT_TYPES",
    "INERTIA_TOLERANCE",
    "JOINT_LIMIT_CHOICES",
    "MOVING_JOINT_TYPES",
    "SUPPORTED_JOINT_TYPES",
    "InertiaCheck",
    "LoadedUrdf",
    "MimicJoint",
    "UrdfCheck",
    "check_body_inertias",
    "check_urdf",
    "coupled_model",
    "inspect_urdf",
    "load_urdf",
    "mimic_joints",
    "mimic_order",
    "prepare_urdf",
    "raise_problems",
]

#: URDF joint types the framework models (one coordinate each, or none).
SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")

#: URDF joint types that give a robot a floating base.
FLOATING_JOINT_TYPES = ("floating", "planar")


#: Base handling of :meth:`RobotModel.from_urdf`: ``"fixed"`` welds the root link (or the
#: child of a floating joint) to the world, with a notice when the robot looks meant to
#: float; ``"auto"`` refuses such a robot.
BASE_CHOICES = ("fixed", "auto")

#: How ``<limit lower upper>`` is read: ``"urdf"`` (lower ≥ upper: the joint cannot move)
#: or ``"bullet"`` (as pybullet: lower > upper, or no lower/upper, is an unlimited joint).
JOINT_LIMIT_CHOICES = ("urdf", "bullet")

#: A body inertia whose smallest eigenvalue is negative by less than this fraction of the
#: robot's largest principal inertia is a rounding defect: clipped to positive
#: semi-definite, with a notice. A larger defect is refused.
INERTIA_TOLERANCE = 1e-6

#: Eigenvalues above −this × the largest are rounding of a merged or rotated inertia [-].
_ROUNDING = 1e-12

#: Placeholder limit written for an unbounded joint before Pinocchio parses it [rad or m];
#: the model then carries ±inf.
_UNBOUNDED = 1.0e9


class UrdfCheck(NamedTuple):
    """What :func:`inspect_urdf` found in a URDF file.

    Attributes:
        root: The parsed ``<robot>`` element.
        problems: Every problem found, each an :class:`~rbc.exceptions.RbcError` whose
            message names the fix (empty: the file can be loaded).
        unbounded: Moving joints without position limits: the continuous ones and, with
            ``joint_limits="bullet"``, the unlimited revolute and prismatic ones.
        welded: The floating and planar joints (welded when ``base="fixed"``).
        blocking: The problems that leave no model to build (no moving joint, a mimic tag
            naming no moving joint or in a cycle), also in ``problems``.
    """

    root: ET.Element
    problems: list[RbcError]
    unbounded: list[str]
    welded: list[str]
    blocking: list[RbcError]


def _float_attr(path: str, element: ET.Element, key: str, default: float, where: str) -> float:
    text = element.get(key)
    return default if text is None else _number(path, f"{where} {key}", text)


def _parse(path: str) -> ET.Element:
    if not os.path.isfile(path):
        raise URDFNotFoundError(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, LookupError, ValueError) as exc:  # LookupError: bad encoding name
        raise URDFParseError(path, str(exc)) from exc
    if root.tag != "robot":
        raise URDFParseError(path, f"root element is <{root.tag}>, expected <robot>")
    return root


def _joint_types(path: str, root: ET.Element) -> dict[str, str]:
    """Name → type of the top-level joints; a joint urdfdom cannot read is an error."""
    types: dict[str, str] = {}
    for joint in root.findall("joint"):
        name = joint.get("name")
        if name is None:
            raise URDFParseError(path, "a top-level <joint> has no name attribute")
        joint_type = joint.get("type")
        if joint_type is None:
            raise URDFParseError(path, f"joint {name!r} has no type attribute")
        if joint_type not in SUPPORTED_JOINT_TYPES + FLOATING_JOINT_TYPES:
            raise UnsupportedJointError(path, name, joint_type)
        types[name] = joint_type
    return types


def _limit_problem(
    path: str, joint: ET.Element, joint_limits: str
) -> tuple[bool, tuple[float, float, bool] | None]:
    """(unbounded, None) or (False, (lower, upper, Bullet hint)) of a locking ``<limit>``."""
    name = joint.get("name")
    limit = joint.find("limit")
    given = limit is not None and (limit.get("lower") is not None or limit.get("upper") is not None)
    if joint_limits == "bullet" and not given:
        return True, None
    if limit is None:
        return False, None  # urdfdom refuses it (a revolute or prismatic joint needs <limit>)
    where = f"joint {name!r} limit"
    lower = _float_attr(path, limit, "lower", 0.0, where)
    upper = _float_attr(path, limit, "upper", 0.0, where)
    if lower < upper:
        return False, None
    if joint_limits == "bullet" and lower > upper:
        return True, None
    return False, (lower, upper, joint_limits == "urdf" and (lower > upper or not given))


def inspect_urdf(path: str, base: str = "fixed", joint_limits: str = "urdf") -> UrdfCheck:
    """Read a URDF file and collect its problems before Pinocchio parses it.

    Only top-level ``<joint>`` elements are joints (urdfdom ignores the ``<joint>``
    elements of ``<gazebo>``, ``<transmission>`` and other extension blocks). A mimic
    joint's own limits are not used.

    Args:
        path: Path to the URDF file.
        base: One of :data:`BASE_CHOICES`: ``"auto"`` counts a floating or planar joint as
            a problem; ``"fixed"`` welds it (see :func:`prepare_urdf`).
        joint_limits: One of :data:`JOINT_LIMIT_CHOICES`.

    Returns:
        The parsed file, its problems, its unbounded and its welded joints.

    Raises:
        ChoiceError: On an unknown ``base`` or ``joint_limits``.
        URDFNotFoundError: If ``path`` is not a readable file.
        URDFParseError: If the file is not well-formed XML, has no ``<robot>`` root, a
            joint without a name or type, or a number that is not one.
        UnsupportedJointError: For a joint type outside :data:`SUPPORTED_JOINT_TYPES`
            (and the floating ones).
    """
    if base not in BASE_CHOICES:
        raise ChoiceError("base", base, list(BASE_CHOICES))
    if joint_limits not in JOINT_LIMIT_CHOICES:
        raise ChoiceError("joint_limits", joint_limits, list(JOINT_LIMIT_CHOICES))
    root = _parse(path)
    types = _joint_types(path, root)
    problems: list[RbcError] = []
    blocking: list[RbcError] = []
    welded = [n for n, t in types.items() if t in FLOATING_JOINT_TYPES]
    if welded and base == "auto":
        joint = next(j for j in root.findall("joint") if j.get("name") == welded[0])
        child = joint.find("child")
        link = child.get("link", "?") if child is not None else "?"
        reason = f"joint {welded[0]!r} is of type {types[welded[0]]!r} (a floating base)"
        problems.append(FloatingBaseError(path, reason, link))
    moving = [n for n, t in types.items() if t in MOVING_JOINT_TYPES]
    if not moving:
        blocking.append(NoMovingJointError(path, root.get("name", "?"), len(types)))
    unbounded = [n for n, t in types.items() if t == "continuous"]
    locked: dict[tuple, list[str]] = {}  # (lower, upper, bullet) → joints
    for joint in root.findall("joint"):
        name, joint_type = joint.get("name"), joint.get("type")
        if joint_type not in ("revolute", "prismatic") or joint.find("mimic") is not None:
            continue
        free, limits = _limit_problem(path, joint, joint_limits)
        if free:
            unbounded.append(name)
        if limits is not None:
            locked.setdefault(limits, []).append(name)
    for (lower, upper, bullet), names in locked.items():  # one line per kind of limits
        problems.append(LockedJointError(path, names[0], lower, upper, bullet, names[1:]))
    blocking += _mimic_problems(path, root, types, moving)
    for link in root.findall("link"):
        problem = _mass_problem(path, link)
        if problem is not None:
            problems.append(problem)
    return UrdfCheck(root, [*blocking, *problems], unbounded, welded, blocking)


def check_urdf(path: str, base: str = "fixed", joint_limits: str = "urdf") -> ET.Element:
    """:func:`inspect_urdf`, its problems raised (:func:`raise_problems`); the ``<robot>``."""
    check = inspect_urdf(path, base, joint_limits)
    raise_problems(path, check.problems)
    return check.root


def raise_problems(path: str | None, problems: list[RbcError]) -> None:
    """Raise the one problem as it is, several as one RobotDescriptionError; none: return."""
    from rbc.exceptions import RobotDescriptionError

    if len(problems) == 1:
        raise problems[0]
    if problems:
        raise RobotDescriptionError(path or "robot", problems)


def _mimic_problems(
    path: str, root: ET.Element, types: dict[str, str], moving: list[str]
) -> list[RbcError]:
    found: list[RbcError] = []
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") not in MOVING_JOINT_TYPES:
            continue
        name, driver = joint.get("name"), mimic.get("joint")
        where = f"joint {name!r} mimic"
        _float_attr(path, mimic, "multiplier", 1.0, where)
        _float_attr(path, mimic, "offset", 0.0, where)
        if types.get(driver) not in MOVING_JOINT_TYPES:
            what = "no joint of the file" if driver not in types else f"a {types[driver]} joint"
            found.append(
                URDFParseError(
                    path,
                    f"joint {name!r} mimics {driver!r}, which is {what}; name one of its "
                    f"{len(moving)} moving joints in <mimic joint=...>",
                )
            )
    if not found:
        try:
            mimic_joints(root)
        except ValueError as exc:
            found.append(URDFParseError(path, f"{exc}; break the cycle"))
    return found


def prepare_urdf(root: ET.Element, unbounded=None) -> tuple[str, list[str]]:
    """The URDF text Pinocchio parses, and the names of the unbounded joints.

    Unbounded joints (continuous ones, and those of ``unbounded``) become revolute (or
    prismatic) joints with placeholder limits ±1e9 (their model limits are then set to
    ±inf), floating and planar joints become fixed (a welded base), and ``<mimic>`` tags
    are dropped (:func:`coupled_model` couples the joints).

    Args:
        root: A ``<robot>`` element read by :func:`inspect_urdf` (it is not modified).
        unbounded: The joints without limits (:attr:`UrdfCheck.unbounded`); default the
            continuous joints.
    """
    root = ET.fromstring(ET.tostring(root))  # a copy
    free = set(unbounded or ())
    out = []
    for joint in root.findall("joint"):
        joint_type = joint.get("type")
        name = joint.get("name")
        if joint_type in FLOATING_JOINT_TYPES:
            joint.set("type", "fixed")
        elif joint_type == "continuous" or name in free:
            out.append(name)
            joint.set("type", "revolute" if joint_type == "continuous" else joint_type)
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
            limit.set("lower", repr(-_UNBOUNDED))
            limit.set("upper", repr(_UNBOUNDED))
        for mimic in joint.findall("mimic"):
            joint.remove(mimic)
    return ET.tostring(root, encoding="unicode"), out


def _number(path: str, where: str, text: str | None) -> float:
    try:
        value = float(text if text is not None else "")
    except ValueError:
        raise URDFParseError(path, f"{where} is not a number: {text!r}") from None
    if not np.isfinite(value):
        raise URDFParseError(path, f"{where} is not finite: {text!r}")
    return value


def _link_inertia(path: str, link: ET.Element) -> tuple[float, np.ndarray] | None:
    """(mass [kg], rotational inertia (3, 3) [kg m²]) of a link's ``<inertial>``, or None."""
    inertial = link.find("inertial")
    if inertial is None:
        return None
    name = link.get("name")
    mass = inertial.find("mass")
    if mass is None:
        raise URDFParseError(path, f"link {name!r}: <inertial> has no <mass>")
    m = _number(path, f"link {name!r} mass", mass.get("value"))
    tensor = inertial.find("inertia")
    if tensor is None:
        raise URDFParseError(path, f"link {name!r}: <inertial> has no <inertia>")
    keys = ("ixx", "ixy", "ixz", "iyy", "iyz", "izz")
    i = {k: _number(path, f"link {name!r} inertia {k}", tensor.get(k, "0")) for k in keys}
    inertia = np.array(
        [
            [i["ixx"], i["ixy"], i["ixz"]],
            [i["ixy"], i["iyy"], i["iyz"]],
            [i["ixz"], i["iyz"], i["izz"]],
        ]
    )
    return m, inertia


def _mass_problem(path: str, link: ET.Element) -> RbcError | None:
    """A link's negative mass (urdfdom would drop a malformed ``<inertial>`` silently)."""
    found = _link_inertia(path, link)
    if found is not None and found[0] < 0.0:
        return URDFParseError(
            path, f"link {link.get('name')!r}: mass {found[0]} kg is negative; give mass >= 0"
        )
    return None


class InertiaCheck(NamedTuple):
    """The body inertias of a model, checked (:func:`check_body_inertias`).

    Attributes:
        problems: Bodies whose inertia is not positive semi-definite beyond the tolerance.
        notices: One line per tolerated defect (clipped, merged away or welded).
        clipped: Joint ids whose body inertia was clipped to positive semi-definite.
    """

    problems: list[RbcError]
    notices: list[str]
    clipped: list[int]


def _body_links(model: pin.Model) -> dict[int, list[str]]:
    out: dict[int, list[str]] = {}
    for frame in model.frames:
        if frame.type == pin.FrameType.BODY:
            out.setdefault(int(frame.parentJoint), []).append(frame.name)
    return out


def check_body_inertias(path: str, root: ET.Element, model: pin.Model) -> InertiaCheck:
    """Check the inertias the dynamics use: those of the bodies, fixed-joint links merged.

    A link's own ``<inertia>`` may be slightly indefinite (TIAGo's 1 mg antenna: ±3.5e-8
    kg m²); what matters is the body it is merged into, and nothing welded to the world
    does. A body whose smallest eigenvalue is below −:data:`INERTIA_TOLERANCE` × the
    largest principal inertia of the robot's bodies is a problem; a smaller defect is
    clipped (eigenvalues raised to 0 in ``model``, in place) with a notice; a defect of a
    link only, gone once merged or welded to the world, is a notice.

    Args:
        path: The URDF, for messages.
        root: Its ``<robot>`` element.
        model: The model built from it (every joint independent); changed in place.
    """
    links = _body_links(model)
    eigen = {j: np.linalg.eigvalsh(model.inertias[j].inertia) for j in range(1, model.njoints)}
    scale = max([float(e[-1]) for e in eigen.values()] + [0.0])
    problems: list[RbcError] = []
    notices, clipped, bad_bodies = [], [], set()
    for j, e in eigen.items():
        if e[0] >= -_ROUNDING * scale:  # PSD, or PSD but for the eigen solver's rounding
            continue
        names = ", ".join(repr(x) for x in links.get(j, [model.names[j]]))
        if scale <= 0.0 or -e[0] > INERTIA_TOLERANCE * scale:
            problems.append(
                URDFParseError(
                    path,
                    f"the body of joint {model.names[j]!r} (links {names}) has an inertia "
                    f"that is not positive semi-definite (eigenvalues {e}); correct the "
                    "<inertia> of those links",
                )
            )
            continue
        values, vectors = np.linalg.eigh(model.inertias[j].inertia)
        fixed = vectors @ np.diag(np.clip(values, 0.0, None)) @ vectors.T
        old = model.inertias[j]
        model.inertias[j] = pin.Inertia(old.mass, old.lever, fixed)
        clipped.append(j)
        bad_bodies.add(j)
        notices.append(
            f"{path}: the body of joint {model.names[j]!r} (links {names}) has an inertia "
            f"eigenvalue of {e[0]:.2g} kg m² (within {INERTIA_TOLERANCE:g} of the robot's "
            f"largest, {scale:.3g} kg m²): clipped to 0"
        )
    body_of = {name: j for j, names in links.items() for name in names}
    merged = []
    for link in root.findall("link"):
        found = _link_inertia(path, link)
        if found is None:
            continue
        e = np.linalg.eigvalsh(found[1])
        j = body_of.get(link.get("name"), 0)
        if e[0] < -1e-12 * max(1.0, abs(e[-1])) and j not in bad_bodies:
            merged.append((link.get("name"), float(e[0]), j))
    if merged:
        name, low, j = merged[0]
        more = f" and {len(merged) - 1} more link(s)" if len(merged) > 1 else ""
        where = (
            "is welded to the world and does not enter the dynamics"
            if j == 0
            else f"is merged into the body of joint {model.names[j]!r}, whose inertia is "
            "positive semi-definite"
        )
        notices.append(
            f"{path}: link {name!r}{more}: <inertia> not positive semi-definite (eigenvalue "
            f"{low:.2g} kg m²); it {where}"
        )
    return InertiaCheck(problems, notices, clipped)


@contextlib.contextmanager
def _captured_stderr():
    """Collect what C++ libraries write to file descriptor 2 during the block.

    Yields a list that is filled with the captured lines when the block ends. The lines
    are not echoed: the caller turns them into one clear error or drops them.
    """
    lines: list[str] = []
    try:
        saved = os.dup(2)
    except OSError:  # no usable stderr: nothing to capture
        yield lines
        return
    with tempfile.TemporaryFile(mode="w+b") as sink:
        os.dup2(sink.fileno(), 2)
        try:
            yield lines
        finally:
            os.dup2(saved, 2)
            os.close(saved)
            sink.seek(0)
            text = sink.read().decode(errors="replace")
            lines.extend(ln.strip() for ln in text.splitlines() if ln.strip())


class LoadedUrdf(NamedTuple):
    """The Pinocchio models of a URDF (:func:`load_urdf`).

    Attributes:
        model: The model whose coordinates are the driving joints (mimic joints as
            ``JointModelMimic``; nq = nv).
        full: The same robot with every mimic joint independent (``model`` itself when
            there is no mimic joint).
        mimics: The couplings of ``full``'s extra joints.
        continuous: Names of the unbounded joints (continuous, or unlimited by
            ``joint_limits="bullet"``).
        root: The parsed ``<robot>`` element.
        problems: The description's problems (:func:`inspect_urdf`, the body inertias);
            :meth:`rbc.model.RobotModel.from_urdf` adds its own and raises them all.
        notices: One line each: what was tolerated or changed (welded base, clipped
            inertia).
    """

    model: pin.Model
    full: pin.Model
    mimics: list[MimicJoint]
    continuous: list[str]
    root: ET.Element
    problems: list[RbcError]
    notices: list[str]


def _build(path: str, xml: str) -> pin.Model:
    failure = None
    full = None
    with _captured_stderr() as messages:
        try:
            full = pin.buildModelFromXML(xml)
        except (RuntimeError, ValueError) as exc:
            failure = exc
    # urdfdom explains a malformed element on stderr (and sometimes carries on)
    errors = [ln.removeprefix("Error:").strip() for ln in messages if ln.startswith("Error")]
    if failure is not None or errors:
        reason = errors[0] if errors else str(failure).strip().splitlines()[0]
        raise URDFParseError(path, f"urdfdom: {reason}") from failure
    return full


def load_urdf(
    path: str,
    base: str = "fixed",
    armature: float | np.ndarray | None = None,
    joint_limits: str = "urdf",
) -> LoadedUrdf:
    """Read a URDF file, collect its problems and build its Pinocchio models.

    Args:
        path: URDF file.
        base: As :func:`inspect_urdf`.
        armature: Rotor inertia added to each driving joint's diagonal of M
            [kg m² or kg], scalar or shape (n,); default none.
        joint_limits: As :func:`inspect_urdf`.

    Raises:
        ChoiceError, URDFNotFoundError, URDFParseError, UnsupportedJointError: see
            :func:`inspect_urdf`; URDFParseError also when urdfdom reports an error.
        RbcError: The problems found, when Pinocchio cannot be given the file (no moving
            joint, a bad mimic tag) (:func:`raise_problems`).
        ParameterError: On a negative or non-finite armature, or a wrong length.
    """
    check = inspect_urdf(path, base, joint_limits)
    if check.blocking:
        raise_problems(path, check.problems)
    xml, unbounded = prepare_urdf(check.root, check.unbounded)
    mimics = mimic_joints(check.root)
    try:
        names = mimic_order(check.root, mimics)
    except ValueError as exc:
        raise_problems(path, [*check.problems, URDFParseError(path, str(exc))])
    full = _build(path, rename_joints(xml, names))
    restore_names(full, names)
    inertias = check_body_inertias(path, check.root, full)
    model = coupled_model(full, mimics, path) if mimics else full
    if armature is not None:
        values = np.broadcast_to(np.asarray(armature, dtype=float), (model.nv,))
        if not np.all(np.isfinite(values)) or np.any(values < 0.0):
            raise ParameterError(f"armature must be finite and >= 0, got {values.tolist()}")
        model.armature = values.copy()
    notices = list(inertias.notices)
    return LoadedUrdf(
        model,
        full,
        mimics,
        unbounded,
        check.root,
        [*check.problems, *inertias.problems],
        notices,
    )
