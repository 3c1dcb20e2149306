"""The compiled filter kernels compute the textbook numpy formulas (to rounding)."""

from __future__ import annotations

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from estimators import kernels
from tests.oracles import kalman_update_reference

T = 1e-3


def _case(seed: int, n: int):
    rng = np.random.default_rng(seed)
    m = 3 * n
    F = rng.normal(size=(m, m)) * rng.choice([1.0, 1e3], size=(m, m))
    A = rng.normal(size=(m, m))
    P = A @ A.T + 1e-3 * np.eye(m)
    return rng, F, P


def _reference_q(M_inv, white, bias_var):
    n = M_inv.shape[0]
    G = M_inv * white
    S = G @ G.T
    c = np.array([[T**4 / 4, T**3 / 2], [T**3 / 2, T**2]])
    Q = np.zeros((3 * n, 3 * n))
    Q[: 2 * n, : 2 * n] = np.kron(c, S)
    Q[2 * n :, 2 * n :] = np.diag(bias_var)
    return Q


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_propagation_is_phi_p_phit_plus_q(seed, n):
    """propagate_into: Φ P Φᵀ + Q with Φ = I + FT + (FT)²/2, exactly symmetric."""
    rng, F, P = _case(seed, n)
    white, bias_var = rng.random(n) * 10, rng.random(n) * 1e-3
    M_inv = np.ascontiguousarray(F[n : 2 * n, 2 * n :])
    Q = np.empty_like(P)
    kernels.process_noise_into(Q, M_inv, T, white, bias_var)
    Q_ref = _reference_q(M_inv, white, bias_var)  # sums with cancellation: scale the atol
    np.testing.assert_allclose(Q, Q_ref, rtol=1e-12, atol=1e-13 * np.abs(Q_ref).max())
    FT = F * T
    Phi = np.eye(3 * n) + FT + FT @ FT / 2
    want = Phi @ P @ Phi.T + Q
    got = P.copy()
    kernels.propagate_into(got, F, T, white, bias_var, np.empty((3, 3 * n, 3 * n)))
    np.testing.assert_allclose(got, want, rtol=1e-12, atol=1e-12 * np.abs(want).max())
    np.testing.assert_array_equal(got, got.T)


def _assert_textbook_update(P, z, index, y, r, K, z_post):
    """K and z_post as the explicit-H update, and subtract_gain_into's P as (I − K H) P."""
    K_want, z_want, P_want = kalman_update_reference(P, z, index, y, r)
    np.testing.assert_allclose(K, K_want, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(z_post, z_want, rtol=1e-9, atol=1e-12)
    P_post = P.copy()
    kernels.subtract_gain_into(P_post, K, index)
    np.testing.assert_allclose(P_post, P_want, rtol=1e-9, atol=1e-12 * np.abs(P).max())
    np.testing.assert_array_equal(P_post, P_post.T)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), st.floats(0.1, 10.0))
def test_position_update_is_the_kalman_update_or_nothing(seed, n, gate):
    """position_update: K = P Hᵀ S⁻¹ and z + K ν when every |ν| passes the gate; else no write."""
    rng, _, P = _case(seed, n)
    z = rng.normal(size=3 * n)
    r = rng.random(n) * 0.1 + 1e-6
    y = z[:n] + rng.normal(size=n) * np.sqrt(P.diagonal()[:n] + r)
    nu = y - z[:n]
    passes = bool(np.all(nu**2 <= gate**2 * (P.diagonal()[:n] + r)))
    K = np.full((3 * n, n), np.nan)
    got = z.copy()
    joints = np.arange(n)
    accepted = kernels.position_update(P, got, joints, y, r, gate**2, K, np.empty((n, n)))
    assert accepted == passes
    if not passes:
        np.testing.assert_array_equal(got, z)
        assert np.all(np.isnan(K))
        return
    _assert_textbook_update(P, z, joints, y, r, K, got)


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_kalman_update_on_any_components_is_the_textbook_update(seed, n):
    """kalman_update + subtract_gain_into on a subset of (q, q̇): the explicit-H formulas."""
    rng, _, P = _case(seed, n)
    z = rng.normal(size=3 * n)
    index = np.sort(rng.choice(2 * n, size=int(rng.integers(1, 2 * n + 1)), replace=False))
    y = z[index] + rng.normal(size=index.size)
    r = rng.random(index.size) * 0.1 + 1e-6
    K = np.full((3 * n, index.size), np.nan)
    got = z.copy()
    kernels.kalman_update(P, got, index, y, r, K, np.empty((3 * n, 3 * n)))
    _assert_textbook_update(P, z, index, y, r, K, got)
    bad = P.copy()
    bad[index[0], 0] = bad[0, index[0]] = np.nan  # a non-finite covariance: non-finite z
    kernels.kalman_update(bad, got, index, y, r, K, np.empty((3 * n, 3 * n)))
    assert np.all(np.isnan(got)) and np.all(np.isnan(K))


