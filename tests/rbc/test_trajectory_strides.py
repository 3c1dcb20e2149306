"""Tests of rbc.trajectory.StrideTimedTrajectory: strides of given lengths, smooth pace."""

from __future__ import annotations

import numpy as np
import pytest

from rbc.exceptions import TrajectoryError
from rbc.trajectory import FourierTrajectory, StrideTimedTrajectory

NAMES = ["hip_vertical", "thigh", "knee"]
PERIOD = 1.2
VARIED = PERIOD * np.array([1.0, 0.97, 1.05, 0.95, 1.02, 1.0])


def cycle(seed: int = 3) -> FourierTrajectory:
    """A random smooth periodic cycle of ``PERIOD``, three joints."""
    rng = np.random.default_rng(seed)
    harmonics = 6
    coefficients = (
        rng.normal(size=(3, 2 * harmonics + 1)) / np.r_[1, np.arange(1, 2 * harmonics + 1)]
    )
    return FourierTrajectory(PERIOD, coefficients, NAMES)


def test_velocity_is_continuous_at_every_stride_start():
    """ṙ just before and at each t_k agree to 1e-9 relative; r too; the pace is the blend."""
    base = cycle()
    timed = StrideTimedTrajectory(base, VARIED)
    starts = timed.stride_starts[1:-1]
    before = np.nextafter(starts, -np.inf)
    r0, rd0, _ = timed.evaluate(before)
    r1, rd1, _ = timed.evaluate(starts)
    scale = np.abs(rd1).max()
    assert np.abs(rd1 - rd0).max() <= 1e-9 * scale
    assert np.abs(r1 - r0).max() <= 1e-9 * np.abs(r1).max()
    # at t_k the pace is m_k = (P_{k−1} + P_k) / 2, not either stride's own
    pace = PERIOD / VARIED
    blend = (pace[:-1] + pace[1:]) / 2
    _, rd_b, _ = base.evaluate(np.zeros(starts.size))
    np.testing.assert_allclose(rd1, rd_b * blend[:, None], rtol=1e-12, atol=1e-12 * scale)
    # a stride whose neighbour differs: the pace was not its own
    assert not np.allclose(rd1[0], rd_b[0] * pace[1], rtol=1e-3)


def test_acceleration_is_the_derivative_of_velocity_away_from_the_stride_starts():
    """Central differences of ṙ and r (h = 1e-5 s) match r̈ and ṙ to 1e-6 relative."""
    timed = StrideTimedTrajectory(cycle(), VARIED)
    t = np.linspace(0.0, timed.duration, 2001)
    gap = np.abs(t[:, None] - timed.stride_starts[None, :]).min(axis=1)
    t = t[gap > 1e-3]
    h = 1e-5
    _, rd, rdd = timed.evaluate(t)
    rp, rdp, _ = timed.evaluate(t + h)
    rm, rdm, _ = timed.evaluate(t - h)
    assert np.abs((rdp - rdm) / (2 * h) - rdd).max() <= 1e-6 * np.abs(rdd).max()
    assert np.abs((rp - rm) / (2 * h) - rd).max() <= 1e-6 * np.abs(rd).max()


def test_every_stride_starts_at_phase_zero_and_is_one_monotonic_cycle():
    """At t_k the base's phase 0 and r = r_b(0); φ rises from 0 to 1, = s between blends."""
    base = cycle()
    timed = StrideTimedTrajectory(base, VARIED)
    np.testing.assert_allclose(timed.stride_starts, np.r_[0.0, np.cumsum(VARIED)], rtol=1e-15)
    k, s = timed.stride_phase(timed.stride_starts[:-1])
    np.testing.assert_array_equal(k, np.arange(VARIED.size))
    np.testing.assert_array_equal(s, 0.0)
    np.testing.assert_array_equal(timed.cycle_phase(timed.stride_starts[:-1]), 0.0)
    r, _, _ = timed.evaluate(timed.stride_starts[:-1])
    np.testing.assert_allclose(r, np.repeat(base(0.0)[0][None, :], VARIED.size, axis=0), atol=1e-12)
    t = np.linspace(0.0, timed.duration, 60001)
    phi = timed.cycle_phase(t)
    k, _ = timed.stride_phase(t)
    for stride in range(VARIED.size):
        within = phi[k == stride]
        assert np.all(np.diff(within) > 0.0)
        assert 0.0 <= within[0] and within[-1] <= 1.0 + 1e-12  # the last: t_K itself
    # between the blends the stride's own pace (φ = s); within them a warp under ε 4/27 |a − 1|
    k, s = timed.stride_phase(t)
    width = timed.blend / timed.durations[k]
    middle = (s >= width) & (s <= 1.0 - width)
    np.testing.assert_allclose(phi[middle], s[middle], rtol=0, atol=1e-15)
    bound = width * 4 / 27 * np.maximum(abs(timed.start_slopes - 1), abs(timed.end_slopes - 1))[k]
    warp = np.abs(phi - s)
    assert np.all(warp <= bound + 1e-15) and warp.max() > 0.5 * bound.max()
    # and the pace: the blend m_k at t_k, the stride's own P_k a blend later
    starts = timed.stride_starts[1:-1]
    _, rd, _ = timed.evaluate(starts + timed.blend)
    _, rd_b, _ = base.evaluate(timed.cycle_phase(starts + timed.blend) * PERIOD)
    np.testing.assert_allclose(rd, rd_b * (PERIOD / VARIED[1:])[:, None], rtol=1e-12)


