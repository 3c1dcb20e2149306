"""The pace-aware stride memory: exact recombination, the projected step, learning over paces."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.error_ilc import (
    ErrorRule,
    PacedMemory,
    PaperRule,
    PhaseStrikes,
    StrideLearning,
    StrideSignals,
    pace_deviation,
    pace_scale,
)
from rbc.exceptions import ParameterError
from rbc.trajectory import ReferenceSample

PERIOD = 1.0
BINS = 100
DT = 1e-3
N = 2


def smooth(seed: int) -> np.ndarray:
    """A stride-periodic signal (BINS, N) of three harmonics."""
    rng = np.random.default_rng(seed)
    phase = np.arange(BINS) / BINS
    out = np.zeros((BINS, N))
    for h in range(1, 4):
        a, b = rng.normal(size=(2, N))
        angle = 2 * np.pi * h * phase
        out += np.outer(np.sin(angle), a) + np.outer(np.cos(angle), b)
    return out


def test_pace_deviation_and_scale():
    assert pace_deviation(1.2, 1.2) == 0.0
    assert pace_deviation(1.0, 0.5) == pytest.approx(3.0)
    assert pace_scale(1.0, [1.0, 1.0]) is None
    d = [pace_deviation(1.0, x) for x in (0.9, 1.1)]
    assert pace_scale(1.0, [0.9, 1.1]) == pytest.approx(np.sqrt(np.mean(np.square(d))))
    with pytest.raises(ParameterError, match="pace scale"):
        PacedMemory(BINS, N, scale=0.0)


@pytest.mark.parametrize("d", [-0.07, 0.0, 0.04, 0.12])
def test_projected_step_plays_the_rule_itself_and_moves_only_along_the_pace(d):
    """After learning, A + d B is exactly the rule's update of the played A + d B.

    The step lies along (1, d) in the metric ‖A‖² + δ²‖B‖², so it never grows the distance
    to a correction A* + d B* that the played stride's rule contracts towards.
    """
    memory = PacedMemory(BINS, N, scale=0.05)
    memory.base.values, memory.pace.values = smooth(1), smooth(2)
    rule = ErrorRule(np.hstack([np.eye(N), 0.1 * np.eye(N)]), PERIOD / BINS, gain=0.6,
                     q_cutoff=8.0, error_cutoff=8.0, forgetting=0.98)  # fmt: skip
    stride = StrideSignals(np.hstack([smooth(3), smooth(4)]), None, PERIOD)
    played = memory.played(d).copy()
    A0, B0 = memory.state()
    target = rule.update(played, stride)
    memory.learn(d, target)
    np.testing.assert_allclose(memory.played(d), target, rtol=0, atol=1e-12)
    A1, B1 = memory.state()
    if d == 0.0:
        np.testing.assert_array_equal(B1, B0)  # a nominal stride: the phase-only rule
        np.testing.assert_array_equal(A1, target)
        return
    # the step (ΔA, ΔB) is parallel to (1, d / δ²): ΔB = (d / δ²) ΔA
    np.testing.assert_allclose(B1 - B0, d / 0.05**2 * (A1 - A0), rtol=1e-9, atol=1e-12)
    # a contraction of the played error by 0.5 towards H* = A* + d B* shrinks the metric
    A_star, B_star = smooth(5), smooth(6)
    memory.restore((A0, B0))
    memory.learn(d, played + 0.5 * (A_star + d * B_star - played))
    A2, B2 = memory.state()

    def dist(A, B):
        return np.sum((A - A_star) ** 2) + 0.05**2 * np.sum((B - B_star) ** 2)

    assert dist(A2, B2) < dist(A0, B0)


def feed_stride(law, start, duration, correction, previous=None, dt=DT):
    """One stride of a static plant: the error is (feedforward − correction(φ)), r = 0.

    The tick at the heel strike itself is still the last stride's as the law plays it
    (phase 1 ≡ 0, its pace: the strike is seen in ``observe`` after the tick's
    feedforward), so the plant needs the last stride's correction there too.
    """
    zero = ReferenceSample(np.zeros(N), np.zeros(N), np.zeros(N))
    ticks = np.arange(start, start + duration - 1e-12, dt)
    errors = []
    for i, t in enumerate(ticks):
        phase = (t - start) / duration
        pace = duration if i > 0 or previous is None else previous
        e = law.feedforward(t, None, None, zero) - correction(phase, pace)
        law.observe(t, e, np.zeros(N), zero)
        errors.append(e)
    return np.sqrt(np.mean(np.square(errors)))


def walk_static_plant(pace_aware: bool, durations, strides=None):
    """StrideLearning (ErrorRule, L = [I 0], no filters) on a static plant.

    Stride k needs exactly A*(φ) + d_k B*(φ); returns the RMS error per stride.
    """
    A_star, B_star = smooth(7), 10.0 * smooth(8)
    phase = np.arange(BINS) / BINS

    def correction(phi, duration):
        d = pace_deviation(PERIOD, duration)
        return np.array([np.interp(phi, phase, c, period=1.0) for c in (A_star + d * B_star).T])

    starts = np.concatenate([[0.0], np.cumsum(durations)])
    rule = ErrorRule(np.hstack([np.eye(N), np.zeros((N, N))]), PERIOD / BINS, gain=0.8,
                     q_cutoff=None, error_cutoff=None)  # fmt: skip
    scale = pace_scale(PERIOD, durations) if pace_aware else None
    detector = PhaseStrikes(PERIOD, events=starts)
    law = StrideLearning(N, rule, period=PERIOD, bins=BINS, detector=detector,
                         pace_scale=scale)  # fmt: skip
    rms = [
        feed_stride(law, s, T, correction, durations[k - 1] if k else None)
        for k, (s, T) in enumerate(zip(starts[:-1], durations, strict=True))
    ]
    return np.array(rms), law


def golden_durations(strides: int, variation: float, offset: float = 0.0) -> np.ndarray:
    k = np.arange(strides)
    return PERIOD * (1.0 + variation * np.sin(2 * np.pi * (k * 0.6180339887498949 + offset)))


@pytest.mark.parametrize("variation, offset", [(0.03, 0.0), (0.05, 0.37)])
def test_a_correction_linear_in_the_pace_is_learned_to_zero_over_varying_strides(variation, offset):
    """The correction A* + d B* over strides of different pace is learned.

    The paced memory drives the error to the resampling floor; the phase-only memory is
    left with the pace part.
    """
    durations = golden_durations(40, variation, offset)
    paced, law = walk_static_plant(True, durations)
    phase_only, _ = walk_static_plant(False, durations)
    assert paced[-5:].max() < 2e-3 * paced[0]
    assert phase_only[-5:].min() > 20 * paced[-5:].max()
    assert np.all(np.isfinite([h.pace for h in law.history]))
    assert law.history[1].pace == pytest.approx(pace_deviation(PERIOD, durations[1]))


def test_constant_strides_leave_the_paced_memory_the_phase_only_one():
    """All strides nominal: the paced law is the phase-only law bit for bit.

    d = 0 at every stride and the pace component stays zero.
    """
    durations = np.full(6, PERIOD)
    # a pace scale given explicitly (a constant gait has none of its own)
    A_star = smooth(9)

    def correction(phi, duration):
        del duration
        return np.array([np.interp(phi, np.arange(BINS) / BINS, c, period=1.0) for c in A_star.T])

    laws = []
    for scale in (None, 0.05):
        rule = ErrorRule(np.hstack([np.eye(N), np.zeros((N, N))]), PERIOD / BINS, gain=0.5,
                         q_cutoff=10.0, error_cutoff=10.0)  # fmt: skip
        starts = np.concatenate([[0.0], np.cumsum(durations)])
        detector = PhaseStrikes(PERIOD, events=starts)
        law = StrideLearning(N, rule, period=PERIOD, bins=BINS, detector=detector,
                             pace_scale=scale)  # fmt: skip
        for s, T in zip(starts[:-1], durations, strict=True):
            feed_stride(law, s, T, correction)
        laws.append(law)
    np.testing.assert_array_equal(laws[0].memory.values, laws[1].memory.values)
    np.testing.assert_array_equal(laws[1].paced.pace.values, 0.0)


def test_rule_27_with_a_paced_memory_learns_the_pace_squared_model_exactly():
    """Rule (27) per stride, D_d = (1 + d) D̄ (the cycle at its own pace), is learned exactly.

    The paced memory's A and B both converge to D̄, so every stride plays its own D_d.
    """
    D_bar = smooth(10)
    durations = golden_durations(40, 0.05)
    memory = PacedMemory(BINS, N, scale=pace_scale(PERIOD, durations))

    class Robot:
        n = N

    rule = PaperRule(Robot(), alpha=0.7)
    for T in durations:
        d = pace_deviation(PERIOD, T)
        stride = StrideSignals(np.zeros((BINS, 2 * N)), (1 + d) * D_bar, T)
        memory.learn(d, rule.update(memory.played(d), stride))
    np.testing.assert_allclose(memory.base.values, D_bar, atol=1e-6 * np.abs(D_bar).max())
    np.testing.assert_allclose(memory.pace.values, D_bar, atol=1e-5 * np.abs(D_bar).max())


def test_a_prior_model_is_played_at_the_reference_sample_not_by_phase():
    """``prior_model`` plays the prior of the reference sample itself at any pace.

    The phase table only bounds the memory; a stride 4 % fast plays A + d B plus the
    model at that tick's (r, ṙ, r̈), not (1 + d) × the table.
    """
    table = smooth(11)
    rule = ErrorRule(np.hstack([np.eye(N), np.zeros((N, N))]), PERIOD / BINS, gain=0.5,
                     q_cutoff=None, error_cutoff=None)  # fmt: skip
    durations = np.array([PERIOD, 0.96 * PERIOD])
    starts = np.concatenate([[0.0], np.cumsum(durations)])

    def model(ref: ReferenceSample) -> np.ndarray:
        return 3.0 * ref.rdd + ref.rd

    law = StrideLearning(
        N, rule, period=PERIOD, bins=BINS, prior=table, prior_model=model,
        detector=PhaseStrikes(PERIOD, events=starts), initial=smooth(12),
        pace_scale=pace_scale(PERIOD, durations), limit=np.full(N, 5.0),
    )  # fmt: skip
    # the table bounds the learned part: memory + table within the limits
    assert np.all(np.abs(law.memory.values + table) <= 5.0 + 1e-12)
    assert np.any(np.abs(law.memory.values + table) == 5.0)
    zero = ReferenceSample(np.zeros(N), np.zeros(N), np.zeros(N))
    t = starts[1] + 0.3
    for tick in np.arange(0.0, t, DT):  # stride 1, then into stride 2, no error
        law.observe(tick, np.zeros(N), np.zeros(N), zero, None)
    ref = ReferenceSample(np.zeros(N), np.array([0.2, -0.1]), np.array([1.5, 4.0]))
    d = pace_deviation(PERIOD, durations[1])
    expected = law.paced.at(law.phase(t), d) + model(ref)
    assert law.phase(t) == pytest.approx(0.3 / durations[1], abs=1e-9)
    np.testing.assert_allclose(law.feedforward(t, np.zeros(N), np.zeros(N), ref), expected)
    plain = law.paced.at(law.phase(t), d) + (1 + d) * law.prior.at(law.phase(t))
    assert not np.allclose(expected, plain)
