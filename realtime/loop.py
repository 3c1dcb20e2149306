"""The soft real-time loop: estimator → controller → safety → device at a fixed period.

Timeline (shared clock, t₀ = the device's tick 0, T the period, default 1 ms): loop tick k is
**released** at t₀ + (k − 1) T + φ T, just after the device sent the sample of its tick
k − 1 (``phase`` φ, default 0.05), and its **deadline** is t₀ + k T, when the device
applies the command of tick k. Deadlines are absolute: the loop sleeps until ``spin``
before the release, then spins (:func:`realtime.clock.sleep_until`), so a late tick never
shifts the later ones. The control time of tick k is t_k = k T — the instant its command
acts, as in :func:`rbc.simulation.simulate` — and its measurement is stamped max(k − d, 0) T
for a device delay of d ≥ 1 ticks, as offline (early on, the device's first sample).

:func:`run_loop` is the scheduler — timing, the late / missed / skip rules, signals, the
device's read and write; what a tick computes is :mod:`realtime.stages`, on the control tick
of the offline runs (:class:`rbc.tick.ControlTick`): the loop inserts only its supervisor
checks, the write and the timing between the law's command and its update, so it runs what
:func:`rbc.simulation.simulate` validated (``tests/rbc/test_tick.py`` checks it tick by tick).

Tick 0 is computed before the start (:meth:`realtime.stages.LoopTick.first_command`): the
plant is held at x₀ until then, so the sample tick 0 would read is already in hand, and a
law's first tick after ``reset`` (a cold Riccati solve) cannot miss its deadline. The timed
loop runs ticks 1, 2, …; each, in order:

1. **read** the newest sample, waiting on the socket until ``late_after`` × T after the
   release for a fresh one;
2. the supervisor checks the reading (watchdog, device status, NaN, position limits);
3. the **estimator** folds the measurement in with the command the device says it applied
   over the last tick (the sample carries that command's seq: a missed deadline means the
   previous command acted, and the estimator is told so) — every tick, also late ones, so
   that its timeline stays on the tick grid; without one, the law gets the true state from a
   simulated device (the offline "ideal" case);
4. the supervisor checks the estimate; the **law**'s pure ``command`` is taken at
   (t_k, q̂, q̂̇, r(t_k)); the supervisor checks and clips it;
5. the command (or the supervisor's damping, or DISABLE) is **written** to the device;
   then, off the deadline's path, the law's ``update`` runs (once per accepted tick whose
   command was written: its warm start and learning advance, and a law with a deferred
   gain — the real-time commands' default, ``defer_gain`` — solves its Riccati equation
   there for the next tick; a failure there trips
   ``exception`` as a failed command does — the tick's row then shows the law's command,
   which was sent, with the supervisor tripped), then the estimator's prediction for the
   next tick (``prepare``: :mod:`estimators.kalman`), the row goes to the flight log, the
   state to the viewer's tap. The tick's compute time (sample in hand → command sent) therefore
   leaves the update out.

**The late-tick rule.** A tick whose sample is not
in hand by ``late_after`` × T after its release (the loop woke late, or the device's sample
was late) is *late*: it holds the last
command (re-sent for tick k), skips the law's ``command`` and ``update`` (so no state or
learning advances on stale timing) and is counted and logged (``late``). A tick whose
command leaves after its deadline is a *missed deadline* (``missed``; the device held the
previous command — it says so in its status, ``COMMAND_LATE``). A loop that wakes more than
a whole period behind *skips* the ticks in between: they are counted (``skipped``), the
estimator is stepped once for each with the held command, and more than the supervisor's
watchdog of them trips ``loop_overrun``. A tick that wakes more than ``shed_after`` × T
after its release is *behind*: it sheds the work that can be shed — a law with a deferred
gain holds it one more tick instead of solving it after the write (``keep_gain``), an
estimator with a linearised carry prepares its prediction only (the next estimate is the
exact carry) — so that a slowed host's minute (the loop's own work stretched past a
period, tick after tick) is caught up before the ticks turn late; such ticks are counted
(``shed``). Nothing is dropped silently. Each late or missed
tick gets its cause after the write (:mod:`realtime.causes`: the loop's own stamps — wake,
sample in hand, estimate, command ready, written — against the device's stamps of the
sample the tick waited for), in the record and the flight log.

Around the loop: the garbage collector is frozen and disabled (:class:`realtime.clock.PausedGc`),
the CPUs' wake-up latency held at 0 µs (:class:`realtime.clock.CpuLatency`);
optional CPU affinity (the flight log's writer and a device process not pinned elsewhere,
started before, are then kept off the loop's CPU: :func:`realtime.clock.keep_off_cpu`) and
``SCHED_FIFO``; SIGINT and SIGTERM set a flag that the next tick
turns into a safe stop (rule ``signal``; a second signal disables at once). When the run's
duration is over the supervisor stops it the same way (rule ``end``); the loop goes on
ticking through the damping until the device is disabled.
"""

