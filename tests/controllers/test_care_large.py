"""The CARE kernels above the Kronecker size: BLAS residual, Bartels–Stewart chord steps."""

from __future__ import annotations

import math

import numpy as np
import scipy.linalg

from controllers.care.lyapunov import KRONECKER_MAX_STATES, SchurFactors, solve_lyapunov
from controllers.care.residual import BLAS_MIN_STATES, evaluate_residual, residual_into
from controllers.riccati import CareSolver


def _sdc_problem(n: int, seed: int, shift: float = 0.0):
    """A, B of a random mechanical SDC pair (2n states), Q and R, with A shifted by ``shift``."""
    rng = np.random.default_rng(seed)
    L = rng.standard_normal((n, n))
    M_inv = np.linalg.inv(L @ L.T + n * np.eye(n))
    C = 0.3 * rng.standard_normal((n, n))
    A = np.block([[np.zeros((n, n)), np.eye(n)], [np.zeros((n, n)), -M_inv @ C]])
    A[n:, n:] += shift * np.eye(n)
    B = np.vstack([np.zeros((n, n)), M_inv])
    Q = np.diag(np.concatenate([np.full(n, 100.0), np.ones(n)]))
    return A, B, Q, np.eye(n)


def test_blas_residual_equals_the_compiled_loops():
    """Above BLAS_MIN_STATES the residual is numpy's products: the loops' values to 1e-14."""
    m = BLAS_MIN_STATES + 6
    rng = np.random.default_rng(3)
    A, S, X = (rng.standard_normal((m, m)) for _ in range(3))
    S, X, Q = S @ S.T, X + X.T, np.eye(m)
    q_norm = math.sqrt(m)
    r = evaluate_residual(A, S, Q, X, q_norm)
    out = np.empty((4, m, m))
    norm, low = residual_into(out, A, S, Q, X, q_norm)
    scale = np.abs(out[0]).max()
    for got, want in zip((r.res, r.sx, r.lyap, r.xsx), out, strict=True):
        assert np.abs(got - want).max() <= 1e-14 * max(scale, np.abs(want).max())
    assert math.isclose(r.norm, norm, rel_tol=1e-14) and math.isclose(r.low, low, rel_tol=1e-14)
    assert np.array_equal(r.lyap, r.lyap.T)


def test_bartels_stewart_solve_keeps_its_schur_factors_and_matches_scipy():
    """A 20-state Lyapunov solve returns SchurFactors; D equals scipy's to rounding."""
    m = 20
    assert m > KRONECKER_MAX_STATES
    rng = np.random.default_rng(4)
    M = rng.standard_normal((m, m)) + 5.0 * np.eye(m)
    rhs = rng.standard_normal((m, m))
    rhs = rhs + rhs.T
    d, ok, factors = solve_lyapunov(np.concatenate([M.ravel(), [0.0]]), rhs)
    assert ok and isinstance(factors, SchurFactors)
    want = scipy.linalg.solve_continuous_lyapunov(M.T, rhs)
    assert np.abs(d - want).max() <= 1e-12 * np.abs(want).max()
    assert np.array_equal(d, d.T)


def test_warm_newton_on_a_large_care_takes_a_chord_step_with_earlier_schur_factors():
    """The next tick's problem, started at the last solution, is solved by one chord step.

    The first problem's run leaves Schur factors; on a problem nearby (A moved by 1e-9)
    the warm start is within the chord range, so the run takes the chord step (no new
    factors) and its answer passes the same tests: residual ≤ tol, and it is scipy's X.
    """
    A, B, Q, R = _sdc_problem(12, seed=5)
    solver = CareSolver(Q, R)
    X = solver.solve(A, B).X
    first = solver.newton_run(A, B, X * (1.0 + 1e-6))  # one full step: Schur factors
    assert first.solution is not None and isinstance(first.factors, SchurFactors)
    A2 = _sdc_problem(12, seed=5, shift=-1e-9)[0]
    start = evaluate_residual(A2, B @ B.T, Q, first.solution.X, math.sqrt(np.vdot(Q, Q)))
    assert solver.tol < start.norm / start.low < 1e-8  # worth a step, within the chord range
    run = solver.newton_run(A2, B, first.solution.X, first.factors)
    assert run.solution is not None and run.solution.residual <= solver.tol
    assert run.factors is first.factors  # the chord step factorised nothing
    want = scipy.linalg.solve_continuous_are(A2, B, Q, R)
    assert np.abs(run.solution.X - want).max() <= 1e-8 * np.abs(want).max()
