"""The CARE's inputs: checked arrays and what a solve needs of the weights Q, R.

:func:`validated_inputs` checks shapes, :func:`weights_of` computes once per distinct
(Q, R) the symmetric Q, the Cholesky factor of R, the norms and the direct methods'
scaling (:class:`Weights`, cached by value), and :func:`input_weight` forms
S = B R⁻¹ Bᵀ exactly symmetric.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.linalg import lapack

from rbc.exceptions import NonFiniteError, ParameterError, StateShapeError


def as_matrix(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    """Float64 C-contiguous array of the given shape, else StateShapeError."""
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise StateShapeError(name, shape, arr.shape)
    return arr


def symmetrised(X: np.ndarray) -> np.ndarray:
    """(X + Xᵀ) / 2, a new array."""
    X = X + X.T
    X *= 0.5
    return X


class Weights(NamedTuple):
    """What a solve needs from the weights Q, R, computed once per distinct (Q, R)."""

    Q: np.ndarray  # symmetric part of Q, (m, m)
    R: np.ndarray  # (k, k)
    u_inv: np.ndarray  # U⁻¹ for R = UᵀU, (k, k)
    u_diag: np.ndarray | None  # its diagonal (k,) when R is diagonal (then so is U⁻¹), else None
    q_norm: float  # ‖Q‖_F
    q_min: float  # λ_min(Q), for the stabilising certificate
    t: np.ndarray  # the direct methods' diagonal scaling, (m,)


_WEIGHTS_CACHE: dict[tuple, Weights] = {}


_WEIGHTS_CACHE: dict[tuple, Weights] = {}
_WEIGHTS_CACHE_SIZE = 8


def weights_of(Q: np.ndarray, R: np.ndarray) -> Weights:
    """The :class:`Weights` of (Q, R) (float64 arrays of checked shapes), cached by value.

    The SDRE loop calls :func:`controllers.riccati.solve_care` with the same weights at
    every tick; the cache (keyed by the arrays' bytes, so later changes of the caller's
    arrays cannot leak in) saves their symmetrisation, the Cholesky factor of R and the
    norms.

    Raises:
        ParameterError: If R is not positive definite.
        NonFiniteError: If Q or R holds NaN or Inf.
    """
    key = (Q.shape, R.shape, Q.tobytes(), R.tobytes())
    w = _WEIGHTS_CACHE.get(key)
    if w is None:
        check_finite(Q=Q, R=R)
        Qs = symmetrised(Q)
        u_inv = r_factor(R)
        diagonal = not np.any(R - np.diag(np.diag(R)))
        w = Weights(
            Qs,
            R.copy(),
            u_inv,
            np.diag(u_inv).copy() if diagonal else None,
            math.sqrt(np.vdot(Qs, Qs)),
            float(np.linalg.eigvalsh(Qs)[0]),
            state_scaling(Qs),
        )
        for arr in (w.Q, w.R, w.u_inv, w.u_diag, w.t):  # shared by every solve with them
            if arr is not None:
                arr.setflags(write=False)
        if len(_WEIGHTS_CACHE) >= _WEIGHTS_CACHE_SIZE:
            del _WEIGHTS_CACHE[next(iter(_WEIGHTS_CACHE))]  # the oldest entry
        _WEIGHTS_CACHE[key] = w
    return w


def validated_inputs(
    A: object, B: object, Q: object, R: object, X0: object | None
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, np.ndarray | None]:
    """Inputs as float arrays of consistent shapes; X0 symmetrised (Q, R as given).

    R is not symmetrised: LAPACK's Cholesky factorisation reads only its upper triangle.
    """
    A = np.ascontiguousarray(A, dtype=np.float64)
    if A.ndim != 2 or A.shape[0] != A.shape[1] or A.shape[0] == 0:
        raise StateShapeError("A", ("m", "m"), A.shape)
    m = A.shape[0]
    B = np.ascontiguousarray(B, dtype=np.float64)
    if B.ndim != 2 or B.shape[0] != m or B.shape[1] == 0:
        raise StateShapeError("B", (m, "k"), B.shape)
    k = B.shape[1]
    Q = as_matrix("Q", Q, (m, m))
    R = as_matrix("R", R, (k, k))
    if X0 is not None:
        X0 = symmetrised(as_matrix("X0", X0, (m, m)))
    return A, B, Q, R, X0


def check_finite(**arrays: np.ndarray | None) -> None:
    """NonFiniteError naming the first of ``arrays`` (by keyword) that holds NaN or Inf."""
    for name, arr in arrays.items():
        if arr is not None and not np.all(np.isfinite(arr)):
            raise NonFiniteError(name, "solve_care input")


def check_options(tol: float, max_iter: int) -> None:
    """ParameterError unless ``tol`` > 0 and ``max_iter`` ≥ 0."""
    if not tol > 0.0:
        raise ParameterError(f"tol must be > 0, got {tol!r}")
    if max_iter < 0:
        raise ParameterError(f"max_iter must be >= 0, got {max_iter!r}")


def r_factor(R: np.ndarray) -> np.ndarray:
    """U⁻¹ for R = UᵀU (U upper Cholesky factor), shape (k, k), so R⁻¹ = U⁻¹U⁻ᵀ.

    Raises:
        ParameterError: If R is not positive definite (NonFiniteError for NaN/Inf).
    """
    u, info = lapack.dpotrf(R)
    if info != 0:
        check_finite(R=R)
        raise ParameterError(f"R must be symmetric positive definite (Cholesky failed at {info})")
    u_inv, info = lapack.dtrtri(u)
    if info != 0:  # pragma: no cover - a Cholesky factor has a positive diagonal
        raise ParameterError("R must be symmetric positive definite (singular factor)")
    return u_inv


def input_weight(B: np.ndarray, w: Weights) -> np.ndarray:
    """S = B R⁻¹ Bᵀ = F Fᵀ with F = B U⁻¹, exactly symmetric, for B (m, k) or (b, m, k).

    For a diagonal R, F is B scaled column by column (the same numbers as the product).
    """
    if B.ndim == 2:
        F = B * w.u_diag if w.u_diag is not None else np.dot(B, w.u_inv)  # (m, k)
        return np.dot(F, F.T)
    F = B @ w.u_inv  # (b, m, k)
    return F @ F.transpose(0, 2, 1)


def state_scaling(Q: np.ndarray) -> np.ndarray:
    """Diagonal state scaling t = diag(Q)^(-1/2), shape (m,) (1 where Q_ii ≤ 0)."""
    d = np.diag(Q)
    t = np.ones_like(d)
    pos = d > 0.0
    t[pos] = 1.0 / np.sqrt(d[pos])
    return t / np.exp(np.mean(np.log(t)))  # geometric mean 1: leaves ‖X‖ near ‖X_s‖
