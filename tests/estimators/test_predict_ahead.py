"""Predicting ahead (``ModelFilter.prepare`` after the write) leaves every number unchanged.

The real-time loop calls ``prepare`` after writing each tick's command; the filter then
runs the next step's first prediction there instead of in the next ``step``. The same
operations on the same operands, earlier: the estimates, the state z and the covariance P
must equal those of the filter stepped without it, bit for bit — with faults (drops,
spikes, a stuck encoder), ticks without a new sample (gaps) and a longer delay.
"""

from __future__ import annotations

import numpy as np
import pytest

from estimators import RigidBodyEkf, SdreFilter
from rbc.contact import PlaneContact
from rbc.control import Measurement
from rbc.device import OSL
from rbc.model import RobotModel
from tests.utils import LEG_URDF, SENSOR_CASES, gait_ticks

T = 1e-3
TICKS = 400


@pytest.fixture(scope="module")
def leg():
    robot = RobotModel.from_urdf(LEG_URDF)
    return robot, PlaneContact(robot, "foot", -0.905, 37000.0, 0.2)


@pytest.mark.parametrize("device", list(SENSOR_CASES.values()), ids=list(SENSOR_CASES))
@pytest.mark.parametrize("kind", [RigidBodyEkf, SdreFilter])
def test_prepare_changes_no_number(leg, device, kind):
    robot, belt = leg
    ticks = gait_ticks(robot, device, 7, TICKS)[0]
    plain, ahead = kind(robot, device, belt), kind(robot, device, belt)
    q0, v0 = ticks[0][0].q, np.zeros(3)
    plain.reset(0.0, q0, v0)
    ahead.reset(0.0, q0, v0)
    prepared = 0
    for m, u in ticks:
        a, b = plain.step(m, u), ahead.step(m, u)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.v, b.v)
        assert a.flagged == b.flagged
        was = ahead.ahead_ticks
        ahead.prepare()
        ahead.prepare()  # idempotent
        prepared += ahead.ahead_ticks - was
    assert plain.flagged_total == ahead.flagged_total
    if kind is RigidBodyEkf:
        assert prepared >= 0.8 * len(ticks)  # it did predict ahead, nearly every tick
        ahead.prepare()
        if ahead.ahead_ticks and plain.filter_tick < ahead.filter_tick:
            plain.predict(plain.pending.pop(0))  # the same prediction, by hand
        np.testing.assert_array_equal(plain.z, ahead.z)
        np.testing.assert_array_equal(plain.P, ahead.P)
    else:
        assert prepared == 0  # the SDRE filter does not opt in
        np.testing.assert_array_equal(plain.z, ahead.z)


def test_measurement_folded_in_once_after_prepare(leg):
    """A stale sample after ``prepare`` is not corrected again; the next fresh one is."""
    robot, belt = leg
    ekf = RigidBodyEkf(robot, OSL, belt)
    q0 = np.array([0.0, 0.1, -0.2])
    ekf.reset(0.0, q0, np.zeros(3))
    u = np.array([100.0, 5.0, -2.0])
    ekf.step(Measurement(0.0, q0, None, np.ones(3, bool)), np.zeros(3))
    ekf.step(Measurement(0.0, q0, None, np.ones(3, bool)), u)
    ekf.prepare()
    assert (ekf.filter_tick, ekf.ahead_ticks, ekf.pending) == (1, 1, [])
    P_prior = ekf.P.copy()
    ekf.step(Measurement(0.0, q0, None, np.ones(3, bool)), u)  # stale: tick 0 again
    np.testing.assert_array_equal(ekf.P, P_prior)  # not corrected
    assert ekf.ahead_ticks == 1 and len(ekf.pending) == 1
    ekf.step(Measurement(T, q0 + 1e-4, None, np.ones(3, bool)), u)  # tick 1: corrected
    assert ekf.ahead_ticks == 0 and ekf.filter_tick == 1
    assert not np.array_equal(ekf.P, P_prior)
