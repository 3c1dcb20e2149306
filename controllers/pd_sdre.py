"""PD-type SDRE, equations (14)–(19), with the symmetrised gains (17)–(18).

Combined with :class:`~controllers.sliding_mode.SlidingMode` it is the robust
PD-SDRE of (22); with :class:`~controllers.ilc.IterativeLearning` as well, the
final law (26): u = −K_SP e − K_SD ė − K_d sat(Φ⁻¹s) + H^i(t) + u_add.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from controllers.sdre import RiccatiController, linear_feedback_into
from rbc.dense import add_symmetrised_into
from rbc.jit import F8, IN_MATRIX, IN_STACK, MATRIX, STACK, jit

#: The R⁻¹ argument of the kernels when R⁻¹ = r I (the scalar r is passed instead).
_ISOTROPIC = np.empty((0, 0))


@jit(numba.types.UniTuple(MATRIX, 2)(IN_MATRIX, IN_MATRIX, IN_MATRIX, F8))
def pd_gains_into(K, M_inv, R_inv, r):  # pragma: no cover - compiled (tested via pd_gains)
    """(17)–(18) for one state: K_SP, K_SD, each (n, n), exactly symmetric.

    With P = K12 M⁻¹ and D = K22 M⁻¹ (K22 symmetric): K_SP = P R⁻¹ Pᵀ / ‖P‖₂ and
    K_SD = D R⁻¹ Dᵀ / ‖D‖₂, ‖X‖₂ = sqrt(λ_max(X Xᵀ)) (the Gram matrix, each entry computed
    once). R⁻¹ is ``R_inv`` (n, n), or r I when ``R_inv`` is empty (0, 0): then the gain is
    r X Xᵀ / ‖X‖₂, the Gram matrix scaled. Off-diagonal pairs are written once from the
    same sums (the general form averages the two products of X R⁻¹ Xᵀ).
    """
    n = M_inv.shape[0]
    isotropic = R_inv.shape[0] == 0
    gains = np.empty((2, n, n))
    zero = np.zeros((n, n))
    X = np.empty((n, n))
    Y = np.empty((n, n))
    for block in range(2):
        for i in range(n):  # rows i of K[block n + i, n:] @ M_inv
            for j in range(n):
                s = 0.0
                for k in range(n):
                    s += K[block * n + i, n + k] * M_inv[k, j]
                X[i, j] = s
        G = gains[block]
        add_symmetrised_into(G, zero, X, X.T, 1.0)  # the Gram matrix X Xᵀ
        norm = math.sqrt(max(np.linalg.eigvalsh(G)[-1], 0.0))
        if isotropic:
            scale = r / norm
            for i in range(n):
                for j in range(n):
                    G[i, j] *= scale
            continue
        for i in range(n):  # Y = X R⁻¹
            for j in range(n):
                s = 0.0
                for k in range(n):
                    s += X[i, k] * R_inv[k, j]
                Y[i, j] = s
        add_symmetrised_into(G, zero, Y, X.T, 1.0)  # X R⁻¹ Xᵀ, symmetrised
        for i in range(n):
            for j in range(n):
                G[i, j] /= norm
    return gains[0], gains[1]


@jit(numba.types.UniTuple(STACK, 2)(IN_STACK, IN_STACK, IN_MATRIX, F8))
def pd_gains_stack(K, M_inv, R_inv, r):  # pragma: no cover - compiled
    """:func:`pd_gains_into` for each member of stacks K (B, 2n, 2n), M_inv (B, n, n)."""
    nb, n = M_inv.shape[0], M_inv.shape[1]
    K_SP = np.empty((nb, n, n))
    K_SD = np.empty((nb, n, n))
    for b in range(nb):
        K_SP[b], K_SD[b] = pd_gains_into(K[b], M_inv[b], R_inv, r)
    return K_SP, K_SD


def pd_gains(K: np.ndarray, M_inv: np.ndarray, R_inv) -> tuple[np.ndarray, np.ndarray]:
    """K_SP and K_SD of equations (17)–(18) from the Riccati solution (compiled).

    One implementation for a single state and for a batch (leading axes).

    Args:
        K: CARE solution, shape (2n, 2n) or (..., 2n, 2n), blocks [[K11, K12], [K12ᵀ, K22]].
        M_inv: Inverse mass matrix, shape (n, n) or (..., n, n).
        R_inv: Inverse input weight, shape (n, n), or a Python float r when R⁻¹ = r I (the
            Gram matrices then give both the gains and the norms).

    Returns:
        K_SP = K12 M⁻¹R⁻¹M⁻¹K12ᵀ / ‖K12 M⁻¹‖₂ and
        K_SD = K22ᵀ M⁻¹R⁻¹M⁻¹K22 / ‖K22 M⁻¹‖₂, each shape (n, n) (or (..., n, n)),
        exactly symmetric, positive semi-definite (definite when K12, K22 have full rank).
        The 2-norms are sqrt(λ_max) of the Gram matrices (:func:`pd_gains_into`).
    """
    if isinstance(R_inv, float):
        R, r = _ISOTROPIC, R_inv
    else:
        R, r = np.ascontiguousarray(R_inv, dtype=float), 0.0
    if K.ndim == 2 and M_inv.ndim == 2:
        return pd_gains_into(K, M_inv, R, r)
    lead = np.broadcast_shapes(K.shape[:-2], M_inv.shape[:-2])
    m, n = K.shape[-1], M_inv.shape[-1]
    Ks = np.broadcast_to(K, (*lead, m, m)).reshape(-1, m, m)
    Ms = np.broadcast_to(M_inv, (*lead, n, n)).reshape(-1, n, n)
    K_SP, K_SD = pd_gains_stack(Ks, Ms, R, r)
    return K_SP.reshape(*lead, n, n), K_SD.reshape(*lead, n, n)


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
    ``tests/controllers/test_fast_paths.py`` for its size on the leg).
    """

    def __init__(self, robot, Q, R, **kwargs) -> None:
        super().__init__(robot, Q, R, **kwargs)
        R_inv = self.gain.R_inv
        diag = float(R_inv[0, 0])
        isotropic = np.array_equal(R_inv, diag * np.eye(robot.n))
        self._r_inv = diag if isotropic else R_inv  # a float selects the cheaper form

    linear_feedback = True

    def gains(self, M_inv: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K_SP, K_SD at a state, each (n, n) (or (B, n, n) for a batch)."""
        return pd_gains(K, M_inv, self._r_inv)

    def feedback(self, e, e_dot, M_inv, K):
        """−K_SP e − K_SD ė, shape (n,) (compiled: ``linear_feedback_into``) or (B, n)."""
        K_SP, K_SD = self.cached(M_inv, K, self.gains)
        if e.ndim == 1:
            out = np.empty(e.shape[0])
            linear_feedback_into(
                out, np.ascontiguousarray(e), np.ascontiguousarray(e_dot), K_SP, K_SD
            )
            return out
        return -(matvec(K_SP, e) + matvec(K_SD, e_dot))
