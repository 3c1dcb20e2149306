"""Tests of controllers.sdre's per-tick Riccati gain: warm start and carried factors."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.riccati import solve_care
from controllers.sdre import GainSolve, RiccatiGain, inverse_spd
from rbc.exceptions import ParameterError
from tests.utils import leg

Q_DIAG = np.array([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_DIAG = np.full(3, 0.1)


def symmetric_polynomial(rng: np.random.Generator, degree: int):
    """The map k ↦ Σ_j C_j k^j, random symmetric 6 × 6 coefficients C_j, j ≤ degree."""
    coefficients = [c + c.T for c in rng.standard_normal((degree + 1, 6, 6))]
    return lambda k: sum(c * float(k) ** j for j, c in enumerate(coefficients))


@pytest.mark.parametrize("order", [0, 1, 2, 3, 4])
def test_extrapolation_is_exact_for_polynomials_of_its_order(order: int) -> None:
    """The warm start of order p continues any degree-p sequence of symmetric matrices."""
    rng = np.random.default_rng(order)
    path = symmetric_polynomial(rng, order)
    gain = RiccatiGain(3, Q_DIAG, R_DIAG, extrapolation=order)
    assert gain.predict() is None
    for k in range(order + 3):
        gain.accept(GainSolve(path(k), 0.0, False, 1, True))
        start = gain.predict()
        np.testing.assert_array_equal(start, start.T)
        if k >= order:  # enough points for the full order
            want = path(k + 1)
            assert np.max(np.abs(start - want)) <= 1e-9 * np.max(np.abs(want)), k


@pytest.mark.parametrize("bad", [-1, 5, 2.5])
def test_extrapolation_order_is_checked(bad) -> None:
    """Orders outside 0–4 are refused with the valid choices named."""
    with pytest.raises(ParameterError, match="0, 1, 2, 3 or 4"):
        RiccatiGain(3, Q_DIAG, R_DIAG, extrapolation=bad)


def test_gain_at_the_loop_rate_mostly_reuses_factors_and_matches_cold_solves() -> None:
    """At 1 kHz most ticks need no new LU; compute is pure; X equals cold solves to 1e-9."""
    robot = leg()
    gain = RiccatiGain(3, Q_DIAG, R_DIAG)
    centre, amplitude, rate = np.array([0.02, 1.5, 0.6]), np.array([0.03, 0.4, 0.5]), 7.0
    phase = rate * 1e-3 * np.arange(150)[:, None] + np.array([0.0, 1.0, 2.0])  # 1 kHz ticks
    q = centre + amplitude * np.sin(phase)  # [m, rad]
    v = amplitude * rate * np.cos(phase)  # [m/s, rad/s]
    for k in range(len(q)):
        terms = robot.terms(q[k], v[k])
        M_inv = inverse_spd(terms.M)
        first = gain.compute(M_inv, terms.C)
        again = gain.compute(M_inv, terms.C)  # pure: the same answer, nothing counted
        np.testing.assert_array_equal(first.X, again.X)
        assert gain.solves == k
        X = gain.accept(first)
        if k % 30 == 0:
            cold = solve_care(*gain.sdc_pair(M_inv, terms.C), gain.Q, gain.R).X
            assert np.linalg.norm(X - cold) <= 1e-9 * np.linalg.norm(cold), k
    assert gain.recoveries == 0
    assert gain.max_residual <= 1e-10
    assert 1 <= gain.factorisations <= 0.3 * (gain.solves - 1), gain.factorisations
    assert gain.newton_steps <= 1.2 * (gain.solves - 1)


def test_a_deep_copy_solves_like_the_original() -> None:
    """copy.deepcopy of a gain (the real-time loop warms up on one) gives the same K."""
    import copy

    robot = leg()
    gain = RiccatiGain(3, Q_DIAG, R_DIAG)
    x = [(np.array([0.02, 1.4, 0.5]) + 1e-3 * k, np.array([0.1, 1.0, 0.4])) for k in range(8)]
    inputs = []
    for q, v in x:
        terms = robot.terms(q, v)
        inputs.append((inverse_spd(terms.M), terms.C))
    for M_inv, C in inputs[:6]:
        gain.solve(M_inv, C)
    twin = copy.deepcopy(gain)
    for M_inv, C in inputs[6:]:
        np.testing.assert_array_equal(twin.solve(M_inv, C), gain.solve(M_inv, C))
    twin.reset()
    np.testing.assert_array_equal(
        twin.solve(*inputs[0]), RiccatiGain(3, Q_DIAG, R_DIAG).solve(*inputs[0])
    )
