"""Properties of the state estimators on a simulated leg run with the OSL-class device."""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest
from scipy import signal
from scipy.integrate import solve_ivp

from estimators import (
    FilteredDifference,
    PassThrough,
    RigidBodyEkf,
    SdreFilter,
    make_estimator,
)
from estimators.model import PredictionModel, process_noise
from rbc.contact import PlaneContact
from rbc.control import Measurement
from rbc.device import OSL, ActuatorHold, DeviceModel, Spike, StuckEncoder
from rbc.exceptions import ChoiceError, ParameterError
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.plant import PerturbedLegPlant
from robots.prosthesis.reference import blended_reference
from tests.utils import LEG_URDF

T = 1e-3
TICKS = 700
SETTLE = 100  # ticks left out of the error statistics (start-up)


class Run(NamedTuple):
    """A closed-loop leg run: true states X (N, 6) and the commands U (N, 3) per tick."""

    X: np.ndarray
    U: np.ndarray


@pytest.fixture(scope="module")
def leg() -> RobotModel:
    return RobotModel.from_urdf(LEG_URDF)


@pytest.fixture(scope="module")
def belt(leg) -> PlaneContact:
    return PlaneContact(leg, "foot", -0.905, 37000.0, 0.2)


def _simulate(leg, belt, plant) -> Run:
    """PD + inverse-dynamics feedforward on the true state, through the OSL actuators."""
    ref = blended_reference(strides=1)
    kp, kd = np.array([5e4, 2e3, 8e2]), np.array([2e3, 60.0, 15.0])
    actuator = OSL.actuator(leg)
    x, X, U = X_INITIAL.copy(), [], []
    for k in range(TICKS):
        t = k * T
        r, rd, rdd = ref(t)
        u = leg.rnea(r, rd, rdd) - belt.force(r).generalized + leg.joint_friction(rd)
        u -= kp * (x[:3] - r) + kd * (x[3:] - rd)
        X.append(x.copy())
        U.append(u)
        hold = actuator.hold(u)

        def rhs(s, z, hold=hold, t=t):
            return np.concatenate([z[3:], plant.acceleration(z[:3], z[3:], hold.torque(s - t))])

        x = solve_ivp(rhs, (t, t + T), x, rtol=1e-8, atol=1e-10, max_step=T).y[:, -1]
        actuator.advance(hold, T)
    return Run(np.array(X), np.array(U))


@pytest.fixture(scope="module")
def nominal_run(leg, belt) -> Run:
    return _simulate(leg, belt, RigidBodyPlant(leg, belt))


@pytest.fixture(scope="module")
def perturbed_run(leg, belt) -> Run:
    return _simulate(leg, belt, PerturbedLegPlant.scaled({f"P{i}": 1.3 for i in range(1, 9)}))


class Estimates(NamedTuple):
    """Estimates (N, 3) each, flags per tick (N,) and the raw readings (N, 3)."""

    q: np.ndarray
    v: np.ndarray
    flagged: np.ndarray
    measured: np.ndarray


def _estimate(estimator, leg, device: DeviceModel, run: Run) -> Estimates:
    sensor = device.device(leg)
    estimator.reset(0.0, run.X[0, :3], run.X[0, 3:])
    q, v, flagged, measured = [], [], [], []
    for k, x in enumerate(run.X):
        m = sensor.sample(k * T, x)
        e = estimator.step(m, run.U[k - 1] if k else np.zeros(3))
        q.append(e.q)
        v.append(e.v)
        flagged.append(e.flagged)
        measured.append(m.q)
    return Estimates(np.array(q), np.array(v), np.array(flagged), np.array(measured))


def _rms(error: np.ndarray) -> np.ndarray:
    return np.sqrt(np.mean(error[SETTLE:] ** 2, axis=0))


@pytest.mark.parametrize("which", ["nominal_run", "perturbed_run"])
def test_ekf_velocity_three_times_better_than_filtered_difference(which, leg, belt, request):
    """EKF q̇ RMS error ≥ 3× below the filtered difference's, per joint, nominal and P +30 %."""
    run = request.getfixturevalue(which)
    ekf = _estimate(RigidBodyEkf(leg, OSL, belt), leg, OSL, run)
    diff = _estimate(FilteredDifference(leg, OSL), leg, OSL, run)
    ratio = _rms(diff.v - run.X[:, 3:]) / _rms(ekf.v - run.X[:, 3:])
    assert np.all(ratio >= 3.0), f"velocity error ratios {ratio}"
    assert ekf.flagged.sum() == 0  # quantisation never trips the 5σ gate


