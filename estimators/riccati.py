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
"""

from __future__ import annotations

import numba
import numpy as np

from rbc.jit import F8, IN_MATRIX, MATRIX, jit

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
