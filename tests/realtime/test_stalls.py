"""Stalls as a device would want them, and the cause of every late or missed tick.

On the virtual clock (:mod:`realtime.inprocess`), deterministically, with the leg, its EKF
and the deferred-gain law at 1 kHz: a 5 ms device-side stall is held through (late ticks,
counted, with their cause), recovered from, and not a trip; a host stall longer than the
watchdog still stops the run safely, with every tick in the flight log.
"""

from __future__ import annotations

import numpy as np
import pytest

from realtime.causes import CAUSE_NAMES, Cause, SampleStamps, cause_counts, tick_cause
from realtime.inprocess import VirtualClock, VirtualDevice
from realtime.protocol import Status
from realtime.safety import SafetyConfig
from realtime.session import summarize
from realtime.sim_device import DeviceStall
from robots.prosthesis.experiment import leg_model
from tests import realtime_fixtures as fx

PERIOD = 1e-3
DURATION = 0.3


def _leg_run(
    tmp_path,
    *,
    device_stalls=(),
    loop_stalls=(),
    watchdog=0.02,
    long_updates=(),
    slow_solves=None,
    shed_after=0.2,
):
    """The leg through the loop on the virtual clock; (loop result, flight log frame).

    ``long_updates``: (t [s], length [s]) pairs: the law's update at control time t takes
    that long (its work after the write runs long). ``slow_solves``: (from [s], to [s],
    length [s]): each Riccati solve of the law's gain in that span of control time takes that
    long (a slowed host's minute: the solve is the update's work that can be shed).
    """
    clock = VirtualClock(loop_stalls=loop_stalls)
    now = [0.0]  # the control time of the update running

    def slow_updates(law):
        update, lengths = law.update, {round(t / PERIOD): round(d * 1e9) for t, d in long_updates}

        def timed_update(t, *args):
            now[0] = t
            update(t, *args)
            clock.t += lengths.get(round(t / PERIOD), 0)

        law.update = timed_update
        if slow_solves is not None:
            compute, (t0, t1, length) = law.gain.compute, slow_solves

            def slow_compute(*args):
                if t0 <= now[0] < t1:
                    clock.t += round(length * 1e9)
                return compute(*args)

            law.gain.compute = slow_compute

    result, frame, report, device = fx.leg_virtual_run(
        tmp_path / "log.parquet",
        lambda backend: VirtualDevice(backend, PERIOD, clock, stalls=device_stalls),
        clock,
        duration=DURATION,
        safety=SafetyConfig(watchdog=watchdog),
        adjust_law=slow_updates if long_updates or slow_solves else None,
        loop_options={"shed_after": shed_after},
    )
    assert report["rows"] == result.record.count == len(frame)  # every tick in the log
    return result, frame, device


def _folder(tmp_path, name):
    folder = tmp_path / name
    folder.mkdir()
    return folder


@pytest.fixture(scope="module")
def calm(tmp_path_factory):
    return _leg_run(tmp_path_factory.mktemp("calm"))


def test_a_5_ms_device_stall_is_held_counted_and_recovered_without_a_trip(tmp_path, calm):
    """The device hangs 5 ms at 0.1 s: the loop holds, counts each tick and carries on.

    The ticks waiting on the hung device are late with cause ``device_silent`` in the log
    (no sample had come by their rows); once the device answers, the sample it owed shows
    it was sent late with its step in time, so the record (and the summary) resolve that
    tick to ``device_send``, while the ticks it carried over unsent stay silent; the device
    flags its OVERRUN; the run ends by its duration, the law commanding again from the tick
    after the stall, tracking within 10 % of the calm run's.
    """
    result, frame, device = _leg_run(tmp_path, device_stalls=[DeviceStall(0.1, 0.005)])
    assert [t.rule for t in result.trips] == ["end"]
    rec = result.record
    late_ticks = rec.tick[rec.late]
    assert 4 <= late_ticks.size <= 6 and rec.skipped == 0 and not rec.missed.any()
    assert late_ticks.min() >= 100 and late_ticks.max() <= 107
    causes = frame.loc[frame["late"], "cause"].astype(str)
    assert set(causes) <= {"device_silent", "device_send"} and "device_silent" in set(causes)
    assert (frame["cause"].astype(str) != "none").sum() == late_ticks.size
    assert (
        device.overruns == 1
        and (frame["status"].astype(int).to_numpy() & int(Status.OVERRUN)).any()
    )
    after = frame[(frame["tick"] > late_ticks.max()) & (frame["state"].astype(str) == "run")]
    assert len(after) >= 180
    assert (~after["late"]).all() and np.isfinite(after["unsaturated.knee"]).all()
    s, calm_s = (
        summarize(result, leg_model().joint_names, PERIOD),
        summarize(calm[0], leg_model().joint_names, PERIOD),
    )
    assert s.causes["device_silent"] == 4 and s.causes["device_send"] == 1
    assert s.causes["skipped"] == 0 and sum(s.causes.values()) == late_ticks.size
    assert np.all(np.asarray(s.rmse) <= 1.1 * np.asarray(calm_s.rmse))


