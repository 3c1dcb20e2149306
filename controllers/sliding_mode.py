"""Robust sliding-mode term of equations (20)–(22) with a saturation boundary layer."""

from __future__ import annotations

import numba
import numpy as np

from rbc.jit import IN_VECTOR, VECTOR, jit
from rbc.validation import positive_per_joint


@jit(numba.void(VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def sliding_term_into(out, e, e_dot, gamma, phi, neg_k_d):  # pragma: no cover - compiled
    """u_SMC = −K_d sat(Φ⁻¹ (ė + Γ e)) of one state, (n,), written into ``out``.

    The operations of numpy's elementwise form (:meth:`SlidingMode.term` on a batch), in
    its order: the same numbers, bit for bit; a NaN stays NaN through the saturation.

    Args:
        out: Output, (n,) [N or N m].
        e: q − r, (n,).
        e_dot: q̇ − ṙ, (n,).
        gamma: Γ's diagonal, (n,) [1/s].
        phi: Φ's diagonal, (n,).
        neg_k_d: −K_d's diagonal, (n,).
    """
    for i in range(e.shape[0]):
        ratio = (e_dot[i] + gamma[i] * e[i]) / phi[i]
        if ratio > 1.0:
            ratio = 1.0
        if ratio < -1.0:
            ratio = -1.0
        out[i] = ratio * neg_k_d[i]


class SlidingMode:
    """u_SMC = −K_d sat(Φ⁻¹ s) with the sliding surface s = ė + Γ e.

    Args:
        n: Number of joints.
        gamma: Diagonal of Γ [1/s], scalar or shape (n,).
        k_d: Diagonal of K_d [N or N m], scalar or shape (n,).
        phi: Boundary-layer widths φ_i of Φ [m/s or rad/s], scalar or shape (n,).

    Attributes:
        neg_k_d: −K_d's diagonal, shape (n,) (the compiled term's operand).
    """

    def __init__(self, n: int, gamma, k_d, phi) -> None:
        self.gamma = positive_per_joint("gamma (Γ)", gamma, n)
        self.k_d = positive_per_joint("k_d (K_d)", k_d, n)
        self.phi = positive_per_joint("phi (Φ)", phi, n)
        self.neg_k_d = -self.k_d

    def surface(self, e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
        """The sliding surface s = ė + Γ e, shape (n,)."""
        return e_dot + self.gamma * e

    def term(self, e: np.ndarray, e_dot: np.ndarray) -> np.ndarray:
        """u_SMC = −K_d sat(Φ⁻¹ s), shape (n,) (or (B, n)) [N or N m]; e = q − r, ė = q̇ − ṙ.

        One state by :func:`sliding_term_into` (compiled), a batch by numpy: the same
        operations.
        """
        if e.ndim == 1:
            out = np.empty(e.shape[0])
            sliding_term_into(out, e, e_dot, self.gamma, self.phi, self.neg_k_d)
            return out
        ratio = self.surface(e, e_dot) / self.phi  # Φ⁻¹ s, shape (B, n)
        np.minimum(ratio, 1.0, out=ratio)  # sat(·) = clip to [−1, 1], in place
        np.maximum(ratio, -1.0, out=ratio)
        ratio *= self.neg_k_d
        return ratio
