"""Continuous-time algebraic Riccati equation (CARE) for SDRE control.

:func:`solve_care` returns the stabilising solution X of

    Aᵀ X + X A − X S X + Q = 0,   S = B R⁻¹ Bᵀ,

with the closed loop A_cl = A − S X Hurwitz. The SDRE loop solves one CARE per control
tick at states 1 ms apart, so the first choice with a previous solution ``X0`` is
Newton–Kleinman warm-started from it: two Lyapunov solves, each a 21 × 21 linear system for
the 6-state leg (the symmetric Kronecker form of the Lyapunov operator, built by one gather
from precomputed indices), and when the residual is then just above ``tol`` a chord step
that reuses the last LU factors. :meth:`CareSolver.newton_run` also takes the factors of an
earlier run (the previous control tick's), so that a start within ``_CHORD_RESIDUAL`` of
the solution (the SDRE gain's quartic extrapolation) is corrected by a triangular solve
alone; full steps follow when it falls short. When a full Newton step does not lower the
residual enough, the step length is chosen by exact line search (Benner & Byers 1998): the
residual along the Newton direction is a quartic in the step length whose coefficients follow
from the two residuals already computed, so the safeguard costs one more residual
evaluation. A run
that stalls (two steps that do not halve the residual), diverges or converges to a
non-stabilising solution (a warm start that is not stabilising) stops early.

Without ``X0``, or when Newton fails, direct methods run in turn, each polished by
Newton–Kleinman, all on the problem scaled by T = diag(Q)^(-1/2) (the leg's
Q = diag(1e13, 1e11, 1e11, 1e6, 1e5, 5e5) makes scipy's unscaled QZ reordering fail at some
states): the ordered real Schur form of the Hamiltonian after a symplectic balancing
(``"hamiltonian-schur"``, several times cheaper than scipy's pencil method), scipy's QZ
method (``scipy.linalg.solve_continuous_are``, balanced), scipy unscaled, the Hamiltonian's
eigenvectors and its matrix sign function. A polish keeps the iterate with the lowest
residual (a Newton step can make a direct answer worse at the rounding floor), and a
candidate is accepted only when its relative residual

    ‖AᵀX + XA − XSX + Q‖_F / max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F)

(scale-invariant, as needed by the CAREX collection's badly scaled cases) is at most ``tol``
and a Lyapunov certificate (X ≻ 0 by Cholesky, and −(A_clᵀ X + X A_cl) ≻ 0 by Cholesky or,
for Q ≻ 0, by ‖res‖ < λ_min(Q); eigenvalues of A_cl when that is inconclusive) proves the
closed loop Hurwitz. When the polish stalls at a stabilising X whose residual cannot be
evaluated to ``tol`` in double precision (its rounding error,
ε‖|Aᵀ||X| + |X||A| + |X||S||X| + |Q|‖_F over the scale, exceeds ``tol``), the solver refuses
at once and says so rather than trying the remaining methods.

The Newton–Kleinman kernels (residual and its scale, the convergence test, the symmetric
Kronecker Lyapunov solve, the stabilising check, the line search) are written once, with an
optional leading batch axis: :func:`solve_care` passes single matrices (LAPACK's dgesv,
dgetrs and dpotrf called directly), :func:`solve_care_batch` stacks of them (numpy's
batched solve and Cholesky).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from rbc.exceptions import NonFiniteError, ParameterError, RiccatiError, StateShapeError
from rbc.jit import (
    F8,
    IN_INDEX,
    IN_INDEX_MATRIX,
    IN_MATRIX,
    IN_STACK,
    IN_VECTOR,
    MATRIX,
    STACK,
    VECTOR,
    jit,
)

__all__ = [
    "KRONECKER_MAX_STATES",
    "BatchCareSolution",
    "CareSolution",
    "CareSolver",
    "NewtonRun",
    "care_residual",
    "solve_care",
    "solve_care_batch",
]

#: Largest state dimension whose Lyapunov equations are solved in symmetric Kronecker form;
#: the gather plan has (n(n+1)/2)² entries. Larger systems use Bartels–Stewart (scipy).
KRONECKER_MAX_STATES = 12

#: A Newton run stops as diverging when its relative residual exceeds this multiple of the
#: smallest residual it has reached.
_DIVERGENCE_FACTOR = 1e3

#: A full Newton step whose residual norm is above this fraction of the previous one is
#: replaced by the exact line search step. Far from the solution a full step leaves about
#: 1/4 (it halves the error); along the leg's gait at 1 kHz the first warm step leaves at
#: most 0.13, and a line search there (t ≈ 0.96) would slow the next step down.
_LINE_SEARCH_RATIO = 0.2

#: Below this relative residual a Newton step may reuse the previous step's LU factors.
_CHORD_RESIDUAL = 1e-8

#: A warm start whose relative residual lies in this range takes its first step as a chord
#: step with the given factors (the previous tick's) although it is above
#: ``_CHORD_RESIDUAL``: from there one Newton step does not reach ``tol`` (1e-10) either, so
#: two steps are needed in any case, and the chord one gains nearly as much when the
#: operator moved little since the factors were made. The leg's law on the EKF's estimates
#: (quantisation noise in q̂, q̂̇) starts at ≈ 4e-4; a chord step leaves ≈ 8e-7 (a Newton
#: step ≈ 5e-7), and the full Newton step that follows reaches the tolerance. On smooth
#: states the start is below 1e-5 (≈ 1e-6) and nothing changes.
_CHORD_NOISY = (1e-5, 1e-2)

#: A Newton run stops as stalled after this many steps in a row that did not halve the
#: smallest residual norm reached (the rounding floor, or convergence too slow to matter).
_STALL_STEPS = 2

_EPS = float(np.finfo(np.float64).eps)

#: ``tuple.__new__``: builds a NamedTuple from a tuple without its Python-level ``__new__``
#: (half the cost, on the per-tick path).
_new = tuple.__new__


class _CareSolutionFields(NamedTuple):
    X: np.ndarray
    method: str
    iterations: int
    residual: float
    recovered: bool


class CareSolution(_CareSolutionFields):
    """Stabilising solution of a CARE and how it was obtained.

    Attributes:
        X: Stabilising solution, symmetric, shape (n, n) [units of Q times seconds; for the
            leg's Q in cost/(m² or rad²) this is cost·s/(m² or rad²)]; positive
            semi-definite when Q is.
        method: Path that produced ``X``: ``"newton-kleinman"`` (warm start from ``X0``),
            ``"hamiltonian-schur"`` (ordered real Schur form of the scaled, balanced
            Hamiltonian), ``"schur-scaled"`` (scipy's QZ method on the problem scaled by
            diag(Q)^(-1/2)), ``"scipy"`` (``scipy.linalg.solve_continuous_are`` unscaled),
            ``"eigen-scaled"`` (eigenvectors of the scaled Hamiltonian) or ``"sign-scaled"``
            (matrix sign function of the scaled Hamiltonian). All but the first are polished
            by Newton–Kleinman.
        iterations: Newton–Kleinman steps (Lyapunov solves) of the run that produced ``X``:
            the warm start's, or the polishing of a direct method (0 when the direct method
            was accurate by itself).
        residual: Relative residual ‖AᵀX + XA − XBR⁻¹BᵀX + Q‖_F divided by the largest of
            ‖Q‖_F, ‖AᵀX + XA‖_F and ‖XBR⁻¹BᵀX‖_F [dimensionless].
        recovered: True when the first-choice method (Newton from ``X0`` if given, else
            ``"hamiltonian-schur"``) failed and a fallback produced ``X``.
    """

    __slots__ = ()

    def __new__(
        cls, X: np.ndarray, method: str, iterations: int, residual: float, recovered: bool
    ) -> CareSolution:
        """The fields, with the shape of X checked (StateShapeError unless (n, n))."""
        if X.ndim != 2 or X.shape[0] != X.shape[1]:
            raise StateShapeError("CareSolution.X", ("n", "n"), X.shape)
        return tuple.__new__(cls, (X, method, iterations, residual, recovered))


# ------------------------------------------------ Newton–Kleinman kernels (batch axis optional)
class _KroneckerPlan(NamedTuple):
    """Precomputed indices of the symmetric Kronecker form of D ↦ Mᵀ D + D M."""

    upper: np.ndarray  # (p,) flat indices of the upper triangle of an (n, n) matrix
    unpack: np.ndarray  # (n, n) index into the p parameters for every entry of X
    first: np.ndarray  # (p, p) flat indices into [M.ravel(), 0] of the first term
    second: np.ndarray  # (p, p) the same for the second term (n·n, the zero, if none)


@lru_cache(maxsize=8)
def _kronecker_plan(n: int) -> _KroneckerPlan:
    """Gather plan for the Lyapunov operator restricted to symmetric matrices.

    With D parameterised by its upper triangle (p = n(n+1)/2 unknowns) and the equations
    taken on the upper triangle, entry (r, c) of the p × p operator matrix is a sum of at
    most two entries of M, so the matrix is ``m[first] + m[second]`` with
    ``m = [M.ravel(), 0]``. The matrix is built transposed (C order) so that its transpose
    is the Fortran-ordered array LAPACK wants without a copy.

    Args:
        n: State dimension.

    Returns:
        The plan's index arrays.
    """
    rows, cols = np.triu_indices(n)
    p = rows.size
    param = np.empty((n, n), dtype=np.intp)
    param[rows, cols] = np.arange(p)
    param[cols, rows] = np.arange(p)
    terms: list[list[int]] = [[] for _ in range(p * p)]
    for r, (i, j) in enumerate(zip(rows, cols, strict=True)):
        for k in range(n):
            # (Mᵀ D)[i, j] = Σ_k M[k, i] D[k, j];  (D M)[i, j] = Σ_k D[i, k] M[k, j]
            # entry (r, c) is stored at c·p + r (transposed, see above).
            terms[param[k, j] * p + r].append(k * n + i)
            terms[param[i, k] * p + r].append(k * n + j)
    if max(len(t) for t in terms) > 2:  # pragma: no cover - structural invariant
        raise RuntimeError("symmetric Kronecker plan needs more than two terms per entry")
    gather = np.full((2, p * p), n * n, dtype=np.intp)  # index n·n is the appended zero
    for e, t in enumerate(terms):
        gather[: len(t), e] = t
    upper = rows * n + cols
    unpack = param
    first, second = gather.reshape(2, p, p)  # [c, r]: operator entry (r, c), transposed
    for arr in (upper, unpack, first, second):
        arr.setflags(write=False)
    return _KroneckerPlan(upper, unpack, first, second)


def _fro(a: np.ndarray) -> float | np.ndarray:
    """Frobenius norm of a matrix (n, n) as a float, or of each matrix of a stack (b, n, n)."""
    if a.ndim == 2:
        return math.sqrt(np.vdot(a, a))
    return np.sqrt(np.einsum("bij,bij->b", a, a))


class _Residual(NamedTuple):
    """Residual of the CARE at X (or at each X of a stack) and the products that made it."""

    res: np.ndarray  # AᵀX + XA − XSX + Q, shape (..., n, n)
    norm: float | np.ndarray  # ‖res‖_F, () or (b,)
    low: float | np.ndarray  # max(‖Q‖_F, ‖XSX‖_F): the scale without ‖AᵀX + XA‖_F, () or (b,)
    sx: np.ndarray  # S X, shape (..., n, n)
    lyap: np.ndarray  # AᵀX + XA, shape (..., n, n)
    xsx: np.ndarray  # X S X, shape (..., n, n)


@jit(numba.types.UniTuple(F8, 2)(STACK, IN_MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, F8))
def _residual_into(out, A, S, Q, X, q_norm):  # pragma: no cover - compiled (via _residual)
    """:func:`_residual` of one matrix into ``out`` (4, n, n) = [res, S X, AᵀX + XA, X S X].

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
def _residual_stack_into(out, A, S, Q, X, q_norm):  # pragma: no cover - compiled
    """:func:`_residual_into` for each member of a stack; ``out`` is (4, b, n, n).

    Returns:
        ‖res‖_F (b,) and low (b,).
    """
    nb = X.shape[0]
    norm = np.empty(nb)
    low = np.empty(nb)
    for b in range(nb):
        norm[b], low[b] = _residual_into(out[:, b], A[b], S[b], Q, X[b], q_norm)
    return norm, low


