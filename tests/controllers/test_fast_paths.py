"""The fast controller step gives the slow reference path's results."""

from __future__ import annotations

import numpy as np
import pytest

from app.trials import CONTROL_PERIOD, run_trials
from controllers.ilc import IterativeLearning
from controllers.pd_sdre import PdSdre, pd_gains
from controllers.riccati import solve_care
from controllers.sdre import RiccatiGain, Sdre, inverse_spd
from controllers.sliding_mode import SlidingMode
from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError
from rbc.simulation import RigidBodyPlant
from rbc.trajectory import ReferenceSample
from robots.prosthesis.experiment import belt, leg_model, leg_pd_sdre, nominal_experiment
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import HIP_NORMALISATION, NOMINAL, X_INITIAL
from robots.prosthesis.reference import blended_reference
from tests.oracles import SlowPdSdre, pd_gains_reference
from tests.utils import assert_close, leg, random_leg_states

DURATION = 0.6  # [s]: the blend into the gait and the first stance (belt contact)
TRIALS = 2
#: Metrics of the fast path and the slow path agree to this (issue 7).
METRICS_RTOL = 1e-6
#: Holding the gains for 5 ticks (5 ms) changes each metric by less than these relative
#: amounts (measured on this window: RMSE 1.2e-5, RMSU 6e-8, feedback RMSU 3.3e-6).
HOLD = 5
HOLD_RTOL = {"rmse": 1e-4, "rmsu": 1e-6, "rmsu_feedback": 1e-4}
#: ... and it does change RMSE by more than this (the knob is not a no-op).
HOLD_MIN_CHANGE = 1e-7
#: Solving the gain after the command, for the next tick (``defer_gain``), changes each
#: metric by less than these (measured on this window: RMSE 6.9e-6, RMSU 1.0e-7, feedback
#: RMSU 1.7e-6 relative) and RMSE by more than HOLD_MIN_CHANGE.
DEFER_RTOL = {"rmse": 1e-4, "rmsu": 1e-6, "rmsu_feedback": 2e-5}


@pytest.fixture(scope="module")
def reference():
    return blended_reference()


def _run(reference, controller_class=PdSdre, **controller_kwargs):
    """The nominal experiment with a chosen controller class and keywords."""
    robot = leg_model()
    controller = leg_pd_sdre(robot, reference, DURATION, controller_class, **controller_kwargs)
    plant = RigidBodyPlant(leg_model(), belt(robot))
    return run_trials(
        plant,
        controller,
        reference,
        X_INITIAL,
        DURATION,
        TRIALS,
        normalisation=HIP_NORMALISATION,
        progress=False,
        joint_names=robot.joint_names,
        control_period=CONTROL_PERIOD,
    )


def _metric_vectors(run) -> dict[str, np.ndarray]:
    out = {}
    for trial in run.trials:
        m = trial.metrics
        for key in ("rmse", "rmsu", "rmsu_feedback"):
            out[f"{key}[{trial.index}]"] = np.asarray(getattr(m, key))
    return out


@pytest.fixture(scope="module")
def fast_run(reference):
    return nominal_experiment(reference, DURATION, TRIALS, progress=False)


def test_fast_path_metrics_equal_the_slow_reference_path(reference, fast_run):
    """RMSE and RMSU of the default fast path equal the cold-scipy path's to 1e-6 relative."""
    slow_run = _run(reference, SlowPdSdre)
    assert slow_run.final.metrics.peak_grf > 100.0, "the window should include belt contact"
    slow = _metric_vectors(slow_run)
    fast = _metric_vectors(fast_run)
    for key, value in slow.items():
        assert_close(fast[key], value, METRICS_RTOL, key)


@pytest.mark.parametrize(
    ("timing", "rtol", "why"),
    [
        ({"gain_hold": HOLD}, HOLD_RTOL, "gain_hold=5 should not reproduce the per-tick solve"),
        ({"defer_gain": True}, DEFER_RTOL, "the deferred gain should act one tick later"),
    ],
)
def test_gain_timing_changes_the_metrics_slightly(reference, fast_run, timing, rtol, why):
    """Holding the gains 5 ticks, or a one-tick-old gain: RMSE < 1e-4, RMSU < 1e-6, not zero."""
    timed = _metric_vectors(_run(reference, **timing))
    fast = _metric_vectors(fast_run)
    rmse_change = 0.0
    for key, value in fast.items():
        assert_close(timed[key], value, rtol[key.split("[")[0]], key)
        if key.startswith("rmse"):
            rmse_change = max(rmse_change, float(np.max(np.abs(timed[key] / value - 1.0))))
    assert rmse_change > HOLD_MIN_CHANGE, why