def test_a_host_stall_past_the_watchdog_still_stops_it_safely(tmp_path):
    """The loop's own process stops for 30 ms at 0.15 s (watchdog 20 ms): it trips.

    The loop wakes 30 ticks behind: more than the watchdog's worth, so ``loop_overrun``
    fires, the supervisor damps and disables, the device confirms; the skipped ticks are
    counted with their cause, and every executed tick is in the log.
    """
    result, frame, _ = _leg_run(tmp_path, loop_stalls=[(1_000_000_000 + 250_000_000, 30_000_000)])
    rules = [t.rule for t in result.trips]
    assert rules[0] == "loop_overrun" and result.disabled
    assert result.record.skipped >= 29
    s = summarize(result, leg_model().joint_names, PERIOD)
    assert s.causes["skipped"] == result.record.skipped and s.state == "disabled"
    assert frame["skipped"].sum() == result.record.skipped
    assert frame["state"].astype(str).iloc[-1] == "disabled"


def test_a_calm_run_has_no_cause_and_its_stamps(calm):
    """On time throughout: no cause, and every timed row has the device's stamps in order."""
    result, frame, _ = calm
    assert [t.rule for t in result.trips] == ["end"]
    timed = frame[(frame["tick"] > 0) & (frame["state"].astype(str) == "run")]
    assert (timed["cause"].astype(str) == "none").all()
    assert np.all(timed["dev_sent_ns"] <= timed["sample_ns"])
    assert np.all(timed["dev_stepped_ns"] <= timed["dev_sent_ns"])
    # the times of the deadline's path are in order
    assert np.all(timed["sample_ns"] <= timed["command_ns"]) and np.all(
        timed["command_ns"] <= timed["sent_ns"]
    )


def test_a_tick_that_runs_into_the_next_release_makes_it_late_with_cause_loop_busy(tmp_path):
    """The law's update at 0.1 s takes 1.6 ms: the next tick is late for the loop's own work.

    That tick's release comes while the loop is still busy with the long one, so it wakes
    past its late time: cause ``loop_busy`` (the log's previous ``end_ns`` after its
    release), not ``loop_wake``; a host stall of the same length between ticks (the loop
    idle at the release) is ``loop_wake``. Each is one late tick, no trip.
    """
    result, frame, _ = _leg_run(_folder(tmp_path, "busy"), long_updates=[(0.1, 0.0016)])
    assert [t.rule for t in result.trips] == ["end"]
    late = frame[frame["late"]]
    assert late["tick"].tolist() == [101] and late["cause"].astype(str).tolist() == ["loop_busy"]
    before = frame.set_index("tick").loc[100]
    assert before["end_ns"] > late["release_ns"].iloc[0] + 0.5 * PERIOD * 1e9  # past L
    assert summarize(result, leg_model().joint_names, PERIOD).causes["loop_busy"] == 1
    stall_at = 1_000_000_000 + 150_000_000  # a wake-up due after 0.15 s on the clock
    result, frame, _ = _leg_run(_folder(tmp_path, "stall"), loop_stalls=[(stall_at, 600_000)])
    late = frame[frame["late"]]
    assert late.shape[0] == 1 and late["cause"].astype(str).tolist() == ["loop_wake"]


