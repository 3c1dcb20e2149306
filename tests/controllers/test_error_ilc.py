"""Error-driven ILC across strides: heel strikes, phase memory, convergence, safety."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
from scipy.optimize import brentq

from controllers.error_ilc import (
    ContactStrikes,
    ConvergenceMonitor,
    ErrorRule,
    PaperRule,
    PhaseStrikes,
    StrideLearning,
    ZeroPhaseFilter,
    design,
    reference_period,
    stride_events,
    to_phase_grid,
)
from rbc.exceptions import ChoiceError, ParameterError
from rbc.simulation import RigidBodyPlant
from rbc.trajectory import ReferenceSample, StrideTimedTrajectory
from robots.prosthesis.experiment import leg_controller
from robots.prosthesis.reference import STRIDE_PERIOD, blended_reference, default_reference
from tests.utils import belt, leg

DT = 1e-3
BINS = round(STRIDE_PERIOD / DT)
N = 3
ZERO = ReferenceSample(np.zeros(N), np.zeros(N), np.zeros(N))


@pytest.fixture(scope="module")
def leg_design():
    """The leg's PD-SDRE + SMC loop linearised at six phases of the gait (its own model)."""
    robot = leg()
    reference = default_reference(1)
    law = leg_controller(robot, reference, STRIDE_PERIOD, learning=False)
    plant = RigidBodyPlant(robot, belt(robot))
    loops = [
        design.linearise_law(plant, law, reference, phase * STRIDE_PERIOD, DT)
        for phase in np.arange(6) / 6
    ]
    return loops, loops[0].feedback


def error_rule(operator, gain, **kwargs):
    """The ErrorRule on the 1 ms grid with the defaults of the package."""
    return ErrorRule(operator, STRIDE_PERIOD / BINS, gain=gain, **kwargs)


def gait_disturbance(seed: int = 0) -> np.ndarray:
    """A stride-periodic force (BINS, 3) [N, N m, N m] with 12 harmonics, like a wrong model."""
    rng = np.random.default_rng(seed)
    phase = np.arange(BINS) / BINS
    d = np.zeros((BINS, N))
    for j, amplitude in enumerate((150.0, 30.0, 10.0)):
        for h in range(1, 13):
            d[:, j] += amplitude / h * np.cos(2 * np.pi * h * phase + rng.uniform(0, 2 * np.pi))
    return d


def walk_linear(
    loop, law, strides: int, disturbance: np.ndarray, noise=None, bias=None
) -> np.ndarray:
    """Walk the linearised loop with ``law`` in it; the errors (e, ė) per tick (K, 6).

    ``noise(6) -> (6,)`` is added to what the controller and the learning measure, and
    ``bias`` (BINS, 6), the same at every stride, too.
    """
    x = np.zeros(2 * N)
    states = []
    for k in range(strides * BINS):
        t = k * DT
        y = x if noise is None else x + noise(2 * N)
        if bias is not None:
            y = y + bias[k % BINS]
        u = law.feedforward(t, y[:N], y[N:], ZERO)
        law.observe(t, y[:N], y[N:], ZERO, None)
        states.append(x)
        x = loop.A @ x + loop.B @ (u + disturbance[k % BINS])
    return np.array(states)


# ------------------------------------------------------------------ heel strikes
def reference_strikes(reference, contact, start: float, end: float) -> list[float]:
    """Instants where the reference's own foot touches the belt (root of the spring force)."""
    robot = contact.robot

    def force(t: float) -> float:
        z = robot.frame_placement(reference(t)[0], contact.frame).translation[2]
        return contact.stiffness * (contact.height - z)

    times = np.arange(start, end, DT / 2)
    f = np.array([force(t) for t in times])
    rising = np.nonzero((f[:-1] <= 0.0) & (f[1:] > 0.0))[0]
    return [brentq(force, times[i], times[i + 1], xtol=1e-12) for i in rising]


def detected(detector, reference, times, noise=None):
    """Strike times a detector reports along the reference (optionally noisy positions)."""
    found = []
    for t in times:
        q = reference(t)[0] if noise is None else reference(t)[0] + noise(N)
        if (s := detector.step(t, q)) is not None:
            found.append(s)
    return found


