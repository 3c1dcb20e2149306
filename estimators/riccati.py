"""The SDRE filter's algebraic Riccati equation, compiled: the structure-preserving doubling.

:class:`estimators.sdre.SdreFilter` re-solves the discrete filter Riccati equation at its
estimate every ``gain_hold`` ticks. scipy's ``solve_discrete_are`` (a generalized Schur
decomposition, with its argument checks) takes about a millisecond for the leg's 9 states:
a whole tick of the real-time loop. :func:`solve_dare_into` solves the same equation by the
structure-preserving doubling algorithm (SDA; Chu, Fan & Lin, Linear Algebra Appl. 396,
2005) in one compiled call of a few tens of microseconds:

    X = Aᵀ X A − Aᵀ X B (R + Bᵀ X B)⁻¹ Bᵀ X A + Q  =  Aᵀ X (I + G X)⁻¹ A + Q,  G = B R⁻¹ Bᵀ,

iterated as A₀ = A, G₀ = G, H₀ = Q and, with W = I + G_k H_k,

    A_{k+1} = A_k W⁻¹ A_k,  G_{k+1} = G_k + A_k W⁻¹ G_k A_kᵀ,  H_{k+1} = H_k + A_kᵀ H_k W⁻¹ A_k,

H_k → X quadratically (the error shrinks as ρ^(2^k), ρ the spectral radius of the closed
loop) when (A, B) is stabilizable and (A, Q) detectable — the conditions of scipy's solver.
It stops when H changes by less than :data:`TOLERANCE` of its size, or after
:data:`MAX_ITERATIONS` (the return value says which).

:func:`filter_prior_into` is the whole solve of the SDRE filter in one call: the SDC pair
from M and C, Φ = I + A T, Q by the rules of :mod:`estimators.model`
(:func:`estimators.kernels.process_noise_into`), the scaling, the doubling and the unscaling.
"""

from __future__ import annotations

import numba
import numpy as np

from estimators.kernels import process_noise_into
from rbc.jit import F8, IN_MATRIX, IN_VECTOR, MATRIX, jit

#: Relative change of H (Frobenius norm) at which the doubling has converged.
TOLERANCE = 1e-13

#: Most doubling steps: ρ^(2^60) is zero for any ρ < 1 the filter can have.
MAX_ITERATIONS = 60


@jit(numba.int64(MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, F8, numba.int64))
def solve_dare_into(
    X: np.ndarray, A: np.ndarray, G: np.ndarray, Q: np.ndarray, tol: float, max_iter: int
) -> int:
    """X of the module docstring's equation (symmetric, (m, m)), written into ``X``.

    Args:
        X: Output, (m, m).
        A: State matrix, (m, m).
        G: B R⁻¹ Bᵀ, symmetric positive semidefinite, (m, m).
        Q: State weight, symmetric positive semidefinite, (m, m).
        tol: Relative change of H at which to stop.
        max_iter: Most doubling steps.

    Returns:
        The doubling steps taken, or −1 when it had not converged after ``max_iter`` (X is
        then the last iterate) or an iterate was not finite.
    """
    m = A.shape[0]
    Ak = A.copy()
    Gk = G.copy()
    Hk = Q.copy()
    eye = np.eye(m)
    rhs = np.empty((m, 2 * m))
    for k in range(max_iter):
        W = eye + Gk @ Hk
        rhs[:, :m] = Ak
        rhs[:, m:] = Gk
        S = np.linalg.solve(W, rhs)  # W⁻¹ [A_k, G_k]: one factorisation
        WA = np.ascontiguousarray(S[:, :m])
        WG = np.ascontiguousarray(S[:, m:])
        AkT = np.ascontiguousarray(Ak.T)
        H_new = Hk + AkT @ (Hk @ WA)
        G_new = Gk + Ak @ (WG @ AkT)
        Ak = Ak @ WA
        change = 0.0
        size = 0.0
        for i in range(m):
            for j in range(m):
                h = 0.5 * (H_new[i, j] + H_new[j, i])
                d = h - Hk[i, j]
                change += d * d
                size += h * h
                X[i, j] = h
        if not np.isfinite(size):
            return -1
        for i in range(m):
            for j in range(m):
                Hk[i, j] = X[i, j]
                Gk[i, j] = 0.5 * (G_new[i, j] + G_new[j, i])
        if change <= tol * tol * size:
            return k + 1
    return -1


@jit(numba.int64(MATRIX, IN_MATRIX, IN_MATRIX, F8, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def filter_prior_into(
    P: np.ndarray,
    M: np.ndarray,
    C: np.ndarray,
    T: float,
    white: np.ndarray,
    bias_var: np.ndarray,
    scale: np.ndarray,
    gain: np.ndarray,
) -> int:
    """The SDRE filter's a-priori P (3n, 3n) at a state, written into ``P``.

    The filter DARE P = Φ P Φᵀ − Φ P Hᵀ (H P Hᵀ + R)⁻¹ H P Φᵀ + Q of
    :mod:`estimators.sdre` for z = (q, q̇, d): A = [[0, I, 0], [0, −M⁻¹C, M⁻¹], [0, 0, 0]],
    Φ = I + A T, solved on the problem scaled by D = ``scale`` (P = D P_s D) as
    :func:`solve_dare_into` with A ← (D⁻¹ Φ D)ᵀ, G = D Hᵀ R⁻¹ H D = diag(``gain``) (each
    measured state i: D_i² / r_i; 0 for the others) and Q ← D⁻¹ Q D⁻¹.

    Args:
        P: Output, (3n, 3n).
        M: Mass matrix at the state, (n, n).
        C: Coriolis matrix at the state, (n, n).
        T: Tick [s].
        white: σ_w per joint [N or N m], (n,).
        bias_var: Variance of d's random walk per tick, (n,).
        scale: D, (3n,).
        gain: diag(G) of the scaled problem, (3n,).

    Returns:
        As :func:`solve_dare_into`: the doubling steps, or −1 (P is then not the solution).
    """
    n = M.shape[0]
    m = 3 * n
    M_inv = np.linalg.inv(np.ascontiguousarray(M))
    MC = M_inv @ np.ascontiguousarray(C)
    Phi = np.eye(m)
    for i in range(n):
        Phi[i, n + i] = T
        for j in range(n):
            Phi[n + i, n + j] -= T * MC[i, j]
            Phi[n + i, 2 * n + j] = T * M_inv[i, j]
    Q = np.empty((m, m))
    process_noise_into(Q, M_inv, T, white, bias_var)
    A_s = np.empty((m, m))
    G = np.zeros((m, m))
    for i in range(m):
        G[i, i] = gain[i]
        for j in range(m):
            A_s[j, i] = Phi[i, j] * scale[j] / scale[i]  # (D⁻¹ Φ D)ᵀ
            Q[i, j] /= scale[i] * scale[j]
    steps = solve_dare_into(P, A_s, G, Q, TOLERANCE, MAX_ITERATIONS)
    for i in range(m):
        for j in range(m):
            P[i, j] *= scale[i] * scale[j]
    return steps
