"""The model filters in the loop when the loop reads its samples late (virtual clock).

On a loaded host the loop's process can be held between its wake-up and its read: the
sample then in hand is not device tick k − 1's but a later one (the device ticked on), and
the next wake-up skips the ticks in between. Deterministically, on the virtual clock
(:mod:`realtime.inprocess`) with the leg, the OSL-class device, device-aware gains and the
deferred-gain law: two such reads (11 ms and 9 ms late) used to trip the supervisor —
``estimator_divergence``, samples rejected 50 ticks in a row, at tick 80 — because the EKF
corrected its present state with the later sample on every tick until the present caught
up (innovations of 178 σ on the hip slide, 63 σ on the knee) and the gate then locked the
drifted joints out. Now each filter runs to the end, and a stuck encoder (a failure the
filter cannot see through) still trips the same rule.
"""

from __future__ import annotations

import numpy as np
import pytest

from rbc.device import OSL, StuckEncoder
from realtime.inprocess import VirtualClock, VirtualDevice
from robots.prosthesis.experiment import leg_model
from tests import realtime_fixtures as fx

PERIOD = 1e-3
DURATION = 0.3
#: (device time [s], length [s]): the loop's reads held there, as measured on a loaded host
LATE_READS = ((0.007, 0.011), (0.020, 0.009))


class LateReads(VirtualDevice):
    """A virtual device whose reads at given device times return ``length`` late.

    The first read at or after each time waits that long first (the loop's process held
    between its wake-up and its read), then reads the newest sample, as a socket would.
    """

    def __init__(self, *args, late_reads=(), **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.late_reads = sorted(late_reads)

    def read(self, wait_until_ns=None, *, spin=False):
        """As :meth:`VirtualDevice.read`, first waiting when a late read is due."""
        if self.started and self.late_reads:
            at, length = self.late_reads[0]
            if self.clock.now_ns() >= self.start_ns + round(at * 1e9):
                self.late_reads.pop(0)
                self.clock.wait_until(self.clock.now_ns() + round(length * 1e9))
        return super().read(wait_until_ns, spin=spin)


def _run(tmp_path, estimator, late_reads=(), device=OSL, duration=DURATION, plant=None):
    """The leg through the loop on the virtual clock; (loop result, flight log frame).

    ``plant``: the simulated device's plant of the leg's model and belt, or None for the
    controller's own model (:class:`rbc.simulation.RigidBodyPlant`).
    """
    clock = VirtualClock()
    result, frame, _, _ = fx.leg_virtual_run(
        tmp_path / f"{estimator}.parquet",
        lambda backend: LateReads(backend, PERIOD, clock, late_reads=late_reads),
        clock,
        estimator=estimator,
        duration=duration,
        device=device,
        plant=plant,
    )
    return result, frame


def _estimate_errors(frame, since: int) -> tuple[np.ndarray, np.ndarray]:
    """Per joint, from tick ``since`` while running: max |q̂̇ − q̇| and its RMS, each (n,)."""
    run = frame[(frame["state"].astype(str) == "run") & (frame["tick"] >= since)]
    err = np.stack([run[f"v_est.{j}"] - run[f"v_true.{j}"] for j in leg_model().joint_names])
    return np.abs(err).max(axis=1), np.sqrt((err**2).mean(axis=1))


@pytest.mark.parametrize("estimator", ["ekf", "sdre"])
def test_samples_read_late_do_not_trip_the_filter(tmp_path, estimator):
    """Two reads 11 ms and 9 ms late: late ticks and skips, counted; no trip; no flag.

    The rows show the later samples in hand (device tick ≥ loop tick); the run ends by
    its duration with no sample flagged, and from 50 ms on (the loop reading on time
    again) the velocity estimate's error is that of the same run read on time: its
    largest within 1.3×, its RMS within 1.1×. (The tracking is worse — for 20 ms the
    device held the last command — which is the stall's, not the filter's.)
    """
    result, frame = _run(tmp_path, estimator, LATE_READS)
    assert [t.rule for t in result.trips] == ["end"]
    assert result.record.skipped >= 15 and result.record.late.sum() >= 2
    ahead = frame[frame["meas_seq"] >= frame["tick"]]
    assert len(ahead) >= 2  # the samples read late were from the loop's future
    assert (frame["flagged"] == 0).all()
    _, calm = _run(tmp_path, estimator)
    (late_max, late_rms), (calm_max, calm_rms) = (
        _estimate_errors(frame, 50),
        _estimate_errors(calm, 50),
    )
    assert np.all(late_max <= 1.3 * calm_max) and np.all(late_rms <= 1.1 * calm_rms)


@pytest.mark.parametrize("estimator", ["ekf", "sdre"])
def test_the_filters_follow_mujocos_own_contact(tmp_path, estimator):
    """The device's plant MuJoCo with its own contact (not the filters' belt spring), 0.3 s.

    At the first contact the hip slide moves slower than the model predicts: its
    innovation grows ≈ 0.13 mm a tick past the gate. Re-acquired with the position's
    variance alone, its velocity stayed wrong and it was rejected again at once — 49 of
    50 ticks flagged, ``estimator_divergence`` at tick 70 (0.070 s), every tick on time.
    Now the covariance grows over the gap, the velocity is re-estimated and the run ends
    by its duration, the gate's flags confined to the contact's first 50 ms.
    """
    pytest.importorskip("mujoco")
    from app.definition import mujoco_plant
    from app.spec import PlantSpec
    from robots.prosthesis.playback import BELT_SPEED

    spec = PlantSpec(engine="mujoco", contact="mujoco")
    result, frame = _run(
        tmp_path,
        estimator,
        plant=lambda robot, contact: mujoco_plant(spec, robot, contact, BELT_SPEED),
    )
    assert [t.rule for t in result.trips] == ["end"]
    flagged = frame.loc[frame["flagged"] > 0, "tick"]
    assert 1 <= len(flagged) <= 40 and flagged.max() <= 60


def test_a_stuck_encoder_still_trips_the_divergence_rule(tmp_path):
    """The knee's encoder frozen for 150 ms from 0.1 s: rejected 50 ticks in a row, it trips."""
    stuck = OSL.with_(stuck=(StuckEncoder(2, 0.1, 0.15),))
    result, frame = _run(tmp_path, "ekf", device=stuck)
    trip = result.trips[0]
    assert trip.rule == "estimator_divergence" and "50 ticks in a row" in trip.detail
    assert 150 <= trip.tick <= 250 and result.disabled
    assert (frame.loc[frame["tick"].between(trip.tick - 49, trip.tick), "flagged"] > 0).all()