from __future__ import annotations

import signal
import time
from contextlib import nullcontext
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from rbc.control import ControlLaw, StateEstimator
from rbc.exceptions import DeviceLostError, ParameterError
from realtime.causes import Cause, SilentTicks, tick_cause
from realtime.clock import (
    SPIN_NS,
    CpuLatency,
    PausedGc,
    current_scheduler,
    now_ns,
    pin_to_cpu,
    restore_cpus,
    restore_scheduler,
    set_fifo_priority,
    set_timer_slack,
    sleep_until,
)
from realtime.flight_log import FlightLog
from realtime.interface import DeviceInterface, DeviceReading
from realtime.safety import Rule, SafetySupervisor, State, Trip
from realtime.stages import (
    TAP_EVERY,
    LoopTick,
    ReferenceGrid,
    TickFlags,
    TickOutputs,
    TickTimes,
    check_first_reading,
)
from realtime.tap import StateTap

__all__ = [
    "SYSTEM_CLOCK",
    "TAP_EVERY",
    "LoopClock",
    "LoopConfig",
    "LoopResult",
    "SystemClock",
    "TickRecord",
    "run_loop",
]


# Enum members as globals for the per-tick code (a member's lookup through its class
# runs Python code; a global's does not)
_DISABLED, _NONE, _SILENT = State.DISABLED, Cause.NONE, Cause.DEVICE_SILENT


class LoopClock(Protocol):
    """The clock a loop's schedule runs on (the shared monotonic clock, or a virtual one)."""

    def now_ns(self) -> int:
        """The time now [ns]."""

    def sleep_until(self, deadline_ns: int, spin_ns: int) -> int:
        """Wait until ``deadline_ns`` (spinning the last ``spin_ns``); returns the wake time."""


class SystemClock:
    """The shared monotonic clock of :mod:`realtime.clock` (every process of the machine)."""

    now_ns = staticmethod(now_ns)
    sleep_until = staticmethod(sleep_until)


#: The clock of a real run.
SYSTEM_CLOCK = SystemClock()