@pytest.mark.parametrize("hold", [1, 3])
def test_deferred_gain_is_the_per_tick_solve_one_tick_later(hold):
    """defer_gain: the same solves as the per-tick law, each acting one tick later.

    The command never solves a CARE (after the first tick); update solves at the tick's
    state, bit for bit the undeferred law's solution there, and the next command's
    feedback is −K_SP e − K_SD ė with the gains of that solution.
    """
    robot = leg()
    Q, R = np.asarray(TABLE2.Q), np.asarray(TABLE2.R)
    contact = PlaneContact(robot, "foot", -NOMINAL.S_z, NOMINAL.k_b, NOMINAL.beta)
    exact = PdSdre(robot, Q, R, contact=contact, gain_hold=hold)
    deferred = PdSdre(robot, Q, R, contact=contact, gain_hold=hold, defer_gain=True)
    t = 1e-3 * np.arange(60)  # [s]
    q = np.column_stack([0.02 + 0.03 * np.sin(6 * t), 1.4 + 0.3 * np.sin(5 * t), 0.5 + 0.5 * t])
    v = np.column_stack([0.18 * np.cos(6 * t), 1.5 * np.cos(5 * t), 0.5 + 0 * t])
    ref = ReferenceSample(q[0] + 0.01, v[0] - 0.02, np.zeros(3))
    compute, computed = deferred.gain.compute, []
    deferred.gain.compute = lambda *args: computed.append(1) or compute(*args)
    solved_before = None  # (M⁻¹, K) the exact law used at the previous solving tick
    for k in range(t.size):
        solves, calls = deferred.gain.solves, len(computed)
        out = deferred.command(t[k], q[k], v[k], ref)
        assert deferred.command(t[k], q[k], v[k], ref).u.tolist() == out.u.tolist()  # pure
        expected = exact.command(t[k], q[k], v[k], ref)
        if k == 0:
            np.testing.assert_array_equal(out.u, expected.u)  # nothing to hold yet: solved
        else:
            assert len(computed) == calls, f"tick {k}: the command solved a CARE"
            K_SP, K_SD = deferred.gains(*solved_before)
            e, e_dot = q[k] - ref.r, v[k] - ref.rd
            np.testing.assert_array_equal(out.feedback, -(K_SP @ e + K_SD @ e_dot))
            np.testing.assert_array_equal(out.compensation, expected.compensation)
        exact.update(t[k], q[k], v[k], ref, expected)
        deferred.update(t[k], q[k], v[k], ref, out)
        assert deferred.gain.solves == exact.gain.solves
        if deferred.gain.solves > solves:  # a solve this tick: the same one as the exact law's
            np.testing.assert_array_equal(deferred.gain.X, exact.gain.X)
            solved_before = (inverse_spd(robot.terms(q[k], v[k]).M), exact.gain.X)
    assert deferred.gain.newton_steps == exact.gain.newton_steps
    assert exact.gain.solves == -(-t.size // hold)


def test_keep_gain_holds_the_deferred_gain_one_more_tick_unsolved():
    """keep_gain: the next update solves nothing and the next command uses the older gain.

    A deferred law told to keep its gain at tick 10 makes no solve in that update; its tick
    11 command is the one of the gain solved at tick 9 (the undisturbed law's tick 10
    command, at tick 11's state); tick 11's update solves again. A law without a deferred
    gain ignores it (its solve is the command's).
    """
    robot = leg()
    Q, R = np.asarray(TABLE2.Q), np.asarray(TABLE2.R)
    contact = PlaneContact(robot, "foot", -NOMINAL.S_z, NOMINAL.k_b, NOMINAL.beta)
    kept = PdSdre(robot, Q, R, contact=contact, defer_gain=True)
    plain = PdSdre(robot, Q, R, contact=contact, defer_gain=True)
    t = 1e-3 * np.arange(14)  # [s]
    q = np.column_stack([0.02 + 0.03 * np.sin(6 * t), 1.4 + 0.3 * np.sin(5 * t), 0.5 + 0.5 * t])
    v = np.column_stack([0.18 * np.cos(6 * t), 1.5 * np.cos(5 * t), 0.5 + 0 * t])
    ref = ReferenceSample(q[0] + 0.01, v[0] - 0.02, np.zeros(3))
    seen = {}
    for k in range(t.size):
        out = kept.command(t[k], q[k], v[k], ref)
        if k == 11:  # the gain of tick 9: what the undisturbed law commanded at tick 10
            np.testing.assert_array_equal(out.feedback, seen["feedback 9"])
        before = kept.gain.solves
        if k == 10:
            kept.keep_gain()
        kept.update(t[k], q[k], v[k], ref, out)
        assert kept.gain.solves == before + (k != 10)
        plain_out = plain.command(t[k], q[k], v[k], ref)
        if k == 10:  # (pure) the tick 9 gain's feedback at tick 11's state
            seen["feedback 9"] = plain.command(t[k], q[k + 1], v[k + 1], ref).feedback
        plain.update(t[k], q[k], v[k], ref, plain_out)
    exact = PdSdre(robot, Q, R, contact=contact)
    out = exact.command(t[0], q[0], v[0], ref)
    exact.keep_gain()
    exact.update(t[0], q[0], v[0], ref, out)
    out = exact.command(t[1], q[1], v[1], ref)
    exact.update(t[1], q[1], v[1], ref, out)
    assert exact.gain.solves == 2


def test_gain_hold_must_be_a_positive_integer():
    """gain_hold = 0, −1, 1.5 or True is refused with ParameterError."""
    robot = leg()
    for bad in (0, -1, 1.5, True):
        with pytest.raises(ParameterError, match="gain_hold"):
            PdSdre(robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R), gain_hold=bad)


