"""The control contract: what the simulator, the batch stepper and every command call.

A control law turns (t, q, q̇, reference) into a command made of named parts. The core
defines the contract here and never imports a law; ``controllers`` implements it.

Per controller tick every caller (:func:`rbc.simulation.simulate`, :func:`rbc.batch.simulate_batch`,
the real-time loop ``realtime.loop``) runs :class:`rbc.tick.ControlTick`, the one
implementation of this order::

    measurement = sensor(x)                       # what the device reports
    q̂, q̂̇       = estimator.step(measurement, u)  # ControlTick.estimate; else the true state
    out          = law.command(t, q̂, q̂̇, ref)     # ControlTick.command: pure, checked finite
    ...                                           # the caller's own step (the real-time
                                                  # supervisor's checks, the device write)
    law.update(t, q̂, q̂̇, ref, out)               # ControlTick.update: once per accepted tick
    apply out.u                                   # zero-order hold until the next tick
                                                  # (rbc.hold.HoldIntegrator, or the device)

``command`` may be called any number of times at any (t, x) — at Runge–Kutta stages when
the law lives inside the integrator, again while recording — and must return the same
output for the same arguments. Everything a law remembers (warm starts and gain caches,
sliding-mode or integral states, adaptive estimates, learning memory) advances in
``update`` only, once per accepted tick. Around whole trials the caller calls
``reset()``, ``start_trial(i)`` before and ``end_trial(i)`` after (trial-wise learning).

A law may also read a measured input that is not the state: the foot load cell's force
(:attr:`Measurement.force`). Such a law is :class:`ContactSensing`: ``ControlTick.estimate``
hands it the tick's measurement (``sense``) before ``command``; the law holds what it read
until the next tick, a sampled input like the reference, and ``command`` stays pure for a
given held input.

Shapes: serial laws take q, q̇ of shape (n,) and return parts of shape (n,); batched laws
(``controllers.batch``) take (B, n) and return (B, n) — the same contract, a leading axis.
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from rbc.trajectory import ReferenceSample

__all__ = [
    "PARTS",
    "ContactSensing",
    "ControlLaw",
    "ControlOutput",
    "Estimate",
    "Measurement",
    "StateEstimator",
    "assemble",
    "saturate",
]

#: ``tuple.__new__``: a NamedTuple from a tuple without its Python-level ``__new__`` (per tick).
_new = tuple.__new__

#: Names of a command's parts, in :class:`ControlOutput` order after ``u`` and
#: ``unsaturated``; the simulator records them and the metrics read them by these names.
PARTS = ("feedback", "robust", "learning", "compensation")


class ControlOutput(NamedTuple):
    """A command and its parts, each shape (n,) — or (B, n) for a batch — [N or N m].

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


def saturate(u: np.ndarray, limit: np.ndarray) -> np.ndarray:
    """Clip ``u`` to [−limit, limit] elementwise, equation (28). Shapes (n,) or (B, n)."""
    out = np.maximum(u, -limit)
    if out.__class__ is np.ndarray:  # in place (not a scalar's result)
        return np.minimum(out, limit, out=out)
    return np.minimum(out, limit)


def assemble(
    feedback: np.ndarray,
    robust: np.ndarray,
    learning: np.ndarray,
    compensation: np.ndarray,
    limit: np.ndarray,
) -> ControlOutput:
    """The command from its parts: their sum, saturated to ``limit`` (shape (n,)).

    Args:
        feedback: Feedback part, shape (n,) or (B, n) [N or N m].
        robust: Robust part, same shape.
        learning: Learned feedforward, same shape.
        compensation: Model compensation, same shape.
        limit: Effort limits, shape (n,) [N or N m]; ``inf`` disables.
    """
    total = feedback + robust
    total += learning
    total += compensation
    u = saturate(total, limit)
    return _new(ControlOutput, (u, total, feedback, robust, learning, compensation))


@runtime_checkable
class ControlLaw(Protocol):
    """What a control law offers its caller (see the module docstring for the order).

    Attributes:
        effort_limit: Saturation limits, shape (n,) [N or N m].
        recoveries: Riccati solves (or other numerical steps) that needed a fallback
            since :meth:`reset`; 0 for laws without one.
    """

    effort_limit: np.ndarray

    @property
    def recoveries(self) -> int:
        """Fallbacks since :meth:`reset`."""

    def reset(self) -> None:
        """Forget per-run state (warm starts, integrals, counters) before a new trial."""

    def start_trial(self, trial: int) -> None:
        """Called before trial ``trial`` (0-based)."""

    def end_trial(self, trial: int) -> None:
        """Called after trial ``trial``: trial-wise learning updates happen here."""

    def command(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample
    ) -> ControlOutput:
        """The command at time ``t`` [s] for positions q and velocities v; pure."""

    def update(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample, out: ControlOutput
    ) -> None:
        """Advance the law's state after the accepted tick at ``t`` whose output was ``out``."""


class Measurement(NamedTuple):
    """What a device reports at one controller tick.

    Attributes:
        t: Time stamp of the sample [s].
        q: Measured joint positions, shape (n,) [m or rad] (after encoder resolution).
        v: Measured joint velocities, shape (n,), or None when the device has no
            velocity sensing.
        valid: Per-joint flags, shape (n,) bool: False where the sample is missing.
        force: The foot load cell's reading: the contact force on the robot at its contact
            frame, world axes (z up), shape (3,) [N]; None when the device has no load
            cell (:attr:`rbc.device.DeviceModel.load_cell`).
    """

    t: float
    q: np.ndarray
    v: np.ndarray | None
    valid: np.ndarray
    force: np.ndarray | None = None


class Estimate(NamedTuple):
    """A state estimate handed to the control law.

    Attributes:
        q: Estimated positions, shape (n,).
        v: Estimated velocities, shape (n,).
        flagged: Number of measurements the estimator rejected or repaired at this tick.
    """

    q: np.ndarray
    v: np.ndarray
    flagged: int = 0


@runtime_checkable
class StateEstimator(Protocol):
    """Between sensor and controller: (q̂, q̂̇) from measurements and the applied command."""

    def reset(self, t0: float, q0: np.ndarray, v0: np.ndarray) -> None:
        """Start a run from the state (q0, v0) at time ``t0`` [s]."""

    def step(self, measurement: Measurement, u_applied: np.ndarray) -> Estimate:
        """Fold in one tick's measurement and return the estimate for the controller.

        Args:
            measurement: The device's sample at this tick.
            u_applied: The command in force since the previous tick, shape (n,) [N or N m].
        """


@runtime_checkable
class ContactSensing(Protocol):
    """A law that reads the tick's measurement besides the state (the module docstring)."""

    def sense(self, measurement: Measurement) -> None:
        """Hold what the law reads from this tick's ``measurement`` (before ``command``)."""
