"""What one tick of the real-time loop does between the scheduler's timing.

:func:`realtime.loop.run_loop` is the scheduler: releases, deadlines, the late / missed /
skip rules, signals, the device's read and write. Everything else a tick does is here, on
the one control tick of the offline runs (:class:`rbc.tick.ControlTick`):

* :class:`LoopTick` — the estimate (or the true state of a simulated device) and the law's
  pure command, with the supervisor's checks around them, and the law's update after the
  scheduler wrote the command; tick 0 (:meth:`LoopTick.first_command`) and the warm-up
  (:func:`warm_up`) run the same tick before the start.
* :class:`TickOutputs` — the tick's row in the :class:`realtime.loop.TickRecord`, the flight
  log and the viewer's tap.
"""

from __future__ import annotations

import copy
from typing import NamedTuple

import numpy as np

from rbc.control import ControlLaw, ControlOutput, Estimate, Measurement, StateEstimator
from rbc.exceptions import NonFiniteError, ParameterError
from rbc.tick import ControlTick
from rbc.trajectory import ReferenceSample
from rbc.validation import outside_limits
from realtime.interface import DeviceReading
from realtime.protocol import Status
from realtime.safety import Rule, SafetySupervisor

_COMMAND_LATE = int(Status.COMMAND_LATE)

__all__ = [
    "TAP_EVERY",
    "LoopTick",
    "ReferenceGrid",
    "TickFlags",
    "TickOutputs",
    "TickTimes",
    "check_first_reading",
    "warm_up",
]

#: Every this many ticks the viewer's tap is refreshed (100 Hz at 1 kHz).
TAP_EVERY = 10


