"""Soft real-time timing: one clock for all processes, absolute deadlines, sleep then spin.

* :func:`now_ns` is ``time.perf_counter_ns``. On Linux it reads ``CLOCK_MONOTONIC``, which
  every process of the machine shares, so a deadline computed by the loop means the same
  instant in a device process (the ENABLE message carries one). Where ``perf_counter`` is
  another clock, :func:`now_ns` falls back to ``time.monotonic_ns``.
* :func:`sleep_until` waits for an absolute deadline: ``time.sleep`` until ``spin`` before
  it (the kernel's wake-up is late by tens of µs), then a busy wait on the clock. Deadlines
  are absolute (tick k at t₀ + k T), so a late wake-up never shifts the later ticks.
* :class:`PausedGc` keeps the garbage collector out of the loop: one collection, then
  ``gc.freeze()`` (everything alive moves to the permanent generation) and ``gc.disable()``;
  reference counting still frees the loop's temporary arrays, and collection resumes after.
  ``PausedGc(disable=False)`` freezes only, for a process that makes reference cycles every
  tick (the simulated device's integrator): the young generations still collect them in
  well under a millisecond, and the full collections that CPython runs every ten or so
  middle ones see only what was allocated since the freeze — not the 60 000 objects of the
  imported modules, whose full collection takes 20–50 ms on a 2-core VM.
* :func:`pin_to_cpu`, :func:`set_fifo_priority` and :func:`set_timer_slack` are the optional
  process settings (CPU affinity, ``SCHED_FIFO``, the kernel's timer slack);
  :func:`keep_off_cpu` keeps a helper process off the loop's CPU.
* :func:`wake_latency` measures the floor under any loop: how late a periodic sleeper that
  does no work wakes on this machine (``bench/bench_realtime.py`` runs it beside the loop).
* :class:`CpuLatency` holds the kernel's PM QoS request ``/dev/cpu_dma_latency`` at 0 µs
  while the loop runs (as ``cyclictest`` does): idle CPUs poll instead of halting. On the
  2-core VM a halted virtual CPU hands its core back to the host, and the next tick
  starts on cold caches: the law's ``command`` took 300–390 µs after a 0.6 ms sleep
  against 110–180 µs back to back, 210–240 µs after the sleep with the request held. The
  request ends when the file is closed (also when the process dies); without the
  privilege it is skipped.

Standard library only: the device processes (also the SDK bridge's) use it.
"""

from __future__ import annotations

import ctypes
import gc
import os
import time
from dataclasses import dataclass

#: The shared monotonic clock [ns]: ``time.perf_counter_ns`` where it is CLOCK_MONOTONIC.
now_ns = (
    time.perf_counter_ns
    if "CLOCK_MONOTONIC" in time.get_clock_info("perf_counter").implementation
    else time.monotonic_ns
)

#: Default busy-wait before a deadline [ns]: the kernel's sleep overshoots by tens of µs
#: (with the timer slack at 1 µs); a longer spin costs CPU time that SCHED_FIFO's throttle
#: (95 % of each second by default) counts.
SPIN_NS = 100_000


def sleep_until(deadline_ns: int, spin_ns: int = SPIN_NS) -> int:
    """Sleep until ``spin_ns`` before ``deadline_ns``, then spin; returns the wake time [ns].

    A deadline already past returns at once (the caller sees the lateness).
    """
    remaining = deadline_ns - now_ns() - spin_ns
    if remaining > 0:
        time.sleep(remaining * 1e-9)
    t = now_ns()
    while t < deadline_ns:
        t = now_ns()
    return t


class PausedGc:
    """Context manager: collect once, freeze (and disable) the collector; restore after.

    Args:
        disable: Also disable the collector (False: it keeps collecting what is made after
            the freeze).
    """

    def __init__(self, disable: bool = True) -> None:
        self.disable = disable

    def __enter__(self) -> PausedGc:
        self.was_enabled = gc.isenabled()
        gc.collect()
        gc.freeze()
        if self.disable:
            gc.disable()
        return self

    def __exit__(self, *exc_info: object) -> None:
        gc.unfreeze()
        if self.was_enabled:
            gc.enable()


