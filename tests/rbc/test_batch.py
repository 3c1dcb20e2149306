"""Batch mode: batched leg dynamics, CARE, integration and closed loop equal the serial ones."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from controllers.batch import BatchPdSdre
from controllers.ilc import IterativeLearning
from controllers.riccati import solve_care, solve_care_batch
from rbc.batch import forward_dynamics, rk45_interval, simulate_batch
from rbc.metrics import compute_metrics
from robots.prosthesis import analytic
from robots.prosthesis.batch_leg import BatchLeg
from robots.prosthesis.experiment import leg_controller, leg_model, nominal_experiment
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import HIP_NORMALISATION, X_INITIAL, p_vector
from robots.prosthesis.reference import blended_reference
from tests.utils import assert_close, leg, random_leg_states

Q_LEG = np.diag(TABLE2.Q)
R_LEG = np.diag(TABLE2.R)
DYNAMICS_RTOL = 1e-12
CARE_RTOL = 1e-9
#: Batched and serial closed loops agree on the metrics to this relative tolerance; the
#: remaining differences are rounding (analytic vs Pinocchio terms, summation order).
CLOSED_LOOP_RTOL = 1e-9


def _perturbed_P(rng: np.random.Generator, count: int) -> np.ndarray:
    """Lumped parameters P (count, 8), each within ±10 % of Table 1's."""
    return p_vector() * rng.uniform(0.9, 1.1, (count, 8))


def test_batched_dynamics_equal_the_serial_analytic_functions():
    """M, C, G, R, T_e and q̈ of every member equal robots.prosthesis.analytic's to 1e-12."""
    rng = np.random.default_rng(1)
    q, v = random_leg_states(rng, 64)
    P = _perturbed_P(rng, 64)
    u = rng.normal(0.0, [300.0, 50.0, 20.0], (64, 3))
    legs = BatchLeg(P)
    terms = legs.terms(q, v)
    T_e = -legs.external(q)  # τ_ext = −T_e
    acc = forward_dynamics(legs, q, v, u)
    assert np.any(T_e[:, 0] > 0.0), "some members should touch the belt"
    for i in range(64):
        assert_close(terms.M[i], analytic.mass_matrix(q[i], P[i]), DYNAMICS_RTOL, "M")
        assert_close(terms.C[i], analytic.coriolis_matrix(q[i], v[i], P[i]), DYNAMICS_RTOL, "C")
        assert_close(terms.g[i], analytic.gravity(q[i], P[i]), DYNAMICS_RTOL, "G")
        assert_close(terms.friction[i], analytic.damping(v[i], P[i]), DYNAMICS_RTOL, "R")
        assert_close(T_e[i], analytic.external_torque(q[i]), DYNAMICS_RTOL, "T_e")
        serial = analytic.AnalyticLeg(P[i]).forward_dynamics(q[i], v[i], u[i])
        assert_close(acc[i], serial, DYNAMICS_RTOL, "q̈")
        assert_close(legs.forward_dynamics(q, v, u)[i], serial, DYNAMICS_RTOL, "q̈ (leg)")


def test_batched_contact_matches_the_pinocchio_belt():
    """The batched foot point and world force equal rbc.contact's on the URDF leg."""
    from tests.utils import belt

    robot = leg()
    contact = belt(robot)
    q, _ = random_leg_states(np.random.default_rng(2), 16)
    force, point = BatchLeg.nominal().contact(q)
    for i in range(16):
        serial = contact.force(q[i])
        assert_close(point[i], serial.position, 1e-12, "foot point")
        np.testing.assert_allclose(force[i], serial.force_world, rtol=1e-9, atol=1e-9)