def _residual(
    A: np.ndarray, S: np.ndarray, Q: np.ndarray, X: np.ndarray, q_norm: float
) -> _Residual:
    """CARE residual at X; all arrays (n, n) or stacks (b, n, n).

    Args:
        A: State matrix (or matrices).
        S: B R⁻¹ Bᵀ.
        Q: State weight, (n, n) (broadcast over a stack).
        X: Candidate solution(s).
        q_norm: ‖Q‖_F.
    """
    out = np.empty((4, *X.shape))  # (4, [b,] n, n): each field a contiguous block
    if X.ndim == 2:  # compiled: numpy's per-call overhead dominates at n = 6
        norm, low = _residual_into(out, A, S, Q, X, q_norm)
        return _new(_Residual, (out[0], norm, low, out[1], out[2], out[3]))
    norm, low = _residual_stack_into(out, A, S, Q, X, q_norm)
    return _Residual(out[0], norm, low, out[1], out[2], out[3])


def _scale(r: _Residual) -> float | np.ndarray:
    """Denominator of the relative residual: max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F)."""
    if r.lyap.ndim == 2:
        return max(r.low, math.sqrt(np.vdot(r.lyap, r.lyap)))
    return np.maximum(r.low, _fro(r.lyap))


def _relative(r: _Residual) -> float | np.ndarray:
    """The relative residual ‖res‖_F / :func:`_scale` (per member) [dimensionless]."""
    return r.norm / _scale(r)


def _converged(r: _Residual, tol: float) -> bool | np.ndarray:
    """The convergence test: relative residual ‖res‖_F / scale ≤ tol (per member).

    For one matrix ‖AᵀX + XA‖_F is computed only when the answer depends on it: the
    scale lies between ``low`` and 2·low + ‖res‖_F (AᵀX + XA = res + XSX − Q).
    """
    if r.res.ndim == 2:
        if r.norm <= tol * r.low:
            return True
        if r.norm > tol * (2.0 * r.low + r.norm):
            return False
    return r.norm <= tol * _scale(r)