def test_heel_strikes_from_contact_force_within_one_tick_of_the_reference():
    """On the default gait at 1 kHz every strike is found, within a tenth of a tick."""
    contact = belt(leg())
    reference = default_reference(4)
    expected = reference_strikes(reference, contact, 0.0, reference.duration)
    found = detected(ContactStrikes(contact), reference, np.arange(4 * BINS) * DT)
    assert len(expected) == 4
    assert len(found) == len(expected)
    np.testing.assert_allclose(found, expected, atol=0.1 * DT, rtol=0)


def test_lift_off_chatter_under_noise_is_not_a_strike():
    """Noisy positions flicker the contact at lift-off; min_swing and refractory reject it."""
    contact = belt(leg())
    reference = default_reference(3)
    times = np.arange(800, 3400) * DT  # from swing (φ = 0.67) over two strides
    expected = reference_strikes(reference, contact, times[0], times[-1])

    def noise(seed):
        rng = np.random.default_rng(seed)
        return lambda n: rng.normal(0.0, 2e-4, n)  # 0.2 mm / 0.2 mrad

    found = detected(ContactStrikes(contact), reference, times, noise(0))
    naive = detected(
        ContactStrikes(contact, min_swing=0.0, refractory=0.0), reference, times, noise(0)
    )
    assert len(naive) > len(expected) == 2  # the noise does chatter (here at lift-off)
    assert len(found) == 2
    # 0.2 mm of foot-height noise at the foot's ≈ 0.2 m/s descent is ≈ 1 ms of jitter
    np.testing.assert_allclose(found, expected, atol=3 * DT, rtol=0)


