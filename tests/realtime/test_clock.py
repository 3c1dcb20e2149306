"""The real-time processes' settings: the garbage collector, CPU latency, CPU affinity."""

from __future__ import annotations

import gc
import os
import signal
import subprocess
import sys
import time

import pytest

from realtime.clock import CpuLatency, PausedGc, keep_off_cpu, wake_latency


class _Cycle:
    """An object in a reference cycle (only the collector frees it)."""

    def __init__(self) -> None:
        self.me = self


def _young_cycles_collected() -> int:
    """Make 100 cycles, drop them, collect the young generation; how many objects it freed."""
    for _ in range(100):
        _Cycle()
    return gc.collect(0)


def test_frozen_heap_still_collects_new_cycles():
    """PausedGc(disable=False) moves the heap to the permanent generation, collector on.

    Everything alive at the start is frozen (a full collection no longer visits it), the
    collector stays enabled and frees cycles made afterwards, and leaving it unfreezes.
    """
    before = len(gc.get_objects())
    with PausedGc(disable=False):
        assert gc.isenabled()
        assert gc.get_freeze_count() >= before // 2
        assert _young_cycles_collected() >= 100
    assert gc.get_freeze_count() == 0
    assert gc.isenabled()


def test_paused_gc_disables_and_restores():
    """PausedGc() freezes and disables the collector; leaving restores both."""
    with PausedGc():
        assert not gc.isenabled()
        assert gc.get_freeze_count() > 0
    assert gc.isenabled()
    assert gc.get_freeze_count() == 0


def test_cpu_latency_request_is_held_while_inside(tmp_path, monkeypatch):
    """CpuLatency writes the limit as a 32-bit integer and keeps the file open inside only.

    Where the request file cannot be opened (no privilege, no such file) it is skipped
    without an error.
    """
    request = tmp_path / "cpu_dma_latency"
    request.write_bytes(b"")
    monkeypatch.setattr(CpuLatency, "PATH", str(request))
    with CpuLatency(0) as latency:
        assert latency.held
        assert request.read_bytes() == (0).to_bytes(4, "little", signed=True)
    assert not latency.held
    monkeypatch.setattr(CpuLatency, "PATH", str(tmp_path / "missing" / "file"))
    with CpuLatency(0) as latency:
        assert not latency.held


def test_wake_latency_counts_every_deadline_and_orders_its_percentiles():
    """wake_latency: one sample per deadline, percentiles ordered, stalls ≤ over-period wake-ups.

    Whatever the machine does, a sleeper never wakes before its deadline (lateness ≥ 0).
    """
    lat = wake_latency(0.05, period=1e-3)
    assert lat.periods == 50
    assert 0.0 <= lat.p50_us <= lat.p99_us <= lat.p999_us <= lat.max_us
    assert 0 <= lat.stalls <= lat.over_period <= lat.periods
    # later than a period is later than the loop's late window (0.45 of it)
    assert lat.window_us == 450.0 and lat.over_period <= lat.over_window <= lat.periods
    assert lat.over_period_fraction == lat.over_period / 50
    assert gc.isenabled()  # the collector is back


@pytest.mark.skipif(
    not hasattr(os, "sched_setaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs CPU affinity and two CPUs",
)
def test_keep_off_cpu_moves_a_helper_and_the_process_it_started():
    """A helper that started a child before the pin: both, every thread, off the CPU.

    The child (a Meshcat server under the viewer, say) inherited its parent's CPUs when it
    started; keep_off_cpu takes the loop's CPU from both, leaves a helper pinned to that
    CPU alone as it is, and does nothing for None.
    """
    cpu = max(os.sched_getaffinity(0))
    code = (
        "import subprocess, sys, time; "
        "subprocess.Popen([sys.executable, '-c', 'import time; time.sleep(30)']); time.sleep(30)"
    )
    parent = subprocess.Popen([sys.executable, "-c", code])
    try:
        children: list[int] = []
        for _ in range(200):  # until the child is up
            with open(f"/proc/{parent.pid}/task/{parent.pid}/children") as f:
                children = [int(c) for c in f.read().split()]
            if children:
                break
            time.sleep(0.01)
        assert children, "the helper's child did not start"
        assert keep_off_cpu(parent.pid, None) is None
        allowed = os.sched_getaffinity(parent.pid)
        assert keep_off_cpu(parent.pid, cpu) == allowed - {cpu}
        for pid in (parent.pid, *children):
            assert cpu not in os.sched_getaffinity(pid)
        os.sched_setaffinity(children[0], {cpu})  # pinned there on purpose: kept
        assert keep_off_cpu(children[0], cpu) is None
        assert os.sched_getaffinity(children[0]) == {cpu}
    finally:
        for pid in children:
            os.kill(pid, signal.SIGKILL)
        parent.kill()
        parent.wait()