@dataclass(frozen=True)
class LoopConfig:
    """The loop's timing (module docstring).

    Attributes:
        period: Tick period T [s] (the device model's period).
        duration: Length of the run [s].
        phase: Release of tick k after the device's tick k − 1, × T, in [0, 1).
        late_after: A tick without its sample this long after release is late, × T.
        spin: Busy wait before each release [s]; None: 100 µs on the normal scheduler, 0
            under ``SCHED_FIFO`` (its wake-ups are prompt, and its throttle — 95 % of each
            second by default — counts busy waiting).
        shed_after: A tick that woke more than this after its release, × T, is *behind*
            (its previous tick ran long, or the host woke it late): its law, if it has a
            deferred gain (``keep_gain``), holds the gain one more tick instead of solving
            it after the write, and an estimator with a linearised carry prepares its
            prediction only — the work that can be shed, so that the loop catches up
            instead of running late tick after tick; counted (``shed``). None: never.
        poll: Wait for the device's sample from the release on by polling its socket
            instead of sleeping in it: in hand as it comes, with no wake-up of a sleeping
            CPU (tens of µs on a VM) before the deadline's path (with a long ``spin``, the
            loop's CPU then never idles between release and write).
        start_delay: Time from enabling to the device's tick 0 [s].
        cpu: CPU to pin the loop's process to, or None.
        priority: ``SCHED_FIFO`` priority (1–99), or None for the normal scheduler.
        freeze_gc: Keep the garbage collector out of the loop.
        cpu_latency: Hold the kernel's CPU wake-up latency at 0 µs during the run
            (:class:`realtime.clock.CpuLatency`; skipped without the privilege).
    """

    period: float = 1e-3
    duration: float = 10.0
    phase: float = 0.05
    late_after: float = 0.5
    spin: float | None = None
    shed_after: float | None = 0.2
    poll: bool = True
    start_delay: float = 0.1
    cpu: int | None = None
    priority: int | None = None
    freeze_gc: bool = True
    cpu_latency: bool = True

    def __post_init__(self) -> None:
        if not (np.isfinite(self.period) and self.period > 0.0):
            raise ParameterError(f"loop period must be > 0 s, got {self.period}")
        if not (np.isfinite(self.duration) and self.duration >= self.period):
            raise ParameterError(f"duration must be at least one period, got {self.duration} s")
        if not 0.0 <= self.phase < 1.0:
            raise ParameterError(f"phase must be in [0, 1), got {self.phase}")
        if not 0.0 < self.late_after <= 1.0 - self.phase:
            raise ParameterError(
                f"late_after must be in (0, 1 - phase = {1.0 - self.phase:g}], "
                f"got {self.late_after}"
            )
        if not ((self.spin is None or self.spin >= 0.0) and self.start_delay > 0.0):
            raise ParameterError("spin must be >= 0 s and start_delay > 0 s")
        if self.shed_after is not None and not 0.0 <= self.shed_after < 1.0:
            raise ParameterError(f"shed_after must be in [0, 1) or None, got {self.shed_after}")

    @property
    def ticks(self) -> int:
        """Ticks of the run: round(duration / period)."""
        return round(self.duration / self.period)


#: The per-tick arrays of :class:`TickRecord` by dtype (besides ``truth_q`` and ``cause``).
TICK_INT_FIELDS = (
    "wake_ns",
    "sample_ns",
    "estimate_ns",
    "command_ns",
    "sent_ns",
    "tick",
    "meas_seq",
)
TICK_BOOL_FIELDS = ("late", "missed", "running", "device_late", "fresh", "shed")


