"""Mimic joints of a URDF: their couplings, a joint order Pinocchio accepts, the coupled model.

:func:`mimic_joints` reads the ``<mimic>`` tags (chains resolved), :func:`mimic_order`
renames the joints so that Pinocchio puts every mimic joint after its driver whatever the
names, and :func:`coupled_model` makes each mimic joint Pinocchio's ``JointModelMimic`` of
its driver. :func:`rbc.urdf_ingest.load_urdf` calls them in that order.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from typing import NamedTuple

import pinocchio as pin

from rbc.exceptions import URDFParseError

#: Joint types with one coordinate.
MOVING_JOINT_TYPES = ("revolute", "continuous", "prismatic")

#: Prefix of the temporary joint names of :func:`mimic_order`.
_ORDER_PREFIX = "__rbc_joint_"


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


def mimic_joints(root: ET.Element) -> list[MimicJoint]:
    """The mimic couplings of the moving top-level joints of a ``<robot>`` element.

    A mimic of a mimic joint is coupled to the last driver of the chain (multipliers and
    offsets composed exactly: q = k₁ (k₂ q_d + c₂) + c₁).

    Raises:
        ValueError: If mimic tags form a cycle.
    """
    direct = {}
    for joint in root.findall("joint"):
        mimic = joint.find("mimic")
        if mimic is None or joint.get("type") not in MOVING_JOINT_TYPES:
            continue
        name = joint.get("name")
        direct[name] = MimicJoint(
            name,
            mimic.get("joint"),
            float(mimic.get("multiplier", "1")),
            float(mimic.get("offset", "0")),
        )
    out = []
    for m in direct.values():
        multiplier, offset, driver, seen = m.multiplier, m.offset, m.driver, {m.name}
        while driver in direct:
            if driver in seen:
                raise ValueError(f"the mimic tags of joints {sorted(seen)} form a cycle")
            seen.add(driver)
            step = direct[driver]
            offset += multiplier * step.offset
            multiplier *= step.multiplier
            driver = step.driver
        out.append(MimicJoint(m.name, driver, multiplier, offset))
    return out


def _children(root: ET.Element) -> tuple[str | None, dict[str, list[tuple[str, str]]]]:
    """(root link, parent link → [(joint, child link)] sorted by joint name, as urdfdom)."""
    tree: dict[str, list[tuple[str, str]]] = {}
    children = set()
    for joint in root.findall("joint"):
        parent, child = joint.find("parent"), joint.find("child")
        if parent is None or child is None:
            continue
        tree.setdefault(parent.get("link"), []).append((joint.get("name"), child.get("link")))
        children.add(child.get("link"))
    for branches in tree.values():
        branches.sort()
    roots = [x.get("name") for x in root.findall("link") if x.get("name") not in children]
    return (roots[0] if len(roots) == 1 else None), tree


def _subtree_joints(tree, link: str) -> set[str]:
    out, stack = set(), [link]
    while stack:
        for joint, child in tree.get(stack.pop(), []):
            out.add(joint)
            stack.append(child)
    return out


def _ordered_branches(tree, link: str, mimics: dict[str, str]) -> list[tuple[str, str]]:
    """The branches of ``link``, a branch holding a driver before one holding its mimic."""
    branches = tree.get(link, [])
    if len(branches) < 2:
        return branches
    held = [_subtree_joints(tree, child) | {joint} for joint, child in branches]
    after = {i: set() for i in range(len(branches))}  # i must come before each of after[i]
    for i, a in enumerate(held):
        for k, b in enumerate(held):
            if i != k and any(mimics.get(m) in a for m in b):
                after[i].add(k)
    indegree = {k: sum(k in s for s in after.values()) for k in after}
    order = []
    while len(order) < len(branches):
        ready = [k for k in sorted(indegree) if indegree[k] == 0 and k not in order]
        if not ready:
            raise ValueError(f"the branches at link {link!r} hold each other's mimic drivers")
        order.append(ready[0])
        for k in after[ready[0]]:
            indegree[k] -= 1
    return [branches[k] for k in order]


def mimic_order(root: ET.Element, mimics: list[MimicJoint]) -> dict[str, str]:
    """Temporary joint names that make Pinocchio put every mimic joint after its driver.

    Pinocchio's ``JointModelMimic`` must follow the joint it mimics in the model's joint
    order, which is the URDF tree's depth-first order with sibling joints sorted by name
    (NAO's ``RFinger11`` sorts before its driver ``RHand``). Renaming every joint by its
    place in a depth-first order whose sibling branches put a driver's branch before its
    mimics' (and otherwise keep the name order) changes the coordinates' order only;
    :func:`load_urdf` gives the model back its names.

    Args:
        root: The ``<robot>`` element.
        mimics: Its couplings (:func:`mimic_joints`).

    Returns:
        Original joint name → temporary name; empty when the name order already works.

    Raises:
        ValueError: If no sibling order works (a mimic joint above its driver in the tree,
            or two branches holding each other's drivers).
    """
    link, tree = _children(root)
    if link is None or not mimics:
        return {}
    driver_of = {m.name: m.driver for m in mimics}
    natural = _depth_first(tree, link, lambda x: tree.get(x, []))
    place = {name: k for k, name in enumerate(natural)}
    if all(place[m.driver] < place[m.name] for m in mimics):
        return {}
    order = _depth_first(tree, link, lambda x: _ordered_branches(tree, x, driver_of))
    place = {name: k for k, name in enumerate(order)}
    for m in mimics:
        if place[m.driver] > place[m.name]:
            raise ValueError(f"mimic joint {m.name!r} is above its driver {m.driver!r}")
    return {name: f"{_ORDER_PREFIX}{k:05d}" for k, name in enumerate(order)}


def _depth_first(tree, link: str, branches) -> list[str]:
    out = []
    for joint, child in branches(link):
        out.append(joint)
        out += _depth_first(tree, child, branches)
    return out


def rename_joints(xml: str, names: dict[str, str]) -> str:
    """``xml`` with its top-level joints renamed (``names``: old → new)."""
    if not names:
        return xml
    root = ET.fromstring(xml)
    for joint in root.findall("joint"):
        joint.set("name", names[joint.get("name")])
    return ET.tostring(root, encoding="unicode")


def restore_names(model: pin.Model, names: dict[str, str]) -> None:
    """Give the joints and joint frames of ``model`` their original names (in place)."""
    original = {new: old for old, new in names.items()}
    for j in range(model.njoints):
        model.names[j] = original.get(model.names[j], model.names[j])
    for frame in model.frames:
        if frame.name in original:
            frame.name = original[frame.name]


def coupled_model(full: pin.Model, mimics: list[MimicJoint], path: str) -> pin.Model:
    """The model whose coordinates are the driving joints, mimic joints coupled to them.

    Each mimic joint becomes Pinocchio's ``JointModelMimic`` of its driver with the
    URDF's multiplier and offset, exactly. ``full`` must put every driver before its mimic
    joints (:func:`mimic_order`).

    Args:
        full: The model with every joint independent.
        mimics: The couplings (mimic joint → driver, multiplier, offset), chains resolved.
        path: The URDF, for error messages.

    Raises:
        URDFParseError: If a mimic joint comes before its driver in ``full``.
    """
    model = full
    for m in sorted(mimics, key=lambda m: full.getJointId(m.name)):
        primary, secondary = model.getJointId(m.driver), model.getJointId(m.name)
        if full.getJointId(m.driver) > full.getJointId(m.name):
            raise URDFParseError(path, f"mimic joint {m.name!r} comes before its driver")
        model = pin.transformJointIntoMimic(model, primary, secondary, m.multiplier, m.offset)
    return model