def test_phase_fallback_strikes_at_the_reference_period():
    """Without a contact model, strikes fall at the reference's phase zero, k · period."""
    assert reference_period(blended_reference(2)) == STRIDE_PERIOD
    detector = PhaseStrikes(STRIDE_PERIOD)
    found = [s for k in range(3 * BINS + 1) if (s := detector.step(k * DT, ZERO.r)) is not None]
    np.testing.assert_allclose(found, [1.2, 2.4, 3.6], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ phase memory
def test_strides_of_different_durations_land_on_the_same_phases():
    """Phase normalisation: a profile e(φ) recorded over 1.1 s and 1.3 s gives one grid."""

    def profile(phase):
        return np.column_stack([np.sin(2 * np.pi * phase), np.cos(4 * np.pi * phase)])

    grids = []
    for duration in (1.1, 1.3):
        times = 5.0 + np.arange(round(duration / DT)) * DT
        grids.append(
            to_phase_grid(times, profile((times - 5.0) / duration), 5.0, 5.0 + duration, BINS)
        )
    np.testing.assert_allclose(grids[0], profile(np.arange(BINS) / BINS), atol=1e-4)
    np.testing.assert_allclose(grids[0], grids[1], atol=1e-4)


def test_zero_phase_filter_gain_is_the_one_the_condition_uses():
    """The periodic filtfilt scales a harmonic by |H|² (ZeroPhaseFilter.gain) with no shift."""
    f = ZeroPhaseFilter(15.0, 4, STRIDE_PERIOD / BINS)
    phase = np.arange(BINS) / BINS
    for harmonic in (3, 12, 18, 30):
        x = np.cos(2 * np.pi * harmonic * phase)[:, None]
        omega = 2 * np.pi * harmonic / STRIDE_PERIOD
        np.testing.assert_allclose(f.apply(x), f.gain(np.array([omega]))[0] * x, atol=1e-6)


def test_the_run_start_is_not_a_heel_strike_of_the_contact_clock():
    """Before the foot first touches nothing is learned or counted: N strides, N records."""
    robot = leg()
    contact = belt(robot)
    reference = default_reference(3)
    operator = np.hstack([np.eye(N), 0.01 * np.eye(N)])
    law = StrideLearning(
        N,
        error_rule(operator, 0.5),
        period=STRIDE_PERIOD,
        bins=BINS,
        detector=ContactStrikes(contact),
    )
    for t in np.arange(round(reference.duration / DT)) * DT:
        r, rd, rdd = reference(t)
        law.observe(t, r, rd + 1e-3, ReferenceSample(r, rd, rdd), None)
    law.end_trial()
    actions = [h.action for h in law.history]
    assert actions == ["learned", "learned", "learned"]  # the third closed at the trial's end
    assert 0.0 < law.history[0].start < 0.01  # the first touch-down, not t = 0
    assert law.history[0].duration == pytest.approx(STRIDE_PERIOD, abs=1e-4)
    assert law.learned_strides == 3


# ------------------------------------------------------------------ convergence
def test_documented_gain_satisfies_the_condition_on_the_gait(leg_design):
    """choose_gain picks γ with ρ < 1 at every phase; too large a γ violates it."""
    loops, operator = leg_design
    choice = design.choose_gain(loops, lambda g: error_rule(operator, g))
    assert 0.0 < choice.gain <= 1.0
    assert choice.factor < 1.0
    assert design.convergence_factor(loops, error_rule(operator, 3.0)).factor > 1.0


def test_stored_error_norm_falls_monotonically_on_the_linearised_leg(leg_design):
    """With the chosen γ, ‖s_k − s*‖ ≤ ρ ‖s_{k−1} − s*‖ and ‖s_k‖ falls every stride."""
    loops, operator = leg_design
    choice = design.choose_gain(loops, lambda g: error_rule(operator, g))
    rule = error_rule(operator, choice.gain)
    rho = design.convergence_factor(loops[:1], rule).factor
    law = StrideLearning(N, rule, period=STRIDE_PERIOD, bins=BINS)
    strides = 30
    states = walk_linear(loops[0], law, strides, gait_disturbance())
    s = [rule.learning_signal(states[k * BINS : (k + 1) * BINS]) for k in range(strides)]
    norms = np.array([np.sqrt(np.mean(np.sum(x**2, axis=1))) for x in s])
    assert np.all(np.diff(norms[:15]) < 0.0), norms[:15]
    assert norms[14] < 0.02 * norms[0]
    fixed = s[-1]  # s* to ρ^30 ≈ 1e-4 of the first distance
    distance = np.array([np.linalg.norm(x - fixed) for x in s[:10]])
    ratios = distance[1:] / distance[:-1]
    assert np.all(ratios <= rho), (ratios, rho)


def test_a_repeating_velocity_error_is_not_learned_as_tracking_error(leg_design):
    """A velocity off by the same b every stride (an estimator's lag) is not learned.

    Learning from the measured ė holds e = −(K_p + jωK_d)⁻¹ K_d b of real error at the
    fixed point; learning ė from the stored positions holds none.
    """
    loops, operator = leg_design
    phase = np.arange(BINS) / BINS
    amplitude = np.array([1e-3, 1e-2, 2e-2])  # [m/s, rad/s, rad/s]
    bias = np.zeros((BINS, 2 * N))
    bias[:, N:] = amplitude * np.cos(4 * np.pi * phase)[:, None]  # the second harmonic

    def last_stride(velocity, with_bias):
        rule = error_rule(operator, 0.6, velocity=velocity)
        law = StrideLearning(N, rule, period=STRIDE_PERIOD, bins=BINS)
        states = walk_linear(
            loops[0], law, 25, gait_disturbance(), bias=bias if with_bias else None
        )
        return states[-BINS:, :N]

    omega = 2.0 * 2 * np.pi / STRIDE_PERIOD
    Kp, Kd = operator[:, :N], operator[:, N:]
    held = -np.linalg.solve(Kp + 1j * omega * Kd, Kd @ amplitude)  # phasor of e at 2 f
    predicted = np.real(held[None, :] * np.exp(1j * 4 * np.pi * phase)[:, None])
    moved = last_stride("measured", True) - last_stride("measured", False)
    np.testing.assert_allclose(moved, predicted, atol=0.05 * np.abs(predicted).max())
    moved = last_stride("positions", True) - last_stride("positions", False)
    assert np.abs(moved).max() < 1e-3 * np.abs(predicted).max()


def test_the_rate_from_the_positions_is_over_the_stride_s_own_length():
    """ė of ``"positions"``: d e / dt at the stride's duration, central differences."""
    rule = error_rule(np.hstack([np.eye(N), np.eye(N)]), 0.5)
    phase = np.arange(BINS) / BINS
    e = np.sin(2 * np.pi * phase)[:, None] * np.ones(N)
    errors = np.hstack([e, np.full((BINS, N), 7.0)])  # the stored ė is ignored
    for duration in (STRIDE_PERIOD, 1.03 * STRIDE_PERIOD):
        rate = rule.stored_error(errors, duration)[:, N:]
        exact = 2 * np.pi / duration * np.cos(2 * np.pi * phase)
        np.testing.assert_allclose(rate[:, 0], exact, atol=1e-4 * np.abs(exact).max())
    measured = error_rule(np.hstack([np.eye(N), np.eye(N)]), 0.5, velocity="measured")
    np.testing.assert_array_equal(measured.stored_error(errors, STRIDE_PERIOD), errors)
    # the design sees the central difference's j sin(ωΔ)/Δ on e and nothing on ė
    omega = np.array([1.0, 100.0])
    response = rule.response(omega)
    dt = STRIDE_PERIOD / BINS
    np.testing.assert_allclose(response[:, 0, 0], 1 + 1j * np.sin(omega * dt) / dt)
    assert np.all(response[:, :, N:] == 0)


def test_measurement_noise_is_not_accumulated(leg_design):
    """With sensor noise the memory's drift stays at one stride's step, not √k steps."""
    loops, operator = leg_design
    std = np.array([1e-5] * N + [1e-3] * N)  # [m or rad, m/s or rad/s]

    def drift_and_step(loop):
        rng = np.random.default_rng(1)
        law = StrideLearning(
            N, error_rule(operator, 0.6), period=STRIDE_PERIOD, bins=BINS, anchor=5
        )
        walk_linear(loop, law, 25, gait_disturbance(), lambda m: std * rng.standard_normal(m))
        step = np.mean([h.change_rms for h in law.history[5:]], axis=0)
        drift = np.max([h.drift_rms for h in law.history[5:]], axis=0)
        return drift / step

    assert np.all(drift_and_step(loops[0]) < 2.0)  # bounded by the loop's contraction
    # the same noise where the learning cannot act on the error (B = 0): a random walk
    blind = loops[0]._replace(B=np.zeros_like(loops[0].B))
    assert np.all(drift_and_step(blind) > 3.0)  # ≈ √20 ≈ 4.5 steps after 20 strides


def test_monitor_stops_learning_when_the_gain_is_too_high(leg_design):
    """γ = 3 (ρ > 1) diverges: the monitor fires, reports it and freezes the best memory."""
    loops, operator = leg_design
    rule = error_rule(operator, 3.0)
    monitor = ConvergenceMonitor(growth=2.0, patience=2)
    law = StrideLearning(N, rule, period=STRIDE_PERIOD, bins=BINS, monitor=monitor)
    states = walk_linear(loops[0], law, 8, gait_disturbance())
    assert len(law.events) == 1
    event = law.events[0]
    assert event.action == "freeze" and event.norm > 2.0 * event.best
    assert "learning stopped at stride" in event.describe()
    actions = [h.action for h in law.history]
    assert "freeze" in actions and actions[-1] == "frozen"
    assert law.frozen and np.array_equal(law.memory.values, np.zeros((BINS, N)))  # the best
    last = rule.learning_signal(states[-BINS:])
    first = rule.learning_signal(states[:BINS])
    assert np.linalg.norm(last) == pytest.approx(np.linalg.norm(first), rel=1e-3)  # bounded


def test_same_gain_without_monitor_diverges(leg_design):
    """The monitor is what stops it: without one the stored error keeps growing."""
    loops, operator = leg_design
    law = StrideLearning(N, error_rule(operator, 3.0), period=STRIDE_PERIOD, bins=BINS)
    walk_linear(loops[0], law, 5, gait_disturbance())
    norms = [h.error_norm for h in law.history]
    assert all(b > 1.5 * a for a, b in itertools.pairwise(norms))


# ------------------------------------------------------------------ safety and rules
def test_feedforward_is_bounded_by_the_effort_limits():
    """However large the stored error, |H| never exceeds the limits."""
    limit = np.array([1200.0, 900.0, 400.0])
    operator = np.hstack([1e7 * np.eye(N), np.zeros((N, N))])
    law = StrideLearning(
        N, error_rule(operator, 1.0, q_cutoff=None), period=STRIDE_PERIOD, bins=BINS, limit=limit
    )
    for k in range(2 * BINS + 2):
        law.observe(k * DT, np.full(N, 0.01), np.zeros(N), ZERO, None)
    assert law.learned_strides == 2
    np.testing.assert_allclose(np.abs(law.memory.values).max(axis=0), limit)


def test_forgetting_factor_decays_the_memory_without_error():
    """With zero error, H_{k+1} = λ H_k (Q keeps a constant): forgetting is geometric."""
    operator = np.hstack([np.eye(N), np.eye(N)])
    H0 = np.full((BINS, N), 10.0)
    law = StrideLearning(
        N, error_rule(operator, 0.5, forgetting=0.9), period=STRIDE_PERIOD, bins=BINS, initial=H0
    )
    for k in range(3 * BINS + 1):
        law.observe(k * DT, np.zeros(N), np.zeros(N), ZERO, None)
    np.testing.assert_allclose(law.memory.values, 0.9**3 * H0, rtol=1e-9)
    law.reset()
    np.testing.assert_array_equal(law.memory.values, H0)


def test_paper_rule_per_stride_converges_like_rule_27():
    """Rule (27) per stride: H_k − D_d = 0.3^k (H_0 − D_d) on a periodic reference."""
    robot = leg()
    reference = default_reference(4)
    law = StrideLearning(N, PaperRule(robot, 0.7), period=STRIDE_PERIOD, bins=BINS)
    for t in np.arange(round(3 * STRIDE_PERIOD / DT) + 1) * DT:
        r, rd, rdd = reference(t)
        law.observe(t, r, rd, ReferenceSample(r, rd, rdd), None)
    phase = np.arange(BINS) / BINS
    r, rd, rdd = reference.evaluate(phase * STRIDE_PERIOD)
    D = np.array([robot.rnea(*x, gravity=False) for x in zip(r, rd, rdd, strict=True)])
    np.testing.assert_allclose(law.memory.values, (1 - 0.3**3) * D, atol=1e-9 * np.abs(D).max())


def test_feedforward_is_pure_and_follows_the_phase():
    """feedforward() changes nothing and reads H at (t − t_s) / T̂, held at 1 when late."""
    law = StrideLearning(N, error_rule(np.hstack([np.eye(N)] * 2), 0.5), period=1.0, bins=1000)
    law.memory.values = np.outer(np.arange(1000) / 1000, np.ones(N))
    law.observe(0.0, ZERO.r, ZERO.r, ZERO, None)
    first = law.feedforward(0.25, ZERO.r, ZERO.r, ZERO)
    assert np.array_equal(first, law.feedforward(0.25, ZERO.r, ZERO.r, ZERO))
    np.testing.assert_allclose(first, 0.25)
    np.testing.assert_allclose(law.feedforward(1.4, ZERO.r, ZERO.r, ZERO), 0.0)  # φ = 1 ≡ 0


def test_end_trial_learns_the_last_stride_and_restarts_the_clock():
    """A trial ending at a stride's end learns it; the next trial's t = 0 starts a stride."""
    law = StrideLearning(N, error_rule(np.hstack([np.eye(N)] * 2), 0.5), period=1.0, bins=1000)
    for _ in range(2):
        for k in range(2000):
            law.observe(k * DT, np.full(N, 1e-3), np.zeros(N), ZERO, None)
        law.end_trial()
    assert [h.action for h in law.history] == ["learned"] * 4
    assert [h.start for h in law.history] == pytest.approx([0.0, 1.0, 0.0, 1.0])


def test_bad_settings_are_refused():
    """Gains, leads, forgetting, filters and the monitor are checked on construction."""
    operator = np.hstack([np.eye(N)] * 2)
    with pytest.raises(ParameterError, match="learning gain"):
        error_rule(operator, 0.0)
    with pytest.raises(ParameterError, match="forgetting"):
        error_rule(operator, 0.5, forgetting=1.5)
    with pytest.raises(ParameterError, match="Nyquist"):
        error_rule(operator, 0.5, q_cutoff=600.0)
    with pytest.raises(ChoiceError, match="velocity source 'estimated'"):
        error_rule(operator, 0.5, velocity="estimated")
    with pytest.raises(ParameterError, match="growth"):
        ConvergenceMonitor(growth=1.0)
    with pytest.raises(ParameterError, match="grid"):
        StrideLearning(N, error_rule(operator, 0.5), period=1.0, bins=BINS)
    with pytest.raises(ParameterError, match="no learning gain"):
        design.choose_gain(
            [design.SampledLoop(np.eye(6), np.zeros((6, 3)), DT, operator, np.eye(6))],
            lambda g: error_rule(operator, g, q_cutoff=None),
        )


def test_choose_design_keeps_the_widest_filter_that_converges(leg_design):
    """On the leg's own loop 15 Hz already converges (ρ ≤ 0.9): no narrower filter, no lead."""
    loops, operator = leg_design

    def make(gain, cutoff, lead):
        return error_rule(operator, gain, q_cutoff=cutoff, error_cutoff=cutoff, lead=lead)

    choice = design.choose_design(loops, make)
    assert (choice.cutoff, choice.lead) == (15.0, 0)
    assert choice.factor <= design.TARGET
    assert len(choice.tried) == 1


def test_delay_and_a_fast_actuator_in_the_linearised_loop():
    """A d-tick delay multiplies the open loop by z^−d; a 1e6 rad/s actuator is no lag."""
    mass, dt = 2.0, DT

    def dynamics(x, tau):  # one free mass, x = (e, ė)
        return np.array([x[1], tau[0] / mass])

    def control(x):
        return np.zeros(1)

    omega = np.array([3.0, 30.0, 300.0])
    z = np.exp(1j * omega * dt)
    plain = design.linearise_loop(dynamics, control, np.zeros(2), dt)
    delayed = design.linearise_loop(dynamics, control, np.zeros(2), dt, delay=3)
    lagged = design.linearise_loop(dynamics, control, np.zeros(2), dt, actuator_bandwidth=1e6)
    shifted = plain.response(omega) * z[:, None, None] ** -3
    np.testing.assert_allclose(delayed.response(omega), shifted, rtol=1e-9)
    np.testing.assert_allclose(lagged.response(omega), plain.response(omega), rtol=1e-3)


def test_a_prior_is_kept_while_the_correction_is_learned_and_bounded():
    """The output is prior + memory; forgetting shrinks the memory only; limits bound the sum."""
    operator = np.hstack([np.eye(N), np.eye(N)])
    prior = np.full((BINS, N), 300.0)
    limit = np.array([1200.0, 900.0, 400.0])
    law = StrideLearning(
        N, error_rule(operator, 0.5, forgetting=0.5), period=STRIDE_PERIOD, bins=BINS,
        prior=prior, initial=np.full((BINS, N), 200.0), limit=limit,
    )  # fmt: skip
    np.testing.assert_allclose(law.feedforward(0.3, ZERO.r, ZERO.r, ZERO), [500.0, 500.0, 400.0])
    for k in range(2 * BINS + 1):
        law.observe(k * DT, np.zeros(N), np.zeros(N), ZERO, None)
    np.testing.assert_allclose(law.memory.values, np.broadcast_to([50.0, 50.0, 25.0], (BINS, N)))
    np.testing.assert_allclose(law.feedforward(0.3, ZERO.r, ZERO.r, ZERO), [350.0, 350.0, 325.0])


# ------------------------------------------------------------------ strides of any length
class CaptureRule:
    """A rule that learns nothing and keeps every stride's errors on the phase grid."""

    name = "capture"

    def __init__(self):
        self.grids = []

    def extra(self, t, q, v, ref):
        """No signal of its own."""
        del t, q, v, ref

    def error_norm(self, stride):
        """RMS of the stored errors."""
        return float(np.sqrt(np.mean(stride.errors**2)))

    def update(self, H, stride):
        """Keep the stride's position errors; H unchanged."""
        self.grids.append(stride.errors[:, :N].copy())
        return H


def test_phase_memory_is_exact_on_a_gait_resampled_at_two_stride_lengths():
    """The gait walked at T and 1.03 T lands on its strides' phase grids, to interpolation.

    The recorded "error" is the gait itself, ticks at 1 ms, the heel strikes the reference's
    own stride starts (1.2 s, 1.236 s, 1.2 s): every stride's grid is the reference at the
    grid's stride phases (the base at φ(i / N) T) within the linear-interpolation bound
    max|r̈| Δt² / 8 of the tick.
    """
    base = default_reference(1)
    timed = StrideTimedTrajectory(base, [STRIDE_PERIOD, 1.03 * STRIDE_PERIOD, STRIDE_PERIOD])
    rule = CaptureRule()
    clock = PhaseStrikes(STRIDE_PERIOD, events=stride_events(timed))
    law = StrideLearning(N, rule, period=STRIDE_PERIOD, bins=BINS, detector=clock)
    times = np.arange(math.floor(timed.duration / DT) + 1) * DT
    r, rd, rdd = timed.evaluate(times)
    phases = []
    for k, t in enumerate(times):
        law.observe(t, r[k], rd[k], ZERO, None)
        phases.append(law.phase(t))
    law.end_trial()
    assert [round(h.duration, 9) for h in law.history] == pytest.approx([1.2, 1.236, 1.2], abs=2e-3)
    bound = np.abs(rdd).max(axis=0) * DT**2 / 8
    for k, grid in enumerate(rule.grids[:2]):  # the last is closed one tick past its samples
        at = timed.stride_starts[k] + timed.durations[k] * np.arange(BINS) / BINS
        exact = base.evaluate(timed.cycle_phase(at) * STRIDE_PERIOD)[0]
        assert np.all(np.abs(grid - exact) <= bound + 1e-12)
    # the expected stride is the reference's own: the phase runs over the 3 % longer one
    second = (times >= timed.stride_starts[1]) & (times < timed.stride_starts[2])
    expected = (times[second] - timed.stride_starts[1]) / timed.durations[1]
    np.testing.assert_allclose(np.array(phases)[second], expected, atol=1e-9)


def test_stride_timed_reference_has_phase_events_and_a_nominal_period():
    """A stride-timed gait: its strides start at phase zero; the clock strikes there."""
    base = default_reference(1)
    timed = StrideTimedTrajectory(base, [1.2, 1.25, 1.15])
    np.testing.assert_allclose(stride_events(timed), [0.0, 1.2, 2.45, 3.6])
    assert reference_period(timed) == STRIDE_PERIOD and not timed.periodic
    for start, length in zip(timed.stride_starts[:-1], timed.durations, strict=True):
        np.testing.assert_allclose(timed(start)[0], base(0.0)[0], atol=1e-12)
        phase = timed.cycle_phase(np.array([start + length / 3]))
        np.testing.assert_allclose(timed(start + length / 3)[0], base(phase[0] * 1.2)[0])
    detector = PhaseStrikes(STRIDE_PERIOD, events=timed.stride_starts)
    found = [s for k in range(3700) if (s := detector.step(k * DT, ZERO.r)) is not None]
    np.testing.assert_allclose(found, [1.2, 2.45, 3.6], atol=1e-12)
    assert detector.stride_after(1.2) == pytest.approx(1.25)


def coupled_loop(coupling: np.ndarray) -> design.SampledLoop:
    """A loop whose L G(z) = coupling · z⁻¹ (two joints, one tick of delay)."""
    n = coupling.shape[0]
    B = np.vstack([coupling, np.zeros((n, n))])
    operator = np.hstack([np.eye(n), np.zeros((n, n))])
    return design.SampledLoop(np.zeros((2 * n, 2 * n)), B, DT, operator, np.eye(2 * n))


def test_wide_search_finds_a_weighted_norm_when_the_plain_one_holds_none():
    """A strongly coupled loop contracts in no plain norm, but in a weighted one (ρ reported)."""
    loop = coupled_loop(np.array([[1.0, 10.0], [0.0, 1.0]]))

    def make(gain, cutoff, lead):
        return ErrorRule(loop.feedback, STRIDE_PERIOD / BINS, gain=gain, lead=lead,
                         q_cutoff=cutoff, error_cutoff=cutoff)  # fmt: skip

    plain = design.choose_design([loop], make, points=200, wide=False)
    assert not plain.converged and plain.factor > 1.0
    choice = design.choose_design([loop], make, points=200)
    assert choice.converged and choice.search == "wide" and choice.factor < 1.0
    assert choice.weights[0] == 1.0 and choice.weights[1] > 10.0
    rule = make(choice.gain, choice.cutoff, choice.lead)
    rule.weights = np.array(choice.weights)
    assert design.convergence_factor([loop], rule, 200).factor == pytest.approx(choice.factor)
    assert 0.0 < choice.omega <= np.pi / DT


def test_no_convergent_design_is_reported_not_raised():
    """A joint whose loop gain is negative converges for no γ > 0 in any norm: converged False."""
    loop = coupled_loop(np.diag([1.0, -1.0]))

    def make(gain, cutoff, lead):
        return ErrorRule(loop.feedback, STRIDE_PERIOD / BINS, gain=gain, lead=lead,
                         q_cutoff=cutoff, error_cutoff=cutoff)  # fmt: skip

    choice = design.choose_design([loop], make, points=100)
    assert not choice.converged and choice.factor >= 1.0
    assert len(choice.tried) == len(design.CUTOFF_GRID) * len(design.LEAD_GRID) + len(
        design.WIDE_CUTOFFS
    ) * len(design.WIDE_LEADS)