def test_batched_care_equals_solve_care_and_falls_back_per_member():
    """Vectorised Newton equals solve_care to 1e-9; a bad warm start falls back alone."""
    rng = np.random.default_rng(3)
    q, v = random_leg_states(rng, 12)
    legs = BatchLeg(_perturbed_P(rng, 12))
    terms = legs.terms(q, v)
    M_inv = np.linalg.inv(terms.M)
    A = np.zeros((12, 6, 6))
    A[:, :3, 3:] = np.eye(3)
    A[:, 3:, 3:] = -M_inv @ terms.C
    B = np.zeros((12, 6, 3))
    B[:, 3:] = M_inv
    cold = [solve_care(A[i], B[i], Q_LEG, R_LEG).X for i in range(12)]
    X0 = np.array([X * rng.uniform(0.999, 1.001) for X in cold])
    X0 = 0.5 * (X0 + X0.transpose(0, 2, 1))
    X0[5] = -cold[5]  # anti-stabilising: Newton must not accept it
    sol = solve_care_batch(A, B, Q_LEG, R_LEG, X0)
    assert sol.fallback.tolist() == [i == 5 for i in range(12)]
    for i in range(12):
        assert_close(sol.X[i], cold[i], CARE_RTOL, f"X[{i}]")
        assert sol.residual[i] <= 1e-10
    np.testing.assert_array_equal(sol.X, sol.X.transpose(0, 2, 1))


def test_batched_rk45_takes_solve_ivps_steps_per_member():
    """rk45_interval equals one solve_ivp per member, also when a member rejects steps."""
    rates = np.array([1.0, 30.0, 3000.0])  # the last one needs several substeps
    y0 = np.array([[1.0, 0.0], [0.5, 1.0], [1.0, -2.0]])

    def fun(y):
        return np.column_stack([y[:, 1], -(rates**2) * y[:, 0] - 0.1 * y[:, 1]])

    got = rk45_interval(fun, y0, 0.0, 1e-3, 1e-3, 1e-7, 1e-9)
    for i in range(3):
        serial = solve_ivp(
            lambda t, y, w=rates[i]: [y[1], -(w**2) * y[0] - 0.1 * y[1]],
            (0.0, 1e-3),
            y0[i],
            method="RK45",
            first_step=1e-3,
            max_step=1e-3,
            rtol=1e-7,
            atol=1e-9,
        )
        assert serial.t.size > 2 or i < 2, "the stiff member should need substeps"
        assert_close(got[i], serial.y[:, -1], 1e-13, f"member {i}")


@pytest.fixture(scope="module")
def reference():
    return blended_reference()


@pytest.mark.parametrize("defer_gain", [False, True])
def test_batched_closed_loop_equals_the_serial_runs(reference, defer_gain):
    """Two ILC trials of two plants at once give each serial run's metrics to 1e-9.

    Also with the gain solved after each command for the next tick (``defer_gain``).
    """
    duration, trials = 0.3, 2
    x0 = np.stack([X_INITIAL, X_INITIAL + np.array([0.004, 0.02, -0.02, 0.0, 0.1, 0.0])])
    robot = leg_model()
    base = leg_controller(robot, reference, duration)
    legs = BatchLeg.nominal()
    learning = IterativeLearning(base.learning.times, base.learning.desired, TABLE2.alpha, 2)
    controller = BatchPdSdre(
        robot,
        legs,
        TABLE2.Q,
        TABLE2.R,
        sliding_mode=base.sliding_mode,
        learning=learning,
        defer_gain=defer_gain,
    )
    for trial in range(trials):
        controller.reset()
        batch = simulate_batch(
            BatchLeg(np.tile(legs.P, (2, 1))), controller, reference, x0, duration
        )
        controller.end_trial(trial)
    assert batch.recoveries == 0
    for i in range(2):
        serial = nominal_experiment(
            reference,
            duration,
            trials,
            progress=False,
            x0=x0[i],
            gain_timing="deferred" if defer_gain else "tick",
        )
        want = serial.final.metrics
        got = compute_metrics(batch.member(i), HIP_NORMALISATION)
        for key in ("rmse", "rmsu", "rmsu_feedback"):
            assert_close(getattr(got, key), getattr(want, key), CLOSED_LOOP_RTOL, key)
        assert got.peak_grf == pytest.approx(want.peak_grf, rel=CLOSED_LOOP_RTOL)
