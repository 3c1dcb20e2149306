"""URDF ingestion: check a URDF file and build the Pinocchio models of a fixed-base robot.

:func:`load_urdf` reads the file (:func:`check_urdf`: the joints, limits and inertias
urdfdom would silently accept or drop), rewrites what Pinocchio should not see
(:func:`prepare_urdf`: continuous joints as unbounded revolute ones, a welded floating
base), has Pinocchio parse it (urdfdom's complaints on stderr become one
:class:`~rbc.exceptions.URDFParseError`) and couples the mimic joints to their drivers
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
    UnsupportedJointError,
    URDFNotFoundError,
    URDFParseError,
)

#: URDF joint types the framework models (one coordinate each, or none).
SUPPORTED_JOINT_TYPES = ("revolute", "continuous", "prismatic", "fixed")

#: URDF joint types that give a robot a floating base.
FLOATING_JOINT_TYPES = ("floating", "planar")

#: Joint types with one coordinate.
MOVING_JOINT_TYPES = ("revolute", "continuous", "prismatic")

#: Base handling of :meth:`RobotModel.from_urdf`.
BASE_CHOICES = ("auto", "fixed")

#: Placeholder limit written for a continuous joint before Pinocchio parses it [rad];
#: the model then carries ±inf.
_UNBOUNDED = 1.0e9


class MimicJoint(NamedTuple):
    """A URDF joint coupled to a driving joint: q = multiplier · q_driver + offset.

    Attributes:
        name: The mimic joint.
        driver: The driving (actuated) joint it follows.
        multiplier: k [-].
        offset: c [m or rad].
    """

    name: str
    driver: str
    multiplier: float
    offset: float


def _float_attr(path: str, element: ET.Element, key: str, default: float, where: str) -> float:
    text = element.get(key)
    return default if text is None else _number(path, f"{where} {key}", text)


def check_urdf(path: str, base: str = "auto") -> ET.Element:
    """Read a URDF file and check its joints and inertias before Pinocchio parses it.

    Only top-level ``<joint>`` elements are joints (urdfdom ignores the ``<joint>``
    elements of ``<gazebo>``, ``<transmission>`` and other extension blocks).

    Args:
        path: Path to the URDF file.
        base: ``"auto"`` refuses a floating or planar joint; ``"fixed"`` accepts it (it is
            then welded, see :func:`prepare_urdf`).

    Returns:
        The parsed ``<robot>`` element.

    Raises:
        URDFNotFoundError: If ``path`` is not a readable file.
        URDFParseError: If the file is not well-formed XML, has no ``<robot>`` root, a
            joint without a name or type, or a mimic tag naming no moving joint.
        UnsupportedJointError: For a joint type outside :data:`SUPPORTED_JOINT_TYPES`
            (and the floating ones).
        FloatingBaseError: For a floating or planar joint when ``base="auto"``.
        NoMovingJointError: If no joint is revolute, continuous or prismatic.
        LockedJointError: For a revolute or prismatic joint with lower ≥ upper.
    """
    if base not in BASE_CHOICES:
        raise ChoiceError("base", base, list(BASE_CHOICES))
    if not os.path.isfile(path):
        raise URDFNotFoundError(path)
    try:
        root = ET.parse(path).getroot()
    except (ET.ParseError, LookupError, ValueError) as exc:  # LookupError: bad encoding name
        raise URDFParseError(path, str(exc)) from exc
    if root.tag != "robot":
        raise URDFParseError(path, f"root element is <{root.tag}>, expected <robot>")
    joints = root.findall("joint")
    types: dict[str, str] = {}
    for joint in joints:
        name = joint.get("name")
        if name is None:
            raise URDFParseError(path, "a top-level <joint> has no name attribute")
        joint_type = joint.get("type")
        if joint_type is None:
            raise URDFParseError(path, f"joint {name!r} has no type attribute")
        if joint_type in FLOATING_JOINT_TYPES:
            if base == "auto":
                child = joint.find("child")
                link = child.get("link", "?") if child is not None else "?"
                raise FloatingBaseError(
                    path, f"joint {name!r} is of type {joint_type!r} (a floating base)", link
                )
        elif joint_type not in SUPPORTED_JOINT_TYPES:
            raise UnsupportedJointError(path, name, joint_type)
        types[name] = joint_type
    moving = [n for n, t in types.items() if t in MOVING_JOINT_TYPES]
    if not moving:
        raise NoMovingJointError(path, root.get("name", "?"), len(types))
    for joint in joints:
        name, joint_type = joint.get("name"), joint.get("type")
        mimic = joint.find("mimic")
        if joint_type not in MOVING_JOINT_TYPES:
            continue
        if mimic is not None:
            driver = mimic.get("joint")
            if types.get(driver) not in MOVING_JOINT_TYPES:
                raise URDFParseError(
                    path,
                    f"joint {name!r} mimics {driver!r}, which is not a moving joint "
                    f"(moving joints: {moving})",
                )
            continue  # a mimic joint's own limits are not used
        limit = joint.find("limit")
        if joint_type in ("revolute", "prismatic") and limit is not None:
            where = f"joint {name!r} limit"
            lower = _float_attr(path, limit, "lower", 0.0, where)
            upper = _float_attr(path, limit, "upper", 0.0, where)
            if not lower < upper:
                raise LockedJointError(path, name, lower, upper)
    for link in root.findall("link"):
        _check_inertial(path, link)
    return root


def mimic_joints(root: ET.Element) -> list[MimicJoint]:
    """The mimic tags of the moving top-level joints of a checked ``<robot>`` element."""
    out = []
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") not in MOVING_JOINT_TYPES:
            continue
        out.append(
            MimicJoint(
                joint.get("name"),
                mimic.get("joint"),
                float(mimic.get("multiplier", "1")),
                float(mimic.get("offset", "0")),
            )
        )
    return out


def prepare_urdf(root: ET.Element) -> tuple[str, list[str]]:
    """The URDF text Pinocchio parses, and the names of the continuous joints.

    Continuous joints become revolute joints with placeholder limits ±1e9 rad (their
    model limits are then set to ±inf), floating and planar joints become fixed (a
    welded base; only reached with ``base="fixed"``), and ``<mimic>`` tags of fixed
    joints are dropped (they couple nothing).

    Args:
        root: A ``<robot>`` element accepted by :func:`check_urdf` (it is not modified).
    """
    root = ET.fromstring(ET.tostring(root))  # a copy
    continuous = []
    for joint in root.findall("joint"):
        joint_type = joint.get("type")
        if joint_type in FLOATING_JOINT_TYPES:
            joint.set("type", "fixed")
        elif joint_type == "continuous":
            continuous.append(joint.get("name"))
            joint.set("type", "revolute")
            limit = joint.find("limit")
            if limit is None:
                limit = ET.SubElement(joint, "limit", {"effort": "0", "velocity": "0"})
            limit.set("lower", repr(-_UNBOUNDED))
            limit.set("upper", repr(_UNBOUNDED))
        if joint.get("type") == "fixed":
            for mimic in joint.findall("mimic"):
                joint.remove(mimic)
    return ET.tostring(root, encoding="unicode"), continuous


def coupled_model(full: pin.Model, mimics: list[MimicJoint], path: str) -> pin.Model:
    """The model whose coordinates are the driving joints, mimic joints coupled to them.

    Pinocchio's ``JointModelMimic`` must follow the joint it mimics in the model's joint
    order, which is the URDF tree's depth-first order with children sorted by name, so a
    mimic joint can come before its driver (Romeo's ``LFinger21`` before ``LHand``). The
    first joint of each coupled group then carries the group's coordinate: with
    multiplier 1 and offset 0 its angle is the driver's, and the driver becomes a mimic of
    it. Each group's coordinate keeps the driver's name, limits and effort limit
    (:class:`RobotModel` reads them from ``full``).

    Args:
        full: The model with every joint independent.
        mimics: The couplings (mimic joint → driver, multiplier, offset).
        path: The URDF, for error messages.

    Raises:
        URDFParseError: If a mimic joint with multiplier ≠ 1 or offset ≠ 0 comes before its
            driver, or a mimic joint's driver is itself a mimic joint.
    """
    mimicking = {m.name for m in mimics}
    groups: dict[str, list[MimicJoint]] = {}
    for m in mimics:
        if m.driver in mimicking:
            raise URDFParseError(
                path, f"joint {m.name!r} mimics {m.driver!r}, which mimics another joint"
            )
        groups.setdefault(m.driver, []).append(m)
    model = full
    for driver, members in groups.items():
        first = min(members, key=lambda m: full.getJointId(m.name))
        primary = driver
        if full.getJointId(first.name) < full.getJointId(driver):
            if first.multiplier != 1.0 or first.offset != 0.0:
                raise URDFParseError(
                    path,
                    f"mimic joint {first.name!r} (multiplier {first.multiplier:g}, offset "
                    f"{first.offset:g}) comes before its driver {driver!r} in the joint "
                    "order; only multiplier 1 and offset 0 are supported there",
                )
            primary = first.name
        followers = [MimicJoint(driver, primary, 1.0, 0.0)] if primary != driver else []
        followers += [m for m in members if m.name != primary]
        for m in followers:
            model = pin.transformJointIntoMimic(
                model, model.getJointId(primary), model.getJointId(m.name), m.multiplier, m.offset
            )
    return model


def _number(path: str, where: str, text: str | None) -> float:
    try:
        value = float(text if text is not None else "")
    except ValueError:
        raise URDFParseError(path, f"{where} is not a number: {text!r}") from None
    if not np.isfinite(value):
        raise URDFParseError(path, f"{where} is not finite: {text!r}")
    return value


def _check_inertial(path: str, link: ET.Element) -> None:
    """Refuse a link whose mass or inertia is missing, non-finite, negative or unphysical.

    urdfdom drops a malformed ``<inertial>`` with a warning and Pinocchio then builds a
    massless link; this check makes that an error naming the link.
    """
    inertial = link.find("inertial")
    if inertial is None:
        return
    name = link.get("name")
    mass = inertial.find("mass")
    if mass is None:
        raise URDFParseError(path, f"link {name!r}: <inertial> has no <mass>")
    m = _number(path, f"link {name!r} mass", mass.get("value"))
    if m < 0.0:
        raise URDFParseError(path, f"link {name!r}: mass {m} kg is negative")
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
    eig = np.linalg.eigvalsh(inertia)
    if eig[0] < -1e-12 * max(1.0, abs(eig[-1])):
        raise URDFParseError(
            path, f"link {name!r}: inertia is not positive semi-definite (eigenvalues {eig})"
        )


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
    """The Pinocchio models of a checked URDF (:func:`load_urdf`).

    Attributes:
        model: The model whose coordinates are the driving joints (mimic joints as
            ``JointModelMimic``; nq = nv).
        full: The same robot with every mimic joint independent (``model`` itself when
            there is no mimic joint).
        mimics: The couplings of ``full``'s extra joints.
        continuous: Names of the continuous (unbounded) joints.
        root: The parsed ``<robot>`` element.
    """

    model: pin.Model
    full: pin.Model
    mimics: list[MimicJoint]
    continuous: list[str]
    root: ET.Element


def load_urdf(
    path: str, base: str = "auto", armature: float | np.ndarray | None = None
) -> LoadedUrdf:
    """Check a URDF file and build its Pinocchio models.

    Args:
        path: URDF file.
        base: As :func:`check_urdf`.
        armature: Rotor inertia added to each driving joint's diagonal of M
            [kg m² or kg], scalar or shape (n,); default none.

    Raises:
        URDFNotFoundError, URDFParseError, UnsupportedJointError, FloatingBaseError,
        NoMovingJointError, LockedJointError: see :func:`check_urdf`; URDFParseError also
        when urdfdom reports an error.
        ParameterError: On a negative or non-finite armature, or a wrong length.
    """
    root = check_urdf(path, base)
    xml, continuous = prepare_urdf(root)
    mimics = mimic_joints(root)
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
    model = coupled_model(full, mimics, path) if mimics else full
    if armature is not None:
        values = np.broadcast_to(np.asarray(armature, dtype=float), (model.nv,))
        if not np.all(np.isfinite(values)) or np.any(values < 0.0):
            raise ParameterError(f"armature must be finite and >= 0, got {values.tolist()}")
        model.armature = values.copy()
    return LoadedUrdf(model, full, mimics, continuous, root)