def _closed_loop_ext(r: _Residual, A: np.ndarray) -> np.ndarray:
    """[(−A_cl).ravel(), 0] = [(SX − A).ravel(), 0], shape (..., n·n + 1), for the solve."""
    n = A.shape[-1]
    if A.ndim == 2:
        ext = np.zeros(n * n + 1)
        np.subtract(r.sx, A, out=ext[:-1].reshape(n, n))  # a view of the contiguous slice
        return ext
    ext = np.zeros((A.shape[0], n * n + 1))
    ext[:, :-1] = (r.sx - A).reshape(A.shape[0], n * n)
    return ext


@jit(
    numba.types.Tuple((MATRIX, VECTOR))(
        IN_VECTOR, IN_INDEX_MATRIX, IN_INDEX_MATRIX, IN_MATRIX, IN_INDEX
    )
)
def _kronecker_system(m_ext, first, second, rhs, upper):  # pragma: no cover - compiled
    """The plan's operator ``m_ext[first] + m_ext[second]`` (p, p) and ``rhs.ravel()[upper]``."""
    p = upper.size
    op_t = np.empty((p, p))
    for c in range(p):
        for r in range(p):
            op_t[c, r] = m_ext[first[c, r]] + m_ext[second[c, r]]
    flat = rhs.ravel()
    b = np.empty(p)
    for i in range(p):
        b[i] = flat[upper[i]]
    return op_t, b


def _lyapunov(
    m_ext: np.ndarray, rhs: np.ndarray
) -> tuple[np.ndarray | None, bool | np.ndarray, tuple | None]:
    """Solve Mᵀ D + D M = rhs for symmetric D, one equation or a stack of them.

    Newton passes M = −A_cl and rhs = res, so that D is the Newton correction.

    Args:
        m_ext: ``[M.ravel(), 0]``, shape (n·n + 1,) or (b, n·n + 1).
        rhs: Symmetric right-hand side(s), shape (n, n) or (b, n, n); only the upper
            triangle is read.

    Returns:
        D, exactly symmetric; whether the solve succeeded (a bool, or a mask (b,)); and for
        one equation in Kronecker form the LU factors of its operator (for
        :func:`_lyapunov_resolve`), else None. For one equation D is None when the
        operator is singular (M has eigenvalues with λ_i + λ_j = 0) or the solve fails.
    """
    n = rhs.shape[-1]
    if rhs.ndim == 2:
        if n <= KRONECKER_MAX_STATES:  # LAPACK's dgesv on the p × p system
            plan = _kronecker_plan(n)
            # op_t (p, p): the operator transposed (C order); op_t.T is Fortran order, no
            # copy; positional overwrite_a = overwrite_b = 1
            op_t, b = _kronecker_system(m_ext, plan.first, plan.second, rhs, plan.upper)
            lu, piv, d, info = lapack.dgesv(op_t.T, b, 1, 1)
            if info != 0:
                return None, False, None
            return d[plan.unpack], True, (lu, piv)
        m = m_ext[:-1].reshape(n, n)
        try:
            d = scipy.linalg.solve_continuous_lyapunov(m.T, rhs)
        except (np.linalg.LinAlgError, ValueError):
            return None, False, None
        if not np.all(np.isfinite(d)):
            return None, False, None
        return 0.5 * (d + d.T), True, None
    nb = rhs.shape[0]
    if n > KRONECKER_MAX_STATES:  # one Bartels–Stewart solve per member
        D = np.zeros_like(rhs)
        ok = np.zeros(nb, dtype=bool)
        for i in range(nb):
            d, ok[i], _ = _lyapunov(m_ext[i], rhs[i])
            if ok[i]:
                D[i] = d
        return D, ok, None
    plan = _kronecker_plan(n)
    p = plan.upper.size
    op = (m_ext[:, plan.first] + m_ext[:, plan.second]).transpose(0, 2, 1)  # (b, p, p)
    b = rhs.reshape(nb, n * n)[:, plan.upper]
    ok = np.ones(nb, dtype=bool)
    try:
        d = np.linalg.solve(op, b[..., None])[..., 0]
    except np.linalg.LinAlgError:  # some member singular: solve one by one
        d = np.zeros((nb, p))
        for i in range(nb):
            try:
                d[i] = np.linalg.solve(op[i], b[i])
            except np.linalg.LinAlgError:
                ok[i] = False
    ok &= np.all(np.isfinite(d), axis=1)
    return d[:, plan.unpack], ok, None


def _lyapunov_resolve(factors: tuple, rhs: np.ndarray) -> np.ndarray | None:
    """D from the LU factors of an earlier Kronecker-form operator (a chord step), (n, n)."""
    n = rhs.shape[-1]
    plan = _kronecker_plan(n)
    d, info = lapack.dgetrs(factors[0], factors[1], rhs.ravel()[plan.upper], 0, 1)
    if info != 0:
        return None
    return d[plan.unpack]


