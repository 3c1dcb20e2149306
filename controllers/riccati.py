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
from typing import NamedTuple

import numpy as np

from controllers.care.direct import DIRECT_METHODS, start_schur_scaled
from controllers.care.lyapunov import KRONECKER_MAX_STATES
from controllers.care.newton import newton_kleinman, newton_kleinman_batch
from controllers.care.residual import (
    evaluate_residual,
    is_stabilising,
    relative_residual,
    residual_scale,
    rounding_floor,
)
from controllers.care.weights import (
    Weights,
    as_matrix,
    check_finite,
    check_options,
    input_weight,
    symmetrised,
    validated_inputs,
    weights_of,
)
from rbc.exceptions import RiccatiError, StateShapeError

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
    A, B, Q, R, X = validated_inputs(A, B, Q, R, X)
    Q = symmetrised(Q)
    S = B @ np.linalg.solve(R, B.T)
    r = evaluate_residual(A, S, Q, X, math.sqrt(np.vdot(Q, Q)))
    return float(relative_residual(r))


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
    A, B, Q, R, X0 = validated_inputs(A, B, Q, R, X0)
    check_options(tol, max_iter)
    w = weights_of(Q, R)
    return _solve(A, B, w, input_weight(B, w), X0, tol, max_iter)


def _solve(
    A: np.ndarray,
    B: np.ndarray,
    w: Weights,
    S: np.ndarray,
    X0: np.ndarray | None,
    tol: float,
    max_iter: int,
) -> CareSolution:
    """Warm Newton from X0, then the direct methods; inputs already validated."""
    tried: list[str] = []
    if X0 is not None:
        nk = newton_kleinman(A, S, X0, w, tol, max_iter)
        if nk.accepted:
            return CareSolution(nk.X, "newton-kleinman", nk.iterations, nk.residual, False)
        tried.append(f"newton-kleinman from X0: {nk.reason}")
    check_finite(A=A, B=B)

    for index, (method, start) in enumerate(DIRECT_METHODS):
        try:
            X_start = start(A, B, w.Q, w.R, S, w.t)
        except (np.linalg.LinAlgError, ValueError) as exc:
            tried.append(f"{method}: {type(exc).__name__}: {exc}")
            continue
        if not np.all(np.isfinite(X_start)):
            tried.append(f"{method}: non-finite solution")
            continue
        nk = newton_kleinman(A, S, X_start, w, tol, max_iter)
        if nk.accepted:
            recovered = X0 is not None or index > 0
            return CareSolution(nk.X, method, nk.iterations, nk.residual, recovered)
        tried.append(f"{method} + Newton polish: {nk.reason}")
        if nk.stalled:
            floor = rounding_floor(A, S, w.Q, nk.X, float(residual_scale(nk.r)))
            if floor > tol and is_stabilising(A, nk.r, nk.X):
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
        check_options(tol, max_iter)
        self._w = weights_of(Q, R)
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
            X0 = symmetrised(as_matrix("X0", X0, self._shape_a))
        S = input_weight(B, self._w)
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
        S = input_weight(B, w)
        try:
            X_start = start_schur_scaled(A, B, w.Q, w.R, S, w.t)
        except (np.linalg.LinAlgError, ValueError):
            X_start = None
        if X_start is not None and np.all(np.isfinite(X_start)):
            nk = newton_kleinman(A, S, X_start, w, self.tol, self.max_iter)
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
        S = input_weight(B, w)
        nk = newton_kleinman(A, S, X0, w, self.tol, self.max_iter, factors)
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
            S = input_weight(B, self._w)  # B R⁻¹ Bᵀ, (b, m, m)
            X, iterations, residual, accepted = newton_kleinman_batch(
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
        factors: Factors of the newest Lyapunov operator (an opaque object for the next
            run's first chord step: LU factors of the Kronecker form, or for
            m > ``KRONECKER_MAX_STATES`` the Schur form of Bartels–Stewart), or None (no
            Lyapunov solve).
    """

    solution: CareSolution | None
    factors: tuple | None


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
