"""Penalty contact of a robot frame against a horizontal plane (a treadmill belt).

The plane is z = ``height`` in world coordinates (z up). When the frame's origin is
below it by a penetration d > 0, the plane pushes with a normal force
F_Z = k · d (upward) and a tangential force of magnitude F_X = β · F_Z along the
belt's direction of travel. The world force f = F_X · t̂ + F_Z · ẑ acts at the frame
origin and maps to generalized forces τ_ext = Jᵀ f (J: linear part of the frame
Jacobian, LOCAL_WORLD_ALIGNED). For the prosthesis, τ_ext = −T_e of the paper's
equation (2).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from rbc.exceptions import ParameterError
from rbc.model import RobotModel


class ContactForce(NamedTuple):
    """Contact state at one instant.

    Attributes:
        penetration: Depth of the frame below the plane, ≥ 0 [m].
        normal: Normal force magnitude F_Z ≥ 0 [N].
        tangential: Tangential force magnitude F_X = β F_Z ≥ 0 [N].
        force_world: World force on the robot at the frame, shape (3,) [N].
        generalized: Jᵀ f, shape (n,) [N or N m].
        position: World position of the frame, shape (3,) [m].
        jacobian: The frame's linear Jacobian in world axes, shape (3, n), in contact;
            None out of contact (or where the contact model does not give it).
    """

    penetration: float
    normal: float
    tangential: float
    force_world: np.ndarray
    generalized: np.ndarray
    position: np.ndarray
    jacobian: np.ndarray | None = None


@dataclass
class PlaneContact:
    """Spring contact of one frame against the plane z = ``height``.

    Attributes:
        robot: The robot model.
        frame: Name of the contact frame (its origin is the contact point).
        height: World z of the plane [m] (the belt at depth S_z is ``-S_z``).
        stiffness: Spring constant k [N/m].
        friction_coefficient: β, ratio F_X / F_Z [-].
        belt_direction: Unit vector in the plane along which F_X acts on the foot
            (the belt's motion), shape (3,). Default −x: the belt runs backward.
    """

    robot: RobotModel
    frame: str
    height: float
    stiffness: float
    friction_coefficient: float = 0.0
    belt_direction: np.ndarray = field(default_factory=lambda: np.array([-1.0, 0.0, 0.0]))

    def __post_init__(self) -> None:
        self.frame_id = self.robot.frame_id(self.frame)
        if not self.stiffness >= 0.0:
            raise ParameterError(f"contact stiffness must be >= 0 N/m, got {self.stiffness}")
        if not self.friction_coefficient >= 0.0:
            raise ParameterError(
                f"contact friction coefficient must be >= 0, got {self.friction_coefficient}"
            )
        d = np.asarray(self.belt_direction, dtype=float)
        if d.shape != (3,) or abs(d[2]) > 1e-12 or not np.linalg.norm(d) > 0:
            raise ParameterError(
                f"belt_direction must be a non-zero horizontal 3-vector, got {self.belt_direction}"
            )
        self.belt_direction = d / np.linalg.norm(d)

    def force(self, q: np.ndarray) -> ContactForce:
        """Contact force and its generalized counterpart at configuration ``q``."""
        robot = self.robot
        q = robot.check_vector(q)
        model, data = robot.model, robot.data
        pin.framesForwardKinematics(model, data, q)
        position = np.array(data.oMf[self.frame_id].translation)  # (3,) [m]
        penetration = max(self.height - float(position[2]), 0.0)
        normal = self.stiffness * penetration
        tangential = self.friction_coefficient * normal
        f = tangential * self.belt_direction
        f[2] += normal
        if normal > 0.0:
            J = pin.computeFrameJacobian(
                model, data, q, self.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
            )[:3]  # (3, n), world axes: the linear rows
            generalized = J.T @ f
        else:
            J, generalized = None, np.zeros(robot.n)
        return ContactForce(penetration, normal, tangential, f, generalized, position, J)

    def generalized_force(self, q: np.ndarray) -> np.ndarray:
        """Jᵀf of the contact at ``q``, shape (n,) [N or N m] (see :meth:`force`)."""
        return self.force(q).generalized
