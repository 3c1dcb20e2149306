"""What the simulator integrates: a plant q̈ = f(q, q̇, τ) and the contact it feels.

:class:`Plant` is the protocol :func:`rbc.simulation.simulate`, :mod:`rbc.hold` and the
simulated device (``realtime.sim_device``) integrate; :class:`RigidBodyPlant` is a URDF robot
with its joint friction and an optional plane contact. A plant may also step itself over a
hold interval (:class:`rbc.hold.SelfSteppingPlant`, e.g. a physics engine's own stepper).
"""

from __future__ import annotations

from typing import Protocol

import numpy as np

from rbc.contact import ContactForce, PlaneContact
from rbc.model import RobotModel

__all__ = ["Plant", "RigidBodyPlant", "foot_force"]


class Plant(Protocol):
    """What the simulator integrates: q̈ = f(q, q̇, τ), plus the contact it feels."""

    n: int

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations, shape (n,), under actuator efforts ``tau`` (n,)."""

    def contact_force(self, q: np.ndarray) -> ContactForce | None:
        """The contact at ``q`` (None without contact)."""


def foot_force(plant: Plant, q: np.ndarray) -> np.ndarray:
    """The plant's true contact force on the robot at ``q``: world axes, shape (3,) [N].

    What a foot load cell reads (:class:`rbc.device.Device`): the belt spring and its
    friction on :class:`RigidBodyPlant`, MuJoCo's contact (``mj_contactForce``) on
    :class:`rbc.mujoco_plant.MujocoPlant`; zeros out of contact or without a contact.
    """
    contact = plant.contact_force(q)
    return np.zeros(3) if contact is None else np.array(contact.force_world, dtype=float)


class RigidBodyPlant:
    """A URDF robot (with its joint friction) and an optional plane contact.

    Args:
        robot: The plant's model (may differ from the controller's).
        contact: Penalty contact of a frame against a plane, or ``None``.
    """

    def __init__(self, robot: RobotModel, contact: PlaneContact | None = None) -> None:
        self.robot = robot
        self.contact = contact
        self.n = robot.n

    def contact_force(self, q: np.ndarray) -> ContactForce | None:
        """The plane contact at ``q``, or None."""
        return None if self.contact is None else self.contact.force(q)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹(τ + Jᵀf − C q̇ − G − R), shape (n,)."""
        return self.acceleration_unchecked(*self.robot.check_state(q, v, tau)[:3])

    def acceleration_unchecked(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """:meth:`acceleration` of float arrays of shape (n,), not checked (per RK4 stage)."""
        contact = self.contact
        ext = None if contact is None else contact.force(q).generalized
        return self.robot.forward_dynamics_unchecked(q, v, tau, ext)

    def damping_rate(self, q: np.ndarray, v: np.ndarray) -> float:
        """ρ = max |λ(M⁻¹ ∂R/∂q̇)|, the fastest velocity relaxation [1/s] (see the module)."""
        M = self.robot.mass_matrix(q)
        rates = np.linalg.eigvals(np.linalg.solve(M, self.robot.friction_derivative(v)))
        return float(np.max(np.abs(rates)))

    def state_jacobian(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """∂ẋ/∂x of x = (q, q̇) under held ``tau`` (contact left out), shape (2n, 2n)."""
        n = self.n
        da_dq, da_dv = self.robot.acceleration_jacobian(q, v, tau)
        J = np.zeros((2 * n, 2 * n))
        J[:n, n:] = np.eye(n)
        J[n:, :n] = da_dq
        J[n:, n:] = da_dv
        return J
