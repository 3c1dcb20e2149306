"""The soft real-time loop: estimator → controller → safety → device at a fixed period.

Timeline (shared clock, t₀ = the device's tick 0, T the period, default 1 ms): loop tick k is
**released** at t₀ + (k − 1) T + φ T, just after the device sent the sample of its tick
k − 1 (``phase`` φ, default 0.05), and its **deadline** is t₀ + k T, when the device
applies the command of tick k. Deadlines are absolute: the loop sleeps until ``spin``
before the release, then spins (:func:`realtime.clock.sleep_until`), so a late tick never
shifts the later ones. The control time of tick k is t_k = k T — the instant its command
acts, as in :func:`rbc.simulation.simulate` — and its measurement is stamped (k − d) T for
a device delay of d ticks.

Tick 0 is computed before the start (:func:`_first_command`): the plant is held at x₀
until then, so the sample tick 0 would read is already in hand, and a law's first tick
after ``reset`` (a cold Riccati solve) cannot miss its deadline. The timed loop runs ticks
1, 2, …; each, in order:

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
   which was sent, with the supervisor tripped), the row goes to the flight log, the state
   to the viewer's tap. The tick's compute time (sample in hand → command sent) therefore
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
watchdog of them trips ``loop_overrun``. Nothing is dropped silently.

Around the loop: the garbage collector is frozen and disabled (:class:`realtime.clock.PausedGc`),
the CPUs' wake-up latency held at 0 µs (:class:`realtime.clock.CpuLatency`);
optional CPU affinity and ``SCHED_FIFO``; SIGINT and SIGTERM set a flag that the next tick
turns into a safe stop (rule ``signal``; a second signal disables at once). When the run's
duration is over the supervisor stops it the same way (rule ``end``); the loop goes on
ticking through the damping until the device is disabled.
"""

from __future__ import annotations

import copy
import signal
from contextlib import nullcontext
from dataclasses import dataclass, field

import numpy as np

from rbc.control import ControlLaw, Estimate, Measurement, StateEstimator
from rbc.exceptions import DeviceLostError, NonFiniteError, ParameterError
from rbc.trajectory import ReferenceSample
from realtime.clock import (
    SPIN_NS,
    CpuLatency,
    PausedGc,
    now_ns,
    pin_to_cpu,
    restore_cpus,
    set_fifo_priority,
    set_timer_slack,
    sleep_until,
)
from realtime.flight_log import FlightLog
from realtime.interface import DeviceInterface, DeviceReading
from realtime.protocol import Status
from realtime.safety import Rule, SafetySupervisor, State, Trip
from realtime.tap import StateTap

#: Every this many ticks the viewer's tap is refreshed (100 Hz at 1 kHz).
TAP_EVERY = 10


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

    @property
    def ticks(self) -> int:
        """Ticks of the run: round(duration / period)."""
        return round(self.duration / self.period)