@dataclass
class TickRecord:
    """Per-tick numbers the summary needs, kept in memory (the log has everything).

    Attributes:
        count: Ticks executed.
        wake_ns, sample_ns, estimate_ns, command_ns, sent_ns: Timing of each executed
            tick (after t₀) [ns].
        tick: The loop tick of each row.
        late, missed: The late-tick rule's flags.
        cause: Why a tick was late or missed (:class:`realtime.causes.Cause` codes; int8 in
            :meth:`trimmed`'s copy).
        running: The supervisor passed the law's command.
        device_late: The device held the previous command at the sample's tick.
        meas_seq: Device tick of the reading.
        fresh: The reading was new.
        shed: The tick was behind and shed the law's deferred gain solve or the estimator's
            carry preparation.
        truth_q: True positions of the reading (NaN from a real device), (N, n).
        skipped: Ticks skipped in all.
    """

    capacity: int
    n: int
    count: int = 0
    skipped: int = 0
    wake_ns: np.ndarray = field(init=False)
    sample_ns: np.ndarray = field(init=False)
    estimate_ns: np.ndarray = field(init=False)
    command_ns: np.ndarray = field(init=False)
    sent_ns: np.ndarray = field(init=False)
    cause: np.ndarray = field(init=False)
    tick: np.ndarray = field(init=False)
    late: np.ndarray = field(init=False)
    missed: np.ndarray = field(init=False)
    running: np.ndarray = field(init=False)
    device_late: np.ndarray = field(init=False)
    meas_seq: np.ndarray = field(init=False)
    fresh: np.ndarray = field(init=False)
    shed: np.ndarray = field(init=False)
    truth_q: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.capacity
        # one row per tick of each dtype, written by one assignment (the fields are its
        # columns); filled now so that no tick takes the first touch of a page
        # (the cause last: its int8 copy is made by trimmed(); the true state whole, (q, q̇))
        self.ints = np.zeros((c, len(TICK_INT_FIELDS) + 1), dtype=np.int64)
        self.bools = np.zeros((c, len(TICK_BOOL_FIELDS)), dtype=bool)
        self.ints.fill(0)
        self.bools.fill(False)
        for i, name in enumerate(TICK_INT_FIELDS):
            setattr(self, name, self.ints[:, i])
        for i, name in enumerate(TICK_BOOL_FIELDS):
            setattr(self, name, self.bools[:, i])
        self.cause = self.ints[:, -1]
        self.truth = np.full((c, 2 * self.n), np.nan)
        self.truth_q = self.truth[:, : self.n]

    def add(self, k, times, start, flags, late, running, device_late, reading) -> None:
        """Tick ``k``'s row.

        ``times``: :class:`realtime.stages.TickTimes` (after ``start``); ``flags``:
        :class:`realtime.stages.TickFlags`; ``late``: counted as late. Rows beyond the
        capacity are dropped (the flight log has them).
        """
        c = self.count
        if c >= self.capacity:
            return
        self.count = c + 1
        _, wake, sample, estimate, command, sent = times
        self.ints[c] = (
            wake - start, sample - start, estimate - start, command - start, sent - start, k,
            reading.seq, flags.cause,
        )  # fmt: skip
        self.bools[c] = (late, flags.missed, running, device_late, reading.fresh, flags.shed)
        self.truth[c] = reading.truth  # (q, q̇) of the reading, (2n,)

    def trimmed(self) -> TickRecord:
        """A copy holding the executed ticks only."""
        out = TickRecord(0, self.n, self.count, self.skipped)
        for name in (*TICK_INT_FIELDS, *TICK_BOOL_FIELDS, "truth_q"):
            setattr(out, name, getattr(self, name)[: self.count].copy())
        out.cause = self.cause[: self.count].astype(np.int8)
        return out


@dataclass
class LoopResult:
    """What one run of the loop did.

    Attributes:
        record: The per-tick numbers (:class:`TickRecord`).
        trips: Every rule that fired (the first started the safe stop).
        state: The supervisor's final state.
        disabled: The device confirmed it is disabled.
        reference: The reference on the tick grid, (N, n) — for the tracking error.
        start_ns: t₀ on the shared clock [ns].
        error: The exception that ended the run early (the device lost), or None.
        cpu_ns: The loop's process CPU time over the timed ticks (enable to the last
            tick's end, every thread of the process) [ns].
    """

    record: TickRecord
    trips: list[Trip]
    state: State
    disabled: bool
    reference: np.ndarray
    start_ns: int
    error: str | None = None
    cpu_ns: int = 0


class _Signals:
    """SIGINT/SIGTERM → a flag the loop reads (a second signal asks for an immediate stop)."""

    def __init__(self) -> None:
        self.name: str | None = None
        self.count = 0
        self.previous: dict = {}

    def __enter__(self) -> _Signals:
        for sig in (signal.SIGINT, signal.SIGTERM):
            self.previous[sig] = signal.signal(sig, self._handle)
        return self

    def _handle(self, signum, frame) -> None:
        self.count += 1
        if self.name is None:
            self.name = signal.Signals(signum).name

    def __exit__(self, *exc_info: object) -> None:
        for sig, handler in self.previous.items():
            signal.signal(sig, handler)


