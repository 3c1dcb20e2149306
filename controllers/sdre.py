"""SDRE control, equations (8)–(13), and the per-tick Riccati gain it needs.

The SDC pair is equation (7), A(x) = [[0, I], [0, −M⁻¹C]], B(x) = [[0], [M⁻¹]]
(:mod:`rbc.sdc`).
"""

from __future__ import annotations

from typing import NamedTuple

import numba
import numpy as np
from scipy.linalg import lapack

from controllers.base import (
    Controller,
    ControlOutput,
    LearningLaw,
    ReferenceSample,
    assemble,
    same_point,
    saturate,
)
from controllers.command_kernel import (
    WITH_SLIDING_MODE,
    command_into,
    command_plan,
    tracking_errors_into,
)
from controllers.compensation import ModelCompensation
from controllers.ilc import IterativeLearning
from controllers.riccati import CareSolution, CareSolver
from controllers.sliding_mode import SlidingMode, sliding_term_into
from rbc.contact import MeasuredContact, PlaneContact
from rbc.control import Measurement
from rbc.dynamics import mirror_upper_into
from rbc.exceptions import ParameterError, RiccatiError
from rbc.jit import IN_VECTOR, MATRIX, VECTOR, jit
from rbc.model import DynamicsTerms, RobotModel
from rbc.sdc import sdc_buffers, sdc_pair
from rbc.validation import spd_matrix


def inverse_spd(M: np.ndarray) -> np.ndarray:
    """Inverse of a symmetric positive definite matrix by Cholesky, exactly symmetric.

    Args:
        M: Symmetric positive definite matrix, shape (n, n) (a mass matrix [kg, kg m²]).

    Returns:
        M⁻¹, shape (n, n); falls back to ``numpy.linalg.inv`` when the Cholesky
        factorisation fails (M not numerically positive definite).
    """
    c, info = lapack.dpotrf(M)
    if info == 0:
        inv, info = lapack.dpotri(c, overwrite_c=True)  # upper triangle only
        if info == 0:
            mirror_upper_into(inv)
            return inv
    return np.linalg.inv(M)