@settings(max_examples=30, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6))
def test_transition_and_contact_stiffness(seed, n):
    """transition_into and add_contact_stiffness_into: the blocks of the model's F."""
    rng = np.random.default_rng(seed)
    A = rng.normal(size=(n, n))
    M_inv = A @ A.T + np.eye(n)
    upper = np.triu(M_inv)  # Pinocchio may fill only the upper triangle
    dq, dv = rng.normal(size=(n, n)), rng.normal(size=(n, n))
    v, friction, damping = rng.normal(size=n) * 3, rng.random(n), rng.random(n)
    G = rng.normal(size=(n + 2, n))  # a mimic-like coupling: ∂R/∂q̇ = Gᵀ diag(c) G, full
    diagonal = friction / np.cosh(v) ** 2 + damping
    for slope in (np.diag(diagonal), G.T @ (damping[0] * G), diagonal[None, :]):
        for given_m in (M_inv, upper):
            F = np.full((3 * n, 3 * n), np.nan)
            kernels.transition_into(F, given_m, dq, dv, slope)
            full = np.diag(slope[0]) if slope.shape[0] == 1 else slope  # (1, n): diagonal
            want = np.zeros((3 * n, 3 * n))
            want[:n, n : 2 * n] = np.eye(n)
            want[n : 2 * n, :n] = dq
            want[n : 2 * n, n : 2 * n] = dv - M_inv @ full
            want[n : 2 * n, 2 * n :] = M_inv
            np.testing.assert_allclose(F, want, rtol=1e-14, atol=1e-13 * np.abs(want).max())
    J = rng.normal(size=(3, n))
    e = np.array([-0.3, 0.0, 1.0])
    k = 4e4
    before = F.copy()
    kernels.add_contact_stiffness_into(F, J, e, -k)
    stiffness = -k * np.outer(J.T @ e, J[2])  # ∂(Jᵀ f)/∂q with f = k·pen·e, pen = h − z
    before[n : 2 * n, :n] += M_inv @ stiffness
    np.testing.assert_allclose(F, before, rtol=1e-12, atol=1e-9)


def test_process_noise_takes_one_bias_for_all_joints():
    """process_noise with a scalar σ_d equals it with σ_d repeated per joint."""
    from estimators.model import process_noise

    M_inv = np.array([[2.0, 0.1, 0.0], [0.1, 1.0, 0.2], [0.0, 0.2, 3.0]])
    white = np.array([1.0, 2.0, 3.0])
    one = process_noise(M_inv, T, white, 40.0, 1.0)
    each = process_noise(M_inv, T, white, np.full(3, 40.0), 1.0)
    np.testing.assert_array_equal(one, each)
    np.testing.assert_allclose(np.diag(one)[6:], 40.0**2 * T)


def test_position_update_leaves_a_non_finite_covariance_to_the_general_path():
    """A NaN anywhere in P[:n, :] (or in y) writes nothing and returns False."""
    rng, _, P = _case(3, 3)
    z = rng.normal(size=9)
    y = z[:3] + 1e-6
    for i, j in ((0, 5), (2, 8), (1, 1)):
        bad = P.copy()
        bad[i, j] = np.nan
        K = np.full((9, 3), 7.0)
        got = z.copy()
        joints, r = np.arange(3), np.full(3, 1e-8)
        assert not kernels.position_update(bad, got, joints, y, r, 25.0, K, np.empty((3, 3)))
        np.testing.assert_array_equal(got, z)
        assert np.all(K == 7.0)
    nan_y = y.copy()
    nan_y[1] = np.nan
    r = np.full(3, 1e-8)
    assert not kernels.position_update(P, z.copy(), joints, nan_y, r, 25.0, K, np.empty((3, 3)))
