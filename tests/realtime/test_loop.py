"""The soft real-time loop against the simulated device in its own process, and its faults.

Each fault must trip the supervisor with its own rule, leave the supervisor disabled and
the device disabled (confirmed by its samples; a killed device is gone), and leave a
complete flight log: one row per executed tick, read back with pandas, ending disabled.
The loop runs at 200 Hz here (:data:`tests.realtime_fixtures.PERIOD`); the 1 kHz timing is
the benchmark's.
"""

from __future__ import annotations

import os
import signal
import threading

import numpy as np
import pandas as pd
import pytest

from estimators import FilteredDifference
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant, simulate
from realtime.clock import now_ns
from realtime.flight_log import read_metadata
from realtime.interface import DeviceReading
from realtime.loop import LoopConfig
from realtime.protocol import Status
from realtime.safety import SafetyConfig, State
from realtime.session import run_session
from realtime.sim_device import DeviceStall
from tests import realtime_fixtures as fx

#: Retried (twice at most; assertions unchanged) for one external cause only: the other jobs
#: on this 2-core VM stall even a bare SCHED_FIFO sleeper for 17-34 ms at times (load 4-5)
#: and a test's loop or device process for up to 100 ms, which trips the watchdog, the
#: device's 50 ms command timeout or loop_overrun before the rule a test asks for. The
#: tests' own timing assumptions (an unstable law racing the velocity limit, a fixed wait
#: before SIGINT, tick 0 logged under device seq -1) are gone.
pytestmark = pytest.mark.flaky(reruns=2)

SHOULDER = (-1.0, 1.2)  # tighter than ±π, wider than the reference's −0.25 … 0.75 rad


@pytest.fixture(scope="module")
def pendulum(tmp_path_factory):
    path = fx.pendulum_urdf(tmp_path_factory.mktemp("rt"), SHOULDER)
    return path, RobotModel.from_urdf(path)


def check_log(path, result, rule):
    """The log has every executed tick, the rule that fired and ends disabled."""
    frame = pd.read_parquet(path)
    assert len(frame) == result.loop.record.count == result.log_rows
    np.testing.assert_array_equal(frame["tick"], result.loop.record.tick)
    assert frame["state"].iloc[-1] == "disabled"
    assert rule in set(frame["rule"].astype(str))
    meta = read_metadata(path)
    assert meta["trips"].count(rule) >= 1 and "summary" in meta
    assert frame.loc[frame["fresh"], "meas_seq"].is_unique  # a sample is fresh once
    return frame