def _is_stabilising(
    A: np.ndarray, r: _Residual, X: np.ndarray, q_min: float = 0.0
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
            if q_min > 0.0 and _w_bounded(r, A.shape[0], q_min):
                return True
            _, info = lapack.dpotrf(2.0 * r.xsx - r.lyap)
            if info == 0:
                return True
        eig = np.linalg.eigvals(A - r.sx)
        return bool(np.all(np.isfinite(eig)) and np.max(eig.real) < 0.0)
    try:
        np.linalg.cholesky(X)
        if not (q_min > 0.0 and np.all(_w_bounded(r, A.shape[-1], q_min))):
            np.linalg.cholesky(2.0 * r.xsx - r.lyap)
        return np.ones(X.shape[0], dtype=bool)
    except np.linalg.LinAlgError:  # some member inconclusive: decide one by one
        return np.array(
            [_is_stabilising(A[i], _member(r, i), X[i], q_min) for i in range(X.shape[0])]
        )


def _w_bounded(r: _Residual, n: int, q_min: float) -> bool | np.ndarray:
    """‖res‖_F plus a rounding margin below λ_min(Q) (so W = XSX + Q − res ≻ 0)."""
    return r.norm + 8.0 * n * _EPS * (2.0 * r.low + r.norm) < q_min  # 2·low + ‖res‖ ≥ scale


def _member(r: _Residual, i: int | np.ndarray) -> _Residual:
    """Member(s) i of a batched residual."""
    return _Residual(*(field[i] for field in r))


def _step_length(alpha: float, delta: float, gamma: float) -> float:
    """Exact line search along a Newton direction D (Benner & Byers 1998).

    With R₀ = res(X) and R₁ = res(X + D), res(X + tD) = (1 − t) R₀ + t² R₁ exactly (the
    CARE is quadratic and D solves the Newton equation), so
    f(t) = ‖res(X + tD)‖²_F = α(1 − t)² + 2δ(1 − t)t² + γt⁴ with α = ‖R₀‖², δ = ⟨R₀, R₁⟩,
    γ = ‖R₁‖². f'(0) < 0 ≤ f'(2), so f has a minimiser in (0, 2]; it is a real root of
    f'(t)/2 = 2γt³ − 3δt² + (α + 2δ)t − α.

    Returns:
        The minimiser t ∈ (0, 2] [dimensionless].
    """
    roots = np.roots([2.0 * gamma, -3.0 * delta, alpha + 2.0 * delta, -alpha])
    candidates = [2.0] + [
        float(z.real) for z in roots if abs(z.imag) <= 1e-12 * abs(z) and 0.0 < z.real < 2.0
    ]
    return min(
        candidates, key=lambda t: alpha * (1 - t) ** 2 + 2 * delta * (1 - t) * t * t + gamma * t**4
    )


def _rounding_floor(
    A: np.ndarray, S: np.ndarray, Q: np.ndarray, X: np.ndarray, scale: float
) -> float:
    """Relative rounding error of evaluating the residual at X in double precision.

    ε ‖|Aᵀ||X| + |X||A| + |X||S||X| + |Q|‖_F / scale [dimensionless]: no X stored in
    double precision can be shown to have a smaller relative residual (rounding X itself
    changes the residual by about this much).
    """
    ax = np.abs(X) @ np.abs(A)
    bound = ax + ax.T + np.abs(X) @ np.abs(S) @ np.abs(X) + np.abs(Q)
    return _EPS * float(np.linalg.norm(bound)) / scale


class _NewtonResult(NamedTuple):
    X: np.ndarray  # the accepted iterate, else the one with the smallest residual
    iterations: int  # Lyapunov solves
    residual: float  # relative residual of X
    accepted: bool
    reason: str  # why not accepted ("" when accepted)
    stalled: bool  # stopped because the residual stopped falling (X is the best iterate)
    r: _Residual  # residual at X
    factors: tuple | None  # LU factors of the last Kronecker operator factorised (or given)


def _newton(
    A: np.ndarray,
    S: np.ndarray,
    X: np.ndarray,
    w: _Weights,
    tol: float,
    max_iter: int,
    factors: tuple | None = None,
) -> _NewtonResult:
    """Newton–Kleinman in residual-correction form from X, with exact line search.

    Each step solves A_clᵀ D + D A_cl = −res(X) with A_cl = A − S X, i.e. Kleinman's step
    A_clᵀ X⁺ + X⁺ A_cl = −(Q + XSX) written for the correction; X ← X + D, or X + tD with
    t from :func:`_step_length` when the full step leaves more than ``_LINE_SEARCH_RATIO``
    of the residual norm. Once the relative residual is below ``_CHORD_RESIDUAL`` the next
    step reuses the LU factors of the last step's operator (a chord step: the operator has
    changed by a relative O(‖S D‖), so the step still gains orders of magnitude, for a
    triangular solve instead of a factorisation); never two chord steps in a row. Given
    ``factors`` (of an earlier solve of a nearby problem: the previous control tick's), the
    first step may be such a chord step too. The run
    stops as stalled after ``_STALL_STEPS`` steps that do not halve the smallest residual
    norm, and as diverged when the norm exceeds ``_DIVERGENCE_FACTOR`` times it. It keeps
    the iterate with the smallest residual: that is what a failed run reports, so a polish
    never returns anything worse than its start.

    Args:
        A: State matrix, shape (m, m).
        S: B R⁻¹ Bᵀ, shape (m, m).
        X: Start, symmetric, shape (m, m).
        w: The weights: Q (symmetric), ‖Q‖_F and λ_min(Q) (> 0 allows the cheap
            stabilising certificate).
        tol: Relative residual to accept.
        max_iter: Newton (and chord) steps at most.
        factors: LU factors of a Kronecker-form operator of this size (from an earlier
            run's result) for a first chord step, or None.
    """
    Q, q_norm = w.Q, w.q_norm
    r = _residual(A, S, Q, X, q_norm)
    best, best_norm, stale, latest = (X, r), math.inf, 0, factors
    for it in range(max_iter + 1):
        norm = r.norm  # the run's own tests (stall, divergence, best) use ‖res‖_F itself
        if not math.isfinite(norm):
            return _failed(best, it, f"non-finite residual after {it} steps", False)
        if _converged(r, tol):
            if _is_stabilising(A, r, X, w.q_min):
                rel = r.norm / _scale(r)
                return _new(_NewtonResult, (X, it, rel, True, "", False, r, latest))
            why = "converged to a non-stabilising solution"
            return _failed((X, r), it, why, False, latest)
        if norm > _DIVERGENCE_FACTOR * best_norm:
            return _failed(best, it, f"diverged (residual {_relative(r):.1e})", False, latest)
        if norm <= 0.5 * best_norm:
            stale = 0
        else:
            stale += 1
        if norm < best_norm:
            best, best_norm = (X, r), norm
        if stale >= _STALL_STEPS:
            why = f"stalled at residual {_relative(best[1]):.1e} after {it} steps"
            return _failed(best, it, why, True, latest)
        if it == max_iter:
            break
        if factors is not None and (
            norm <= _CHORD_RESIDUAL * r.low
            or (it == 0 and _CHORD_NOISY[0] * r.low < norm <= _CHORD_NOISY[1] * r.low)
        ):
            D, factors = _lyapunov_resolve(factors, r.res), None
            if D is not None:
                X = X + D
                r = _residual(A, S, Q, X, q_norm)
                continue
        D, ok, factors = _lyapunov(_closed_loop_ext(r, A), r.res)  # (−A_cl)ᵀD + D(−A_cl) = res
        if not ok:
            return _failed(best, it, "singular Lyapunov operator", False, latest)
        if factors is not None:
            latest = factors
        X_full = X + D
        r_full = _residual(A, S, Q, X_full, q_norm)
        if r_full.norm > _LINE_SEARCH_RATIO * norm and math.isfinite(r_full.norm):
            t = _step_length(norm**2, float(np.vdot(r.res, r_full.res)), r_full.norm**2)
            X_full = X + t * D
            r_full = _residual(A, S, Q, X_full, q_norm)
        X, r = X_full, r_full
    why = f"residual {_relative(best[1]):.1e} > tol after {max_iter} steps"
    return _failed(best, max_iter, why, True, latest)


def _failed(
    best: tuple[np.ndarray, _Residual],
    it: int,
    reason: str,
    stalled: bool,
    factors: tuple | None = None,
) -> _NewtonResult:
    X, r = best
    return _NewtonResult(X, it, float(_relative(r)), False, reason, stalled, r, factors)


# --------------------------------------------------------------------- input handling
def _as_matrix(name: str, value: object, shape: tuple[int, int]) -> np.ndarray:
    """Float64 C-contiguous array of the given shape, else StateShapeError."""
    arr = np.ascontiguousarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise StateShapeError(name, shape, arr.shape)
    return arr


def _symmetric(X: np.ndarray) -> np.ndarray:
    """(X + Xᵀ) / 2, a new array."""
    X = X + X.T
    X *= 0.5
    return X


class _Weights(NamedTuple):
    """What a solve needs from the weights Q, R, computed once per distinct (Q, R)."""

    Q: np.ndarray  # symmetric part of Q, (m, m)
    R: np.ndarray  # (k, k)
    u_inv: np.ndarray  # U⁻¹ for R = UᵀU, (k, k)
    u_diag: np.ndarray | None  # its diagonal (k,) when R is diagonal (then so is U⁻¹), else None
    q_norm: float  # ‖Q‖_F
    q_min: float  # λ_min(Q), for the stabilising certificate
    t: np.ndarray  # the direct methods' diagonal scaling, (m,)


_WEIGHTS_CACHE: dict[tuple, _Weights] = {}
_WEIGHTS_CACHE_SIZE = 8


def _weights(Q: np.ndarray, R: np.ndarray) -> _Weights:
    """The :class:`_Weights` of (Q, R) (float64 arrays of checked shapes), cached by value.

    The SDRE loop calls :func:`solve_care` with the same weights at every tick; the cache
    (keyed by the arrays' bytes, so later changes of the caller's arrays cannot leak in)
    saves their symmetrisation, the Cholesky factor of R and the norms.

    Raises:
        ParameterError: If R is not positive definite.
        NonFiniteError: If Q or R holds NaN or Inf.
    """
    key = (Q.shape, R.shape, Q.tobytes(), R.tobytes())
    w = _WEIGHTS_CACHE.get(key)
    if w is None:
        _check_finite(Q=Q, R=R)
        Qs = _symmetric(Q)
        u_inv = _r_factor(R)
        diagonal = not np.any(R - np.diag(np.diag(R)))
        w = _Weights(
            Qs,
            R.copy(),
            u_inv,
            np.diag(u_inv).copy() if diagonal else None,
            math.sqrt(np.vdot(Qs, Qs)),
            float(np.linalg.eigvalsh(Qs)[0]),
            _scaling(Qs),
        )
        for arr in (w.Q, w.R, w.u_inv, w.u_diag, w.t):  # shared by every solve with them
            if arr is not None:
                arr.setflags(write=False)
        if len(_WEIGHTS_CACHE) >= _WEIGHTS_CACHE_SIZE:
            del _WEIGHTS_CACHE[next(iter(_WEIGHTS_CACHE))]  # the oldest entry
        _WEIGHTS_CACHE[key] = w
    return w


def _validated(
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
    Q = _as_matrix("Q", Q, (m, m))
    R = _as_matrix("R", R, (k, k))
    if X0 is not None:
        X0 = _symmetric(_as_matrix("X0", X0, (m, m)))
    return A, B, Q, R, X0


def _check_finite(**arrays: np.ndarray | None) -> None:
    for name, arr in arrays.items():
        if arr is not None and not np.all(np.isfinite(arr)):
            raise NonFiniteError(name, "solve_care input")


def _check_options(tol: float, max_iter: int) -> None:
    if not tol > 0.0:
        raise ParameterError(f"tol must be > 0, got {tol!r}")
    if max_iter < 0:
        raise ParameterError(f"max_iter must be >= 0, got {max_iter!r}")


def _r_factor(R: np.ndarray) -> np.ndarray:
    """U⁻¹ for R = UᵀU (U upper Cholesky factor), shape (k, k), so R⁻¹ = U⁻¹U⁻ᵀ.

    Raises:
        ParameterError: If R is not positive definite (NonFiniteError for NaN/Inf).
    """
    u, info = lapack.dpotrf(R)
    if info != 0:
        _check_finite(R=R)
        raise ParameterError(f"R must be symmetric positive definite (Cholesky failed at {info})")
    u_inv, info = lapack.dtrtri(u)
    if info != 0:  # pragma: no cover - a Cholesky factor has a positive diagonal
        raise ParameterError("R must be symmetric positive definite (singular factor)")
    return u_inv


def _input_weight(B: np.ndarray, w: _Weights) -> np.ndarray:
    """S = B R⁻¹ Bᵀ = F Fᵀ with F = B U⁻¹, exactly symmetric, for B (m, k) or (b, m, k).

    For a diagonal R, F is B scaled column by column (the same numbers as the product).
    """
    if B.ndim == 2:
        F = B * w.u_diag if w.u_diag is not None else np.dot(B, w.u_inv)  # (m, k)
        return np.dot(F, F.T)
    F = B @ w.u_inv  # (b, m, k)
    return F @ F.transpose(0, 2, 1)


# ---------------------------------------------------------------------- direct methods
def _scaling(Q: np.ndarray) -> np.ndarray:
    """Diagonal state scaling t = diag(Q)^(-1/2), shape (m,) (1 where Q_ii ≤ 0)."""
    d = np.diag(Q)
    t = np.ones_like(d)
    pos = d > 0.0
    t[pos] = 1.0 / np.sqrt(d[pos])
    return t / np.exp(np.mean(np.log(t)))  # geometric mean 1: leaves ‖X‖ near ‖X_s‖


def _scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Problem in coordinates x = T z, T = diag(t): A_s = T⁻¹AT, B_s = T⁻¹B, Q_s = TQT."""
    return A * t[None, :] / t[:, None], B / t[:, None], Q * t[:, None] * t[None, :]


def _unscale(X_s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """X = T⁻¹ X_s T⁻¹, symmetrised."""
    return _symmetric(X_s / t[:, None] / t[None, :])


def _start_scipy(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    return _symmetric(scipy.linalg.solve_continuous_are(A, B, Q, R, balanced=True))


def _start_schur_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    As, Bs, Qs = _scaled(A, B, Q, t)
    return _unscale(scipy.linalg.solve_continuous_are(As, Bs, Qs, R, balanced=True), t)


def _hamiltonian(A: np.ndarray, S: np.ndarray, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Hamiltonian [[A_s, −S_s], [−Q_s, −A_sᵀ]] of the scaled problem, shape (2m, 2m)."""
    As = A * t[None, :] / t[:, None]
    Ss = S / t[:, None] / t[None, :]
    Qs = Q * t[:, None] * t[None, :]
    return np.block([[As, -Ss], [-Qs, -As.T]])


def _balanced_scaling(A: np.ndarray, S: np.ndarray, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The scaling t refined by a symplectic balancing of the scaled Hamiltonian, shape (m,).

    LAPACK's balancing (``scipy.linalg.matrix_balance``, no permutation) of |H| without its
    diagonal gives D = diag(d₁, d₂); the Hamiltonian structure allows only
    diag(T', T'⁻¹) (a change of state coordinates), so T' = (d₁ / d₂)^(1/2) rounded to
    powers of 2.
    """
    m = A.shape[0]
    H = np.abs(_hamiltonian(A, S, Q, t))
    np.fill_diagonal(H, 0.0)
    _, (sca, _) = scipy.linalg.matrix_balance(H, permute=False, separate=True)
    log = np.log2(sca)
    return t * np.exp2(np.round(0.5 * (log[:m] - log[m:])))


def _start_hamiltonian_schur(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    m = A.shape[0]
    tb = _balanced_scaling(A, S, Q, t)
    _, Z, sdim = scipy.linalg.schur(_hamiltonian(A, S, Q, tb), output="real", sort="lhp")
    if sdim != m:
        raise np.linalg.LinAlgError(f"Hamiltonian has {sdim} eigenvalues with Re < 0, expected {m}")
    X_s = np.linalg.solve(Z[:m, :m].T, Z[m:, :m].T).T  # U2 U1⁻¹ of the stable Schur vectors
    return _unscale(X_s, tb)


def _start_eigen_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    m = A.shape[0]
    w, V = np.linalg.eig(_hamiltonian(A, S, Q, t))
    stable = w.real < 0.0
    if int(np.count_nonzero(stable)) != m:
        raise np.linalg.LinAlgError(
            f"Hamiltonian has {int(np.count_nonzero(stable))} stable eigenvalues, expected {m}"
        )
    U = V[:, stable]
    X_s = np.linalg.solve(U[:m].T, U[m:].T).T  # U2 U1⁻¹
    return _unscale(np.real(X_s), t)


def _start_sign_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    m = A.shape[0]
    Z = _hamiltonian(A, S, Q, t)
    two_m = 2 * m
    for _ in range(100):
        Z_inv = np.linalg.inv(Z)
        _, logdet = np.linalg.slogdet(Z)
        c = np.exp(-logdet / two_m)  # determinant scaling
        Z_next = 0.5 * (c * Z + Z_inv / c)
        done = np.linalg.norm(Z_next - Z, 1) <= 1e-13 * np.linalg.norm(Z_next, 1)
        Z = Z_next
        if done:
            break
    else:
        raise np.linalg.LinAlgError("matrix sign iteration did not converge in 100 steps")
    eye = np.eye(m)
    lhs = np.vstack([Z[:m, m:], Z[m:, m:] + eye])
    rhs = -np.vstack([Z[:m, :m] + eye, Z[m:, :m]])
    X_s = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return _unscale(X_s, t)


#: The cold chain, in order: the first is the first choice without a warm start.
_DIRECT_METHODS = (
    ("hamiltonian-schur", _start_hamiltonian_schur),
    ("schur-scaled", _start_schur_scaled),
    ("scipy", _start_scipy),
    ("eigen-scaled", _start_eigen_scaled),
    ("sign-scaled", _start_sign_scaled),
)


# ------------------------------------------------------------------------------ API
def care_residual(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, X: np.ndarray
) -> float:
    """Relative residual of X in the CARE, as reported by :class:`CareSolution`.

    Args:
        A: State matrix, shape (m, m).
        B: Input matrix, shape (m, k).
        Q: State weight, shape (m, m).
        R: Input weight, shape (k, k), symmetric positive definite.
        X: Candidate solution, shape (m, m).

    Returns:
        ‖AᵀX + XA − XBR⁻¹BᵀX + Q‖_F / max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XBR⁻¹BᵀX‖_F).

    Raises:
        StateShapeError: If the shapes are inconsistent.
    """
    A, B, Q, R, X = _validated(A, B, Q, R, X)
    Q = _symmetric(Q)
    S = B @ np.linalg.solve(R, B.T)
    r = _residual(A, S, Q, X, math.sqrt(np.vdot(Q, Q)))
    return float(_relative(r))


def solve_care(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    X0: np.ndarray | None = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 8,
) -> CareSolution:
    """Stabilising solution of Aᵀ X + X A − X B R⁻¹ Bᵀ X + Q = 0.

    With ``X0`` (e.g. the previous control tick's solution) Newton–Kleinman with exact line
    search starts from it; otherwise, or when that fails, the direct methods (the ordered
    Schur form of the scaled and balanced Hamiltonian, scipy's QZ method on the diagonally
    scaled problem, then unscaled, the scaled Hamiltonian's eigenvectors, its matrix sign
    function) are tried in turn, each polished by Newton–Kleinman. A candidate is accepted
    when its relative residual is at most ``tol`` and its closed loop A − B R⁻¹ Bᵀ X is
    Hurwitz. Only the symmetric parts of Q and X0 and the upper triangle of R are used.

    Args:
        A: State matrix, shape (m, m) [1/s for the leg's velocity rows].
        B: Input matrix, shape (m, k) [state units per input unit per second].
        Q: State weight, shape (m, m), symmetric (positive semi-definite for a PSD X)
            [cost per state unit²].
        R: Input weight, shape (k, k), symmetric positive definite [cost per input unit²].
        X0: Initial guess, shape (m, m), ideally stabilising (A − B R⁻¹ Bᵀ X0 Hurwitz);
            None for a cold solve.
        tol: Relative residual to accept [dimensionless], > 0.
        max_iter: Newton–Kleinman steps per run (the warm start, and the polishing of each
            direct method), ≥ 0.

    Returns:
        The solution, the method that produced it, the Newton steps used, its relative
        residual and whether a fallback was needed.

    Raises:
        StateShapeError: If A is not square, or B, Q, R or X0 do not match it.
        ParameterError: If R is not positive definite, ``tol`` ≤ 0 or ``max_iter`` < 0.
        NonFiniteError: If an input holds NaN or Inf.
        RiccatiError: If no method produced a stabilising solution within ``tol`` (the
            message lists each method tried and why it failed), or when the residual at
            a stabilising solution cannot be evaluated to ``tol`` in double precision (the
            message gives that rounding floor).
    """
    A, B, Q, R, X0 = _validated(A, B, Q, R, X0)
    _check_options(tol, max_iter)
    w = _weights(Q, R)
    return _solve(A, B, w, _input_weight(B, w), X0, tol, max_iter)


def _solve(
    A: np.ndarray,
    B: np.ndarray,
    w: _Weights,
    S: np.ndarray,
    X0: np.ndarray | None,
    tol: float,
    max_iter: int,
) -> CareSolution:
    """Warm Newton from X0, then the direct methods; inputs already validated."""
    tried: list[str] = []
    if X0 is not None:
        nk = _newton(A, S, X0, w, tol, max_iter)
        if nk.accepted:
            return CareSolution(nk.X, "newton-kleinman", nk.iterations, nk.residual, False)
        tried.append(f"newton-kleinman from X0: {nk.reason}")
    _check_finite(A=A, B=B)

    for index, (method, start) in enumerate(_DIRECT_METHODS):
        try:
            X_start = start(A, B, w.Q, w.R, S, w.t)
        except (np.linalg.LinAlgError, ValueError) as exc:
            tried.append(f"{method}: {type(exc).__name__}: {exc}")
            continue
        if not np.all(np.isfinite(X_start)):
            tried.append(f"{method}: non-finite solution")
            continue
        nk = _newton(A, S, X_start, w, tol, max_iter)
        if nk.accepted:
            recovered = X0 is not None or index > 0
            return CareSolution(nk.X, method, nk.iterations, nk.residual, recovered)
        tried.append(f"{method} + Newton polish: {nk.reason}")
        if nk.stalled:
            floor = _rounding_floor(A, S, w.Q, nk.X, float(_scale(nk.r)))
            if floor > tol and _is_stabilising(A, nk.r, nk.X):
                raise RiccatiError(
                    f"CARE (m={A.shape[0]}, k={B.shape[1]}) not solvable to tol={tol:.1e} in "
                    f"double precision: at the stabilising solution found by {method} the "
                    f"residual's rounding error is {floor:.1e} relative (best residual "
                    f"{nk.residual:.1e}); " + "; ".join(tried)
                )
    raise RiccatiError(
        f"no method solved the CARE (m={A.shape[0]}, k={B.shape[1]}, tol={tol:.1e}): "
        + "; ".join(tried)
    )


class CareSolver:
    """:func:`solve_care` for fixed weights Q, R, with their checks and factors done once.

    The SDRE loop solves a CARE with the same Q and R at every tick; this object validates
    them, factors R and computes ‖Q‖_F and the direct methods' scaling once, so a warm
    solve costs only the Newton–Kleinman steps. Results equal :func:`solve_care`'s bit for
    bit.

    Args:
        Q: State weight, shape (m, m), symmetric positive (semi-)definite [cost per state
            unit²]; only its symmetric part is used.
        R: Input weight, shape (k, k), symmetric positive definite [cost per input unit²].
        tol: Relative residual to accept [dimensionless], > 0.
        max_iter: Newton–Kleinman steps per run, ≥ 0.

    Raises:
        StateShapeError: If Q or R is not square.
        ParameterError: If R is not positive definite, ``tol`` ≤ 0 or ``max_iter`` < 0.
        NonFiniteError: If Q or R holds NaN or Inf.
    """

    def __init__(self, Q, R, *, tol: float = 1e-10, max_iter: int = 8) -> None:
        Q = np.ascontiguousarray(Q, dtype=np.float64)
        if Q.ndim != 2 or Q.shape[0] != Q.shape[1] or Q.shape[0] == 0:
            raise StateShapeError("Q", ("m", "m"), Q.shape)
        R = np.ascontiguousarray(R, dtype=np.float64)
        if R.ndim != 2 or R.shape[0] != R.shape[1] or R.shape[0] == 0:
            raise StateShapeError("R", ("k", "k"), R.shape)
        _check_options(tol, max_iter)
        self._w = _weights(Q, R)
        self.Q = self._w.Q
        self.R = self._w.R
        self.tol = float(tol)
        self.max_iter = int(max_iter)
        self._shape_a = self.Q.shape
        self._shape_b = (self.Q.shape[0], R.shape[0])

    def _checked(self, A: np.ndarray, B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        A = np.ascontiguousarray(A, dtype=np.float64)
        if A.shape != self._shape_a:
            raise StateShapeError("A", self._shape_a, A.shape)
        B = np.ascontiguousarray(B, dtype=np.float64)
        if B.shape != self._shape_b:
            raise StateShapeError("B", self._shape_b, B.shape)
        return A, B

    def solve(self, A: np.ndarray, B: np.ndarray, X0: np.ndarray | None = None) -> CareSolution:
        """The stabilising solution at (A, B); see :func:`solve_care` for the method.

        Args:
            A: State matrix, shape (m, m).
            B: Input matrix, shape (m, k).
            X0: Warm start, shape (m, m) (symmetrised here), or None for a cold solve.

        Returns:
            As :func:`solve_care`.

        Raises:
            StateShapeError: If A, B or X0 do not match Q and R.
            NonFiniteError: If Newton from X0 fails and A or B holds NaN or Inf.
            RiccatiError: If no method produced a stabilising solution within ``tol``.
        """
        A, B = self._checked(A, B)
        if X0 is not None:
            X0 = _symmetric(_as_matrix("X0", X0, self._shape_a))
        S = _input_weight(B, self._w)
        return _solve(A, B, self._w, S, X0, self.tol, self.max_iter)

    def solve_scaled(self, A: np.ndarray, B: np.ndarray) -> CareSolution:
        """Cold reference solve: scipy's QZ method on the scaled problem, Newton-polished.

        The slow, warm-start-free path that the fast one is checked against (method
        ``"schur-scaled"``, the second direct method, independent of the first). When it
        fails the whole chain of :meth:`solve` runs.

        Args:
            A: State matrix, shape (m, m).
            B: Input matrix, shape (m, k).

        Raises:
            RiccatiError: If no method produced a stabilising solution within ``tol``.
        """
        A, B = self._checked(A, B)
        w = self._w
        S = _input_weight(B, w)
        try:
            X_start = _start_schur_scaled(A, B, w.Q, w.R, S, w.t)
        except (np.linalg.LinAlgError, ValueError):
            X_start = None
        if X_start is not None and np.all(np.isfinite(X_start)):
            nk = _newton(A, S, X_start, w, self.tol, self.max_iter)
            if nk.accepted:
                return CareSolution(nk.X, "schur-scaled", nk.iterations, nk.residual, False)
        return self.solve(A, B)

    def newton(self, A: np.ndarray, B: np.ndarray, X0: np.ndarray) -> CareSolution | None:
        """Newton–Kleinman from a symmetric X0 only: the solution, or None when it fails.

        No fallback and no symmetrisation of X0 (pass a previous solution or a linear
        combination of previous solutions, which are exactly symmetric).

        Args:
            A: State matrix, shape (m, m).
            B: Input matrix, shape (m, k).
            X0: Symmetric warm start, shape (m, m).
        """
        return self.newton_run(A, B, X0).solution

    def newton_run(
        self, A: np.ndarray, B: np.ndarray, X0: np.ndarray, factors: tuple | None = None
    ) -> NewtonRun:
        """:meth:`newton`, optionally reusing an earlier run's LU factors for its first step.

        With ``factors`` from the previous control tick's run (the Kronecker-form operator
        of a problem 1 ms away), a start already within ``_CHORD_RESIDUAL`` of the solution
        is corrected by a triangular solve with them instead of a new factorisation (a chord
        step); a chord step that does not reach ``tol`` is followed by full Newton steps,
        and every answer passes the same residual and stabilising tests.

        Args:
            A: State matrix, shape (m, m).
            B: Input matrix, shape (m, k).
            X0: Symmetric warm start, shape (m, m).
            factors: :attr:`NewtonRun.factors` of an earlier run with the same (m, k), or
                None.

        Returns:
            The solution (None when Newton fails) and the newest LU factors.
        """
        A = np.ascontiguousarray(A, dtype=np.float64)  # as _checked, inline: once per tick
        B = np.ascontiguousarray(B, dtype=np.float64)
        if A.shape != self._shape_a or B.shape != self._shape_b:
            self._checked(A, B)  # raises, naming the array
        w = self._w
        S = _input_weight(B, w)
        nk = _newton(A, S, X0, w, self.tol, self.max_iter, factors)
        if not nk.accepted:
            return _new(NewtonRun, (None, nk.factors))
        sol = _new(CareSolution, (nk.X, "newton-kleinman", nk.iterations, nk.residual, False))
        return _new(NewtonRun, (sol, nk.factors))

    def solve_batch(
        self, A: np.ndarray, B: np.ndarray, X0: np.ndarray | None = None
    ) -> BatchCareSolution:
        """:func:`solve_care_batch` with these weights (see there).

        Args:
            A: State matrices, shape (b, m, m).
            B: Input matrices, shape (b, m, k).
            X0: Symmetric warm starts, shape (b, m, m), or None.

        Raises:
            StateShapeError: On inconsistent shapes.
            RiccatiError: If a member's fallback finds no stabilising solution.
        """
        A = np.asarray(A, dtype=float)
        B = np.asarray(B, dtype=float)
        m, k = self._shape_b
        if A.ndim != 3 or A.shape[1:] != (m, m):
            raise StateShapeError("A", ("B", m, m), A.shape)
        nb = A.shape[0]
        if B.shape != (nb, m, k):
            raise StateShapeError("B", (nb, m, k), B.shape)
        if X0 is None:
            X = np.zeros((nb, m, m))
            iterations = np.zeros(nb, dtype=int)
            residual = np.full(nb, np.inf)
            accepted = np.zeros(nb, dtype=bool)
        else:
            X = np.array(X0, dtype=float)
            if X.shape != (nb, m, m):
                raise StateShapeError("X0", (nb, m, m), X.shape)
            S = _input_weight(B, self._w)  # B R⁻¹ Bᵀ, (b, m, m)
            X, iterations, residual, accepted = _newton_batch(
                A, S, X, self._w, self.tol, self.max_iter
            )
        fallback = ~accepted
        for i in np.flatnonzero(fallback):
            sol = self.solve(A[i], B[i], None if X0 is None else X0[i])
            X[i], iterations[i], residual[i] = sol.X, sol.iterations, sol.residual
        return BatchCareSolution(X, iterations, residual, fallback)


class NewtonRun(NamedTuple):
    """Result of :meth:`CareSolver.newton_run`.

    Attributes:
        solution: The accepted solution, or None when Newton–Kleinman failed.
        factors: LU factors of the newest Kronecker-form Lyapunov operator (an opaque
            object for the next run's first chord step), or None (no Kronecker solve,
            e.g. m > ``KRONECKER_MAX_STATES``).
    """

    solution: CareSolution | None
    factors: tuple | None


# ------------------------------------------------------------------------- batched CARE
@dataclass(frozen=True)
class BatchCareSolution:
    """Stabilising CARE solutions of a batch.

    Attributes:
        X: Solutions, shape (B, m, m), exactly symmetric.
        iterations: Newton–Kleinman steps per member, shape (B,) (of the fallback's
            polishing for members that fell back).
        residual: Relative residuals as in :class:`CareSolution`, (B,).
        fallback: Members solved by :func:`solve_care` one by one
            because the vectorised Newton run did not converge for them, shape (B,).
    """

    X: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    fallback: np.ndarray

    def __post_init__(self) -> None:
        if self.X.ndim != 3 or self.X.shape[1] != self.X.shape[2]:
            raise StateShapeError("BatchCareSolution.X", ("B", "m", "m"), self.X.shape)


def _newton_batch(
    A: np.ndarray, S: np.ndarray, X: np.ndarray, w: _Weights, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`_newton` for a stack (b, m, m), with the same kernels, step rule and tests.

    Members leave the run when accepted or when they fail (non-finite, singular, diverged,
    stalled, out of steps); they are not accepted then and the caller solves them alone.
    The serial run's chord step (a reuse of one member's LU factors) has no batched
    counterpart, so a member may take one Newton step where the serial run takes a chord
    step; both stop at the same test.

    Returns:
        X (b, m, m) (accepted members' solutions; others unspecified), iterations (b,),
        relative residuals (b,) and the accepted mask (b,).
    """
    Q, q_norm = w.Q, w.q_norm
    nb = A.shape[0]
    X = X.copy()
    iterations = np.zeros(nb, dtype=int)
    residual = np.full(nb, np.inf)
    accepted = np.zeros(nb, dtype=bool)
    best_norm = np.full(nb, np.inf)
    stale = np.zeros(nb, dtype=int)
    active = np.arange(nb)
    r = _residual(A, S, Q, X, q_norm)
    for it in range(max_iter + 1):
        norm = r.norm  # as in _newton: the run's own tests use ‖res‖_F
        done = _converged(r, tol)
        if np.any(done):
            idx = active[done]
            member = _member(r, done)
            stable = _is_stabilising(A[idx], member, X[idx], w.q_min)
            accepted[idx[stable]] = True
            residual[idx] = _relative(member)
            iterations[idx] = it
        b = best_norm[active]
        stale[active] = np.where(norm <= 0.5 * b, 0, stale[active] + 1)
        best_norm[active] = np.minimum(b, norm)
        keep = ~done & np.isfinite(norm) & (norm <= _DIVERGENCE_FACTOR * b)
        keep &= stale[active] < _STALL_STEPS
        if it == max_iter or not np.any(keep):
            break
        active, r = active[keep], _member(r, keep)
        Aa, Sa, Xa = A[active], S[active], X[active]
        D, ok, _ = _lyapunov(_closed_loop_ext(r, Aa), r.res)
        X_full = Xa + D
        r_full = _residual(Aa, Sa, Q, X_full, q_norm)
        search = np.flatnonzero(
            ok & (r_full.norm > _LINE_SEARCH_RATIO * r.norm) & np.isfinite(r_full.norm)
        )
        for i in search:
            t = _step_length(
                r.norm[i] ** 2, float(np.vdot(r.res[i], r_full.res[i])), r_full.norm[i] ** 2
            )
            X_full[i] = Xa[i] + t * D[i]
        if search.size:
            fresh = _residual(Aa[search], Sa[search], Q, X_full[search], q_norm)
            for field, value in zip(r_full, fresh, strict=True):
                field[search] = value
        X[active[ok]] = X_full[ok]
        active, r = active[ok], _member(r_full, ok)
        if active.size == 0:
            break
    return X, iterations, residual, accepted


def solve_care_batch(A: np.ndarray, B: np.ndarray, Q, R, X0=None, **options) -> BatchCareSolution:
    """Stabilising solutions of Aᵢᵀ X + X Aᵢ − X Bᵢ R⁻¹ Bᵢᵀ X + Q = 0 for a batch.

    Newton–Kleinman from ``X0`` for all members at once, with the kernels, step rule and
    acceptance test of :func:`solve_care` (each step one batched ``numpy.linalg.solve`` on
    the (B, p, p) symmetric Kronecker systems, p = m(m+1)/2). Members that are not
    accepted within ``max_iter`` steps, and all members when ``X0`` is None, are solved by
    :func:`solve_care` one by one (warm from their X0 when given). The same as
    ``CareSolver(Q, R, **options).solve_batch(A, B, X0)``.

    Args:
        A: State matrices, shape (B, m, m).
        B: Input matrices, shape (B, m, k).
        Q: State weight, shape (m, m), symmetric.
        R: Input weight, shape (k, k), symmetric positive definite.
        X0: Symmetric warm starts, shape (B, m, m), or None.
        **options: ``tol`` (relative residual to accept, default 1e-10) and ``max_iter``
            (Newton steps of the vectorised run, default 8), as for :func:`solve_care`.

    Returns:
        The solutions and per-member diagnostics.

    Raises:
        StateShapeError: On inconsistent shapes.
        ParameterError: On bad weights or options.
        RiccatiError: If a member's fallback finds no stabilising solution.
    """
    return CareSolver(Q, R, **options).solve_batch(A, B, X0)