class CpuLatency:
    """Context manager: hold ``/dev/cpu_dma_latency`` at ``limit_us`` (module docstring).

    Args:
        limit_us: The wake-up latency asked for [µs] (0: idle CPUs poll).

    Attributes:
        held: Whether the request is in force (False without the privilege or the file).
    """

    PATH = "/dev/cpu_dma_latency"

    def __init__(self, limit_us: int = 0) -> None:
        self.limit_us = int(limit_us)
        self.fd: int | None = None

    @property
    def held(self) -> bool:
        """Whether the request is in force."""
        return self.fd is not None

    def __enter__(self) -> CpuLatency:
        try:
            self.fd = os.open(self.PATH, os.O_WRONLY)
            os.write(self.fd, self.limit_us.to_bytes(4, "little", signed=True))
        except OSError:
            if self.fd is not None:
                os.close(self.fd)
            self.fd = None
        return self

    def __exit__(self, *exc_info: object) -> None:
        if self.fd is not None:
            os.close(self.fd)
            self.fd = None


def pin_to_cpu(cpu: int | None) -> set[int] | None:
    """Run this process on CPU ``cpu`` only; returns the previous set (None: unchanged).

    Raises:
        ValueError: ``cpu`` is not one of the CPUs this process may use.
    """
    if cpu is None:
        return None
    allowed = os.sched_getaffinity(0)
    if cpu not in allowed:
        raise ValueError(f"CPU {cpu} is not available; this process may use {sorted(allowed)}")
    os.sched_setaffinity(0, {cpu})
    return allowed


def keep_off_cpu(pid: int, cpu: int | None) -> set[int] | None:
    """Keep process ``pid`` — every thread of it and of its children — off CPU ``cpu``.

    A helper process started before the loop pinned itself (the flight log's writer, a
    device that was not given a CPU, the viewer and the Meshcat server it started) may run
    on any CPU, the loop's too, and delay its wake-up. Its CPUs become its own minus
    ``cpu``; nothing changes when ``cpu`` is None, or it is the helper's only CPU (it was
    pinned there on purpose), or the process is gone.

    Returns:
        The process's CPUs now, or None if unchanged.
    """
    if cpu is None or not hasattr(os, "sched_setaffinity"):
        return None
    try:
        cpus = os.sched_getaffinity(pid) - {cpu}
        if not cpus or cpus == os.sched_getaffinity(pid):
            return None
    except (ProcessLookupError, PermissionError):
        return None
    for tid in _threads(pid):
        try:
            os.sched_setaffinity(tid, cpus)
        except (ProcessLookupError, PermissionError):  # a thread that ended meanwhile
            pass
        for child in _children(pid, tid):
            keep_off_cpu(child, cpu)
    return cpus


def _threads(pid: int) -> list[int]:
    """The threads of ``pid`` (each keeps its own mask; new ones inherit their creator's)."""
    try:
        return [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]
    except OSError:
        return [pid]


def _children(pid: int, tid: int) -> list[int]:
    """The processes thread ``tid`` of ``pid`` started (none where /proc does not say)."""
    try:
        with open(f"/proc/{pid}/task/{tid}/children") as f:
            return [int(c) for c in f.read().split()]
    except (OSError, ValueError):
        return []


def restore_cpus(cpus: set[int] | None) -> None:
    """Undo :func:`pin_to_cpu` with the set it returned (None: nothing to undo)."""
    if cpus is not None:
        os.sched_setaffinity(0, cpus)


def set_fifo_priority(priority: int | None) -> bool:
    """Switch this process to ``SCHED_FIFO`` at ``priority`` (1–99); False if not permitted."""
    if priority is None:
        return False
    if not 1 <= priority <= 99:
        raise ValueError(f"SCHED_FIFO priority must be in 1..99, got {priority}")
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (PermissionError, OSError):
        return False
    return True


