"""Base class of the control laws and the typed command they return."""

from __future__ import annotations

import abc
from typing import NamedTuple

import numpy as np

from rbc.model import DynamicsTerms, RobotModel
from rbc.trajectory import ReferenceSample


class ControlOutput(NamedTuple):
    """A command and its parts, all shape (n,) [N or N m].

    ``unsaturated = feedback + robust + learning + compensation`` and ``u`` is it
    clipped to the effort limits (equation (28)).

    Attributes:
        u: Command sent to the actuators, after saturation.
        unsaturated: Command before saturation.
        feedback: Optimal feedback part (PD-SDRE, SDRE, LQR, PD, ...).
        robust: Sliding-mode (or other robust) part.
        learning: Learned feedforward (ILC H(t)), zero without learning.
        compensation: Model terms u_add = G + R + T_e (or inverse-dynamics feedforward).
    """

    u: np.ndarray
    unsaturated: np.ndarray
    feedback: np.ndarray
    robust: np.ndarray
    learning: np.ndarray
    compensation: np.ndarray


#: Names of the command parts recorded by the simulator, in ControlOutput order.
PARTS = ("feedback", "robust", "learning", "compensation")


def saturate(u: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Clip ``u`` to [−limit, limit] elementwise, equation (28). Shapes (n,)."""
    return np.minimum(np.maximum(u, -limit), limit)


class Controller(abc.ABC):
    """A joint-space control law for a :class:`~rbc.model.RobotModel`.

    Subclasses implement :meth:`parts`; :meth:`command` adds the parts and applies
    the saturation of equation (28) with the robot's URDF effort limits.

    Attributes:
        robot: The controller's model of the robot (may differ from the plant's).
        effort_limit: Saturation limits, shape (n,) [N or N m]; ``inf`` disables.
        recoveries: Number of Riccati solves that needed a fallback since :meth:`reset`.
    """

    def __init__(self, robot: RobotModel, effort_limit: np.ndarray | None = None) -> None:
        self.robot = robot
        limit = robot.effort_limit if effort_limit is None else effort_limit
        self.effort_limit = robot.check_vector(limit, "effort_limit")
        self._zero = np.zeros(robot.n)

    @property
    def recoveries(self) -> int:
        """Riccati solves that needed a fallback since :meth:`reset` (0 without Riccati)."""
        return 0

    def reset(self) -> None:  # noqa: B027 (optional hook)
        """Forget per-run state (warm starts, counters) before a new trial."""

    def start_trial(self, trial: int) -> None:
        """Hook called by the trial runner before trial ``trial`` (0-based)."""
        del trial

    def end_trial(self, trial: int) -> None:
        """Hook called by the trial runner after trial ``trial`` (learning updates)."""
        del trial

    @abc.abstractmethod
    def parts(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample, terms: DynamicsTerms
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The command parts (feedback, robust, learning, compensation), each shape (n,).

        Args:
            t: Time since the start of the trial [s].
            q: Measured positions, shape (n,).
            v: Measured velocities, shape (n,).
            ref: Reference at ``t``.
            terms: The controller model's M, C, G, R at (q, v), computed once per tick.
        """

    def command(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample
    ) -> ControlOutput:
        """The saturated command at time ``t`` and state (q, v), with its parts."""
        terms = self.robot.terms(q, v)
        feedback, robust, learning, compensation = self.parts(t, q, v, ref, terms)
        total = feedback + robust
        total += learning
        total += compensation
        return ControlOutput(
            saturate(total, self.effort_limit), total, feedback, robust, learning, compensation
        )
