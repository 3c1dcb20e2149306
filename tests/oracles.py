"""Numpy references of compiled production kernels: the oracles the tests compare with.

Production has one implementation of each formula (compiled where the tick needs it); the
textbook numpy form of it lives here, for the tests (and the benchmarks) only.
"""

from __future__ import annotations

import numpy as np

from controllers.pd_sdre import PdSdre
from controllers.sdre import ColdRiccatiGain


def pd_gains_reference(
    K: np.ndarray, M_inv: np.ndarray, R_inv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(17)–(18) as first written: P = K12 M⁻¹, D = K22 M⁻¹, 2-norms by SVD, symmetrised.

    Args:
        K: CARE solution, (2n, 2n).
        M_inv: Inverse mass matrix, (n, n).
        R_inv: Inverse input weight, (n, n).

    Returns:
        K_SP = P R⁻¹ Pᵀ / ‖P‖₂ and K_SD = D R⁻¹ Dᵀ / ‖D‖₂, each (n, n).
    """
    n = M_inv.shape[0]
    P, D = K[:n, n:] @ M_inv, K[n:, n:].T @ M_inv
    K_SP = P @ R_inv @ P.T / np.linalg.svd(P, compute_uv=False)[0]
    K_SD = D @ R_inv @ D.T / np.linalg.svd(D, compute_uv=False)[0]
    return 0.5 * (K_SP + K_SP.T), 0.5 * (K_SD + K_SD.T)


class SlowPdSdre(PdSdre):
    """The slow reference path of :class:`~controllers.pd_sdre.PdSdre`, to check or time it.

    Per tick: a cold CARE solve (scaled scipy + Newton polish,
    :class:`~controllers.sdre.ColdRiccatiGain`), M⁻¹ by ``numpy.linalg.inv`` and the gains
    (17)–(18) by :func:`pd_gains_reference` (SVD 2-norms). Same arguments as
    :class:`~controllers.pd_sdre.PdSdre`; about ten times slower.
    """

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self.gain = ColdRiccatiGain(self.robot.n, self.gain.Q, self.gain.R)

    def inverse(self, M):
        """M⁻¹ by numpy."""
        return np.linalg.inv(M)

    def gains(self, M_inv, K):
        """(17)–(18) by :func:`pd_gains_reference`."""
        return pd_gains_reference(K, M_inv, self.gain.R_inv)


def friction_slope_reference(
    v: np.ndarray, friction: np.ndarray, damping: np.ndarray
) -> np.ndarray:
    """dR/dq̇ = f / cosh²(q̇) + b per joint, shape (n,): :func:`rbc.dynamics.friction_slope_into`."""
    return np.asarray(friction) / np.cosh(v) ** 2 + np.asarray(damping)


def kalman_update_reference(
    P: np.ndarray, z: np.ndarray, index: np.ndarray, y: np.ndarray, r: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The textbook Kalman update with an explicit H selecting ``index`` (m,).

    Args:
        P: Prior covariance (N, N).
        z: Prior state (N,).
        index: Measured components (m,).
        y: Measurements (m,).
        r: Their variances (m,).

    Returns:
        K = P Hᵀ (H P Hᵀ + diag r)⁻¹ (N, m), z + K (y − H z) (N,) and the symmetrised
        (I − K H) P (N, N).
    """
    H = np.eye(z.size)[index]
    K = P @ H.T @ np.linalg.inv(H @ P @ H.T + np.diag(r))
    post = (np.eye(z.size) - K @ H) @ P
    return K, z + K @ (y - H @ z), 0.5 * (post + post.T)
