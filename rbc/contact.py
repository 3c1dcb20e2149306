"""Penalty contact of a robot frame against a horizontal plane (a treadmill belt).

The plane is z = ``height`` in world coordinates (z up). When the frame's origin is
below it by a penetration d > 0, the plane pushes with a normal force
F_Z = k · d (upward) and a tangential force of magnitude F_X = β · F_Z along the
belt's direction of travel. The world force f = F_X · t̂ + F_Z · ẑ acts at the frame
origin and maps to generalized forces τ_ext = Jᵀ f (J: linear part of the frame
Jacobian, LOCAL_WORLD_ALIGNED). For the prosthesis, τ_ext = −T_e of the paper's
equation (2).

:class:`MeasuredContact` is the same interface fed by a sensor instead of a law: the force a
foot load cell measured (``rbc.control.Measurement.force``), held from tick to tick, mapped
by the frame's Jacobian at the controller's configuration. A law compensates with it what
the plant's contact actually did rather than what the spring model says
(``--contact-force measured``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from rbc.exceptions import ParameterError, StateShapeError
from rbc.model import RobotModel

#: The frame Jacobian's axes: the frame's origin, world-aligned.
_WORLD_ALIGNED = pin.ReferenceFrame.LOCAL_WORLD_ALIGNED

#: ``tuple.__new__``: a NamedTuple from a tuple without its Python-level ``__new__`` (per call).
_new = tuple.__new__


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


class _FrameKinematics:
    """The contact frame's Jacobian and origin in one Pinocchio call (both contacts' base).

    Needs ``robot`` and ``frame_id``; keeps a live view of the frame's origin in the
    model's data (``_origin``, dropped when pickled or copied).
    """

    robot: RobotModel
    frame_id: int
    _origin: tuple | None = None  # (data, a live view of the frame's origin in it)

    def __getstate__(self) -> dict:
        """Pickle and copy without the view into the model's data (made again on use)."""
        return {**self.__dict__, "_origin": None}

    def placed(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The frame's Jacobian and origin at q (float, shape (n,), not checked): one call.

        ``computeFrameJacobian`` runs the kinematics of the frame's supporting joints and
        places the frame on the way: the placement of the joints' forward kinematics, bit
        for bit.

        Returns:
            The Jacobian (LOCAL_WORLD_ALIGNED: linear rows first), shape (6, n), a new
            array; the frame's origin [m], shape (3,), a view into the model's data (valid
            until its next kinematics).
        """
        robot = self.robot
        data = robot.data
        J = pin.computeFrameJacobian(robot.model, data, q, self.frame_id, _WORLD_ALIGNED)
        origin = self._origin
        if origin is None or origin[0] is not data:
            origin = self._origin = (data, data.oMf[self.frame_id].translation)
        return J, origin[1]


@dataclass
class PlaneContact(_FrameKinematics):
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

    def spring(self, z: float) -> tuple[float, float, float]:
        """(penetration d [m], F_Z = k d, F_X = β F_Z [N]) with the frame's origin at height z.

        d = max(height − z, 0) (a NaN stays NaN: no force is then applied).
        """
        depth = self.height - z
        penetration = 0.0 if 0.0 > depth else depth
        normal = self.stiffness * penetration
        return penetration, normal, self.friction_coefficient * normal

    def world_force(self, normal: float, tangential: float) -> np.ndarray:
        """The world force f = F_X t̂ + F_Z ẑ, shape (3,) [N] (t̂ scaled, F_Z added to z)."""
        x, y, z = self.belt_direction.tolist()
        return np.array((tangential * x, tangential * y, tangential * z + normal))

    def force(self, q: np.ndarray) -> ContactForce:
        """Contact force and its generalized counterpart at configuration ``q`` (n,)."""
        return self.force_unchecked(self.robot.check_vector(q))

    def force_unchecked(self, q: np.ndarray) -> ContactForce:
        """:meth:`force` of a float array q of shape (n,), not checked (per-tick callers).

        One Pinocchio call (:meth:`placed`); Jᵀf only in contact.
        """
        J, origin = self.placed(q)
        penetration, normal, tangential = self.spring(origin.item(2))
        f = self.world_force(normal, tangential)
        if normal > 0.0:
            J = J[:3]  # (3, n), world axes: the linear rows
            generalized = np.dot(f, J)  # Jᵀf (J.T @ f's BLAS call, without matmul's cost)
        else:
            J, generalized = None, np.zeros(self.robot.n)
        position = origin.copy()  # (3,) [m]
        return _new(ContactForce, (penetration, normal, tangential, f, generalized, position, J))

    def generalized_force(self, q: np.ndarray) -> np.ndarray:
        """Jᵀf of the contact at ``q``, shape (n,) [N or N m] (see :meth:`force`).

        :meth:`force`'s ``generalized``, without the rest of the contact state (a law's
        compensation).
        """
        J, origin = self.placed(self.robot.check_vector(q))
        _, normal, tangential = self.spring(origin.item(2))
        if not normal > 0.0:
            return np.zeros(self.robot.n)
        return np.dot(self.world_force(normal, tangential), J[:3])  # Jᵀf


class MeasuredContact(_FrameKinematics):
    """The contact as a load cell measured it: a held world force at one frame.

    Quacks like :class:`PlaneContact` for a law's compensation and an estimator's prediction
    (``force(q)``, ``generalized_force(q)``): the held force f (world axes, on the robot) at
    the frame's origin, τ_ext = J(q)ᵀ f with J the frame's linear Jacobian
    (LOCAL_WORLD_ALIGNED) at the configuration asked for. The force is what the sensor said at
    the last :meth:`hold` (zero-order hold between samples).

    With a ``model`` (the belt the controller models) the contact also carries what a
    linearisation needs of it: the model's ``stiffness``, ``friction_coefficient``,
    ``belt_direction`` and ``height``, and in :meth:`force` the model's penetration and
    Jacobian at q (an estimator's linearised contact stiffness); before the first reading
    :meth:`force` is the model's (an estimator's start, before the first tick).

    Args:
        robot: The controller's model.
        frame: Name of the frame the load cell reads the contact at (the contact frame).
        model: The modelled contact at that frame, or None.

    Attributes:
        measured: The held force, shape (3,) [N], or None before the first sample.
        samples: Forces held since construction or :meth:`reset`.
    """

    def __init__(self, robot: RobotModel, frame: str, model: PlaneContact | None = None) -> None:
        self.robot = robot
        self.frame = frame
        self.frame_id = robot.frame_id(frame)
        self.model = model
        if model is not None:
            if model.frame != frame:
                raise ParameterError(
                    f"the load cell reads frame {frame!r}, the contact model is at {model.frame!r}"
                )
            self.stiffness = model.stiffness
            self.friction_coefficient = model.friction_coefficient
            self.belt_direction = model.belt_direction
            self.height = model.height
        self.reset()

    def reset(self) -> None:
        """Forget the held force (a new run starts without a sample)."""
        self.measured: np.ndarray | None = None
        self.samples = 0
        self._reading: tuple = (None,)  # (measured, any(f), F_Z, |F_X|) of the held force

    def hold(self, force: np.ndarray | None) -> None:
        """Hold the sensor's world force ``force`` (3,) [N] until the next sample.

        Raises:
            ParameterError: ``force`` is None (the measurement carries no load-cell
                reading: the device has no load cell, or the loop does not read the plant's
                contact force).
            StateShapeError: ``force`` is not a 3-vector.
        """
        if force is None:
            raise ParameterError(
                "the measured contact force needs a load-cell reading in the measurement: "
                "a device with a load cell (DeviceModel.load_cell, e.g. the 'osl' preset) in "
                "a sampled simulation; or use the model's contact force"
            )
        f = np.asarray(force, dtype=float)
        if f.shape != (3,):
            raise StateShapeError("measured contact force", (3,), f.shape)
        self.measured = f.copy()
        self.samples += 1

    def reading(self) -> tuple[np.ndarray, bool, float, float]:
        """The held force f (3,) [N], whether any component is non-zero, F_Z and |F_X| [N].

        Computed once per held force (the force may be asked for many times a tick).

        Raises:
            ParameterError: Nothing is held (see :meth:`hold`).
        """
        f = self.measured
        if f is None:
            self.hold(None)
        reading = self._reading
        if reading[0] is not f:
            reading = (f, bool(np.any(f)), float(f[2]), float(np.hypot(f[0], f[1])))
            self._reading = reading
        return reading

    def force(self, q: np.ndarray) -> ContactForce:
        """The held force at configuration ``q`` as a :class:`ContactForce` (see the class)."""
        return self.force_unchecked(self.robot.check_vector(q))

    def force_unchecked(self, q: np.ndarray) -> ContactForce:
        """:meth:`force` of a float array q of shape (n,), not checked (per-tick callers).

        One Pinocchio call for the frame's Jacobian and origin, shared with the model's
        penetration when the model is of this robot.
        """
        contact = self.model
        if self.measured is None and contact is not None:
            return contact.force_unchecked(q)
        f, nonzero, normal, tangential = self.reading()
        robot = self.robot
        J6, origin = self.placed(q)
        if contact is None:
            depth, J = 0.0, None
        elif contact.robot is robot:
            depth, model_normal, _ = contact.spring(origin.item(2))
            J = J6[:3] if model_normal > 0.0 else None
        else:
            modelled = contact.force_unchecked(q)
            depth, J = modelled.penetration, modelled.jacobian
        position = origin.copy()
        if not nonzero:
            return _new(ContactForce, (depth, 0.0, 0.0, f.copy(), np.zeros(robot.n), position, J))
        frame_jacobian = J6[:3]
        if contact is None:
            J = frame_jacobian
        generalized = np.dot(f, frame_jacobian)  # Jᵀf
        return _new(ContactForce, (depth, normal, tangential, f.copy(), generalized, position, J))

    def generalized_force(self, q: np.ndarray) -> np.ndarray:
        """J(q)ᵀ f of the held force, shape (n,) [N or N m] (:meth:`force`'s numbers)."""
        robot = self.robot
        q = robot.check_vector(q)
        if self.measured is None and self.model is not None:
            return self.model.generalized_force(q)
        f, nonzero, _, _ = self.reading()
        if not nonzero:
            return np.zeros(robot.n)
        J = pin.computeFrameJacobian(robot.model, robot.data, q, self.frame_id, _WORLD_ALIGNED)
        return np.dot(f, J[:3])  # Jᵀf
