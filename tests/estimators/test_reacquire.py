"""The model filters' timeline and gate after late, stale and unmodelled samples.

A sample stamped after the filter's present tick (a real-time loop that read it late, the
device having ticked on) waits for its own tick: folded in there, with the commands in
force, the numbers are those of a filter that got it on time with no sample in between —
not a correction of the present state by a later sample (repeated on every tick until the
present caught up: 178 σ innovations, the knee's velocity at 16 rad/s, before). A joint
pushed off the model's prediction (a velocity the commands do not explain) is re-acquired
after :data:`estimators.model.REACQUIRE` rejected ticks, its covariance grown over the gap,
and not rejected again: before, a 0.2 m/s push on the hip slide was rejected for 100 ticks
in a row (a supervisor trips at 50).
"""

from __future__ import annotations

import numpy as np
import pytest

from estimators import RigidBodyEkf, SdreFilter
from estimators.model import REACQUIRE
from rbc.control import Measurement
from rbc.device import OSL
from rbc.model import RobotModel
from robots.prosthesis.reference import blended_reference
from tests.utils import LEG_URDF

T = 1e-3
TICKS = 400
PUSH_AT = 200  # the tick after which the plant's velocity jumps


@pytest.fixture(scope="module")
def leg():
    return RobotModel.from_urdf(LEG_URDF)


def _ticks(robot, push=(0.0, 0.0, 0.0)):
    """(measurement, command in force, true velocity) per tick from the designed gait.

    The commands are the reference's inverse dynamics (the model's own prediction follows
    the reference); after :data:`PUSH_AT` the plant moves at the reference's velocity plus
    ``push`` (n,) — a push the commands do not explain.
    """
    t = np.arange(TICKS) * T
    r, rd, rdd = blended_reference(strides=1).evaluate(t)
    sensor = OSL.device(robot)
    push = np.asarray(push, dtype=float)
    out = []
    for k in range(TICKS):
        after = max(k - PUSH_AT, 0)
        q, v = r[k] + push * after * T, rd[k] + (push if after else 0.0)
        m = sensor.sample(k * T, np.concatenate([q, v]))
        u = robot.rnea(r[k - 1], rd[k - 1], rdd[k - 1]) if k else np.zeros(3)
        out.append((m, u, v))
    return out


def _longest_run(flags) -> int:
    """The most consecutive ticks with a flagged sample."""
    best = run = 0
    for f in flags:
        run = run + 1 if f else 0
        best = max(best, run)
    return best


@pytest.mark.parametrize("kind", [RigidBodyEkf, SdreFilter])
def test_a_sample_read_late_waits_for_its_own_tick(leg, kind):
    """At tick 100 the sample of tick 109 is in hand (the loop read 10 ticks late).

    The filter holds it until its present reaches tick 109 and folds it in there: from
    then on estimate, z and P equal, bit for bit, those of a filter that had no new sample
    on ticks 100–108 and got that one at tick 109. Nothing is flagged.
    """
    ticks = _ticks(leg)
    early, on_time = kind(leg, OSL), kind(leg, OSL)
    for f in (early, on_time):
        f.reset(0.0, ticks[0][0].q, np.array([0.09, 0.0, 1.6]))
    late_sample = ticks[110][0]  # stamped (110 − d) T = tick 109
    assert round(late_sample.t / T) == 109
    for k, (m, u, _) in enumerate(ticks):
        if 100 <= k <= 110:
            a = early.step(late_sample, u)
            b = on_time.step(late_sample if k >= 109 else ticks[99][0], u)
        else:
            a, b = early.step(m, u), on_time.step(m, u)
        assert a.flagged == 0 and b.flagged == 0
        if k >= 109:
            np.testing.assert_array_equal(a.q, b.q)
            np.testing.assert_array_equal(a.v, b.v)
    np.testing.assert_array_equal(early.z, on_time.z)
    np.testing.assert_array_equal(early.prior(), on_time.prior())
    assert early.corrected == on_time.corrected == TICKS - 1 - OSL.delay_ticks


