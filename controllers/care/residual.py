"""The CARE residual and the tests on it: convergence, the stabilising certificate.

For X (or a stack of X) the residual AᵀX + XA − XSX + Q (S = B R⁻¹ Bᵀ), its Frobenius
norm and scale (:func:`evaluate_residual`, compiled for one matrix), the relative residual
‖res‖_F / max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F), the convergence test, the Lyapunov
certificate that A − S X is Hurwitz (:func:`is_stabilising`) and the rounding floor of
the residual in double precision. See :mod:`controllers.riccati` for how the solver uses
them.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from scipy.linalg import lapack

from rbc.jit import (
    F8,
    IN_MATRIX,
    IN_STACK,
    STACK,
    VECTOR,
    jit,
)

EPS = float(np.finfo(np.float64).eps)

#: Above this state dimension one residual is evaluated by BLAS matrix products (numpy)
#: rather than the compiled loops, which cost n³ multiply-adds each without blocking
#: (3 ms at 86 states against 0.2 ms); the leg's 6 and the arm's 12 states keep the loops.
BLAS_MIN_STATES = 24


#: ``tuple.__new__``: builds a NamedTuple from a tuple without its Python-level ``__new__``
#: (half the cost, on the per-tick path).
_new = tuple.__new__


def frobenius(a: np.ndarray) -> float | np.ndarray:
    """Frobenius norm of a matrix (n, n) as a float, or of each matrix of a stack (b, n, n)."""
    if a.ndim == 2:
        return math.sqrt(np.vdot(a, a))
    return np.sqrt(np.einsum("bij,bij->b", a, a))


class Residual(NamedTuple):
    """Residual of the CARE at X (or at each X of a stack) and the products that made it."""

    res: np.ndarray  # AᵀX + XA − XSX + Q, shape (..., n, n)
    norm: float | np.ndarray  # ‖res‖_F, () or (b,)
    low: float | np.ndarray  # max(‖Q‖_F, ‖XSX‖_F): the scale without ‖AᵀX + XA‖_F, () or (b,)
    sx: np.ndarray  # S X, shape (..., n, n)
    lyap: np.ndarray  # AᵀX + XA, shape (..., n, n)
    xsx: np.ndarray  # X S X, shape (..., n, n)


@jit(numba.types.UniTuple(F8, 2)(STACK, IN_MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, F8))
def residual_into(out, A, S, Q, X, q_norm):  # pragma: no cover - compiled (via evaluate_residual)
    """:func:`evaluate_residual` of one matrix into ``out`` (4, n, n) = [res, S X, AᵀX + XA, X S X].

    Returns:
        (‖res‖_F, low).
    """
    n = X.shape[0]
    res, sx, lyap, xsx = out[0], out[1], out[2], out[3]
    for i in range(n):
        for j in range(n):
            s = 0.0
            a = 0.0
            for k in range(n):
                s += S[i, k] * X[k, j]
                a += X[i, k] * A[k, j]
            sx[i, j] = s
            lyap[i, j] = a  # X A for now
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += X[i, k] * sx[k, j]
            xsx[i, j] = s
    res_sq = 0.0
    xsx_sq = 0.0
    for i in range(n):
        for j in range(i, n):
            value = lyap[i, j] + lyap[j, i]
            lyap[i, j] = value
            lyap[j, i] = value
    for i in range(n):
        for j in range(n):
            r = lyap[i, j] - xsx[i, j] + Q[i, j]
            res[i, j] = r
            res_sq += r * r
            xsx_sq += xsx[i, j] * xsx[i, j]
    return math.sqrt(res_sq), max(math.sqrt(xsx_sq), q_norm, 1e-300)


@jit(
    numba.types.UniTuple(VECTOR, 2)(
        numba.float64[:, :, :, :], IN_STACK, IN_STACK, IN_MATRIX, IN_STACK, F8
    )
)
def residual_stack_into(out, A, S, Q, X, q_norm):  # pragma: no cover - compiled
    """:func:`residual_into` for each member of a stack; ``out`` is (4, b, n, n).

    Returns:
        ‖res‖_F (b,) and low (b,).
    """
    nb = X.shape[0]
    norm = np.empty(nb)
    low = np.empty(nb)
    for b in range(nb):
        norm[b], low[b] = residual_into(out[:, b], A[b], S[b], Q, X[b], q_norm)
    return norm, low


def _blas_residual(out, A, S, Q, X, q_norm) -> Residual:
    """:func:`residual_into` by BLAS products, for one (n, n) matrix with n large."""
    res, sx, lyap, xsx = out
    np.matmul(S, X, out=sx)
    np.matmul(X, A, out=lyap)  # X A for now
    lyap += lyap.T.copy()  # X A + Aᵀ X (X symmetric), exactly symmetric
    np.matmul(X, sx, out=xsx)
    np.subtract(lyap, xsx, out=res)
    res += Q
    norm = math.sqrt(np.vdot(res, res))
    low = max(math.sqrt(np.vdot(xsx, xsx)), q_norm, 1e-300)
    return _new(Residual, (res, norm, low, sx, lyap, xsx))


def evaluate_residual(
    A: np.ndarray, S: np.ndarray, Q: np.ndarray, X: np.ndarray, q_norm: float
) -> Residual:
    """CARE residual at X; all arrays (n, n) or stacks (b, n, n).

    Args:
        A: State matrix (or matrices).
        S: B R⁻¹ Bᵀ.
        Q: State weight, (n, n) (broadcast over a stack).
        X: Candidate solution(s).
        q_norm: ‖Q‖_F.
    """
    out = np.empty((4, *X.shape))  # (4, [b,] n, n): each field a contiguous block
    if X.ndim == 2 and X.shape[0] > BLAS_MIN_STATES:  # BLAS: the loops' n³ dominates
        return _blas_residual(out, A, S, Q, X, q_norm)
    if X.ndim == 2:  # compiled: numpy's per-call overhead dominates at n = 6
        norm, low = residual_into(out, A, S, Q, X, q_norm)
        return _new(Residual, (out[0], norm, low, out[1], out[2], out[3]))
    norm, low = residual_stack_into(out, A, S, Q, X, q_norm)
    return Residual(out[0], norm, low, out[1], out[2], out[3])


def residual_scale(r: Residual) -> float | np.ndarray:
    """Denominator of the relative residual: max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F)."""
    if r.lyap.ndim == 2:
        return max(r.low, math.sqrt(np.vdot(r.lyap, r.lyap)))
    return np.maximum(r.low, frobenius(r.lyap))


def relative_residual(r: Residual) -> float | np.ndarray:
    """The relative residual ‖res‖_F / :func:`residual_scale` (per member) [dimensionless]."""
    return r.norm / residual_scale(r)


def is_converged(r: Residual, tol: float) -> bool | np.ndarray:
    """The convergence test: relative residual ‖res‖_F / scale ≤ tol (per member).

    For one matrix ‖AᵀX + XA‖_F is computed only when the answer depends on it: the
    scale lies between ``low`` and 2·low + ‖res‖_F (AᵀX + XA = res + XSX − Q).
    """
    if r.res.ndim == 2:
        if r.norm <= tol * r.low:
            return True
        if r.norm > tol * (2.0 * r.low + r.norm):
            return False
    return r.norm <= tol * residual_scale(r)


def closed_loop_ext(r: Residual, A: np.ndarray) -> np.ndarray:
    """[(−A_cl).ravel(), 0] = [(SX − A).ravel(), 0], shape (..., n·n + 1), for the solve."""
    n = A.shape[-1]
    if A.ndim == 2:
        ext = np.zeros(n * n + 1)
        np.subtract(r.sx, A, out=ext[:-1].reshape(n, n))  # a view of the contiguous slice
        return ext
    ext = np.zeros((A.shape[0], n * n + 1))
    ext[:, :-1] = (r.sx - A).reshape(A.shape[0], n * n)
    return ext


def is_stabilising(
    A: np.ndarray, r: Residual, X: np.ndarray, q_min: float = 0.0
) -> bool | np.ndarray:
    """Whether A_cl = A − S X is Hurwitz (for one X, or per member of a stack).

    First a Lyapunov certificate: X ≻ 0 and W = −(A_clᵀ X + X A_cl) = 2 XSX − (AᵀX + XA) ≻ 0,
    each by a Cholesky factorisation (LAPACK's dpotrf for one matrix, sub-microsecond for
    n = 6; numpy's batched Cholesky for a stack). W = XSX + Q − res with XSX ⪰ 0, so
    W ≻ 0 needs no factorisation when ‖res‖_F plus a rounding margin is below
    ``q_min`` = λ_min(Q) > 0. When a factorisation fails (X only semi-definite, e.g. for a
    singular Q) the eigenvalues of A_cl decide.

    Args:
        A: State matrix (or matrices), (n, n) or (b, n, n).
        r: The residual at X.
        X: Candidate(s), (n, n) or (b, n, n).
        q_min: A lower bound on the smallest eigenvalue of Q (0: unknown).
    """
    if X.ndim == 2:
        _, info = lapack.dpotrf(X)
        if info == 0:
            if q_min > 0.0 and w_bounded(r, A.shape[0], q_min):
                return True
            _, info = lapack.dpotrf(2.0 * r.xsx - r.lyap)
            if info == 0:
                return True
        eig = np.linalg.eigvals(A - r.sx)
        return bool(np.all(np.isfinite(eig)) and np.max(eig.real) < 0.0)
    try:
        np.linalg.cholesky(X)
        if not (q_min > 0.0 and np.all(w_bounded(r, A.shape[-1], q_min))):
            np.linalg.cholesky(2.0 * r.xsx - r.lyap)
        return np.ones(X.shape[0], dtype=bool)
    except np.linalg.LinAlgError:  # some member inconclusive: decide one by one
        return np.array(
            [is_stabilising(A[i], member_of(r, i), X[i], q_min) for i in range(X.shape[0])]
        )


def w_bounded(r: Residual, n: int, q_min: float) -> bool | np.ndarray:
    """‖res‖_F plus a rounding margin below λ_min(Q) (so W = XSX + Q − res ≻ 0)."""
    return r.norm + 8.0 * n * EPS * (2.0 * r.low + r.norm) < q_min  # 2·low + ‖res‖ ≥ scale


def member_of(r: Residual, i: int | np.ndarray) -> Residual:
    """Member(s) i of a batched residual."""
    return Residual(*(field[i] for field in r))


def rounding_floor(
    A: np.ndarray, S: np.ndarray, Q: np.ndarray, X: np.ndarray, scale: float
) -> float:
    """Relative rounding error of evaluating the residual at X in double precision.

    ε ‖|Aᵀ||X| + |X||A| + |X||S||X| + |Q|‖_F / scale [dimensionless]: no X stored in
    double precision can be shown to have a smaller relative residual (rounding X itself
    changes the residual by about this much).
    """
    ax = np.abs(X) @ np.abs(A)
    bound = ax + ax.T + np.abs(X) @ np.abs(S) @ np.abs(X) + np.abs(Q)
    return EPS * float(np.linalg.norm(bound)) / scale
