"""Newton–Kleinman iterations for the CARE, with exact line search and chord steps.

:func:`newton_kleinman` runs the iteration from a start X for one equation (chord steps
with earlier LU factors, stall and divergence stops, the best iterate kept);
:func:`newton_kleinman_batch` runs it for a stack with the same kernels, step rule and
tests. The rules and their constants are documented in :mod:`controllers.riccati`.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controllers.care.lyapunov import lyapunov_resolve, solve_lyapunov
from controllers.care.residual import (
    Residual,
    closed_loop_ext,
    evaluate_residual,
    is_converged,
    is_stabilising,
    member_of,
    relative_residual,
    residual_scale,
)
from controllers.care.weights import Weights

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


#: ``tuple.__new__``: builds a NamedTuple from a tuple without its Python-level ``__new__``
#: (half the cost, on the per-tick path).
_new = tuple.__new__


def line_search_step(alpha: float, delta: float, gamma: float) -> float:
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


class NewtonResult(NamedTuple):
    """The outcome of :func:`newton_kleinman`."""

    X: np.ndarray  # the accepted iterate, else the one with the smallest residual
    iterations: int  # Lyapunov solves
    residual: float  # relative residual of X
    accepted: bool
    reason: str  # why not accepted ("" when accepted)
    stalled: bool  # stopped because the residual stopped falling (X is the best iterate)
    r: Residual  # residual at X
    factors: tuple | None  # factors of the last Lyapunov operator factorised (or given)


def newton_kleinman(
    A: np.ndarray,
    S: np.ndarray,
    X: np.ndarray,
    w: Weights,
    tol: float,
    max_iter: int,
    factors: tuple | None = None,
) -> NewtonResult:
    """Newton–Kleinman in residual-correction form from X, with exact line search.

    Each step solves A_clᵀ D + D A_cl = −res(X) with A_cl = A − S X, i.e. Kleinman's step
    A_clᵀ X⁺ + X⁺ A_cl = −(Q + XSX) written for the correction; X ← X + D, or X + tD with
    t from :func:`line_search_step` when the full step leaves more than ``_LINE_SEARCH_RATIO``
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
        factors: Factors of a Lyapunov operator of this size (from an earlier run's
            result: LU factors of the Kronecker form, or the Schur form of Bartels–Stewart)
            for a first chord step, or None.
    """
    Q, q_norm = w.Q, w.q_norm
    r = evaluate_residual(A, S, Q, X, q_norm)
    best, best_norm, stale, latest = (X, r), math.inf, 0, factors
    for it in range(max_iter + 1):
        norm = r.norm  # the run's own tests (stall, divergence, best) use ‖res‖_F itself
        if not math.isfinite(norm):
            return _failed(best, it, f"non-finite residual after {it} steps", False)
        if is_converged(r, tol):
            if is_stabilising(A, r, X, w.q_min):
                rel = r.norm / residual_scale(r)
                return _new(NewtonResult, (X, it, rel, True, "", False, r, latest))
            why = "converged to a non-stabilising solution"
            return _failed((X, r), it, why, False, latest)
        if norm > _DIVERGENCE_FACTOR * best_norm:
            return _failed(
                best, it, f"diverged (residual {relative_residual(r):.1e})", False, latest
            )
        if norm <= 0.5 * best_norm:
            stale = 0
        else:
            stale += 1
        if norm < best_norm:
            best, best_norm = (X, r), norm
        if stale >= _STALL_STEPS:
            why = f"stalled at residual {relative_residual(best[1]):.1e} after {it} steps"
            return _failed(best, it, why, True, latest)
        if it == max_iter:
            break
        if factors is not None and (
            norm <= _CHORD_RESIDUAL * r.low
            or (it == 0 and _CHORD_NOISY[0] * r.low < norm <= _CHORD_NOISY[1] * r.low)
        ):
            D, factors = lyapunov_resolve(factors, r.res), None
            if D is not None:
                X = X + D
                r = evaluate_residual(A, S, Q, X, q_norm)
                continue
        D, ok, factors = solve_lyapunov(closed_loop_ext(r, A), r.res)  # (−A_cl)ᵀD + D(−A_cl) = res
        if not ok:
            return _failed(best, it, "singular Lyapunov operator", False, latest)
        if factors is not None:
            latest = factors
        X_full = X + D
        r_full = evaluate_residual(A, S, Q, X_full, q_norm)
        if r_full.norm > _LINE_SEARCH_RATIO * norm and math.isfinite(r_full.norm):
            t = line_search_step(norm**2, float(np.vdot(r.res, r_full.res)), r_full.norm**2)
            X_full = X + t * D
            r_full = evaluate_residual(A, S, Q, X_full, q_norm)
        X, r = X_full, r_full
    why = f"residual {relative_residual(best[1]):.1e} > tol after {max_iter} steps"
    return _failed(best, max_iter, why, True, latest)


def _failed(
    best: tuple[np.ndarray, Residual],
    it: int,
    reason: str,
    stalled: bool,
    factors: tuple | None = None,
) -> NewtonResult:
    X, r = best
    return NewtonResult(X, it, float(relative_residual(r)), False, reason, stalled, r, factors)


def newton_kleinman_batch(
    A: np.ndarray, S: np.ndarray, X: np.ndarray, w: Weights, tol: float, max_iter: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """:func:`newton_kleinman` for a stack (b, m, m), with the same kernels, step rule and tests.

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
    r = evaluate_residual(A, S, Q, X, q_norm)
    for it in range(max_iter + 1):
        norm = r.norm  # as in newton_kleinman: the run's own tests use ‖res‖_F
        done = is_converged(r, tol)
        if np.any(done):
            idx = active[done]
            member = member_of(r, done)
            stable = is_stabilising(A[idx], member, X[idx], w.q_min)
            accepted[idx[stable]] = True
            residual[idx] = relative_residual(member)
            iterations[idx] = it
        b = best_norm[active]
        stale[active] = np.where(norm <= 0.5 * b, 0, stale[active] + 1)
        best_norm[active] = np.minimum(b, norm)
        keep = ~done & np.isfinite(norm) & (norm <= _DIVERGENCE_FACTOR * b)
        keep &= stale[active] < _STALL_STEPS
        if it == max_iter or not np.any(keep):
            break
        active, r = active[keep], member_of(r, keep)
        Aa, Sa, Xa = A[active], S[active], X[active]
        D, ok, _ = solve_lyapunov(closed_loop_ext(r, Aa), r.res)
        X_full = Xa + D
        r_full = evaluate_residual(Aa, Sa, Q, X_full, q_norm)
        search = np.flatnonzero(
            ok & (r_full.norm > _LINE_SEARCH_RATIO * r.norm) & np.isfinite(r_full.norm)
        )
        for i in search:
            t = line_search_step(
                r.norm[i] ** 2, float(np.vdot(r.res[i], r_full.res[i])), r_full.norm[i] ** 2
            )
            X_full[i] = Xa[i] + t * D[i]
        if search.size:
            fresh = evaluate_residual(Aa[search], Sa[search], Q, X_full[search], q_norm)
            for field, value in zip(r_full, fresh, strict=True):
                field[search] = value
        X[active[ok]] = X_full[ok]
        active, r = active[ok], member_of(r_full, ok)
        if active.size == 0:
            break
    return X, iterations, residual, accepted