@pytest.mark.parametrize("kind", [RigidBodyEkf, SdreFilter])
@pytest.mark.parametrize(
    "push", [(0.2, 0.0, 0.0), (0.0, 1.0, 0.0), (0.0, 0.0, 3.0)], ids=["hip", "thigh", "knee"]
)
def test_an_unmodelled_push_is_reacquired_not_locked_out(leg, kind, push):
    """The plant's velocity jumps by ``push`` at tick 200, the commands unchanged.

    The gate rejects the joint until it is re-acquired — at most :data:`REACQUIRE` ticks
    in a row, once — and the grown covariance lets the next samples re-estimate the
    velocity: 50 ticks after the push the velocity error is back within that of the
    filter before the push.
    """
    ticks = _ticks(leg, push)
    f = kind(leg, OSL)
    f.reset(0.0, ticks[0][0].q, np.array([0.09, 0.0, 1.6]))
    flags, err = [], []
    for m, u, v in ticks:
        e = f.step(m, u)
        flags.append(e.flagged)
        err.append(np.abs(e.v - v).max())
    flags, err = np.array(flags), np.array(err)
    assert flags[:PUSH_AT].sum() == 0
    assert 1 <= _longest_run(flags) <= REACQUIRE
    assert flags[PUSH_AT + 2 * REACQUIRE :].sum() == 0
    calm = err[100:PUSH_AT].max()
    assert err[PUSH_AT + 50 :].max() <= 1.5 * calm


@pytest.mark.parametrize("kind", [RigidBodyEkf, SdreFilter])
def test_a_push_is_reacquired_in_time_when_samples_are_sparse(leg, kind):
    """The knee pushed by 3 rad/s while a new sample comes only every 5th tick.

    (A loaded real-time loop reads most ticks late.) Two rejected samples spanning
    :data:`REACQUIRE` ticks re-acquire the joint, not ten samples (50 ticks): the last
    flagged sample is within 20 ticks of the push, and 50 ticks after it the velocity
    error is back within 1.5× the filter's before the push.
    """
    ticks = _ticks(leg, (0.0, 0.0, 3.0))
    f = kind(leg, OSL)
    f.reset(0.0, ticks[0][0].q, np.array([0.09, 0.0, 1.6]))
    flagged, err, last = [], [], ticks[0][0]
    for k, (m, u, v) in enumerate(ticks):
        last = m if k % 5 == 0 else last  # the other ticks: no new sample
        e = f.step(last, u)
        flagged.append(e.flagged)
        err.append(np.abs(e.v - v).max())
    flagged, err = np.array(flagged), np.array(err)
    hits = np.nonzero(flagged)[0]
    assert hits.size >= 1 and hits.min() > PUSH_AT and hits.max() <= PUSH_AT + 20
    assert err[PUSH_AT + 50 :].max() <= 1.5 * err[100:PUSH_AT].max()


def test_a_filter_told_the_wrong_commands_still_follows_its_samples(leg):
    """The EKF told 3× the commands the plant got, from tick 200: a model far off.

    Re-acquired every :data:`REACQUIRE` ticks, it stays on the samples: position within
    2 mrad, velocity within 0.3 rad/s (locked out before, it drifted to 0.06 rad and
    5.8 rad/s: rejected 397 ticks in a row).
    """
    ticks = _ticks(leg)
    f = RigidBodyEkf(leg, OSL)
    f.reset(0.0, ticks[0][0].q, np.array([0.09, 0.0, 1.6]))
    t = np.arange(TICKS) * T
    r, rd, _ = blended_reference(strides=1).evaluate(t)
    flags, q_err, v_err = [], [], []
    for k, (m, u, _) in enumerate(ticks):
        e = f.step(m, 3.0 * u if k > PUSH_AT else u)
        flags.append(e.flagged)
        q_err.append(np.abs(e.q - r[k]).max())
        v_err.append(np.abs(e.v - rd[k]).max())
    assert _longest_run(flags) <= REACQUIRE
    assert max(q_err[PUSH_AT:]) < 2e-3 and max(v_err[PUSH_AT:]) < 0.3


def test_a_stuck_encoder_is_never_reacquired(leg):
    """A frozen reading on a moving knee is rejected tick after tick, never re-acquired.

    Its samples are the one failure the gate is for: the supervisor's divergence rule
    (50 rejected ticks in a row) still fires on it.
    """
    ticks = _ticks(leg)
    f = RigidBodyEkf(leg, OSL)
    f.reset(0.0, ticks[0][0].q, np.array([0.09, 0.0, 1.6]))
    stuck_q = ticks[20][0].q[2]  # the knee at 2.5 rad/s here
    flags = []
    for k, (m, u, _) in enumerate(ticks[:120]):
        if k >= 20:
            m = Measurement(m.t, np.array([m.q[0], m.q[1], stuck_q]), None, m.valid)
        flags.append(f.step(m, u).flagged)
    # rejected on every tick until the knee swings back through the frozen value
    assert _longest_run(flags) > 50  # realtime.safety's divergence_ticks: it trips
