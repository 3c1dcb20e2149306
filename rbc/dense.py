"""Compiled small dense algebra shared by the controllers' and the estimators' kernels.

Imported only by compiled modules (it loads Numba; :mod:`rbc`'s package does not import
it). Signatures as :mod:`rbc.jit`'s: any layout, inputs read-only.
"""

from __future__ import annotations

import numba
import numpy as np

from rbc.jit import F8, IN_MATRIX, MATRIX, jit

__all__ = ["add_symmetrised_into"]


@jit(numba.void(MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, F8))
def add_symmetrised_into(
    out: np.ndarray, base: np.ndarray, X: np.ndarray, Y: np.ndarray, sign: float
) -> None:
    """Write base + sign · ½ (X Y + (X Y)ᵀ) into ``out``, exactly symmetric; X (m, p), Y (p, m).

    Each pair (i, j), (j, i) is written once from the same two sums; ``out`` may be ``base``
    only if X and Y do not read it. With Y = Xᵀ, base 0 and sign 1 it is the Gram matrix
    X Xᵀ (the two sums are then equal: ½ (s + s) = s exactly).
    """
    m, p = X.shape
    for i in range(m):
        for j in range(i, m):
            s = 0.0
            t = 0.0
            for k in range(p):
                s += X[i, k] * Y[k, j]
                t += X[j, k] * Y[k, i]
            value = base[i, j] + sign * (0.5 * (s + t))
            out[i, j] = value
            out[j, i] = value