class TickZeroLostDevice:
    """An in-process device whose sample of device tick 0 never arrives (the plant held).

    Loop tick k reads device tick k − 1 (the command of tick k − 1 is the newest written);
    for tick 1 that is device tick 0, lost, so tick 1 gets device tick −1's sample — as a
    real device does when its tick 0 comes late. Before the start it answers on a free
    phase far below −1; the read right after ENABLE gets device tick −20, and until the
    start the held ticks' samples as their times come (device tick −j at t₀ − j T).
    """

    def __init__(self, robot: RobotModel, x0: np.ndarray, period: float) -> None:
        self.n, self.period, self.x0 = robot.n, period, x0
        self.enabled = False
        self.written = None
        self.after_enable = False
        self.idle_seq = -(10**6)
        self.last = None

    def _due(self) -> int:
        if self.written is None:
            self.idle_seq += 1
            return self.idle_seq
        if self.after_enable:
            self.after_enable = False
            return -20
        if self.written == 0:  # the plant held until tick 0: device tick −j at t₀ − j T
            return max(min((now_ns() - self.start_ns) // round(self.period * 1e9), -1), -19)
        return self.written

    def read(self, wait_until_ns=None, *, spin=False) -> DeviceReading:
        """The sample due now (fresh if newer than the last one read)."""
        seq = self._due()
        if self.last is not None and seq <= self.last.seq:
            return self.last._replace(fresh=False)
        status = (Status.ENABLED if self.enabled else Status(0)) | (
            Status.FROZEN if seq < 0 else Status(0)
        )
        n = self.n
        self.last = DeviceReading(
            seq, seq * self.period, self.x0[:n].copy(), np.ones(n, bool), status, True,
            now_ns(), np.zeros(n), self.x0.copy(), max(seq, -1),
        )  # fmt: skip
        return self.last

    def write(self, tick: int, u: np.ndarray) -> None:
        """Remember the newest tick written."""
        self.written = tick

    def enable(self, start_ns: int, timeout: float = 1.0) -> None:
        """Enabled at once, tick 0 at ``start_ns``."""
        self.enabled = self.after_enable = True
        self.start_ns = start_ns

    def disable(self, tick: int, timeout: float = 0.1) -> bool:
        """Disabled at once, and confirmed."""
        self.enabled = False
        return True

    def close(self) -> None:
        """Nothing to release."""


def _short_run(robot: RobotModel, device, law, log=None):
    """50 ms of the loop at 200 Hz from the reference's start, on an in-process device."""
    r, rd, _ = fx.reference(robot)(0.0)
    return run_session(
        device,
        law,
        fx.reference(robot),
        robot,
        fx.DEVICE,
        LoopConfig(period=fx.PERIOD, duration=0.05),
        safety=SafetyConfig(watchdog=0.1),
        initial_state=np.concatenate([r, rd]),
        log_path=log,
    )


def test_a_sample_is_fresh_in_exactly_one_tick(pendulum, tmp_path):
    """Every device sample is fresh in one tick of the log only, also device tick −1's.

    Tick 0 is computed before the start from a sample read then; when the device's tick 0
    sample is late, tick 1 gets device tick −1's. Both are logged fresh once, under their
    own device seq (tick 0's is the free-phase seq, below −1).
    """
    _, robot = pendulum
    r, rd, _ = fx.reference(robot)(0.0)
    x0 = np.concatenate([r, rd])
    log = tmp_path / "fresh.parquet"
    result = _short_run(robot, TickZeroLostDevice(robot, x0, fx.PERIOD), fx.pd_law(robot), log)
    frame = check_log(log, result, "end")
    assert frame["tick"].iloc[0] == 0 and frame["fresh"].iloc[0]
    assert frame["meas_seq"].iloc[0] < -1
    stale = frame[frame["fresh"] & (frame["meas_seq"] == -1)]
    assert len(stale) == 1 and stale["tick"].iloc[0] >= 1
    record = result.loop.record
    assert np.unique(record.meas_seq[record.fresh]).size == record.fresh.sum()


class _RecordedLaw:
    """Wraps a law: its calls go into ``events`` as (kind, tick, output)."""

    def __init__(self, law, events: list) -> None:
        self.law, self.events = law, events

    def __getattr__(self, name):
        if name in ("law", "events"):  # not yet set (a copy being made)
            raise AttributeError(name)
        return getattr(self.law, name)

    def command(self, t, q, v, ref):
        out = self.law.command(t, q, v, ref)
        self.events.append(("command", round(t / fx.PERIOD), out))
        return out

    def update(self, t, q, v, ref, out) -> None:
        self.events.append(("update", round(t / fx.PERIOD), out))
        self.law.update(t, q, v, ref, out)


class _RecordedDevice(TickZeroLostDevice):
    """:class:`TickZeroLostDevice` whose writes go into ``events`` too."""

    def __init__(self, events: list, *args) -> None:
        super().__init__(*args)
        self.events = events

    def write(self, tick: int, u: np.ndarray) -> None:
        self.events.append(("write", tick, None))
        super().write(tick, u)


def test_law_update_follows_the_write_once_per_commanded_tick(pendulum, tmp_path):
    """Off the deadline's path: tick k's ``update`` runs after its command was written.

    Each timed tick's update comes once, after that tick's ``write``, with the very output
    its ``command`` returned (tick 0's, computed before the start, before any write).
    """
    _, robot = pendulum
    r, rd, _ = fx.reference(robot)(0.0)
    x0 = np.concatenate([r, rd])
    events: list = []
    device = _RecordedDevice(events, robot, x0, fx.PERIOD)
    law = _RecordedLaw(fx.pd_law(robot), events)
    _short_run(robot, device, law)
    updates = [e for e in events if e[0] == "update"]
    assert len(updates) >= 5
    assert len({tick for _, tick, _ in updates}) == len(updates)  # once per tick
    for i, (kind, tick, out) in enumerate(events):
        if kind != "update" or tick == 0:
            continue
        before = events[:i]
        last_command = [e for e in before if e[0] == "command" and e[1] == tick][-1]
        assert last_command[2] is out
        writes = [j for j, e in enumerate(before) if e[0] == "write" and e[1] == tick]
        assert writes and writes[-1] > before.index(last_command), f"tick {tick}: update first"


def test_normal_run(pendulum, tmp_path):
    """A run reaches its duration, stops by the rule 'end' and disables the device.

    Its log has the measurement, the true state and the command of every tick; the
    measurement is the true position quantised to the encoder's 14 bits. (How well it
    tracks: :func:`test_tracking_is_the_offline_runs`.)
    """
    path, robot = pendulum
    log = tmp_path / "run.parquet"
    result, _ = fx.run(path, fx.pd_law(robot), 0.6, log=log)
    s = result.summary
    assert [t["rule"] for t in s.trips] == ["end"] and not s.faults
    assert s.state == "disabled" and s.disabled
    assert s.ticks == 120 and s.period_us["p50"] == pytest.approx(5000.0, abs=50.0)
    frame = check_log(log, result, "end")
    run = frame[frame["state"] == "run"]
    assert np.all(np.isfinite(run["q_true.shoulder"])) and np.all(np.isfinite(run["u.elbow"]))
    # the measurement is the true position of its own tick, quantised to 14 bits
    step = 2 * np.pi / 2**14
    assert np.max(np.abs(run["q_meas.shoulder"] - run["q_true.shoulder"])) <= step / 2 + 1e-12


#: Tracking RMSE real time / offline allowed per joint: measured 1.0038 / 1.0046 (pendulum,
#: filtered difference, 1 s at 200 Hz, no late tick; one late tick moves it by ≈ 0.003).
RATIO_BOUND = 0.02
#: Largest fraction of late, missed or skipped ticks the comparison accepts; a host stall
#: beyond it fails the run, which the file's retry mark repeats.
LATE_FRACTION = 0.02


def test_tracking_is_the_offline_runs(pendulum):
    """The loop tracks as ``rbc.simulation.simulate`` does the same experiment offline.

    Same robot, law (:func:`tests.realtime_fixtures.estimated_pd_law`), estimator
    (filtered difference) and OSL device model at 200 Hz, the offline run over the same
    span: per joint, RMSE real time / offline within 1 ± :data:`RATIO_BOUND` (the README's
    1 kHz leg with the EKF: 1.000–1.006). Only a run with at most :data:`LATE_FRACTION`
    late, missed or skipped ticks is compared (more is a stall of the host, not the loop).
    """
    path, robot = pendulum
    duration = 1.0
    result, _ = fx.run(
        path,
        fx.estimated_pd_law(robot),
        duration,
        estimator=FilteredDifference(robot, fx.DEVICE),
    )
    s = result.summary
    assert [t["rule"] for t in s.trips] == ["end"], s.trips
    stalled = s.late + s.missed + s.skipped
    assert stalled <= LATE_FRACTION * s.ticks, f"host stall: {stalled} of {s.ticks} ticks late"
    traj = fx.reference(robot)
    r, rd, _ = traj(0.0)
    offline = simulate(
        RigidBodyPlant(robot),
        fx.estimated_pd_law(robot),
        traj,
        np.concatenate([r, rd]),
        duration,
        control_period=fx.PERIOD,
        output_dt=fx.PERIOD,
        device=fx.DEVICE.device(robot),
        estimator=FilteredDifference(robot, fx.DEVICE),
    )
    span = offline.t <= (s.ticks + s.skipped - 1) * fx.PERIOD + 1e-9
    assert span.sum() == s.ticks + s.skipped
    rmse = np.sqrt(np.mean((offline.q[span] - offline.r[span]) ** 2, axis=0))
    ratio = np.asarray(s.rmse) / rmse
    np.testing.assert_allclose(ratio, 1.0, atol=RATIO_BOUND, err_msg=f"ratio {ratio}")


def test_a_polling_loop_reads_every_sample(pendulum, tmp_path):
    """With ``spin`` and ``poll`` the loop never sleeps in the socket, and reads as before.

    Every timed tick (but a host stall's) has the device's sample of the tick before it,
    fresh, and the run ends by its duration.
    """
    path, robot = pendulum
    log = tmp_path / "poll.parquet"
    spin = 0.8 * fx.PERIOD
    result, _ = fx.run(path, fx.pd_law(robot), 0.3, log=log, loop={"spin": spin, "poll": True})
    s = result.summary
    assert [t["rule"] for t in s.trips] == ["end"], s.trips
    frame = check_log(log, result, "end")
    run = frame[(frame["state"] == "run") & (frame["tick"] > 0) & ~frame["late"]]
    assert len(run) >= (1 - LATE_FRACTION) * s.ticks
    assert run["fresh"].all() and (run["meas_seq"] == run["tick"] - 1).all()


def test_joint_driven_past_its_limit(pendulum, tmp_path):
    """A joint driven past its URDF limit trips position_limit, naming the joint.

    A law pushing the shoulder 0.9 rad off its reference drives it past 1.2 rad:
    position_limit, naming the joint.
    """
    path, robot = pendulum
    log = tmp_path / "limit.parquet"
    result, _ = fx.run(path, fx.PushedLaw(robot, 18.0), 3.0, log=log)
    s = result.summary
    assert s.faults[0]["rule"] == "position_limit" and "shoulder" in s.faults[0]["detail"]
    assert s.state == "disabled" and s.disabled
    frame = check_log(log, result, "position_limit")
    assert (frame["state"] == "damp").any()


def test_nan_from_the_estimator(pendulum, tmp_path):
    """An estimator that returns NaN trips non_finite at that tick.

    An estimator that returns NaN trips non_finite; the damping uses the supervisor's
    own velocity filter, then the device is disabled.
    """
    path, robot = pendulum
    log = tmp_path / "nan.parquet"
    estimator = fx.NanAfter(FilteredDifference(robot, fx.DEVICE), 40)
    result, _ = fx.run(path, fx.estimated_pd_law(robot), 3.0, estimator=estimator, log=log)
    s = result.summary
    assert s.faults[0]["rule"] == "non_finite" and "estimate v" in s.faults[0]["detail"]
    assert s.faults[0]["tick"] == 40
    assert s.state == "disabled" and s.disabled
    frame = check_log(log, result, "non_finite")
    damp = frame[frame["state"] == "damp"]
    assert len(damp) > 0 and np.all(np.isfinite(damp["u.shoulder"]))


def test_device_process_killed(pendulum, tmp_path):
    """A killed device process trips device_lost (or the watchdog first).

    SIGKILL of the device process: device_lost (or the watchdog first), disabled at
    once, and the log is complete.
    """
    path, robot = pendulum
    log = tmp_path / "killed.parquet"
    r, rd, _ = fx.reference(robot)(0.0)
    device = fx.start_device(path, np.concatenate([r, rd]))
    killer = threading.Timer(1.0, os.kill, (device.process.pid, signal.SIGKILL))
    killer.start()
    result = run_session(
        device,
        fx.pd_law(robot),
        fx.reference(robot),
        robot,
        fx.DEVICE,
        LoopConfig(period=fx.PERIOD, duration=5.0, priority=fx.PRIORITY),
        safety=SafetyConfig(watchdog=0.1),
        initial_state=np.concatenate([r, rd]),
        log_path=log,
    )
    killer.join()
    s = result.summary
    assert s.faults[0]["rule"] in ("device_lost", "watchdog")
    assert s.state == "disabled" and not device.alive
    assert s.ticks < 5.0 / fx.PERIOD
    check_log(log, result, s.faults[0]["rule"])


def test_device_stall_of_200_ms(pendulum, tmp_path):
    """A device that hangs for 200 ms trips the watchdog (100 ms) during the stall.

    The device hangs for 200 ms: the watchdog (100 ms) trips; when the device answers
    again it receives the DISABLE and confirms it.
    """
    path, robot = pendulum
    log = tmp_path / "stall.parquet"
    result, _ = fx.run(path, fx.pd_law(robot), 3.0, log=log, stall=DeviceStall(0.5, 0.2))
    s = result.summary
    assert s.faults[0]["rule"] == "watchdog"
    assert 0.5 <= s.faults[0]["t"] <= 0.5 + 0.2
    assert s.state == "disabled" and s.disabled
    check_log(log, result, "watchdog")


def test_device_stall_of_5_ms_is_held_without_a_trip(pendulum, tmp_path):
    """A device process that hangs 5 ms (one period here) is held through, not tripped on.

    The real device process sleeps 5 ms at 0.3 s: the ticks waiting on it hold the last
    command and are counted late, their cause the device's (its sample sent late, or none
    come); the run ends by its duration, and every tick's row,
    its cause and the device's stamps are in the log.
    """
    path, robot = pendulum
    log = tmp_path / "stall5.parquet"
    result, _ = fx.run(path, fx.pd_law(robot), 0.6, log=log, stall=DeviceStall(0.3, 0.005))
    s = result.summary
    assert [t["rule"] for t in s.trips] == ["end"] and s.faults == []
    frame = check_log(log, result, "end")
    near = frame[(frame["t"] > 0.3) & (frame["t"] <= 0.3 + 0.02)]
    stalled = near[near["late"]]
    assert len(stalled) >= 1
    assert set(stalled["cause"].astype(str)) <= {"device_send", "device_silent", "device_step"}
    assert s.causes["device_send"] + s.causes["device_silent"] + s.causes["device_step"] >= 1
    timed = frame[(frame["tick"] > 0) & (frame["state"].astype(str) == "run") & frame["fresh"]]
    assert np.isfinite(timed["dev_sent_ns"]).mean() > 0.99  # the device's stamps are there


class _PreparingEstimator:
    """A filtered difference with a ``prepare`` hook; its calls go into ``events``.

    ``prepare`` raises at its ``fail_at``-th call (1-based), if given.
    """

    def __init__(self, robot, events: list, fail_at: int | None = None) -> None:
        self.inner, self.events, self.fail_at, self.prepared = (
            FilteredDifference(robot, fx.DEVICE), events, fail_at, 0,
        )  # fmt: skip

    def reset(self, t0, q0, v0) -> None:
        self.inner.reset(t0, q0, v0)

    def step(self, measurement, u_applied):
        self.events.append(("step", None, None))
        return self.inner.step(measurement, u_applied)

    def prepare(self, u_next=None) -> None:
        self.prepared += 1
        self.events.append(("prepare", None, None))
        if self.prepared == self.fail_at:
            raise FloatingPointError("the prediction failed")


def _preparing_run(robot, tmp_path, fail_at=None):
    r, rd, _ = fx.reference(robot)(0.0)
    events: list = []
    device = _RecordedDevice(events, robot, np.concatenate([r, rd]), fx.PERIOD)
    estimator = _PreparingEstimator(robot, events, fail_at)
    log = tmp_path / "prepare.parquet"
    result = run_session(
        device, fx.estimated_pd_law(robot), fx.reference(robot), robot, fx.DEVICE,
        LoopConfig(period=fx.PERIOD, duration=0.05), estimator=estimator,
        safety=SafetyConfig(watchdog=0.1), initial_state=np.concatenate([r, rd]), log_path=log,
    )  # fmt: skip
    return result, events, log


def test_estimator_prepare_runs_after_the_write(pendulum, tmp_path):
    """The estimator's ``prepare`` runs after each timed tick's write, off the deadline.

    Once per tick that made an estimate, right after its write and before the next step.
    """
    _, robot = pendulum
    result, events, _ = _preparing_run(robot, tmp_path)
    assert [t.rule for t in result.loop.trips] == ["end"]
    kinds = [kind for kind, _, _ in events]
    assert kinds.count("prepare") >= 1  # (a loaded host skips ticks: no prepare for those)
    for i, kind in enumerate(kinds):
        if kind == "prepare":
            assert kinds[i - 1] == "write", kinds[max(i - 3, 0) : i + 1]
            later = kinds[i + 1 :]
            assert "prepare" not in later[: later.index("step")] if "step" in later else True


def test_a_failing_prepare_trips_exception(pendulum, tmp_path):
    """A ``prepare`` that raises stops the run safely: rule ``exception``, log complete."""
    _, robot = pendulum
    result, _, log = _preparing_run(robot, tmp_path, fail_at=1)
    first = result.loop.trips[0]
    assert first.rule == "exception"
    assert first.detail == "estimator: FloatingPointError: the prediction failed"
    assert result.loop.state is State.DISABLED and result.loop.disabled
    check_log(log, result, "exception")


def test_a_python_caller_gets_its_scheduler_back(pendulum):
    """After a run at SCHED_FIFO the calling process is on the scheduler it had before."""
    path, robot = pendulum
    before = os.sched_getscheduler(0)
    r, rd, _ = fx.reference(robot)(0.0)
    device = fx.start_device(path, np.concatenate([r, rd]))
    try:
        run_session(
            device,
            fx.pd_law(robot),
            fx.reference(robot),
            robot,
            fx.DEVICE,
            LoopConfig(period=fx.PERIOD, duration=0.05, priority=fx.PRIORITY),
            safety=SafetyConfig(watchdog=0.1),
            initial_state=np.concatenate([r, rd]),
        )
    finally:
        device.close()
    if before == os.SCHED_FIFO:
        pytest.skip("the test process already runs at SCHED_FIFO")
    assert os.sched_getscheduler(0) == before


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs CPU affinity and two CPUs",
)
def test_a_pinned_loop_keeps_its_log_writer_off_its_cpu(pendulum, tmp_path):
    """``LoopConfig.cpu``: the log's writer (started before the pin) runs on the other CPUs.

    On the virtual clock; also: the loop's CPU time over its ticks is counted.
    """
    from realtime.flight_log import FlightLog
    from realtime.inprocess import VirtualClock, VirtualDevice
    from realtime.loop import run_loop
    from realtime.safety import SafetySupervisor
    from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec

    _, robot = pendulum
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    r, rd, _ = fx.reference(robot)(0.0)
    x0 = np.concatenate([r, rd])
    clock = VirtualClock()
    spec = SimulatedDeviceSpec(RigidBodyPlant(robot), robot, fx.DEVICE, x0)
    log = FlightLog(tmp_path / "f.parquet", robot.joint_names)
    try:
        result = run_loop(
            VirtualDevice(SimulatedBackend(spec), fx.PERIOD, clock),
            fx.pd_law(robot),
            fx.reference(robot),
            SafetySupervisor(robot, fx.DEVICE),
            LoopConfig(period=fx.PERIOD, duration=0.05, cpu=cpu, cpu_latency=False),
            log=log,
            clock=clock,
        )
        assert os.sched_getaffinity(0) == allowed  # the loop's own pin undone
        threads = os.listdir(f"/proc/{log.process.pid}/task")
        assert threads and all(cpu not in os.sched_getaffinity(int(tid)) for tid in threads), (
            "a thread of the log writer may run on the loop's CPU"
        )
    finally:
        log.close()
    assert result.record.count > 10 and 0 < result.cpu_ns  # 10 ticks, then the damping
