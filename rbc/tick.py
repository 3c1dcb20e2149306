"""The control tick: the one implementation of the contract of :mod:`rbc.control`.

Every caller of a control law runs its ticks through a :class:`ControlTick`:
:func:`rbc.simulation.simulate` (sampled, and the law inside the integrator),
:func:`rbc.batch.simulate_batch` and the real-time loop (``realtime.loop``, its tick 0 and its
warm-up included). A tick has these stages, in this order::

    estimate = tick.estimate(measurement, u_applied, truth)   # sense → estimate
    out      = tick.command(t, estimate.q, estimate.v, ref)   # pure, checked finite
    ...                                                       # the caller's own step
    tick.update(t, estimate.q, estimate.v, ref, out)          # once per accepted tick
    hold out.u                                                # rbc.hold, or the device

The caller's own step between command and update is what only it has: the real-time loop's
supervisor checks and clips the command and writes it to the device; the simulators have
nothing there and call :meth:`ControlTick.run` for the three stages at once. Without an
estimator the law acts on the true state when the caller has it (a simulated device; the
offline "ideal" estimator), else on the measurement. A law that reads more of the
measurement than the state (:class:`rbc.control.ContactSensing`: the foot load cell's force)
is handed it in ``estimate``, before the command.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from rbc.control import (
    ContactSensing,
    ControlLaw,
    ControlOutput,
    Estimate,
    Measurement,
    StateEstimator,
)
from rbc.exceptions import NonFiniteError
from rbc.trajectory import ReferenceSample

__all__ = ["ControlTick", "TickOutput", "check_finite"]


def check_finite(what: str, t: float, value: np.ndarray, tick: int | None = None) -> None:
    """Raise :class:`rbc.exceptions.NonFiniteError` naming ``what`` if ``value`` has NaN or Inf.

    Args:
        what: The signal's name ("state", "command", "reference", ...).
        t: Time [s] of the value.
        value: The values, any shape.
        tick: The controller tick, named in the message when given.
    """
    if not np.all(np.isfinite(value)):
        where = f"t = {t:.6f} s" if tick is None else f"tick {tick} (t = {t:.6f} s)"
        raise NonFiniteError(what, where)


class TickOutput(NamedTuple):
    """What one tick of :meth:`ControlTick.run` gave.

    Attributes:
        estimate: The state the law acted on (q̂, q̂̇), each (n,) — or (B, n).
        output: The law's command and its parts.
    """

    estimate: Estimate
    output: ControlOutput


class ControlTick:
    """One controller tick of a law and an optional estimator (the module docstring).

    Args:
        law: The control law (:class:`rbc.control.ControlLaw`, serial or batched).
        estimator: Between measurement and law, or None (the true state, else the
            measurement).
        check: Raise :class:`~rbc.exceptions.NonFiniteError` when a command is not finite
            (False for a caller whose own step checks it, as the real-time supervisor does
            with its rule).

    Attributes:
        evaluations: Commands taken since construction or :meth:`reset`.
        flagged: Measurements the estimator rejected or repaired since then.
    """

    def __init__(
        self, law: ControlLaw, estimator: StateEstimator | None = None, *, check: bool = True
    ) -> None:
        self.law = law
        self.sensing = law if isinstance(law, ContactSensing) else None
        self.estimator = estimator
        self.check = check
        self.evaluations = 0
        self.flagged = 0

    def reset(self, t0: float, q0: np.ndarray, v0: np.ndarray) -> None:
        """Start a run from (q0, v0) at ``t0`` [s]: the estimator is reset, the counts zeroed.

        The law is not reset here: its trials are the caller's (``reset``, ``start_trial``).
        """
        if self.estimator is not None:
            self.estimator.reset(t0, q0, v0)
        self.evaluations = 0
        self.flagged = 0

    def estimate(
        self, measurement: Measurement, u_applied: np.ndarray, truth: np.ndarray | None = None
    ) -> Estimate:
        """Sense → estimate: what the law acts on at this tick.

        Args:
            measurement: The device's (or sensor's) sample of this tick.
            u_applied: The command in force since the previous tick, (n,) [N or N m].
            truth: The true state (q, q̇), (2n,), when the caller has it: the law's state
                without an estimator. None: the measurement's (q, q̇).
        """
        if self.sensing is not None:
            self.sensing.sense(measurement)
        if self.estimator is not None:
            estimate = self.estimator.step(measurement, u_applied)
            self.flagged += estimate.flagged
            return estimate
        if truth is not None:
            n = truth.shape[-1] // 2
            return Estimate(truth[..., :n], truth[..., n:], 0)
        return Estimate(measurement.q, measurement.v, 0)

    def command(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample, tick: int | None = None
    ) -> ControlOutput:
        """The law's pure command at (t, q, v), checked finite unless ``check`` is False.

        Args:
            t: Control time [s] (the instant the command acts).
            q: Positions the law acts on, (n,) or (B, n).
            v: Velocities the law acts on, same shape.
            ref: The reference at ``t``.
            tick: The tick, for the error message.
        """
        self.evaluations += 1
        out = self.law.command(t, q, v, ref)
        if self.check:
            check_finite("command", t, out.unsaturated, tick)
        return out

    def update(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample, out: ControlOutput
    ) -> None:
        """Advance the law once, after the accepted tick at ``t`` whose command was ``out``."""
        self.law.update(t, q, v, ref, out)

    def run(
        self,
        t: float,
        measurement: Measurement,
        u_applied: np.ndarray,
        ref: ReferenceSample,
        truth: np.ndarray | None = None,
        tick: int | None = None,
    ) -> TickOutput:
        """Estimate, command and update at once: a tick with nothing of the caller's between.

        Args:
            t: Control time [s].
            measurement: The sample of this tick.
            u_applied: The command in force since the previous tick, (n,).
            ref: The reference at ``t``.
            truth: The true state (2n,) for a law without estimator, or None.
            tick: The tick, for error messages.

        Returns:
            The estimate the law acted on and its command; hold ``output.u`` until the next
            tick.
        """
        estimate = self.estimate(measurement, u_applied, truth)
        out = self.command(t, estimate.q, estimate.v, ref, tick)
        self.update(t, estimate.q, estimate.v, ref, out)
        return TickOutput(estimate, out)