def test_a_behind_loop_sheds_the_gain_solve_and_catches_up_instead_of_running_late(tmp_path):
    """Every Riccati solve for 50 ms takes 1.1 ms: shedding keeps every tick on time.

    Without shedding (``shed_after=None``) each tick ends 0.1 ms later than the one before
    until one wakes past its late time: late ticks every few ticks, cause ``loop_busy``.
    With the default (0.2 T) a tick that woke more than 0.2 ms late holds the gain one more
    tick (no solve): no tick is late, about every third tick in the span is shed, none
    outside it, and the tracking stays within 1 % of the run without shedding.
    """
    slow = (0.1, 0.15, 0.0011)
    result, frame, _ = _leg_run(_folder(tmp_path, "off"), slow_solves=slow, shed_after=None)
    late = frame[frame["late"]]
    assert late.shape[0] >= 5 and set(late["cause"].astype(str)) == {"loop_busy"}
    assert not frame["shed"].any()
    off = summarize(result, leg_model().joint_names, PERIOD)
    result, frame, _ = _leg_run(_folder(tmp_path, "on"), slow_solves=slow)
    assert not frame["late"].any() and not frame["missed"].any()
    shed = frame.loc[frame["shed"], "t"]
    assert 10 <= shed.size <= 30 and shed.between(0.1, 0.16).all()
    on = summarize(result, leg_model().joint_names, PERIOD)
    assert on.shed == shed.size and on.late == 0
    assert np.allclose(on.rmse, off.rmse, rtol=0.01)


def test_tick_cause_decides_each_case():
    """Each branch of the rule of :mod:`realtime.causes`, on made-up stamps [ns]."""
    R, L, S, D = 50, 550, 150, 1000  # release, late time, device's tick k − 1, deadline
    on_time = (100, 200)
    assert tick_cause(False, False, R, L, S, on_time, 600, D) is Cause.NONE
    assert tick_cause(True, False, 700, L, S, on_time, 700, D) is Cause.LOOP_WAKE
    assert tick_cause(True, False, R, L, S, on_time, 700, D) is Cause.LOOP_READ
    assert tick_cause(True, False, R, L, S, (100, 600), 700, D) is Cause.DEVICE_SEND
    assert tick_cause(True, False, R, L, S, (580, 600), 700, D) is Cause.DEVICE_STEP
    assert tick_cause(True, False, R, L, S, None, 700, D) is Cause.DEVICE_SILENT
    busy = dict(busy=True)  # the previous tick still running at the release
    assert tick_cause(True, False, 700, L, S, on_time, 700, D, **busy) is Cause.LOOP_BUSY
    assert tick_cause(True, False, R, L, S, on_time, 700, D, **busy) is Cause.LOOP_BUSY
    assert tick_cause(True, False, R, L, S, (100, 600), 700, D, **busy) is Cause.DEVICE_SEND
    assert tick_cause(True, False, R, L, S, None, 700, D, **busy) is Cause.DEVICE_SILENT
    assert tick_cause(False, True, R, L, S, on_time, 1001, D) is Cause.COMPUTE
    assert tick_cause(False, True, R, L, S, on_time, 990, D) is Cause.WRITE
    counts = cause_counts(np.array([0, 1, 5, 5, 6]), np.array([0, 3, 0, 0, 0]))
    assert counts["device_silent"] == 2 and counts["skipped"] == 3 and "none" not in counts
    assert cause_counts(np.array(["compute", "none"]), np.zeros(2))["compute"] == 1
    assert CAUSE_NAMES[Cause.WRITE] == "write"


def test_sample_stamps_keep_each_seq_until_overwritten():
    stamps = SampleStamps(capacity=4)
    stamps.add(-3, 1, 2, 3)  # before the start: not kept
    for seq in range(6):
        stamps.add(seq, 10 * seq, 10 * seq + 1, 10 * seq + 2)
    assert stamps.of(-3) is None and stamps.of(1) is None  # overwritten by 5
    assert stamps.of(5) == (50, 51, 52) and stamps.of(2) == (20, 21, 22)
    stamps.clear()
    assert stamps.of(5) is None