class ReferenceGrid(NamedTuple):
    """The reference on the loop's tick grid t_k = k T, each (N, n), checked finite.

    Attributes:
        r: Positions [m or rad].
        rd: Velocities.
        rdd: Accelerations.
    """

    r: np.ndarray
    rd: np.ndarray
    rdd: np.ndarray

    @classmethod
    def of(cls, reference, steps: int, period: float) -> ReferenceGrid:
        """``reference.evaluate`` on ticks 0 … steps − 1.

        Raises:
            NonFiniteError: A NaN or Inf on the grid (the tick is named).
        """
        t_grid = np.arange(steps) * period
        R, RD, RDD = (np.asarray(a, dtype=float) for a in reference.evaluate(t_grid))
        bad = ~np.all(np.isfinite(np.hstack([R, RD, RDD])), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            raise NonFiniteError("reference", f"tick {k} (t = {t_grid[k]:.6f} s)")
        return cls(R, RD, RDD)

    def at(self, k: int) -> ReferenceSample:
        """The sample of tick ``k`` (the last one after the grid's end)."""
        i = min(k, self.r.shape[0] - 1)
        return ReferenceSample(self.r[i], self.rd[i], self.rdd[i])


class TickTimes(NamedTuple):
    """One tick's times on the shared clock [ns].

    Attributes:
        release: The tick's release.
        wake: The loop woke.
        sample: The sample was in hand.
        estimate: The estimate was made and checked (the law's command starts).
        command: The command (or the held one) was ready to write.
        sent: The write returned.
    """

    release: int
    wake: int
    sample: int
    estimate: int
    command: int
    sent: int


class TickFlags(NamedTuple):
    """One tick's timing verdicts (:mod:`realtime.loop`, :mod:`realtime.causes`).

    Attributes:
        late: The sample was not in hand by the late time.
        missed: The command left after the deadline.
        skipped: Ticks skipped before this one.
        cause: Why it was late or missed (:class:`realtime.causes.Cause`).
        expected: The device's (stepped, sent) stamps of the sample the tick waited for
            (device tick k − 1) [ns], as far as known when the row was written, or None.
        shed: The tick was behind and shed the law's deferred gain solve or the
            estimator's carry preparation (:class:`realtime.loop.LoopConfig`'s
            ``shed_after``).
    """

    late: bool
    missed: bool
    skipped: int
    cause: int = 0
    expected: tuple | None = None
    shed: bool = False


def check_first_reading(
    first: DeviceReading, supervisor: SafetySupervisor, estimator: StateEstimator | None
) -> None:
    """Refuse to start on a first measurement the run cannot begin from.

    Raises:
        ParameterError: It is not finite or outside the position limits, or there is no
            estimator and the device does not report its true state.
    """
    if not np.all(np.isfinite(first.q)):
        raise ParameterError(f"the device's first measurement is not finite: {first.q.tolist()}")
    outside = outside_limits(first.q, supervisor.lower, supervisor.upper)
    if outside.any():
        j = int(np.argmax(outside))
        raise ParameterError(
            f"refusing to start: {supervisor.limits.names[j]} = {first.q[j]:.6g} is outside "
            f"[{supervisor.lower[j]:.6g}, {supervisor.upper[j]:.6g}]"
        )
    if estimator is None and not np.all(np.isfinite(first.truth)):
        raise ParameterError(
            "without an estimator the law needs the true state, which only a simulated "
            "device reports; choose an estimator"
        )


def _measurement(reading: DeviceReading) -> Measurement:
    """What the estimator is told of a reading: its stamp, positions and valid flags."""
    return Measurement(reading.t, reading.q, None, reading.valid)


def warm_up(law, estimator, reading, q0, v0, ref0, T, ticks: int = 20) -> None:
    """Run the tick on copies of the law and estimator for a few ticks before the start.

    The first calls of a law or filter are slow (lazy imports, caches, a cold Riccati
    solve); on copies they cost nothing to the run. Then one pure ``command`` on the
    original at tick 0's own arguments (a law may memoise it) — ``command`` is pure.

    Args:
        law: The run's law (left reset).
        estimator: The run's estimator, or None.
        reading: The device's first reading (its positions feed the copies).
        q0: Initial positions, (n,).
        v0: Initial velocities, (n,).
        ref0: The reference at tick 0.
        T: Period [s].
        ticks: Ticks to run on the copies.
    """
    tick = ControlTick(copy.deepcopy(law), copy.deepcopy(estimator), check=False)
    tick.law.reset()
    tick.law.start_trial(0)
    tick.reset(0.0, q0, v0)
    u = np.zeros(q0.shape[0])
    truth = np.concatenate([q0, v0])
    for k in range(ticks):
        measurement = Measurement((k - 1) * T, reading.q, None, reading.valid)
        tick.run(k * T, measurement, u, ref0, truth)
    law.reset()
    ControlTick(law, check=False).command(0.0, q0, v0, ref0)


class LoopTick:
    """The control part of the loop's ticks: :class:`rbc.tick.ControlTick` and the supervisor.

    Args:
        law: The control law.
        estimator: The state estimator, or None for the true state of a simulated device.
        supervisor: The safety supervisor (its checks and trips).
        grid: The reference on the tick grid.
    """

    def __init__(
        self,
        law: ControlLaw,
        estimator: StateEstimator | None,
        supervisor: SafetySupervisor,
        grid: ReferenceGrid,
    ) -> None:
        # the supervisor checks the command's finiteness with its own rule
        self.tick = ControlTick(law, estimator, check=False)
        self.law = law
        self.estimator = estimator
        self.supervisor = supervisor
        self.grid = grid
        self.last = grid.r.shape[0] - 1
        self.ahead = getattr(estimator, "prepare", None)  # its work that can wait
        self.keep_gain = getattr(law, "keep_gain", None)  # its work that can be shed
        self.carries_linearised = getattr(estimator, "linear_carry", False)  # and its

    def start(self, first: DeviceReading, q0: np.ndarray, v0: np.ndarray, T: float):
        """Warm up, reset law, estimator and supervisor, and compute tick 0's command.

        Returns:
            (u₀ (n,), (reading, estimate, output) of tick 0 for the log).

        Raises:
            ParameterError: The first estimate or command fails the supervisor.
        """
        warm_up(self.law, self.estimator, first, q0, v0, self.grid.at(0), T)
        self.tick.reset(0.0, q0, v0)
        self.law.reset()
        self.law.start_trial(0)
        self.supervisor.reset()
        return self.first_command(first)

    def first_command(self, first: DeviceReading):
        """Tick 0's command, computed before the start from the device's held initial state.

        The plant is held at x₀ until tick 0 (a simulated device's FROZEN samples), so the
        sample tick 0 would read — device tick −1 — is the one in hand: the estimator's first
        step, the law's ``command`` and ``update`` for t = 0 run now, off the clock, and the
        first tick of the timed loop is tick 1. (A law's first tick after ``reset`` is a cold
        solve that would miss the deadline.) The sample is stamped t = 0, as offline: it
        measures x(0) = x₀ (the plant held), and the offline device's first sample is the
        one of tick 0 (:meth:`rbc.device.Device.sample`: early on, the oldest one taken), so
        the estimator folds in the same sample at the same tick as in
        :func:`rbc.simulation.simulate`. Tick 0's row keeps the device seq of the sample
        read before the start (on the device's free phase, far below −1), not −1: device
        tick −1's own sample is read by tick 1 when tick 0's sample comes late, and a sample
        is fresh in exactly one tick.

        Returns:
            (u₀ (n,), (reading, estimate, output) for the log).

        Raises:
            ParameterError: The first estimate or command fails the supervisor.
        """
        supervisor, n = self.supervisor, first.q.shape[0]
        reading = first._replace(t=0.0, fresh=True)
        ref = self.grid.at(0)
        estimate = self.tick.estimate(_measurement(reading), np.zeros(n), reading.truth)
        supervisor.check_estimate(0, 0.0, estimate, reading)
        out = self.tick.command(0.0, estimate.q, estimate.v, ref, 0)
        u = supervisor.filter_command(0, 0.0, out)
        if u is None or not supervisor.running:
            raise ParameterError(f"refusing to start: {supervisor.first_trip.detail}")
        self.tick.update(0.0, estimate.q, estimate.v, ref, out)
        return u, (reading, estimate, out)

    def catch_up(self, reading: DeviceReading, u_prev: np.ndarray, skipped: int) -> None:
        """Step the estimator once per skipped tick with the held command (its tick grid)."""
        if self.estimator is None:
            return
        measurement = _measurement(reading)
        for _ in range(skipped):
            self.tick.estimate(measurement, u_prev)

    def estimate(
        self, k: int, t: float, reading: DeviceReading, u_prev: np.ndarray
    ) -> Estimate | None:
        """The estimate of tick ``k`` checked by the supervisor; None once it is not running.

        A raising estimator trips the supervisor (rule ``exception``).
        """
        supervisor = self.supervisor
        if not supervisor.running:  # the safe mode does not use the estimate
            return None
        measurement = Measurement(reading.t, reading.q, None, reading.valid)
        try:
            estimate = self.tick.estimate(measurement, u_prev, reading.truth)
        except Exception as exc:  # the estimator failed: stop safely, say why
            supervisor.trip(k, t, Rule.EXCEPTION, f"estimator: {type(exc).__name__}: {exc}")
            return None
        supervisor.check_estimate(k, t, estimate, reading)
        return estimate

    def command(
        self, k: int, t: float, estimate: Estimate | None, late: bool, u_prev: np.ndarray
    ) -> tuple[np.ndarray | None, ControlOutput | None, tuple | None]:
        """The law's pure command through the supervisor, or the held one on a late tick.

        Returns:
            (what to write, or None for the scheduler to ask the safe mode; the law's
            output or None; the update's arguments (t, q̂, q̂̇, ref, output) when the
            supervisor passed it — a plain tuple: this is the deadline's path).
        """
        supervisor = self.supervisor
        if not supervisor.running:
            return None, None, None
        if late:  # hold the last command, no command or update on stale timing
            return u_prev, None, None
        i = k if k < self.last else self.last  # the grid's last sample after its end
        grid = self.grid
        ref = ReferenceSample(grid.r[i], grid.rd[i], grid.rdd[i])
        try:
            out = self.tick.command(t, estimate.q, estimate.v, ref, k)
            u = supervisor.filter_command(k, t, out)
        except Exception as exc:  # the law failed: stop safely, say why
            supervisor.trip(k, t, Rule.EXCEPTION, f"law: {type(exc).__name__}: {exc}", estimate)
            return None, None, None
        if u is None:
            return None, out, None
        return u, out, (t, estimate.q, estimate.v, ref, out)

    def prepare(
        self,
        k: int,
        t: float,
        estimate: Estimate | None,
        u: np.ndarray | None = None,
        shed: bool = False,
    ) -> bool:
        """After the write: the estimator's work for the next tick that can wait (``prepare``).

        The EKF's next prediction and the next estimate's carry under ``u``, the command
        just written (:meth:`estimators.kalman.ModelFilter.prepare`), the SDRE filter's next
        Riccati solve (:meth:`estimators.SdreFilter.prepare`). Only after a tick whose
        estimate was made; a failure trips ``exception``. ``shed`` (the tick is behind):
        the prediction only — the next estimate is then the exact carry, computed on the
        next deadline's path, where the prediction after it reuses it (one model
        evaluation a tick less in all, the same filter).

        Returns:
            True when the carry's preparation was shed (a filter that carries linearised).
        """
        if self.ahead is None or estimate is None:
            return False
        shed = shed and self.carries_linearised
        try:
            self.ahead(None if shed else u)
        except Exception as exc:  # as a failed estimate: stop safely, say why
            self.supervisor.trip(k, t, Rule.EXCEPTION, f"estimator: {type(exc).__name__}: {exc}")
        return shed

    def update(
        self, k: int, accepted: tuple | None, estimate: Estimate | None, shed: bool = False
    ) -> bool:
        """After the write (off the deadline): the law's update on an accepted tick.

        The estimator's own work that can wait is :meth:`prepare`, called next. A failure
        trips ``exception``.

        Args:
            k: The tick.
            accepted: (t, q̂, q̂̇, ref, output) of :meth:`command`, or None (no update).
            estimate: The tick's estimate (for the trip's record).
            shed: The tick is behind: a law with a deferred gain holds it one more tick
                instead of solving it (``keep_gain``).

        Returns:
            True when the update shed the law's gain solve.
        """
        if accepted is None:
            return False
        shed = shed and self.keep_gain is not None
        if shed:
            self.keep_gain()
        try:
            self.tick.update(*accepted)
        except Exception as exc:  # as a failed command: stop safely, say why
            self.supervisor.trip(
                k, accepted[0], Rule.EXCEPTION, f"law: {type(exc).__name__}: {exc}", estimate
            )
        return shed


class TickOutputs:
    """Where a tick's numbers go: the in-memory record, the flight log, the viewer's tap.

    Everything a row needs that does not change from tick to tick is made once here: the
    NaN vectors of the missing signals, the reference's (r, ṙ) rows side by side; a row
    is one tuple of scalars and one concatenation of the vectors into the log's ring.

    Args:
        record: The loop's :class:`realtime.loop.TickRecord`.
        log: Flight log (:class:`realtime.flight_log.FlightLog`), or None.
        tap: Viewer's slot (:class:`realtime.tap.StateTap`), or None.
        grid: The reference on the tick grid.
        supervisor: The supervisor (its state and fired rules go in the log).
        now_ns: The shared clock [ns].
    """

    def __init__(self, record, log, tap, grid: ReferenceGrid, supervisor, now_ns) -> None:
        self.record = record
        self.log = log
        self.tap = tap
        self.grid = grid
        self.supervisor = supervisor
        self.now_ns = now_ns
        self.start = 0
        n = grid.r.shape[1]
        self.last = grid.r.shape[0] - 1
        self.r_rd = np.hstack([grid.r, grid.rd])  # the log's r and rd of a tick, (N, 2n)
        self.nan = np.full(n, np.nan)  # the command of a tick that wrote none
        self.nan_estimate = np.full(2 * n, np.nan)  # q̂, q̂̇ of a tick without an estimate
        self.nan_parts = np.full(5 * n, np.nan)  # the law's parts of a tick without them

    def tick(self, k, t, times: TickTimes, flags: TickFlags, reading, estimate, u, out, show=True):
        """Tick ``k``'s row everywhere.

        ``show``: refresh the viewer's tap on its ticks (not for tick 0, before the start).
        """
        running = self.supervisor.running
        device_late = bool(int(reading.status) & _COMMAND_LATE)
        self.record.add(
            k, times, self.start, flags, flags.late and running, running, device_late, reading
        )
        if self.log is not None:
            self.log_row(k, t, times, flags, reading, estimate, u, out)
        if show and self.tap is not None and k % TAP_EVERY == 0:
            n = reading.q.shape[0]
            truth = reading.truth[:n]
            shown = truth if np.all(np.isfinite(truth)) else reading.q
            self.tap.publish(t, shown, self.grid.r[k if k < self.last else self.last])

    def log_row(self, k, t, times: TickTimes, flags: TickFlags, reading, estimate, u, out):
        """Append tick ``k``'s row to the flight log (:data:`realtime.flight_log.SCALARS`, ...).

        The vectors go as the log's neighbouring signals together: the true state (q, q̇)
        (2n,), the estimate's (q̂, q̂̇), the reference's (r, ṙ), the law's five parts.
        """
        start, supervisor = self.start, self.supervisor
        late, missed, skipped, cause, expected, shed = flags
        if expected is None:
            stepped = sent = np.nan
        else:
            stepped, sent = expected[0] - start, expected[1] - start
        if estimate is None:
            estimated = (self.nan_estimate,)
            flagged = 0
        else:
            estimated = (estimate.q, estimate.v)
            flagged = estimate.flagged
        self.log.append(
            (
                k,
                t,
                times.release - start,
                times.wake - start,
                times.sample - start,
                times.estimate - start,
                times.command - start,
                times.sent - start,
                self.now_ns() - start,
                stepped,
                sent,
                late,
                missed,
                skipped,
                shed,
                cause,
                reading.seq,
                reading.t,
                reading.fresh,
                int(reading.status),
                reading.command_seq,
                flagged,
                int(supervisor.state),
                supervisor.fired,
            ),
            (
                reading.q,
                reading.valid,
                reading.tau,
                reading.truth,
                *estimated,
                self.r_rd[k if k < self.last else self.last],
                self.nan if u is None else u,
                *((self.nan_parts,) if out is None else out[1:]),
            ),
        )