def run_loop(
    device: DeviceInterface,
    law: ControlLaw,
    reference,
    supervisor: SafetySupervisor,
    config: LoopConfig,
    *,
    estimator: StateEstimator | None = None,
    initial_state: np.ndarray | None = None,
    log: FlightLog | None = None,
    tap: StateTap | None = None,
    clock: LoopClock | None = None,
) -> LoopResult:
    """Run the loop of the module docstring on an opened device; it ends disabled.

    Args:
        device: The device (its process started, not yet enabled).
        law: The control law (:class:`rbc.control.ControlLaw`).
        reference: Trajectory with ``evaluate(t) -> (r, ṙ, r̈)`` arrays (N, n).
        supervisor: The safety supervisor (reset here).
        config: Timing.
        estimator: State estimator, or None for the true state of a simulated device.
        initial_state: (q₀, q̇₀) (2n,) the estimator starts from; None: the device's first
            measurement at rest.
        log: Flight log to append every tick to, or None.
        tap: Viewer's slot, or None.
        clock: The clock the schedule runs on; None: the shared monotonic clock
            (:data:`SYSTEM_CLOCK`). A virtual clock (:class:`realtime.inprocess.VirtualClock`)
            runs the loop without real time, deterministically.

    Raises:
        NonFiniteError: The reference has a NaN or Inf on the tick grid (before starting).
        ParameterError: No estimator but the device does not report its true state, or
            the device's first measurement is outside the position limits (before starting).
    """
    clock = SYSTEM_CLOCK if clock is None else clock
    n, T = device.n, config.period
    steps = config.ticks
    grid = ReferenceGrid.of(reference, steps, T)
    first = device.read(clock.now_ns() + 2_000_000_000)
    check_first_reading(first, supervisor, estimator)
    if initial_state is None:
        q0, v0 = first.q.copy(), np.zeros(n)
    else:
        q0, v0 = np.asarray(initial_state[:n], float), np.asarray(initial_state[n:], float)
    parts = LoopTick(law, estimator, supervisor, grid)
    u0, row0 = parts.start(first, q0, v0, T)
    record = TickRecord(steps + round(2.0 / T) + 16, n)
    outputs = TickOutputs(record, log, tap, grid, supervisor, clock.now_ns)
    previous_cpus = pin_to_cpu(config.cpu)
    for helper in (log, device):  # processes started before the pin: off the loop's CPU
        avoid = getattr(helper, "avoid_cpu", None)
        if avoid is not None:
            avoid(config.cpu)
    previous_scheduler = current_scheduler()
    fifo = set_fifo_priority(config.priority)
    set_timer_slack()
    run = TickScheduler(device, parts, outputs, supervisor, config, clock, fifo)
    try:
        with (
            _Signals() as signals,
            PausedGc() if config.freeze_gc else nullcontext(),
            CpuLatency() if config.cpu_latency else nullcontext(),
        ):
            cpu_ns = time.process_time_ns()
            run.begin(u0, row0)
            while run.step(signals):
                pass
            cpu_ns = time.process_time_ns() - cpu_ns
        if not run.disabled and run.error is None:
            run.disabled = device.disable(run.k, timeout=0.2)
        if run.silent.pending and run.error is None:  # the samples that came after all
            run.silent.resolve(run.k + 10**9, run.stamps_of, record.cause)
    finally:
        restore_cpus(previous_cpus)
        if fifo:  # a caller from Python gets its own scheduler back
            restore_scheduler(previous_scheduler)
    first_trip = supervisor.first_trip
    if first_trip is not None and first_trip.rule == Rule.END.value:
        law.end_trial(0)  # trial-wise learning only after a whole, undisturbed trial
    return LoopResult(
        record.trimmed(), list(supervisor.trips), supervisor.state, run.disabled, grid.r,
        run.start, run.error, cpu_ns,
    )  # fmt: skip


