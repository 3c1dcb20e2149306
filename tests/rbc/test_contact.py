"""The belt contact's force: the cheap evaluation gives the straightforward formula's bits.

:meth:`rbc.contact.PlaneContact.force` runs the joints' forward kinematics and the one
frame's placement, and the frame's Jacobian only in contact. The reference here is the
formula as first written: the kinematics of every frame, the frame's origin, the spring
and its friction, and ``computeFrameJacobian`` after them. Every field must agree bit for
bit (signed zeros included) — the contact feeds the plant, the estimator and the law.
"""

from __future__ import annotations

import copy
import pickle

import numpy as np
import pinocchio as pin
import pytest

from rbc.contact import ContactForce, MeasuredContact, PlaneContact
from rbc.exceptions import StateShapeError
from robots.prosthesis.parameters import X_INITIAL
from tests.utils import belt, leg

_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED


def reference_force(contact: PlaneContact, q: np.ndarray) -> ContactForce:
    """The spring contact from every frame's kinematics and a separate Jacobian."""
    model, data = contact.robot.model, contact.robot.data
    pin.framesForwardKinematics(model, data, q)
    position = np.array(data.oMf[contact.frame_id].translation)
    penetration = max(contact.height - float(position[2]), 0.0)
    normal = contact.stiffness * penetration
    tangential = contact.friction_coefficient * normal
    f = tangential * contact.belt_direction
    f[2] += normal
    if normal > 0.0:
        J = pin.computeFrameJacobian(model, data, q, contact.frame_id, _WORLD_ALIGNED)[:3]
        return ContactForce(penetration, normal, tangential, f, J.T @ f, position, J)
    return ContactForce(penetration, normal, tangential, f, np.zeros(q.size), position, None)


def reference_measured(contact: MeasuredContact, q: np.ndarray) -> ContactForce:
    """The held force mapped by the frame's Jacobian, from every frame's kinematics."""
    robot, f = contact.robot, contact.measured
    model, data = robot.model, robot.data
    modelled = None if contact.model is None else reference_force(contact.model, q)
    pin.framesForwardKinematics(model, data, q)
    position = np.array(data.oMf[contact.frame_id].translation)
    depth = 0.0 if modelled is None else modelled.penetration
    J = None if modelled is None else modelled.jacobian
    if not np.any(f):
        return ContactForce(depth, 0.0, 0.0, f.copy(), np.zeros(robot.n), position, J)
    frame_jacobian = pin.computeFrameJacobian(model, data, q, contact.frame_id, _WORLD_ALIGNED)[:3]
    J = frame_jacobian if modelled is None else J
    tangential = float(np.hypot(f[0], f[1]))
    return ContactForce(depth, float(f[2]), tangential, f.copy(), frame_jacobian.T @ f, position, J)


def assert_same_bits(actual: ContactForce, expected: ContactForce) -> None:
    """Every field of two contact states equal bit for bit (None where None)."""
    for name, a, b in zip(ContactForce._fields, actual, expected, strict=True):
        if b is None:
            assert a is None, name
            continue
        a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name


def configurations(contact: PlaneContact, count: int) -> list[np.ndarray]:
    """``count`` leg configurations around the start, about half with the foot in the belt."""
    rng = np.random.default_rng(7)
    base = X_INITIAL[:3].copy()
    base[0] += contact.force(base).position[2] - contact.height  # the foot on the belt
    qs = [base + rng.normal(0.0, [0.02, 0.3, 0.3]) for _ in range(count)]
    inside = sum(contact.force(q).normal > 0.0 for q in qs)
    assert 0.2 * count < inside < 0.8 * count  # both branches are exercised
    return qs


@pytest.mark.parametrize("friction", [0.0, 0.35])
def test_the_spring_contact_is_the_formulas_numbers_bit_for_bit(friction):
    """The spring's force and generalized_force: the reference's bits, in and out of the belt."""
    robot = leg()
    contact = PlaneContact(robot, "foot", belt(robot).height, 2.0e5, friction)
    for q in configurations(contact, 200):
        state = contact.force(q)
        assert_same_bits(state, reference_force(contact, q))
        generalized = contact.generalized_force(q)
        assert generalized.tobytes() == state.generalized.tobytes()


@pytest.mark.parametrize("model", ["none", "this robot's", "another robot's"])
def test_the_measured_contact_is_the_formulas_numbers_bit_for_bit(model):
    """MeasuredContact with and without the belt model, a zero and a non-zero reading."""
    robot = leg()
    belt_model = {"none": None, "this robot's": belt(robot), "another robot's": belt(leg())}
    contact = MeasuredContact(robot, "foot", model=belt_model[model])
    for i, q in enumerate(configurations(belt(robot), 60)):
        contact.hold(np.zeros(3) if i % 3 == 0 else np.array([-80.0, 2.0, 400.0 + i]))
        state = contact.force(q)
        assert_same_bits(state, reference_measured(contact, q))
        assert contact.generalized_force(q).tobytes() == state.generalized.tobytes()


def test_a_copied_or_pickled_contact_is_evaluated_on_its_own_model():
    """A copy (or an unpickled contact) reads its own robot's data, not the original's."""
    robot = leg()
    contact = belt(robot)
    q_in, q_out = configurations(contact, 20)[:2]
    expected = contact.force(q_in)
    contact.force(q_out)  # the original's data last at q_out
    for other in (copy.deepcopy(contact), pickle.loads(pickle.dumps(contact))):
        assert other.robot.data is not robot.data
        assert_same_bits(other.force(q_in), expected)
        contact.force(q_out)  # moves the original's data, not the copy's
        assert_same_bits(other.force(q_in), expected)


def test_the_contact_state_owns_its_arrays():
    """A result is not a view of Pinocchio's data: a later call leaves it as it was."""
    robot = leg()
    contact = belt(robot)
    first, second = configurations(contact, 20)[:2]
    state = contact.force(first)
    kept = [None if a is None else np.array(a) for a in state]
    contact.force(second)
    robot.frame_placement(second, "shank")  # other users of the model's data
    for a, b in zip(state, kept, strict=True):
        assert (a is None and b is None) or np.array_equal(a, b)


def test_a_wrong_configuration_is_refused():
    """The checked entries refuse a q of the wrong length with the expected shape."""
    robot = leg()
    contact = belt(robot)
    measured = MeasuredContact(robot, "foot", model=contact)
    for call in (contact.force, contact.generalized_force, measured.force):
        with pytest.raises(StateShapeError, match="q"):
            call(np.zeros(robot.n + 1))


def test_the_generalized_force_product_is_matmuls_numbers():
    """Jᵀf as ``np.dot(f, J)`` is ``J.T @ f`` bit for bit (the same BLAS product).

    On the Jacobians' layout (Pinocchio's (6, n) rows, the first three) and forces over
    many magnitudes, with zero components as in the belt's force.
    """
    rng = np.random.default_rng(3)
    for n in (1, 3, 7):
        for _ in range(2000):
            J = rng.normal(0.0, 1.0, (6, n)) * 10.0 ** rng.integers(-3, 3)
            f = rng.normal(0.0, 300.0, 3) * 10.0 ** rng.integers(-3, 3)
            f[1] *= rng.integers(0, 2)
            assert np.dot(f, J[:3]).tobytes() == (J[:3].T @ f).tobytes()
