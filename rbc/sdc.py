"""The state-dependent coefficient (SDC) pair of equation (7), written once.

    ẋ = A(x) x + B(x) u,   A = [[0, I], [0, −M⁻¹C]],   B = [[0], [M⁻¹]],

for x = (q, q̇) of n joints. :func:`sdc_pair` builds it from M⁻¹ and C for one state or a
stack of states (leading axes), into reusable buffers (:func:`sdc_buffers`) when a loop
asks for it every tick; the SDRE laws, the batched laws, the LQR and the SDRE filter all
take it from here.
"""

from __future__ import annotations

import numpy as np

__all__ = ["sdc_buffers", "sdc_from_terms", "sdc_pair"]


def sdc_buffers(n: int, lead: tuple[int, ...] = ()) -> tuple[np.ndarray, np.ndarray]:
    """Zeroed A (..., 2n, 2n) with its constant identity block, and zeroed B (..., 2n, n)."""
    A = np.zeros((*lead, 2 * n, 2 * n))
    A[..., :n, n:] = np.eye(n)
    return A, np.zeros((*lead, 2 * n, n))


def sdc_pair(
    M_inv: np.ndarray, C: np.ndarray, out: tuple[np.ndarray, np.ndarray] | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """A, B of equation (7) from M⁻¹ and C, each (n, n) or stacks (..., n, n).

    Args:
        M_inv: Inverse mass matrix (or matrices).
        C: Coriolis matrix (or matrices), same shape.
        out: Buffers from :func:`sdc_buffers` of the matching shape to write into (only
            their M⁻¹-dependent blocks are written), or None for new arrays.

    Returns:
        A of shape (..., 2n, 2n) and B of shape (..., 2n, n) (``out`` when given).
    """
    n = M_inv.shape[-1]
    A, B = sdc_buffers(n, M_inv.shape[:-2]) if out is None else out
    np.matmul(-M_inv, C, out=A[..., n:, n:])
    B[..., n:, :] = M_inv
    return A, B


def sdc_from_terms(M: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """SDC pair (A, B) of equation (7) from a mass matrix and a Coriolis matrix.

    Args:
        M: Mass matrix, shape (n, n).
        C: Coriolis matrix, shape (n, n).

    Returns:
        A of shape (2n, 2n) and B of shape (2n, n).
    """
    return sdc_pair(np.linalg.inv(M), C)