class TickScheduler:
    """One run's schedule: releases, deadlines, the late / missed / skip rules, read, write.

    What a tick computes is :class:`realtime.stages.LoopTick`'s; where its numbers go,
    :class:`realtime.stages.TickOutputs`'.
    """

    def __init__(
        self, device, parts: LoopTick, outputs: TickOutputs, supervisor, config, clock, fifo
    ):
        self.device, self.parts, self.outputs = device, parts, outputs
        self.supervisor, self.config, self.clock = supervisor, config, clock
        self.now_ns = clock.now_ns
        T_ns = round(config.period * 1e9)
        self.T, self.T_ns, self.steps = config.period, T_ns, config.ticks
        self.phase_ns = round(config.phase * T_ns)
        self.late_ns = round(config.late_after * T_ns)
        spin = config.spin if config.spin is not None else (0.0 if fifo else SPIN_NS * 1e-9)
        self.spin_ns = round(spin * 1e9)
        shed_after = config.shed_after
        self.shed_ns = None if shed_after is None else round(shed_after * T_ns)
        self.watchdog_ticks = max(supervisor.watchdog_ns // T_ns, 1)
        self.zeros = np.zeros(device.n)
        self.u_prev = self.zeros
        self.sent: dict[int, np.ndarray] = {-1: self.zeros}  # the last 64 commands by tick
        self.error: str | None = None
        self.disabled = False
        self.k = 0
        self.start = 0
        self.busy_ns = 0  # when the last tick ended (its row and all) [ns]
        self.reading: DeviceReading | None = None
        self.stamps_of = getattr(device, "stamps_of", None)  # the device's own stamps
        self.silent = SilentTicks()

    def begin(self, u0: np.ndarray, row0) -> None:
        """Enable the device, write tick 0's command (computed before the start), log it."""
        device = self.device
        self.start = self.outputs.start = self.now_ns() + round(self.config.start_delay * 1e9)
        device.enable(self.start)
        device.write(0, u0)  # tick 0, computed before the start (LoopTick.first_command)
        self.sent[0] = self.u_prev = u0
        self.reading = device.read()
        t0 = self.now_ns()
        reading, estimate, out = row0
        times = TickTimes(t0, t0, t0, t0, t0, t0)
        self.outputs.tick(
            0, 0.0, times, TickFlags(False, False, 0), reading, estimate, u0, out, False
        )
        self.k = 1
        self.busy_ns = self.now_ns()

    def step(self, signals: _Signals) -> bool:
        """One tick of the module docstring; False once the supervisor is disabled."""
        supervisor, parts = self.supervisor, self.parts
        k, release, wake, skipped = self.wake()
        t = k * self.T
        self.rules(k, t, skipped, signals)
        reading, sample_ns, late = self.read(k, t, release)
        if reading.fresh:  # what the device applied over the last tick, by its seq
            self.u_prev = self.sent.get(reading.command_seq, self.u_prev)
        supervisor.check_reading(k, t, reading, sample_ns)
        estimate = parts.estimate(k, t, reading, self.u_prev)
        estimate_ns = self.now_ns()
        u, out, accepted = parts.command(k, t, estimate, late, self.u_prev)
        if not supervisor.running:
            u = supervisor.safe_command(k, self.u_prev)
        command_ns = self.now_ns()
        if not self.write(k, t, u):
            accepted = None  # the command never arrived: nothing to learn from
        sent_ns = self.now_ns()
        missed = sent_ns > self.start + k * self.T_ns
        behind = self.shed_ns is not None and wake - release > self.shed_ns
        shed = parts.update(k, accepted, estimate, behind)  # after the write: off the path
        shed |= parts.prepare(k, t, estimate, u, behind)  # the estimator's next prediction
        times = TickTimes(release, wake, sample_ns, estimate_ns, command_ns, sent_ns)
        flags = self.flags(k, reading, times, late, missed, skipped, shed)
        self.outputs.tick(k, t, times, flags, reading, estimate, u, out)
        if self.silent.pending:
            self.silent.resolve(k, self.stamps_of, self.outputs.record.cause)
        self.u_prev = self.zeros if u is None else u
        self.sent[k] = self.u_prev
        self.sent.pop(k - 64, None)
        self.k = k + 1
        self.busy_ns = self.now_ns()
        return supervisor.state is not _DISABLED

    def flags(self, k, reading: DeviceReading, times: TickTimes, late, missed, skipped, shed):
        """The tick's :class:`realtime.stages.TickFlags`, its cause decided after the write."""
        expected = None
        if reading.seq == k - 1 and reading.fresh:
            expected = (reading.stepped_ns, reading.sent_ns)
        elif self.stamps_of is not None and (late or missed):
            expected = self.stamps_of(k - 1)
        cause = _NONE
        if late or missed:
            scheduled = self.start + (k - 1) * self.T_ns
            busy = self.busy_ns > times.release  # the last tick ran into this one's release
            cause = tick_cause(
                late, missed, times.wake, times.release + self.late_ns, scheduled, expected,
                times.command, self.start + k * self.T_ns, busy,
            )  # fmt: skip
            if cause is _SILENT and self.stamps_of is not None:  # resolved later
                self.silent.add(
                    self.outputs.record.count, k, times.release + self.late_ns, scheduled, busy
                )
        if expected is not None and expected[1] == 0:
            expected = None  # a device without stamps
        return TickFlags(late, missed, skipped, int(cause), expected, shed)

    def release_of(self, k: int) -> int:
        """Release of tick ``k`` on the clock [ns]: just after the device's tick k − 1."""
        return self.start + (k - 1) * self.T_ns + self.phase_ns

    def wake(self) -> tuple[int, int, int, int]:
        """Sleep until the next release; skip the ticks a late wake-up left behind.

        Returns:
            (tick, its release, the wake-up [ns], ticks skipped).
        """
        k = self.k
        release = self.release_of(k)
        if k == 1:  # the start delay: the device's samples taken as they come, off the clock
            self.drain_until(release - 3 * self.T_ns)
        wake = self.clock.sleep_until(release, self.spin_ns)
        skipped = int((wake - release) // self.T_ns)
        if skipped:  # a whole period or more behind: skip to the present tick
            if self.supervisor.running and skipped <= self.watchdog_ticks:
                self.parts.catch_up(self.reading, self.u_prev, skipped)
            k += skipped
            self.outputs.record.skipped += skipped
            release = self.release_of(k)
        return k, release, wake, skipped

    def drain_until(self, until_ns: int) -> None:
        """Sleep until ``until_ns`` a period at a time, taking the device's samples as they come.

        Before tick 1 the device sends a sample every period of the start delay, the plant
        held; read at once by tick 1, the ≈ 100 queued samples would take a millisecond to
        decode on the clock (tick 1 late). Taken here, the last ones (device ticks −2 on)
        are left for tick 1. A device lost now is the first read's to report.
        """
        clock, device, T_ns = self.clock, self.device, self.T_ns
        while self.now_ns() + T_ns < until_ns:
            clock.sleep_until(self.now_ns() + T_ns, 0)
            try:
                device.read()
            except DeviceLostError:
                return

    def rules(self, k: int, t: float, skipped: int, signals: _Signals) -> None:
        """The scheduler's rules: overrun, signals, the end of the run."""
        supervisor = self.supervisor
        supervisor.begin_tick()
        if skipped > self.watchdog_ticks and supervisor.running:
            supervisor.trip(
                k, t, Rule.LOOP_OVERRUN, f"the loop woke {skipped} ticks behind its schedule"
            )
        if signals.name is not None and supervisor.running:
            supervisor.trip(k, t, Rule.SIGNAL, signals.name)
        if signals.count > 1:
            supervisor.state = State.DISABLED
        if k >= self.steps and supervisor.running:
            supervisor.trip(k, t, Rule.END, f"duration {self.config.duration:g} s reached")

    def read(self, k: int, t: float, release: int) -> tuple[DeviceReading, int, bool]:
        """The newest sample, waited for until the late time; (reading, in hand [ns], late)."""
        try:
            if self.config.poll:
                reading = self.device.read(release + self.late_ns, spin=True)
            else:
                reading = self.device.read(release + self.late_ns)
        except DeviceLostError as exc:
            self.supervisor.trip(k, t, Rule.DEVICE_LOST, str(exc))
            self.error = str(exc)
            reading = self.reading._replace(fresh=False)
        self.reading = reading
        sample_ns = self.now_ns()
        late = k > 0 and sample_ns > release + self.late_ns  # tick 0 has nothing to hold
        return reading, sample_ns, late

    def write(self, k: int, t: float, u: np.ndarray | None) -> bool:
        """Write ``u`` for tick ``k`` (None: disable); False when the device is lost."""
        try:
            if u is None:
                self.disabled = self.device.disable(k, timeout=0.0) or self.disabled
            else:
                self.device.write(k, u)
        except DeviceLostError as exc:
            self.supervisor.trip(k, t, Rule.DEVICE_LOST, str(exc))
            self.error = self.error or str(exc)
            return False
        return True