@pytest.mark.parametrize("length", [PERIOD, 1.1])
def test_constant_strides_are_the_base_time_scaled_bit_for_bit(length):
    """Equal strides: φ = s exactly and r, ṙ, r̈ = r_b(sT), ṙ_b T/T_k, r̈_b (T/T_k)², bitwise."""
    base = cycle()
    timed = StrideTimedTrajectory(base, [length] * 4)
    np.testing.assert_array_equal(timed.start_slopes, 1.0)
    np.testing.assert_array_equal(timed.end_slopes, 1.0)
    t = np.linspace(-0.3, timed.duration + 0.3, 4001)
    k, s = timed.stride_phase(t)
    r, rd, rdd = timed.evaluate(t)
    rb, rdb, rddb = base.evaluate(s * PERIOD)
    pace = (PERIOD / timed.durations[k])[:, None]
    np.testing.assert_array_equal(timed.cycle_phase(t), s)
    np.testing.assert_array_equal(r, rb)
    np.testing.assert_array_equal(rd, rdb * pace)
    np.testing.assert_array_equal(rdd, rddb * pace**2)
    if length == PERIOD:  # and that is the base itself, to rounding
        np.testing.assert_allclose(r, base.evaluate(t)[0], atol=1e-12)


def test_pace_continues_before_and_after_the_strides():
    """Before t_0 the first stride's pace, after t_K the last one's: φ' = 1 there."""
    base = cycle()
    timed = StrideTimedTrajectory(base, VARIED)
    t = np.array([-0.2, timed.duration + 0.2])
    _, rd, rdd = timed.evaluate(t)
    pace = PERIOD / VARIED[[0, -1]]
    _, rdb, rddb = base.evaluate(np.array([-0.2 * pace[0], PERIOD + 0.2 * pace[1]]))
    np.testing.assert_allclose(rd, rdb * pace[:, None], rtol=1e-9)
    np.testing.assert_allclose(rdd, rddb * pace[:, None] ** 2, rtol=1e-9)


def test_refuses_strides_too_different_for_a_monotonic_phase():
    """A stride 5× its neighbour puts a slope at 3: one line naming the stride and the bound."""
    base = cycle()
    StrideTimedTrajectory(base, [1.0, 4.9])  # within 5×: accepted
    with pytest.raises(TrajectoryError, match=r"stride 1 .*within 5× .*\(0, 3\)"):
        StrideTimedTrajectory(base, [1.0, 5.0])
    with pytest.raises(TrajectoryError, match=r"stride 0 .*within 5×"):
        StrideTimedTrajectory(base, [5.0, 1.0, 1.0])


@pytest.mark.parametrize("blend", [0.0, -0.1, 0.61, float("nan")])
def test_refuses_a_blend_outside_half_the_shortest_stride(blend):
    """The pace blend must be in (0, min T_k / 2]: one line naming the range."""
    with pytest.raises(TrajectoryError, match=r"pace blend must be in \(0, 0\.6\] s"):
        StrideTimedTrajectory(cycle(), [1.2, 1.3], blend=blend)
    StrideTimedTrajectory(cycle(), [1.2, 1.3], blend=0.6)  # the bound itself: accepted