def test_ekf_positions_beat_the_delayed_encoder(leg, belt, nominal_run):
    """The EKF's q̂, carried over the delay, beats the delayed quantised reading on every joint."""
    ekf = _estimate(RigidBodyEkf(leg, OSL, belt), leg, OSL, nominal_run)
    truth = nominal_run.X[:, :3]
    assert np.all(_rms(ekf.q - truth) < _rms(ekf.measured - truth))


def test_prediction_across_a_longer_delay(leg, belt, nominal_run):
    """From 1 to 4 ticks of delay the EKF's error grows < 60 % as much as the raw reading's.

    The raw reading's error grows about 4×; the estimate is carried to the present.
    """
    device4 = OSL.with_(delay_ticks=4)
    e1 = _estimate(RigidBodyEkf(leg, OSL, belt), leg, OSL, nominal_run)
    e4 = _estimate(RigidBodyEkf(leg, device4, belt), leg, device4, nominal_run)
    truth = nominal_run.X[:, :3]
    growth_ekf = _rms(e4.q - truth) / _rms(e1.q - truth)
    growth_raw = _rms(e4.measured - truth) / _rms(e1.measured - truth)
    assert np.all(growth_raw > 3.0), growth_raw
    assert np.all(growth_ekf < 0.6 * growth_raw), (growth_ekf, growth_raw)


def test_sdre_filter_beats_the_difference_and_solves_its_riccati_equation(leg, belt, nominal_run):
    """SDRE filter: q̇ error ≥ 3× below the difference's; its P solves the filter DARE.

    The DARE of the SDC pair at the estimate is checked to a scaled residual ≤ 1e-8.
    """
    sdre = SdreFilter(leg, OSL, belt)
    est = _estimate(sdre, leg, OSL, nominal_run)
    diff = _estimate(FilteredDifference(leg, OSL), leg, OSL, nominal_run)
    truth = nominal_run.X[:, 3:]
    ratio = _rms(diff.v - truth) / _rms(est.v - truth)
    assert np.all(ratio >= 3.0), f"velocity error ratios {ratio}"
    assert sdre.solves >= TICKS // sdre.gain_hold - 1
    # the DARE of the scaled problem, checked independently
    P = sdre.solve()
    A, _ = sdre.sdc_matrix()
    Phi = np.eye(9) + A * T
    Hs = np.zeros((3, 9))
    Hs[np.arange(3), np.arange(3)] = 1.0
    R = np.diag(sdre.R_q)
    S = Hs @ P @ Hs.T + R
    residual = Phi @ P @ Phi.T - Phi @ P @ Hs.T @ np.linalg.solve(S, Hs @ P @ Phi.T) - P
    residual += process_noise(
        np.linalg.inv(leg.mass_matrix(sdre.z[:3])),
        T,
        sdre.white,
        sdre.bias,
        sdre.uncertainty.bias_time,
    )
    D = np.sqrt(np.abs(np.diag(P)))
    assert np.max(np.abs(residual / np.outer(D, D))) <= 1e-8


@pytest.mark.parametrize("faults", [False, True])
def test_sdre_filter_prepared_off_the_path_gives_the_same_numbers(leg, belt, nominal_run, faults):
    """``prepare()`` after every tick (as the real-time loop calls it): bit-for-bit estimates.

    Every Riccati solve but the first then happens in ``prepare``, none inside a
    correction, on the clean device; with dropped samples and a spike (P propagated, the
    state not the one prepared for) the filter still gives the same numbers, solving in
    the correction where it must.
    """
    device = OSL.with_(drop_rate=0.1, spikes=(Spike(2, 0.3, 100.0),), seed=3) if faults else OSL
    plain = _estimate(SdreFilter(leg, device, belt), leg, device, nominal_run)
    prepared = SdreFilter(leg, device, belt)
    sensor = device.device(leg)
    prepared.reset(0.0, nominal_run.X[0, :3], nominal_run.X[0, 3:])
    for k, x in enumerate(nominal_run.X):
        e = prepared.step(sensor.sample(k * T, x), nominal_run.U[k - 1] if k else np.zeros(3))
        np.testing.assert_array_equal(e.q, plain.q[k])
        np.testing.assert_array_equal(e.v, plain.v[k])
        prepared.prepare()
    if not faults:
        assert prepared.solves >= TICKS // prepared.gain_hold - 1
        assert prepared.on_path == 1  # the first correction, before any prepare