def test_inverse_spd_matches_numpy():
    """The Cholesky inverse of M is exactly symmetric and equals numpy's inv to 1e-12."""
    robot = leg()
    rng = np.random.default_rng(3)
    qs, vs = random_leg_states(rng, 30)
    for q, v in zip(qs, vs, strict=True):
        terms = robot.terms(q, v)
        M_inv = inverse_spd(terms.M)
        np.testing.assert_array_equal(M_inv, M_inv.T)
        assert_close(M_inv, np.linalg.inv(terms.M), 1e-12, "M⁻¹")


def test_pd_gains_equal_the_numpy_formula():
    """pd_gains (R = r I, and a general R) give the SVD formula's K_SP, K_SD to 1e-12."""
    robot = leg()
    gain = RiccatiGain(3, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    qs, vs = random_leg_states(np.random.default_rng(5), 20)
    for q, v in zip(qs, vs, strict=True):
        terms = robot.terms(q, v)
        M_inv = inverse_spd(terms.M)
        gain.reset()
        K = gain.solve(M_inv, terms.C)
        fast = pd_gains(K, M_inv, float(gain.R_inv[0, 0]))
        for got, want in zip(fast, pd_gains_reference(K, M_inv, gain.R_inv), strict=True):
            np.testing.assert_array_equal(got, got.T)
            assert_close(got, want, 1e-12, "PD gain")
        R_inv = np.diag([10.0, 3.0, 0.5]) + 0.2  # a general (non-diagonal) R⁻¹, SPD
        general = pd_gains(K, M_inv, R_inv)
        for got, want in zip(general, pd_gains_reference(K, M_inv, R_inv), strict=True):
            np.testing.assert_array_equal(got, got.T)
            assert_close(got, want, 1e-12, "PD gain, general R")
        for got, alone in zip(pd_gains(np.stack([K, K]), M_inv, R_inv), general, strict=True):
            np.testing.assert_array_equal(got, np.stack([alone, alone]))
        # leading axes (2, 2) and a shared M⁻¹ broadcast: each member as alone, bit for bit
        stacked = pd_gains(np.broadcast_to(K, (2, 2, 6, 6)), M_inv, float(gain.R_inv[0, 0]))
        for got, alone in zip(stacked, fast, strict=True):
            assert got.shape == (2, 2, 3, 3)
            np.testing.assert_array_equal(got, np.broadcast_to(alone, (2, 2, 3, 3)))


def test_extrapolated_warm_start_needs_one_newton_step_and_matches_cold_solves():
    """Along a smooth 1 kHz path the quadratic prediction needs ~1 step and X matches 1e-9."""
    robot = leg()
    gain = RiccatiGain(3, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    t = 1e-3 * np.arange(200)  # [s]
    q = np.column_stack([0.02 + 0.03 * np.sin(6 * t), 1.4 + 0.3 * np.sin(5 * t), 0.5 + 0.5 * t])
    v = np.column_stack([0.18 * np.cos(6 * t), 1.5 * np.cos(5 * t), 0.5 + 0 * t])
    for k in range(t.size):
        terms = robot.terms(q[k], v[k])
        M_inv = inverse_spd(terms.M)
        X = gain.solve(M_inv, terms.C)
        if k % 40 == 0:
            A, B = gain.sdc_pair(M_inv, terms.C)
            cold = solve_care(A, B, gain.Q, gain.R).X
            assert_close(X, cold, 1e-9, f"X at tick {k}")
    assert gain.recoveries == 0
    assert gain.newton_steps / (gain.solves - 1) < 1.2


@pytest.mark.parametrize("law_class", [PdSdre, Sdre])
@pytest.mark.parametrize("defer", [False, True])
def test_compiled_parts_are_the_numpy_formulas_bit_for_bit(law_class, defer):
    """One state's command, compiled and (deferred) without M or C, is numpy's formulas.

    The feedback and the sliding mode are one compiled call, the ILC's interpolation
    another, and a deferred gain's command computes no M or C; bit for bit:
    Feedback −(A e + B ė) with the gains of the solution the command used, the sliding
    mode −K_d sat(Φ⁻¹(ė + Γ e)), the learned (1 − w) H[k] + w H[k + 1] (a random H, so the
    interpolation is not of zeros), u_add = G + R + T_e from the full model terms, and the
    saturated sum.
    """
    rng = np.random.default_rng(11)
    robot = leg()
    contact = PlaneContact(robot, "foot", -NOMINAL.S_z, NOMINAL.k_b, NOMINAL.beta)
    smc = SlidingMode(3, [20.0, 15.0, 10.0], [300.0, 40.0, 20.0], [0.05, 0.2, 0.3])
    times = np.linspace(0.0, 0.1, 101)
    learning = IterativeLearning(times, rng.normal(0.0, 50.0, (101, 3)))
    learning.H = rng.normal(0.0, 50.0, (101, 3))
    law = law_class(
        robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R), contact=contact,
        sliding_mode=smc, learning=learning, defer_gain=defer,
    )  # fmt: skip
    q, v = random_leg_states(rng, 40)
    used = None  # (M⁻¹, K) the command's gain comes from
    for k in range(q.shape[0]):
        t = 7.3e-4 * k
        ref = ReferenceSample(q[k] + rng.normal(0, 0.02, 3), v[k] + rng.normal(0, 0.3, 3), 0 * q[k])
        out = law.command(t, q[k], v[k], ref)
        if not defer or k == 0:
            used = law._memo[2], law._memo[3].X  # the solve the command made
        A, B = law.gains(*used)
        e, e_dot = q[k] - ref.r, v[k] - ref.rd
        np.testing.assert_array_equal(out.feedback, -(A @ e + B @ e_dot))
        ratio = (e_dot + smc.gamma * e) / smc.phi
        np.testing.assert_array_equal(out.robust, np.clip(ratio, -1.0, 1.0) * -smc.k_d)
        x = t / (times[1] - times[0])
        i, w = int(x), x - int(x)
        np.testing.assert_array_equal(out.learning, (1 - w) * learning.H[i] + w * learning.H[i + 1])
        terms = robot.terms(q[k], v[k])
        u_add = terms.g + terms.friction - contact.generalized_force(q[k])
        np.testing.assert_array_equal(out.compensation, u_add)
        total = out.feedback + out.robust + out.learning + out.compensation
        np.testing.assert_array_equal(out.unsaturated, total)
        np.testing.assert_array_equal(out.u, np.clip(total, -law.effort_limit, law.effort_limit))
        law.update(t, q[k], v[k], ref, out)
        if defer:  # the next command's gain: the solve update made at this state
            used = inverse_spd(terms.M), law.gain.X
