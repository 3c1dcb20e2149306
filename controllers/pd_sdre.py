"""PD-type SDRE, equations (14)–(19), with the symmetrised gains (17)–(18).

Combined with :class:`~controllers.sliding_mode.SlidingMode` it is the robust
PD-SDRE of (22); with :class:`~controllers.ilc.IterativeLearning` as well, the
final law (26): u = −K_SP e − K_SD ė − K_d sat(Φ⁻¹s) + H^i(t) + u_add.
"""

from __future__ import annotations

import numpy as np

from controllers.sdre import _RiccatiController


def pd_gains(
    K: np.ndarray, M_inv: np.ndarray, R_inv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """K_SP and K_SD of equations (17)–(18) from the Riccati solution.

    Args:
        K: CARE solution, shape (2n, 2n), blocks [[K11, K12], [K12ᵀ, K22]].
        M_inv: Inverse mass matrix, shape (n, n).
        R_inv: Inverse input weight, shape (n, n).

    Returns:
        K_SP = K12 M⁻¹R⁻¹M⁻¹K12ᵀ / ‖K12 M⁻¹‖₂ and
        K_SD = K22ᵀ M⁻¹R⁻¹M⁻¹K22 / ‖K22 M⁻¹‖₂, each shape (n, n), symmetric
        positive semi-definite (definite when K12, K22 have full rank).
    """
    n = M_inv.shape[0]
    P = K[:n, n:] @ M_inv  # K12 M⁻¹, (n, n)
    D = K[n:, n:].T @ M_inv  # K22ᵀ M⁻¹ = (M⁻¹ K22)ᵀ, (n, n)
    # ‖·‖₂ is the largest singular value; K22 is symmetric, so ‖K22 M⁻¹‖₂ = ‖D‖₂
    K_SP = P @ R_inv @ P.T / np.linalg.svd(P, compute_uv=False)[0]
    K_SD = D @ R_inv @ D.T / np.linalg.svd(D, compute_uv=False)[0]
    return 0.5 * (K_SP + K_SP.T), 0.5 * (K_SD + K_SD.T)


class PdSdre(_RiccatiController):
    """PD-SDRE control, equation (19): u = −K_SP(x) e − K_SD(x) ė (+ SMC, ILC, u_add).

    Args:
        robot: The controller's model.
        Q: State weight (2n, 2n) or its diagonal; Table 2 for the leg.
        R: Input weight (n, n), diagonal or scalar.
        contact: The modelled contact for T_e in u_add, or ``None``.
        sliding_mode: Optional robust term (20)–(22).
        learning: Optional ILC feedforward H(t), (23)–(27).
        effort_limit: Saturation limits (n,); default the URDF's.
    """

    def gains(self, M_inv: np.ndarray, K: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """K_SP, K_SD at a state, each (n, n)."""
        return pd_gains(K, M_inv, self.gain.R_inv)

    def feedback(self, e, e_dot, M_inv, K):
        """−K_SP e − K_SD ė, shape (n,)."""
        K_SP, K_SD = self.gains(M_inv, K)
        return -K_SP @ e - K_SD @ e_dot