@dataclass
class TickRecord:
    """Per-tick numbers the summary needs, kept in memory (the log has everything).

    Attributes:
        count: Ticks executed.
        wake_ns, sample_ns, sent_ns: Timing of each executed tick (after t₀) [ns].
        tick: The loop tick of each row.
        late, missed: The late-tick rule's flags.
        running: The supervisor passed the law's command.
        device_late: The device held the previous command at the sample's tick.
        meas_seq: Device tick of the reading.
        fresh: The reading was new.
        truth_q: True positions of the reading (NaN from a real device), (N, n).
        skipped: Ticks skipped in all.
    """

    capacity: int
    n: int
    count: int = 0
    skipped: int = 0
    wake_ns: np.ndarray = field(init=False)
    sample_ns: np.ndarray = field(init=False)
    sent_ns: np.ndarray = field(init=False)
    tick: np.ndarray = field(init=False)
    late: np.ndarray = field(init=False)
    missed: np.ndarray = field(init=False)
    running: np.ndarray = field(init=False)
    device_late: np.ndarray = field(init=False)
    meas_seq: np.ndarray = field(init=False)
    fresh: np.ndarray = field(init=False)
    truth_q: np.ndarray = field(init=False)

    def __post_init__(self) -> None:
        c = self.capacity
        for name in ("wake_ns", "sample_ns", "sent_ns", "tick", "meas_seq"):
            setattr(self, name, np.zeros(c, dtype=np.int64))
        for name in ("late", "missed", "running", "device_late", "fresh"):
            setattr(self, name, np.zeros(c, dtype=bool))
        self.truth_q = np.full((c, self.n), np.nan)

    def trimmed(self) -> TickRecord:
        """A copy holding the executed ticks only."""
        out = TickRecord(0, self.n, self.count, self.skipped)
        for name in (
            "wake_ns",
            "sample_ns",
            "sent_ns",
            "tick",
            "late",
            "missed",
            "running",
            "device_late",
            "meas_seq",
            "fresh",
            "truth_q",
        ):
            setattr(out, name, getattr(self, name)[: self.count].copy())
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
    """

    record: TickRecord
    trips: list[Trip]
    state: State
    disabled: bool
    reference: np.ndarray
    start_ns: int
    error: str | None = None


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

    Raises:
        NonFiniteError: The reference has a NaN or Inf on the tick grid (before starting).
        ParameterError: No estimator but the device does not report its true state, or
            the device's first measurement is outside the position limits (before starting).
    """
    n, T = device.n, config.period
    T_ns = round(T * 1e9)
    steps = config.ticks
    t_grid = np.arange(steps) * T
    R, RD, RDD = (np.asarray(a, dtype=float) for a in reference.evaluate(t_grid))
    bad = ~np.all(np.isfinite(np.hstack([R, RD, RDD])), axis=1)
    if bad.any():
        k = int(np.argmax(bad))
        raise NonFiniteError("reference", f"tick {k} (t = {t_grid[k]:.6f} s)")
    first = device.read(now_ns() + 2_000_000_000)
    if not np.all(np.isfinite(first.q)):
        raise ParameterError(f"the device's first measurement is not finite: {first.q.tolist()}")
    outside = (first.q < supervisor.lower) | (first.q > supervisor.upper)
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
    if initial_state is None:
        q0, v0 = first.q.copy(), np.zeros(n)
    else:
        q0, v0 = np.asarray(initial_state[:n], float), np.asarray(initial_state[n:], float)
    _warm_up(law, estimator, first, q0, v0, ReferenceSample(R[0], RD[0], RDD[0]), T, n)
    if estimator is not None:
        estimator.reset(0.0, q0, v0)
    law.reset()
    law.start_trial(0)
    supervisor.reset()
    u0, row0 = _first_command(law, estimator, supervisor, first, R, RD, RDD, n, T)
    record = TickRecord(steps + round(2.0 / T) + 16, n)
    previous_cpus = pin_to_cpu(config.cpu)
    fifo = set_fifo_priority(config.priority)
    set_timer_slack()
    phase_ns = round(config.phase * T_ns)
    late_ns = round(config.late_after * T_ns)
    spin = config.spin if config.spin is not None else (0.0 if fifo else SPIN_NS * 1e-9)
    spin_ns = round(spin * 1e9)
    watchdog_ticks = max(supervisor.watchdog_ns // T_ns, 1)
    zeros = np.zeros(n)
    u_prev = zeros
    sent: dict[int, np.ndarray] = {-1: zeros}  # the last 64 commands by tick (-1: none yet)
    error = None
    disabled = False
    try:
        with (
            _Signals() as signals,
            PausedGc() if config.freeze_gc else nullcontext(),
            CpuLatency() if config.cpu_latency else nullcontext(),
        ):
            start = now_ns() + round(config.start_delay * 1e9)
            device.enable(start)
            device.write(0, u0)  # tick 0, computed before the start (see _first_command)
            sent[0] = u_prev = u0
            reading = device.read()
            t0 = now_ns()
            record.count = 1
            record.wake_ns[0] = record.sample_ns[0] = record.sent_ns[0] = t0 - start
            record.running[0], record.fresh[0], record.meas_seq[0] = True, True, first.seq
            record.truth_q[0] = first.truth[:n]
            if log is not None:
                times = (t0, t0, t0, t0)
                _log_row(
                    log,
                    0,
                    0.0,
                    start,
                    times,
                    (False, False, 0),
                    row0[0],
                    row0[1],
                    (R[0], RD[0]),
                    u0,
                    row0[2],
                    supervisor,
                )
            k = 1
            while True:
                release = start + (k - 1) * T_ns + phase_ns
                wake = sleep_until(release, spin_ns)
                skipped = int((wake - release) // T_ns)
                if skipped:  # a whole period or more behind: skip to the present tick
                    if estimator is not None and supervisor.running and skipped <= watchdog_ticks:
                        measurement = Measurement(reading.t, reading.q, None, reading.valid)
                        for _ in range(skipped):  # keep the estimator on the tick grid
                            estimator.step(measurement, u_prev)
                    k += skipped
                    record.skipped += skipped
                    release = start + (k - 1) * T_ns + phase_ns
                t = k * T
                supervisor.begin_tick()
                if skipped > watchdog_ticks and supervisor.running:
                    supervisor.trip(
                        k,
                        t,
                        Rule.LOOP_OVERRUN,
                        f"the loop woke {skipped} ticks behind its schedule",
                    )
                if signals.name is not None and supervisor.running:
                    supervisor.trip(k, t, Rule.SIGNAL, signals.name)
                if signals.count > 1:
                    supervisor.state = State.DISABLED
                if k >= steps and supervisor.running:
                    supervisor.trip(k, t, Rule.END, f"duration {config.duration:g} s reached")
                try:
                    reading = device.read(release + late_ns)
                except DeviceLostError as exc:
                    supervisor.trip(k, t, Rule.DEVICE_LOST, str(exc))
                    error = str(exc)
                    reading = reading._replace(fresh=False)
                sample_ns = now_ns()
                late = k > 0 and sample_ns > release + late_ns  # tick 0 has nothing to hold
                if reading.fresh:  # what the device applied over the last tick, by its seq
                    u_prev = sent.get(reading.command_seq, u_prev)
                supervisor.check_reading(k, t, reading, sample_ns)
                estimate = None
                if supervisor.running:  # the safe mode does not use the estimate
                    estimate = _estimate(estimator, reading, u_prev, n, supervisor, k, t)
                    if estimate is not None:
                        supervisor.check_estimate(k, t, estimate, reading)
                u = None
                out = None
                accepted = None  # the law's update, run after the write (off the deadline)
                if supervisor.running:
                    i = min(k, steps - 1)
                    ref = ReferenceSample(R[i], RD[i], RDD[i])
                    if late:
                        u = u_prev
                    else:
                        try:
                            out = law.command(t, estimate.q, estimate.v, ref)
                            u = supervisor.filter_command(k, t, out)
                            if u is not None:
                                accepted = (t, estimate.q, estimate.v, ref, out)
                        except Exception as exc:  # the law failed: stop safely, say why
                            supervisor.trip(
                                k, t, Rule.EXCEPTION, f"law: {type(exc).__name__}: {exc}", estimate
                            )
                            u = None
                if not supervisor.running:
                    u = supervisor.safe_command(k, u_prev)
                try:
                    if u is None:
                        disabled = device.disable(k, timeout=0.0) or disabled
                    else:
                        device.write(k, u)
                except DeviceLostError as exc:
                    supervisor.trip(k, t, Rule.DEVICE_LOST, str(exc))
                    error = error or str(exc)
                    accepted = None  # the command never arrived: nothing to learn from
                sent_ns = now_ns()
                missed = sent_ns > start + k * T_ns
                if accepted is not None:
                    try:
                        law.update(*accepted)
                    except Exception as exc:  # as a failed command: stop safely, say why
                        supervisor.trip(
                            k, t, Rule.EXCEPTION, f"law: {type(exc).__name__}: {exc}", estimate
                        )
                c = record.count
                if c < record.capacity:
                    record.count += 1
                    record.wake_ns[c] = wake - start
                    record.sample_ns[c] = sample_ns - start
                    record.sent_ns[c] = sent_ns - start
                    record.tick[c] = k
                    record.late[c] = late and supervisor.running
                    record.missed[c] = missed
                    record.running[c] = supervisor.running
                    record.device_late[c] = bool(reading.status & Status.COMMAND_LATE)
                    record.meas_seq[c] = reading.seq
                    record.fresh[c] = reading.fresh
                    record.truth_q[c] = reading.truth[:n]
                if log is not None:
                    i = min(k, steps - 1)
                    times = (release, wake, sample_ns, sent_ns)
                    _log_row(
                        log,
                        k,
                        t,
                        start,
                        times,
                        (late, missed, skipped),
                        reading,
                        estimate,
                        (R[i], RD[i]),
                        u,
                        out,
                        supervisor,
                    )
                if tap is not None and k % TAP_EVERY == 0:
                    shown = (
                        reading.truth[:n] if np.all(np.isfinite(reading.truth[:n])) else reading.q
                    )
                    tap.publish(t, shown, R[min(k, steps - 1)])
                u_prev = zeros if u is None else u
                sent[k] = u_prev
                sent.pop(k - 64, None)
                k += 1
                if supervisor.state is State.DISABLED:
                    break
        if not disabled and error is None:
            disabled = device.disable(k, timeout=0.2)
    finally:
        restore_cpus(previous_cpus)
    first_trip = supervisor.first_trip
    if first_trip is not None and first_trip.rule == Rule.END.value:
        law.end_trial(0)  # trial-wise learning only after a whole, undisturbed trial
    return LoopResult(
        record.trimmed(), list(supervisor.trips), supervisor.state, disabled, R, start, error
    )


def _first_command(law, estimator, supervisor, first, R, RD, RDD, n, T):
    """Tick 0's command, computed before the start from the device's held initial state.

    The plant is held at x₀ until tick 0 (a simulated device's FROZEN samples), so the
    sample tick 0 would read — device tick −1 — is the one in hand: the estimator's first
    step, the law's ``command`` and ``update`` for t = 0 run now, off the clock, and the
    first tick of the timed loop is tick 1. (A law's first tick after ``reset`` is a cold
    solve that would miss the deadline.) Tick 0's row keeps the device seq of the sample
    read before the start (on the device's free phase, far below −1; stamped −T, as the
    estimator is told), not −1: device tick −1's own sample is read by tick 1 when tick 0's
    sample comes late, and a sample is fresh in exactly one tick.

    Returns:
        (u₀ (n,), (reading, estimate, output) for the log).

    Raises:
        ParameterError: The first estimate or command fails the supervisor.
    """
    reading = first._replace(t=-T, fresh=True)
    ref = ReferenceSample(R[0], RD[0], RDD[0])
    if estimator is None:
        estimate = Estimate(first.truth[:n].copy(), first.truth[n:].copy(), 0)
    else:
        estimate = estimator.step(Measurement(-T, first.q, None, first.valid), np.zeros(n))
    supervisor.check_estimate(0, 0.0, estimate, reading)
    out = law.command(0.0, estimate.q, estimate.v, ref)
    u = supervisor.filter_command(0, 0.0, out)
    if u is None or not supervisor.running:
        raise ParameterError(f"refusing to start: {supervisor.first_trip.detail}")
    law.update(0.0, estimate.q, estimate.v, ref, out)
    return u, (reading, estimate, out)


def _warm_up(law, estimator, reading, q0, v0, ref0, T, n, ticks: int = 20) -> None:
    """Run the estimator and law on copies for a few ticks before the start.

    The first calls of a law or filter are slow (lazy imports, caches, a cold Riccati
    solve); on copies they cost nothing to the run. Then one pure ``command`` on the
    original at tick 0's own arguments (a law may memoise it) — ``command`` is pure.
    """
    law_copy, est_copy = copy.deepcopy(law), copy.deepcopy(estimator)
    law_copy.reset()
    law_copy.start_trial(0)
    u = np.zeros(n)
    if est_copy is not None:
        est_copy.reset(0.0, q0, v0)
    for k in range(ticks):
        q, v = q0, v0
        if est_copy is not None:
            e = est_copy.step(Measurement((k - 1) * T, reading.q, None, reading.valid), u)
            q, v = e.q, e.v
        out = law_copy.command(k * T, q, v, ref0)
        law_copy.update(k * T, q, v, ref0, out)
        u = np.zeros(n)
    law.reset()
    law.command(0.0, q0, v0, ref0)


def _estimate(estimator, reading: DeviceReading, u_prev, n, supervisor, k, t) -> Estimate | None:
    """The estimator's step (or the true state); a raising estimator trips the supervisor."""
    if estimator is None:
        return Estimate(reading.truth[:n].copy(), reading.truth[n:].copy(), 0)
    try:
        return estimator.step(Measurement(reading.t, reading.q, None, reading.valid), u_prev)
    except Exception as exc:  # the estimator failed: stop safely, say why
        supervisor.trip(k, t, Rule.EXCEPTION, f"estimator: {type(exc).__name__}: {exc}")
        return None


def _log_row(log, k, t, start, times, flags, reading, estimate, ref, u, out, supervisor):
    """Append tick ``k``'s row to the flight log.

    ``times`` = (release, wake, sample, sent) [ns, shared clock], ``flags`` = (late, missed,
    skipped), ``ref`` = (r, ṙ).
    """
    n = reading.q.shape[0]
    nan = np.full(n, np.nan)
    est_q, est_v = (nan, nan) if estimate is None else (estimate.q, estimate.v)
    parts = (
        (nan,) * 5
        if out is None
        else (out.unsaturated, out.feedback, out.robust, out.learning, out.compensation)
    )
    release, wake, sample_ns, sent_ns = times
    late, missed, skipped = flags
    log.append(
        (
            k,
            t,
            release - start,
            wake - start,
            sample_ns - start,
            sent_ns - start,
            now_ns() - start,
            late,
            missed,
            skipped,
            reading.seq,
            reading.t,
            reading.fresh,
            int(reading.status),
            reading.command_seq,
            0 if estimate is None else estimate.flagged,
            int(supervisor.state),
            supervisor.fired,
        ),
        (
            reading.q,
            reading.valid,
            reading.tau,
            reading.truth[:n],
            reading.truth[n:],
            est_q,
            est_v,
            ref[0],
            ref[1],
            nan if u is None else u,
            *parts,
        ),
    )