@pytest.mark.parametrize("name", ["ekf", "sdre"])
def test_faults_are_flagged_and_the_estimate_survives(name, leg, belt, nominal_run):
    """Drops (10 %), a 100-step spike, a 50 ms stuck encoder: all flagged, error bounded.

    The position error stays within ten encoder steps and its RMS within twice the
    fault-free one (plus a step).
    """
    step = OSL.steps(leg)
    faulty = OSL.with_(
        drop_rate=0.1,
        spikes=(Spike(2, 0.300, 100.0),),
        stuck=(StuckEncoder(1, 0.400, 0.050),),
        seed=3,
    )
    est = _estimate(make_estimator(name, leg, faulty, belt), leg, faulty, nominal_run)
    clean = _estimate(make_estimator(name, leg, OSL, belt), leg, OSL, nominal_run)
    truth = nominal_run.X[:, :3]
    spike_tick = 300 + OSL.delay_ticks  # the corrupted sample arrives one tick late
    assert est.flagged[spike_tick] >= 1
    stuck = slice(400 + 10, 450 + OSL.delay_ticks)  # once the reading has fallen behind
    assert np.all(est.flagged[stuck] >= 1)
    assert est.flagged.sum() >= 0.1 * 3 * TICKS * 0.8  # the drops
    error = np.abs(est.q - truth)[SETTLE:]
    assert np.all(error.max(axis=0) <= 10 * np.maximum(step, 1e-6)), error.max(axis=0)
    assert np.all(_rms(est.q - truth) <= 2.0 * _rms(clean.q - truth) + step)


def test_filtered_difference_delay_and_dc_gain(leg):
    """Filtered difference on a ramp: unit DC gain, position lag d T, stated delay right.

    The stated delay is d T + T/2 + the filter's group delay.
    """
    device = OSL.with_(encoder_bits=None, linear_step=0.0, delay_ticks=2)
    est = FilteredDifference(leg, device)
    assert math.isclose(est.delay, 2 * T + 0.5 * T + est.filter_delay)
    assert 5e-3 < est.filter_delay < 1e-2  # 2nd-order Butterworth at 30 Hz: ≈ 7.5 ms
    slope = np.array([0.1, 0.5, -1.0])
    sensor = device.device(leg)
    est.reset(0.0, np.zeros(3), np.zeros(3))
    for k in range(400):
        x = np.concatenate([slope * k * T, slope])
        e = est.step(sensor.sample(k * T, x), np.zeros(3))
    np.testing.assert_allclose(e.v, slope, rtol=1e-6)
    np.testing.assert_allclose(e.q, slope * (k - 2) * T, rtol=1e-12)


def test_filtered_difference_rejects_an_implausible_jump(leg):
    """A sample implying more than the URDF velocity limit is held and flagged."""
    est = FilteredDifference(leg, OSL)
    est.reset(0.0, np.zeros(3), np.zeros(3))
    ok = Measurement(0.0, np.zeros(3), None, np.ones(3, bool))
    est.step(ok, np.zeros(3))
    jump = Measurement(T, np.array([0.0, 0.5, 0.0]), None, np.ones(3, bool))  # 500 rad/s
    e = est.step(jump, np.zeros(3))
    assert e.flagged == 1 and e.q[1] == 0.0


def test_filtered_difference_reacquires_a_fast_joint_after_missing_samples(leg):
    """A joint near its velocity limit loses 5 samples: re-acquired at once, its speed right.

    The first sample after the gap is 6 ticks of motion from the last accepted one: more
    than one tick's plausible step, but within 6 ticks' worth, so it is accepted (not a
    spike), differenced over the 6 ticks, and nothing is flagged afterwards; a one-sample
    spike in the same motion is still rejected and the next sample accepted.
    """
    est = FilteredDifference(leg, OSL)
    speed = 0.9 * np.asarray(leg.model.velocityLimit, dtype=float)  # (3,) [m/s, rad/s]
    est.reset(0.0, np.zeros(3), speed)
    ones, gap = np.ones(3, bool), np.array([True, True, False])
    flagged = []
    for k in range(40):
        q = speed * k * T
        if k == 30:
            q = q + np.array([0.0, 0.0, 0.5])  # a spike on the knee
        valid = gap if 10 <= k < 15 else ones
        e = est.step(Measurement(k * T, q, None, valid), np.zeros(3))
        flagged.append(e.flagged)
        if k == 15:
            np.testing.assert_allclose(est.v_raw, speed, rtol=1e-9)
    assert flagged[10:15] == [1] * 5 and flagged[15:30] == [0] * 15
    assert flagged[30] == 1 and flagged[31:] == [0] * 9
    np.testing.assert_allclose(e.q, speed * 39 * T, rtol=1e-12)


