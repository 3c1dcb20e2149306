"""The Lyapunov equations of Newton–Kleinman, in symmetric Kronecker form.

Each Newton step of the CARE solver solves Mᵀ D + D M = rhs for a symmetric D. For up to
:data:`KRONECKER_MAX_STATES` states the operator restricted to symmetric matrices is a
p × p matrix (p = m(m+1)/2) built by one gather from precomputed indices
(:func:`kronecker_plan`, :func:`kronecker_system`, compiled, also for a stack of
equations) and solved by LAPACK (``dgesv`` for one equation, whose LU factors a chord step
reuses: :func:`lyapunov_resolve`; numpy's batched solve for a stack); larger systems use
Bartels–Stewart (scipy's real Schur form and LAPACK's dtrsyl), whose Schur factors a chord
step reuses the same way (a triangular Sylvester solve instead of a Schur decomposition:
about a third of the cost at 86 states).
"""

from __future__ import annotations

from functools import lru_cache
from typing import NamedTuple

import numba
import numpy as np
import scipy.linalg
from scipy.linalg import lapack

from rbc.jit import (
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

#: Largest state dimension whose Lyapunov equations are solved in symmetric Kronecker form;
#: the gather plan has (n(n+1)/2)² entries. Larger systems use Bartels–Stewart (scipy).
KRONECKER_MAX_STATES = 12


class SchurFactors(NamedTuple):
    """Real Schur form Mᵀ = U T Uᵀ of a Bartels–Stewart solve, kept for chord steps."""

    T: np.ndarray  # (n, n) quasi-upper-triangular
    U: np.ndarray  # (n, n) orthogonal


_trsyl = lapack.get_lapack_funcs("trsyl", (np.empty((1, 1)),))


class KroneckerPlan(NamedTuple):
    """Precomputed indices of the symmetric Kronecker form of D ↦ Mᵀ D + D M."""

    upper: np.ndarray  # (p,) flat indices of the upper triangle of an (n, n) matrix
    unpack: np.ndarray  # (n, n) index into the p parameters for every entry of X
    first: np.ndarray  # (p, p) flat indices into [M.ravel(), 0] of the first term
    second: np.ndarray  # (p, p) the same for the second term (n·n, the zero, if none)


@lru_cache(maxsize=8)
def kronecker_plan(n: int) -> KroneckerPlan:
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
    return KroneckerPlan(upper, unpack, first, second)


@jit(
    numba.types.Tuple((MATRIX, VECTOR))(
        IN_VECTOR, IN_INDEX_MATRIX, IN_INDEX_MATRIX, IN_MATRIX, IN_INDEX
    )
)
def kronecker_system(m_ext, first, second, rhs, upper):  # pragma: no cover - compiled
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


@jit(
    numba.types.Tuple((STACK, MATRIX))(
        IN_MATRIX, IN_INDEX_MATRIX, IN_INDEX_MATRIX, IN_STACK, IN_INDEX
    )
)
def kronecker_systems(m_ext, first, second, rhs, upper):  # pragma: no cover - compiled
    """:func:`kronecker_system` for each member: m_ext (b, n·n + 1), rhs (b, n, n).

    Returns:
        The operators transposed (b, p, p) and the right-hand sides (b, p).
    """
    nb = rhs.shape[0]
    p = upper.size
    op_t = np.empty((nb, p, p))
    b = np.empty((nb, p))
    for k in range(nb):
        op_t[k], b[k] = kronecker_system(m_ext[k], first, second, rhs[k], upper)
    return op_t, b


def solve_lyapunov(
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
        one equation the factors for :func:`lyapunov_resolve` (the LU factors of its
        Kronecker-form operator, or the :class:`SchurFactors` of Bartels–Stewart), else
        None. For one equation D is None when the
        operator is singular (M has eigenvalues with λ_i + λ_j = 0) or the solve fails.
    """
    n = rhs.shape[-1]
    if rhs.ndim == 2:
        if n <= KRONECKER_MAX_STATES:  # LAPACK's dgesv on the p × p system
            plan = kronecker_plan(n)
            # op_t (p, p): the operator transposed (C order); op_t.T is Fortran order, no
            # copy; positional overwrite_a = overwrite_b = 1
            op_t, b = kronecker_system(m_ext, plan.first, plan.second, rhs, plan.upper)
            lu, piv, d, info = lapack.dgesv(op_t.T, b, 1, 1)
            if info != 0:
                return None, False, None
            return d[plan.unpack], True, (lu, piv)
        m = m_ext[:-1].reshape(n, n)
        try:  # Bartels–Stewart as scipy's solve_continuous_lyapunov(m.T, rhs), factors kept
            T, U = scipy.linalg.schur(m.T, output="real")
        except (np.linalg.LinAlgError, ValueError):
            return None, False, None
        factors = SchurFactors(T, U)
        d = lyapunov_resolve(factors, rhs)
        if d is None:
            return None, False, None
        return d, True, factors
    nb = rhs.shape[0]
    if n > KRONECKER_MAX_STATES:  # one Bartels–Stewart solve per member
        D = np.zeros_like(rhs)
        ok = np.zeros(nb, dtype=bool)
        for i in range(nb):
            d, ok[i], _ = solve_lyapunov(m_ext[i], rhs[i])
            if ok[i]:
                D[i] = d
        return D, ok, None
    plan = kronecker_plan(n)
    p = plan.upper.size
    op_t, b = kronecker_systems(m_ext, plan.first, plan.second, rhs, plan.upper)
    op = op_t.transpose(0, 2, 1)  # (b, p, p)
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


def lyapunov_resolve(factors: tuple, rhs: np.ndarray) -> np.ndarray | None:
    """D from the factors of an earlier operator (a chord step), (n, n); None on failure.

    ``factors``: the LU factors of a Kronecker-form operator, or the :class:`SchurFactors`
    of a Bartels–Stewart solve (then D = U Y Uᵀ with T Y + Y Tᵀ = Uᵀ rhs U, LAPACK's
    dtrsyl, exactly symmetrised).
    """
    n = rhs.shape[-1]
    if isinstance(factors, SchurFactors):
        T, U = factors
        y, scale, info = _trsyl(T, T, U.T @ (rhs @ U), tranb="T")
        if info < 0:
            return None
        y *= scale  # as scipy's solve_continuous_lyapunov (info 1: a perturbed T)
        d = U @ y @ U.T
        if not np.all(np.isfinite(d)):
            return None
        return 0.5 * (d + d.T)
    plan = kronecker_plan(n)
    d, info = lapack.dgetrs(factors[0], factors[1], rhs.ravel()[plan.upper], 0, 1)
    if info != 0:
        return None
    return d[plan.unpack]
