"""PD-type SDRE, equations (14)–(19), with the symmetrised gains (17)–(18).

Combined with :class:`~controllers.sliding_mode.SlidingMode` it is the robust
PD-SDRE of (22); with :class:`~controllers.ilc.IterativeLearning` as well, the
final law (26): u = −K_SP e − K_SD ė − K_d sat(Φ⁻¹s) + H^i(t) + u_add.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from scipy.linalg import lapack

from controllers.sdre import ColdRiccatiGain, RiccatiController
from rbc.jit import F8, IN_MATRIX, IN_STACK, MATRIX, STACK, jit


def spectral_norm(P: np.ndarray) -> np.ndarray | float:
    """‖P‖₂, the largest singular value, as sqrt(λ_max(P Pᵀ)).

    Exact up to rounding (relative error of order machine epsilon for the largest
    singular value); for a single matrix LAPACK's dsyev, about five times cheaper than an
    SVD for 3 × 3.

    Args:
        P: Square matrix, shape (n, n), or a stack (..., n, n).

    Returns:
        A float, or shape (...) for a stack.
    """
    return norm_from_gram(P @ P.swapaxes(-1, -2))


def norm_from_gram(gram: np.ndarray) -> np.ndarray | float:
    """sqrt(λ_max) of symmetric positive semi-definite Gram matrices P Pᵀ, (n, n) or (..., n, n)."""
    if gram.ndim > 2:
        return np.sqrt(np.maximum(np.linalg.eigvalsh(gram)[..., -1], 0.0))
    w, _, info = lapack.dsyev(gram, compute_v=0)
    if info != 0:  # pragma: no cover - dsyev does not fail on finite symmetric input
        return float(np.linalg.svd(gram, compute_uv=False)[0]) ** 0.5
    return math.sqrt(max(float(w[-1]), 0.0))


@jit(numba.types.UniTuple(MATRIX, 2)(IN_MATRIX, IN_MATRIX, F8))
def _isotropic_gains(K, M_inv, r):  # pragma: no cover - compiled (tested via pd_gains)
    """(17)–(18) with R⁻¹ = r I for one state: Gram matrices give gains and norms.

    With P = K12 M⁻¹ and D = K22 M⁻¹ (K22 symmetric): K_SP = r P Pᵀ / ‖P‖₂ and
    K_SD = r D Dᵀ / ‖D‖₂, ‖·‖₂ = sqrt(λ_max) of the Gram matrix; each Gram entry is
    computed once, so the gains are exactly symmetric.
    """
    n = M_inv.shape[0]
    gains = np.empty((2, n, n))
    for block in range(2):
        X = np.empty((n, n))
        for i in range(n):  # rows i of K[block n + i, n:] @ M_inv
            for j in range(n):
                s = 0.0
                for k in range(n):
                    s += K[block * n + i, n + k] * M_inv[k, j]
                X[i, j] = s
        G = gains[block]
        for i in range(n):
            for j in range(i, n):
                s = 0.0
                for k in range(n):
                    s += X[i, k] * X[j, k]
                G[i, j] = s
                G[j, i] = s
        norm = math.sqrt(max(np.linalg.eigvalsh(G)[-1], 0.0))
        scale = r / norm
        for i in range(n):
            for j in range(n):
                G[i, j] *= scale
    return gains[0], gains[1]


@jit(numba.types.UniTuple(STACK, 2)(IN_STACK, IN_STACK, F8))
def _isotropic_gains_stack(K, M_inv, r):  # pragma: no cover - compiled
    """:func:`_isotropic_gains` for each member of stacks K (B, 2n, 2n), M_inv (B, n, n)."""
    nb, n = M_inv.shape[0], M_inv.shape[1]
    K_SP = np.empty((nb, n, n))
    K_SD = np.empty((nb, n, n))
    for b in range(nb):
        K_SP[b], K_SD[b] = _isotropic_gains(K[b], M_inv[b], r)
    return K_SP, K_SD


def pd_gains(K: np.ndarray, M_inv: np.ndarray, R_inv) -> tuple[np.ndarray, np.ndarray]:
    """K_SP and K_SD of equations (17)–(18) from the Riccati solution.

    One implementation for a single state and for a batch (leading axes).

    Args:
        K: CARE solution, shape (2n, 2n) or (..., 2n, 2n), blocks [[K11, K12], [K12ᵀ, K22]].
        M_inv: Inverse mass matrix, shape (n, n) or (..., n, n).
        R_inv: Inverse input weight, shape (n, n), or a Python float r when R⁻¹ = r I (then the
            Gram matrices give both the gains and the norms, compiled:
            :func:`_isotropic_gains`).

    Returns:
        K_SP = K12 M⁻¹R⁻¹M⁻¹K12ᵀ / ‖K12 M⁻¹‖₂ and
        K_SD = K22ᵀ M⁻¹R⁻¹M⁻¹K22 / ‖K22 M⁻¹‖₂, each shape (n, n) (or (..., n, n)),
        exactly symmetric, positive semi-definite (definite when K12, K22 have full rank).
        The 2-norms are sqrt(λ_max) of the Gram matrices (see :func:`spectral_norm`).
    """
    if isinstance(R_inv, float):  # compiled (one state, or a loop over a stack)
        if K.ndim == 2 and M_inv.ndim == 2:
            return _isotropic_gains(K, M_inv, R_inv)
        lead = np.broadcast_shapes(K.shape[:-2], M_inv.shape[:-2])
        m, n = K.shape[-1], M_inv.shape[-1]
        Ks = np.broadcast_to(K, (*lead, m, m)).reshape(-1, m, m)
        Ms = np.broadcast_to(M_inv, (*lead, n, n)).reshape(-1, n, n)
        K_SP, K_SD = _isotropic_gains_stack(Ks, Ms, R_inv)
        return K_SP.reshape(*lead, n, n), K_SD.reshape(*lead, n, n)
    n = M_inv.shape[-1]
    stacked = K[..., n:] @ M_inv  # [K12 M⁻¹; K22 M⁻¹] = [P; D] (K22 symmetric), (..., 2n, n)
    stacked_t = stacked.swapaxes(-1, -2)
    gains = []
    for X, Xt in (
        (stacked[..., :n, :], stacked_t[..., :n]),
        (stacked[..., n:, :], stacked_t[..., n:]),
    ):
        norm = norm_from_gram(X @ Xt)
        G = X @ R_inv @ Xt / (norm[..., None, None] if X.ndim > 2 else norm)
        gains.append(0.5 * (G + G.swapaxes(-1, -2)))
    return gains[0], gains[1]


def matvec(A: np.ndarray, x: np.ndarray) -> np.ndarray:
    """A x for one matrix (n, n) and vector (n,), or for stacks (B, n, n) and (B, n)."""
    if x.ndim == 1:
        return A @ x
    return (A @ x[..., None])[..., 0]


class PdSdre(RiccatiController):
    """PD-SDRE control, equation (19): u = −K_SP(x) e − K_SD(x) ė (+ SMC, ILC, u_add).

    The arguments are those of :class:`~controllers.sdre.RiccatiController`: with the
    sliding mode (20)–(22) it is the robust PD-SDRE of (22), with the ILC feedforward
    H(t) of (23)–(27) as well the final law (26). Holding the gains for k ticks
    (``gain_hold``) divides the Riccati work by k at an accuracy cost (see
    ``tests/test_fast_paths.py`` for its size on the leg).
    """

    def __init__(self, robot, Q, R, **kwargs) -> None:
        super().__init__(robot, Q, R, **kwargs)
        R_inv = self.gain.R_inv
        diag = float(R_inv[0, 0])
        isotropic = np.array_equal(R_inv, diag * np.eye(robot.n))
        self._r_inv = diag if isotropic else R_inv  # a float selects the cheaper form

    def gains(self, M_inv: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K_SP, K_SD at a state, each (n, n) (or (B, n, n) for a batch)."""
        return pd_gains(K, M_inv, self._r_inv)

    def feedback(self, e, e_dot, M_inv, K):
        """−K_SP e − K_SD ė, shape (n,) (or (B, n))."""
        K_SP, K_SD = self.cached(M_inv, K, self.gains)
        if e.ndim == 1:
            return -(K_SP @ e + K_SD @ e_dot)
        return -(matvec(K_SP, e) + matvec(K_SD, e_dot))


class SlowPdSdre(PdSdre):
    """The slow reference path of :class:`PdSdre`, to check or time the fast one.

    Per tick: a cold CARE solve (scaled scipy + Newton polish, :class:`ColdRiccatiGain`),
    M⁻¹ by ``numpy.linalg.inv`` and the 2-norms of (17)–(18) by SVD. Same arguments as
    :class:`PdSdre`; about ten times slower.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.gain = ColdRiccatiGain(self.robot.n, self.gain.Q, self.gain.R)

    def inverse(self, M):
        """M⁻¹ by numpy."""
        return np.linalg.inv(M)

    def gains(self, M_inv, K):
        """(17)–(18) with SVD 2-norms, as first written."""
        n = self.robot.n
        R_inv = self.gain.R_inv
        P, D = K[:n, n:] @ M_inv, K[n:, n:].T @ M_inv
        K_SP = P @ R_inv @ P.T / np.linalg.svd(P, compute_uv=False)[0]
        K_SD = D @ R_inv @ D.T / np.linalg.svd(D, compute_uv=False)[0]
        return 0.5 * (K_SP + K_SP.T), 0.5 * (K_SD + K_SD.T)