@jit(VECTOR(IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def _quartic_flat(h0, h1, h2, h3, h4):  # pragma: no cover - compiled (via _quartic)
    out = np.empty_like(h0)
    for i in range(h0.size):
        out[i] = (h0[i] - h3[i]) * 5.0 - (h1[i] - h2[i]) * 10.0 + h4[i]
    return out


def _quartic(*h: np.ndarray) -> np.ndarray:
    """5 h0 − 10 h1 + 10 h2 − 5 h3 + h4 of five arrays of one shape, compiled (one pass)."""
    return _quartic_flat(*(x.reshape(-1) for x in h)).reshape(h[0].shape)


#: ``tuple.__new__``: builds a NamedTuple without its Python-level ``__new__`` (per tick).
_new = tuple.__new__

#: A C-contiguous matrix, only read (BLAS's operand in :func:`linear_feedback_into`).
_IN_C_MATRIX = numba.types.Array(numba.float64, 2, "C", readonly=True)
_IN_C_VECTOR = numba.types.Array(numba.float64, 1, "C", readonly=True)


@jit(numba.void(VECTOR, _IN_C_VECTOR, _IN_C_VECTOR, _IN_C_MATRIX, _IN_C_MATRIX))
def linear_feedback_into(out, e, e_dot, A, B):  # pragma: no cover - compiled
    """−(A e + B ė), (n,), written into ``out``: the SDRE laws' feedback of one state.

    The products are BLAS's (``np.dot``), as numpy's ``A @ e``: the same numbers.

    Args:
        out: Output, (n,) [N or N m].
        e: q − r, (n,).
        e_dot: q̇ − ṙ, (n,).
        A: Gain on e, (n, n) (K_SP, or K_p).
        B: Gain on ė, (n, n) (K_SD, or K_d).
    """
    a = np.dot(A, e)
    b = np.dot(B, e_dot)
    for i in range(out.shape[0]):
        out[i] = -(a[i] + b[i])


@jit(
    numba.void(
        MATRIX, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, _IN_C_MATRIX, _IN_C_MATRIX,
        IN_VECTOR, IN_VECTOR, IN_VECTOR,
    )
)  # fmt: skip
def feedback_parts_into(out, q, v, r, rd, A, B, gamma, phi, neg_k_d):  # pragma: no cover
    """The feedback and robust parts of one state in one call, into ``out`` (2, n).

    Row 0: :func:`linear_feedback_into` of e = q − r, ė = q̇ − ṙ; row 1: the sliding
    mode's :func:`~controllers.sliding_mode.sliding_term_into` (left alone when ``gamma``
    is empty: no sliding mode).
    """
    n = q.shape[0]
    e = np.empty(n)
    e_dot = np.empty(n)
    tracking_errors_into(e, e_dot, q, v, r, rd)
    linear_feedback_into(out[0], e, e_dot, A, B)
    if gamma.shape[0]:
        sliding_term_into(out[1], e, e_dot, gamma, phi, neg_k_d)


#: An empty vector: no sliding mode in :func:`feedback_parts_into`.
_NONE = np.empty(0)

#: No learned feedforward in :func:`~controllers.command_kernel.command_into` (no grid rows).
_NO_ROWS = np.empty((0, 0))


class GainSolve(NamedTuple):
    """One tick's Riccati solution, before :meth:`RiccatiGain.accept` takes it.

    Attributes:
        X: The solution K(x), shape (2n, 2n) (or (B, 2n, 2n) for a batch).
        residual: Its relative CARE residual (largest of the batch) [dimensionless].
        recovered: Whether a fallback was needed (count of members for a batch).
        newton_steps: Newton–Kleinman (and chord) steps of the warm solve (0 for a cold
            one).
        fresh: False when no method succeeded and the last good solution is held.
        factors: LU factors of the newest Lyapunov operator of the warm solve
            (:attr:`~controllers.riccati.NewtonRun.factors`), for the next tick's first
            step; None when there are none.
    """

    X: np.ndarray
    residual: float
    recovered: int
    newton_steps: int
    fresh: bool
    factors: tuple | None = None


class RiccatiGain:
    """K(x) of equation (10), solved at every tick, warm-started from the last ticks.

    The warm start is the polynomial extrapolation of the last solutions (order
    ``extrapolation``: 0 the previous solution, 1 linear, 2 quadratic, … 4 quartic). At
    1 kHz along the leg's gait the quartic prediction's relative residual is ≈ 2e-10
    (median; the quadratic one's 1e-7), so one step reaches the tolerance at almost every
    tick, and that step is a chord step: a triangular solve with the LU factors of the
    last Lyapunov operator factorised, carried from tick to tick
    (:meth:`~controllers.riccati.CareSolver.newton_run`), instead of assembling and
    factorising a new one; a full Newton step (new factors) follows when it falls short.
    A start that fails is retried from the previous solution, then the fallback chain of
    :func:`~controllers.riccati.solve_care` runs.

    Args:
        n: Number of joints (the state has 2n entries).
        Q: State weight, shape (2n, 2n), or its diagonal (2n,).
        R: Input weight, shape (n, n), or its diagonal (n,), or a scalar.
        extrapolation: Order of the warm-start extrapolation, 0 to 4.
        tol: Relative CARE residual to accept [dimensionless].

    Attributes:
        recoveries: Solves where the first-choice method failed and a fallback (or the
            last good gain) was used, since :meth:`reset`.
        solves: Number of solves since :meth:`reset`.
        max_residual: Largest relative CARE residual accepted since :meth:`reset`.
        newton_steps: Newton–Kleinman (and chord) steps of the accepted warm solves since
            :meth:`reset`.
        factorisations: Accepted warm solves that factorised a new Lyapunov operator (the
            others reused the carried LU factors only) since :meth:`reset`.
    """

    def __init__(self, n: int, Q, R, *, extrapolation: int = 4, tol: float = 1e-10) -> None:
        if extrapolation not in (0, 1, 2, 3, 4):
            raise ParameterError(f"extrapolation must be 0, 1, 2, 3 or 4, got {extrapolation!r}")
        self.n = n
        self.Q = spd_matrix("Q", Q, 2 * n)
        self.R = spd_matrix("R", R, n)
        self.R_inv = np.linalg.inv(self.R)
        self.extrapolation = extrapolation
        self.care = CareSolver(self.Q, self.R, tol=tol)
        self._sdc = sdc_buffers(n)
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the counters."""
        self.X: np.ndarray | None = None
        self._history: list[np.ndarray] = []  # last solutions, newest first
        self._factors: tuple | None = None  # LU of the newest Lyapunov operator
        self.recoveries = 0
        self.solves = 0
        self.max_residual = 0.0
        self.newton_steps = 0
        self.factorisations = 0

    def sdc_pair(self, M_inv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A, B of equation (7) from M⁻¹ (n, n) and C (n, n) (:func:`rbc.sdc.sdc_pair`).

        Reuses two buffers (whole arrays: a deepcopy of a view would detach it).
        """
        return sdc_pair(M_inv, C, out=self._sdc)

    def predict(self) -> np.ndarray | None:
        """Warm start for the next solve, shape (2n, 2n), or None before the first."""
        h = self._history
        order = min(self.extrapolation, len(h) - 1)
        if order < 0:
            return None
        if order == 0:
            return h[0]
        if order == 1:
            return 2.0 * h[0] - h[1]
        if order == 2:
            return 3.0 * (h[0] - h[1]) + h[2]
        if order == 3:  # 4 h0 − 6 h1 + 4 h2 − h3, in place on one new array
            start = np.add(h[0], h[2])
            start *= 4.0
            rest = h[1] * 6.0
            rest += h[3]
            start -= rest
            return start
        return _quartic(h[0], h[1], h[2], h[3], h[4])

    def cold_solution(self, A: np.ndarray, B: np.ndarray) -> CareSolution:
        """The CARE solved without a warm start (the first tick of a trial)."""
        return self.care.solve(A, B)

    def compute(self, M_inv: np.ndarray, C: np.ndarray) -> GainSolve:
        """K(x) at the state without changing the gain's history or counters (pure).

        Args:
            M_inv: Inverse mass matrix, shape (n, n).
            C: Coriolis matrix, shape (n, n).

        Raises:
            RiccatiError: On the first solve of a run (nothing to hold) when no method
                finds a stabilising solution.
        """
        A, B = self.sdc_pair(M_inv, C)
        if self.X is None:
            sol = self.cold_solution(A, B)  # raises RiccatiError: nothing to hold
            return GainSolve(sol.X, sol.residual, sol.recovered, 0, True)
        start = self.predict()
        run = self.care.newton_run(A, B, start, self._factors)
        sol = run.solution
        if sol is None and start is not self.X:
            run = self.care.newton_run(A, B, self.X, run.factors)
            sol = run.solution
        if sol is not None:
            return _new(GainSolve, (sol.X, sol.residual, False, sol.iterations, True, run.factors))
        try:
            sol = self.care.solve(A, B)
        except RiccatiError:
            return GainSolve(self.X, 0.0, True, 0, False)  # hold the last good gain
        return GainSolve(sol.X, sol.residual, True, 0, True)

    def accept(self, result: GainSolve) -> np.ndarray:
        """Take a :meth:`compute` result as this tick's solution: history and counters."""
        self.solves += 1
        self.recoveries += int(result.recovered)
        self.newton_steps += result.newton_steps
        if result.fresh:
            self.max_residual = max(self.max_residual, result.residual)
            if result.factors is not None and result.factors is not self._factors:
                self.factorisations += 1
            self._factors = result.factors
            self.X = result.X
            self._history.insert(0, result.X)
            del self._history[self.extrapolation + 1 :]
        return result.X

    def solve(self, M_inv: np.ndarray, C: np.ndarray) -> np.ndarray:
        """K(x), the stabilising CARE solution at the state, shape (2n, 2n); accepted."""
        return self.accept(self.compute(M_inv, C))


class ColdRiccatiGain(RiccatiGain):
    """The slow reference path: a cold CARE solve at every tick, no warm start.

    Each tick solves with scipy's QZ method on the diagonally scaled problem and polishes
    with Newton–Kleinman (:meth:`~controllers.riccati.CareSolver.solve_scaled`); about
    ten times the cost of :class:`RiccatiGain`. Swap it into a controller
    (``controller.gain = ColdRiccatiGain(n, Q, R)``) to check or time the fast path.
    """

    def compute(self, M_inv: np.ndarray, C: np.ndarray) -> GainSolve:
        """K(x) solved from scratch, shape (2n, 2n); pure."""
        A, B = self.sdc_pair(M_inv, C)
        try:
            sol = self.care.solve_scaled(A, B)
        except RiccatiError:
            if self.X is None:
                raise
            return GainSolve(self.X, 0.0, True, 0, False)
        recovered = sol.recovered or sol.method != "schur-scaled"
        return GainSolve(sol.X, sol.residual, recovered, 0, True)


def check_gain_hold(gain_hold) -> None:
    """ParameterError unless ``gain_hold`` is an integer ≥ 1 (not a bool)."""
    if isinstance(gain_hold, bool) or not isinstance(gain_hold, int | np.integer) or gain_hold < 1:
        raise ParameterError(f"gain_hold must be an integer >= 1, got {gain_hold!r}")


def _memo_at(memo: tuple | None, q: np.ndarray, v: np.ndarray) -> bool:
    """Whether a (q, v, ...) memo was made at the state (q, v)."""
    return memo is not None and same_point(memo[0], q) and same_point(memo[1], v)


class RiccatiController(Controller):
    """Shared structure of the SDRE-family laws: gain, SMC, ILC, compensation.

    ``gain_hold`` trades accuracy for speed: the Riccati solution K, the M⁻¹ it was
    computed with and the feedback gains derived from them are held for that many ticks
    (a zero-order hold on the gains; the errors e, ė and the other parts are still
    evaluated at every tick). 1, the default, is the exact per-tick SDRE.

    ``defer_gain`` moves the Riccati solve out of :meth:`command`, for a real-time loop
    whose deadline is the command: :meth:`update` (which a loop runs after writing the
    command) solves at the tick's accepted state and derives the feedback gains, and the
    next command uses them — a gain one tick (``gain_hold`` ticks) old. The solves are
    those of the undeferred law, at the same states from the same warm starts (the same
    K_k, bit for bit); only the tick they act on moves one on. The command then evaluates
    M, C, G at its state and the parts, never a Riccati equation (except the first tick
    after :meth:`reset`, which has no gain to hold yet).

    :meth:`command` is pure; it memoises its last Riccati solve so that :meth:`update`
    (once per accepted tick) accepts it into the warm-start history without solving again.
    Subclasses implement :meth:`feedback`.

    Args:
        robot: The controller's model.
        Q: State weight (2n, 2n) or its diagonal; Table 2 for the leg.
        R: Input weight (n, n), diagonal or scalar.
        contact: The contact for T_e in u_add: the modelled one (a
            :class:`rbc.contact.PlaneContact`), the load cell's
            (:class:`rbc.contact.MeasuredContact`, fed by :meth:`sense`), or ``None``.
        sliding_mode: Optional robust term added to the command.
        learning: Optional learned feedforward (a LearningLaw, e.g. the ILC H(t)).
        effort_limit: Saturation limits (n,); default the URDF's.
        gain_hold: Ticks to hold K and the gains derived from it (≥ 1; 1 = solve at
            every tick).
        defer_gain: Solve in :meth:`update` for the next command instead of in
            :meth:`command` (a one-tick-old gain; see above).
    """

    def __init__(
        self,
        robot: RobotModel,
        Q,
        R,
        *,
        contact: PlaneContact | MeasuredContact | None = None,
        sliding_mode: SlidingMode | None = None,
        learning: LearningLaw | None = None,
        effort_limit: np.ndarray | None = None,
        gain_hold: int = 1,
        defer_gain: bool = False,
    ) -> None:
        super().__init__(robot, effort_limit)
        check_gain_hold(gain_hold)
        self.gain = RiccatiGain(robot.n, Q, R)
        self.compensation = ModelCompensation(contact)
        self.sliding_mode = sliding_mode
        self.learning = learning
        self.gain_hold = int(gain_hold)
        self.defer_gain = bool(defer_gain)
        self._gain_cache: tuple[np.ndarray, np.ndarray, tuple] | None = None
        # parts reads only G and R of the terms once a gain is held (see command)
        self._light = (
            type(self).parts is RiccatiController.parts
            and type(self).model_terms is Controller.model_terms
            and type(self.compensation) is ModelCompensation
        )
        # ... and then it is one compiled call (command_into) for these parts
        self._one_call = (
            self._light
            and self.linear_feedback
            and (sliding_mode is None or type(sliding_mode) is SlidingMode)
            and robot.coupling is None
        )
        self._plan: list | None = None  # see _command_plan
        self._reset_hold()

    def _reset_hold(self) -> None:
        self._held: tuple[np.ndarray, np.ndarray] | None = None  # (M⁻¹, K)
        self._age = 0  # ticks since the held K was solved
        self._keep = False  # the next update holds K one more tick (keep_gain)
        self._memo: tuple | None = None  # (q, v, M⁻¹, GainSolve) of the last command
        self._terms: tuple | None = None  # (q, v, terms) of the last deferred command

    def reset(self) -> None:
        """Forget the warm start, the held gains and the counters (the learned H is kept)."""
        super().reset()
        self.gain.reset()
        self._reset_hold()
        self._gain_cache = None
        if isinstance(self.compensation.contact, MeasuredContact):
            self.compensation.contact.reset()

    def sense(self, measurement: Measurement) -> None:
        """Hold the load cell's force for T_e when the contact is measured (else nothing).

        :class:`rbc.control.ContactSensing`: the tick calls it before :meth:`command`.
        """
        contact = self.compensation.contact
        if isinstance(contact, MeasuredContact):
            contact.hold(measurement.force)

    @property
    def recoveries(self) -> int:
        """Riccati solves that needed a fallback since :meth:`reset`."""
        return self.gain.recoveries

    def end_trial(self, trial: int) -> None:
        """Let the learning law learn from the whole trial (the ILC rule (27))."""
        if self.learning is not None:
            self.learning.end_trial()

    #: Whether :meth:`feedback` is −(A e + B ė) with (A, B) = :meth:`gains` (cached).
    linear_feedback = False

    def feedback(
        self, e: np.ndarray, e_dot: np.ndarray, M_inv: np.ndarray, K: np.ndarray
    ) -> np.ndarray:
        """The optimal feedback part from the Riccati solution K, shape (n,)."""
        raise NotImplementedError

    def cached(self, M_inv: np.ndarray, K: np.ndarray, make) -> tuple:
        """``make(M_inv, K)``, recomputed only when (M_inv, K) are new arrays (held gains)."""
        cache = self._gain_cache
        if cache is not None and cache[0] is M_inv and cache[1] is K:
            return cache[2]
        value = make(M_inv, K)
        self._gain_cache = (M_inv, K, value)
        return value

    def inverse(self, M: np.ndarray) -> np.ndarray:
        """M⁻¹ of the mass matrix (Cholesky), shape (n, n)."""
        return inverse_spd(M)

    def gains(self, M_inv: np.ndarray, K: np.ndarray):
        """The feedback gains :meth:`feedback` derives from (M⁻¹, K) (subclasses; cached)."""
        raise NotImplementedError

    def riccati(self, q, v, terms: DynamicsTerms) -> tuple[np.ndarray, np.ndarray]:
        """(M⁻¹, K) for a command at (q, v): held from an earlier tick, or solved now.

        Pure in its results: it only memoises (the solve, or with ``defer_gain`` the
        model terms) for :meth:`update` at the same state.
        """
        if self._held is not None and (self.defer_gain or self._age < self.gain_hold):
            if self.defer_gain and terms.M is not None:
                self._terms = (q, v, terms)  # for update's solve at this state
            return self._held
        return self._solve(q, v, terms)

    def _solve(self, q, v, terms: DynamicsTerms) -> tuple[np.ndarray, np.ndarray]:
        """Solve K at (q, v) without accepting it (memoised for :meth:`update`)."""
        M_inv = self.inverse(terms.M)
        result = self.gain.compute(M_inv, terms.C)
        self._memo = (q, v, M_inv, result)
        return M_inv, result.X

    def keep_gain(self) -> None:
        """With ``defer_gain``: the next :meth:`update` holds K one more tick, unsolved.

        A real-time loop that is behind sheds the deferred solve this way
        (:class:`realtime.loop.LoopConfig`'s ``shed_after``): the next command uses the
        gain of the tick before, one tick older, as with ``gain_hold``; the update after
        solves again at its own state (its warm start extrapolated over the held tick).
        Without ``defer_gain`` (the solve is the command's, already done) nothing changes.
        """
        self._keep = self.defer_gain and self._held is not None

    def update(self, t, q, v, ref: ReferenceSample, out) -> None:
        """Accept this tick's Riccati solution (warm-start history, held gain, counters).

        With ``defer_gain`` the solve happens here, at (q, v), and the feedback gains of
        the next command are derived from it here too — unless :meth:`keep_gain` was
        called since the last update.
        """
        if self._keep:
            self._keep = False
        elif self._held is None or self._age >= self.gain_hold:
            if not _memo_at(self._memo, q, v):
                known = self._terms
                self._solve(q, v, known[2] if _memo_at(known, q, v) else self.model_terms(q, v))
            memo = self._memo
            self._held = (memo[2], self.gain.accept(memo[3]))
            self._age = 0
            if self.defer_gain:
                if self._one_call:
                    self._command_plan()  # the gains and the next command's plan
                else:
                    self.cached(*self._held, self.gains)
        self._memo = self._terms = None
        self._age += 1
        if self.learning is not None:
            self.learning.observe(t, q, v, ref, out)

    def command(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample):
        """The saturated command with its parts; pure.

        With ``defer_gain`` and a gain held from the last :meth:`update`, the command needs
        of the model terms only G and R (u_add): M and C — the next solve's — are left to
        :meth:`update`, after a real-time loop's write. The numbers are the same (the terms
        at one state do not depend on which of them are computed).
        """
        if self.defer_gain and self._held is not None and self._light and q.ndim == 1:
            if self._one_call:
                return self._command_one_call(t, q, v, ref)
            robot = self.robot
            terms = _new(DynamicsTerms, (None, None, robot.gravity(q), robot.joint_friction(v)))
            return assemble(*self.parts(t, q, v, ref, terms), self.effort_limit)
        return super().command(t, q, v, ref)

    def _command_one_call(self, t, q, v, ref: ReferenceSample) -> ControlOutput:
        """The deferred command by :func:`~controllers.command_kernel.command_into`.

        The numbers of :meth:`parts` and :func:`rbc.control.assemble` at the held
        gain, from G(q), numpy's tanh(q̇), the contact's Jᵀf and the learned feedforward's
        grid point; its parts are the rows of one (6, n) array.
        """
        robot = self.robot
        q = robot.check_vector(q)
        v = robot.check_vector(v, "v")
        plan = self._command_plan()
        learning = self.learning
        if learning is None:
            H, k, w = _NO_ROWS, 0, 0.0
        elif type(learning) is IterativeLearning and learning.batch is None:
            H = learning.H
            k, w = learning.grid_point(t)
            if k < 0 or k >= H.shape[0]:  # held beyond the grid: any row index past it
                k = -1 if k < 0 else H.shape[0]
        else:  # any other learned feedforward: one row, held
            H, k, w = np.asarray(learning.feedforward(t, q, v, ref), dtype=float)[None], 0, 0.0
        contact = self.compensation.contact
        generalized = self._zero if contact is None else contact.generalized_force(q)
        out = np.empty((6, robot.n))
        g, tanh_v = robot.gravity_unchecked(q), np.tanh(v)
        command_into(out, q, v, ref.r, ref.rd, plan[3], plan[5], H, k, w, g, tanh_v, generalized)
        if not plan[4]:  # a limit <= 0: numpy's saturation (its signed zeros)
            out[0] = saturate(out[1], self.effort_limit)
        return _new(ControlOutput, (out[0], out[1], out[2], out[3], out[4], out[5]))

    def _command_plan(self) -> list:
        """[held gain, sliding mode, limit, plan, limits > 0, flags] of :func:`command_into`.

        One plan array is kept; its gain rows are rewritten for a new held gain (each
        :meth:`update` with ``defer_gain``, after the loop's write), the rest rebuilt when
        the sliding mode or the limits are other objects.
        """
        plan, held, smc, limit = self._plan, self._held, self.sliding_mode, self.effort_limit
        if plan is not None and plan[0] is held and plan[1] is smc and plan[2] is limit:
            return plan
        A, B = self.cached(*held, self.gains)
        if plan is None or plan[1] is not smc or plan[2] is not limit:
            flags = 0 if smc is None else WITH_SLIDING_MODE
            made = command_plan(A, B, smc, self.robot, limit)
            plan = self._plan = [held, smc, limit, made, bool(np.all(limit > 0.0)), flags]
        else:
            n = A.shape[0]
            plan[3][:n], plan[3][n : 2 * n] = A, B
            plan[0] = held
        return plan

    def parts(self, t, q, v, ref: ReferenceSample, terms: DynamicsTerms):
        """Feedback from K(x), sliding mode, learned feedforward and u_add; pure.

        For one state of a law whose feedback is linear in (e, ė) (:attr:`linear_feedback`)
        the feedback and the sliding mode are one compiled call
        (:func:`feedback_parts_into`), with the numbers of the separate ones.
        """
        M_inv, K = self.riccati(q, v, terms)
        smc = self.sliding_mode
        if self.linear_feedback and q.ndim == 1 and (smc is None or type(smc) is SlidingMode):
            A, B = self.cached(M_inv, K, self.gains)
            out = np.empty((2, q.shape[0]))
            sliding = (_NONE,) * 3 if smc is None else (smc.gamma, smc.phi, smc.neg_k_d)
            feedback_parts_into(out, q, v, ref.r, ref.rd, A, B, *sliding)
            feedback, robust = out[0], (self._zero if smc is None else out[1])
        else:
            e = q - ref.r
            e_dot = v - ref.rd
            feedback = self.feedback(e, e_dot, M_inv, K)
            robust = self._zero if smc is None else smc.term(e, e_dot)
        learning = self._zero if self.learning is None else self.learning.feedforward(t, q, v, ref)
        return feedback, robust, learning, self.compensation(q, terms)


def sdre_gains(
    K: np.ndarray, M_inv: np.ndarray, R_inv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Position and velocity gains of the SDRE law: R⁻¹BᵀK = [K_p, K_d].

    Args:
        K: CARE solution, shape (2n, 2n), blocks [[K11, K12], [K12ᵀ, K22]].
        M_inv: Inverse mass matrix, shape (n, n).
        R_inv: Inverse input weight, shape (n, n).

    Returns:
        K_p = R⁻¹M⁻¹K12ᵀ and K_d = R⁻¹M⁻¹K22, each shape (n, n).
    """
    n = M_inv.shape[0]
    RM = R_inv @ M_inv
    return RM @ K[n:, :n], RM @ K[n:, n:]


class Sdre(RiccatiController):
    """SDRE tracking control, equations (9) and (13): u = −R⁻¹BᵀK[e; ė] + u_add.

    The arguments are those of :class:`RiccatiController`.
    """

    linear_feedback = True

    def gains(self, M_inv, K):
        """K_p, K_d = R⁻¹BᵀK at a state (:func:`sdre_gains`), each (n, n)."""
        return sdre_gains(K, M_inv, self.gain.R_inv)

    def feedback(self, e, e_dot, M_inv, K):
        """−R⁻¹ M⁻¹ (K12ᵀ e + K22 ė), i.e. −R⁻¹BᵀK[e; ė] (:func:`linear_feedback_into`)."""
        K_p, K_d = self.cached(M_inv, K, self.gains)
        out = np.empty(e.shape[0])
        linear_feedback_into(out, np.ascontiguousarray(e), np.ascontiguousarray(e_dot), K_p, K_d)
        return out