@pytest.mark.parametrize("order", [1, 2, 3, 4])
def test_filtered_difference_runs_sosfilt_bit_for_bit(leg, order):
    """The per-tick low-pass gives exactly what ``scipy.signal.sosfilt`` gives, state too."""
    est = FilteredDifference(leg, OSL, order=order)
    rng = np.random.default_rng(order)
    est.reset(0.0, np.zeros(3), rng.normal(size=3))
    zi = est.zi.copy()
    for x in rng.normal(scale=[0.1, 1.0, 10.0], size=(500, 3)):
        y, zi = signal.sosfilt(est.sos, x[:, None], axis=-1, zi=zi)
        np.testing.assert_array_equal(est.filter(x), y[:, 0])
    np.testing.assert_array_equal(est.zi, zi)


@pytest.mark.parametrize("integrator", ["euler", "rk4"])
def test_lookahead_equals_advance_and_linearised_step(leg, belt, nominal_run, integrator):
    """One-contact lookahead: the numbers of advance and linearised_step, bit for bit.

    Drawn states in and out of the belt. Without F the step is :meth:`advance`'s; with F
    it is :meth:`linearised_step`'s (Euler: the derivative call's q̈, which agrees with
    ``pin.aba`` to rounding), and the contact's stiffness added later at the same q gives
    the same F.
    """
    dyn = PredictionModel(leg, OSL, belt, integrator)
    omega = OSL.actuator(leg).omega
    rng = np.random.default_rng(7)
    contacts = 0
    for k in rng.choice(TICKS - 1, size=25, replace=False):
        q, v = nominal_run.X[k, :3], nominal_run.X[k, 3:]
        d = rng.normal(scale=[50.0, 20.0, 5.0])
        u, tau0 = nominal_run.U[k + 1], nominal_run.U[k]
        hold = ActuatorHold(u, tau0, omega)
        q1, v1 = dyn.advance(q, v, d, hold)
        q_lin, v_lin, F = dyn.linearised_step(q, v, d, hold)
        np.testing.assert_allclose(q_lin, q1, rtol=0, atol=1e-13)
        np.testing.assert_allclose(v_lin, v1, rtol=1e-12, atol=1e-12)
        plain = dyn.lookahead(q, v, d, u, tau0, False)
        for got, want in zip(plain[:3], (q1, v1, hold.torque(T)), strict=True):
            np.testing.assert_array_equal(got, want)
        ahead = dyn.lookahead(q, v, d, u, tau0, True)
        contacts += belt.force(q).normal > 0.0
        stepped = (q1, v1) if integrator != "euler" else (q_lin, v_lin)
        want_all = (*stepped, hold.torque(T), q_lin, v_lin, F)
        for got, want in zip(ahead, want_all, strict=False):
            np.testing.assert_array_equal(got, want)
        assert ahead.stiffness_jacobian is None
        deferred = dyn.lookahead(q, v, d, u, tau0, True, defer_contact=True)
        np.testing.assert_array_equal(deferred.q, stepped[0])
        if integrator != "euler":  # F is left to linearised_step
            assert deferred.F is None
            continue
        if deferred.stiffness_jacobian is not None:
            dyn.add_contact_stiffness(deferred.F, deferred.stiffness_jacobian)
        np.testing.assert_array_equal(deferred.F, F)
    assert 0 < contacts < 25  # both cases drawn


def test_pass_through(leg):
    """Pass-through: the true state with the ideal device; refused without velocity sensing."""
    est = PassThrough(leg, DeviceModel())
    sensor = DeviceModel().device(leg)
    x = np.array([0.01, 1.1, 0.2, 0.1, -0.3, 2.0])
    est.reset(0.0, x[:3], x[3:])
    e = est.step(sensor.sample(0.0, x), np.zeros(3))
    np.testing.assert_array_equal(np.concatenate([e.q, e.v]), x)
    with pytest.raises(ParameterError, match="velocity"):
        PassThrough(leg, OSL)


def test_unknown_estimator_lists_choices(leg):
    """make_estimator refuses an unknown name with the valid names."""
    with pytest.raises(ChoiceError, match=r"ideal.*measured.*difference.*ekf.*sdre"):
        make_estimator("ukf", leg, OSL)
    assert make_estimator("ideal", leg, OSL) is None  # the law gets the true state


def test_estimators_import_only_the_core():
    """No module of estimators/ imports controllers, robots or viz (one way down)."""
    import ast
    from pathlib import Path

    import estimators

    root = Path(estimators.__file__).resolve().parent
    offenders = {}
    for path in sorted(root.glob("*.py")):
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = (
                [a.name for a in node.names]
                if isinstance(node, ast.Import)
                else ([node.module] if isinstance(node, ast.ImportFrom) and node.module else [])
            )
            for name in names:
                if name.split(".")[0] in ("controllers", "robots", "viz"):
                    offenders[path.name] = name
    assert not offenders, offenders