def set_timer_slack(slack_ns: int = 1_000) -> bool:
    """Set the kernel's timer slack of this thread (Linux ``prctl``); False where unsupported."""
    PR_SET_TIMERSLACK = 29
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(slack_ns), 0, 0, 0) == 0
    except (OSError, AttributeError):  # pragma: no cover (not Linux)
        return False


def current_scheduler() -> tuple[int, int]:
    """This process's scheduling policy and priority, for :func:`restore_scheduler`."""
    return os.sched_getscheduler(0), os.sched_getparam(0).sched_priority


def restore_scheduler(previous: tuple[int, int]) -> None:
    """Put this process back on the policy and priority :func:`current_scheduler` returned."""
    policy, priority = previous
    try:
        os.sched_setscheduler(0, policy, os.sched_param(priority))
    except (PermissionError, OSError):  # pragma: no cover - lowering needs no privilege
        pass


def set_normal_priority() -> None:
    """Switch this process back to the normal scheduler (undoes :func:`set_fifo_priority`)."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (PermissionError, OSError):  # pragma: no cover - lowering needs no privilege
        pass


@dataclass(frozen=True)
class WakeLatency:
    """How late a periodic sleeper that does no work wakes: the platform's floor.

    Attributes:
        periods: Deadlines waited for.
        p50_us, p99_us, p999_us, max_us: Lateness of the wake-ups [µs] (median, 99th,
            99.9th percentile, largest).
        over_period: Wake-ups more than one period late — deadlines that a loop with no
            work at all would have missed (one stall of s periods counts about s).
        stalls: Distinct stalls: wake-ups more than one period late after one that was not.
        window_us: The late window the probe also counts against [µs] (the loop's: a tick
            whose sample is not in hand this long after its release is late).
        over_window: Wake-ups later than ``window_us`` — the ticks a loop with that window
            and no work at all would have had late.
    """

    periods: int
    p50_us: float
    p99_us: float
    p999_us: float
    max_us: float
    over_period: int
    stalls: int
    window_us: float = 0.0
    over_window: int = 0

    @property
    def over_period_fraction(self) -> float:
        """``over_period`` / ``periods``."""
        return self.over_period / self.periods if self.periods else 0.0

    @property
    def over_window_fraction(self) -> float:
        """``over_window`` / ``periods``."""
        return self.over_window / self.periods if self.periods else 0.0


def wake_latency(
    duration: float, period: float = 1e-3, spin_ns: int = 0, window: float = 0.45
) -> WakeLatency:
    """Sleep to absolute deadlines every ``period`` [s] for ``duration`` [s], doing nothing.

    :func:`sleep_until` with a busy wait of ``spin_ns`` (0, as the loop under
    ``SCHED_FIFO``; the loop spins 100 µs on the normal scheduler), in this process with its
    current CPU, scheduler and timer slack (set them first, as the loop does), the collector
    paused and the CPU wake-up latency held at 0: what remains is the operating system's
    and the machine's lateness (``cyclictest``'s measurement). Wake-ups are also counted
    against ``window`` × ``period`` (default the loop's late window: ``late_after`` −
    ``phase`` = 0.45). Standard library only.
    """
    count = max(round(duration / period), 1)
    T = round(period * 1e9)
    late = [0] * count
    with PausedGc(), CpuLatency():
        start = now_ns()
        for k in range(count):
            deadline = start + (k + 1) * T
            late[k] = sleep_until(deadline, spin_ns) - deadline
    over = [x > T for x in late]
    stalls = sum(1 for k in range(count) if over[k] and (k == 0 or not over[k - 1]))
    ordered = sorted(late)

    def pct(p: float) -> float:
        return ordered[min(int(p / 100.0 * count), count - 1)] / 1e3

    window_ns = window * T
    over_window = sum(1 for x in late if x > window_ns)
    return WakeLatency(
        count, pct(50), pct(99), pct(99.9), ordered[-1] / 1e3, sum(over), stalls,
        window_ns / 1e3, over_window,
    )  # fmt: skip
