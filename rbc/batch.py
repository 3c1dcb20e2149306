"""Many independent plants stepped together: batched CARE, PD-SDRE step and closed loop.

For sweeps (Monte Carlo over plant parameters or initial states) the per-tick Python
overhead of B serial runs is paid once for the batch: the dynamics, the Riccati solves
(vectorised Newton–Kleinman on a (B, p, p) stack of symmetric Kronecker systems), the
gains and the plant integration (:func:`rk45_interval`, B RK45 integrations advanced
together) are NumPy operations over a leading batch axis. Robot-specific dynamics come
in through :class:`BatchDynamics` (e.g. ``robots.prosthesis.batch_leg.BatchLeg``);
nothing here knows a robot.

The closed loop is the serial one of :func:`rbc.simulation.simulate` with
``control_period`` set: a sampled controller with zero-order hold and, per tick, RK45
steps starting with one of min(max_step, period). The integration is not one
``solve_ivp`` on the stacked (B·2n,) state: that would control one RMS error over the
whole batch, so a step that one member alone would reject could be accepted (and a
stiff member would shrink every member's step). :func:`rk45_interval` is instead a
vectorised copy of scipy's RK45 (its Dormand–Prince tableau ``RK45.A``, ``RK45.B``,
``RK45.E`` and its step-size controller) that keeps the error norm, the step acceptance
or rejection and the step size per member, so each member takes exactly the steps
``solve_ivp(..., method="RK45")`` would take for it alone. ``tests/test_batch.py``
checks it against one ``solve_ivp`` per member to 1e-13 (also with rejected steps) and
the batched closed loop against the serial runs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, NamedTuple, Protocol

import numpy as np
from scipy.integrate import RK45

from rbc.exceptions import NonFiniteError, ParameterError, StateShapeError
from rbc.simulation import SimulationResult

if TYPE_CHECKING:  # controllers depend on rbc, not back: imported where used
    from controllers.sliding_mode import SlidingMode

__all__ = [
    "BatchCareSolution",
    "BatchDynamics",
    "BatchPdSdre",
    "BatchResult",
    "BatchTerms",
    "forward_dynamics",
    "simulate_batch",
    "solve_care_batch",
]


class BatchTerms(NamedTuple):
    """Joint-space dynamics of B robots at their states.

    Attributes:
        M: Mass matrices, shape (B, n, n).
        C: Coriolis matrices, shape (B, n, n).
        g: Generalized gravity, shape (B, n) [N or N m].
        friction: Joint friction and damping R(q̇), shape (B, n) [N or N m].
    """

    M: np.ndarray
    C: np.ndarray
    g: np.ndarray
    friction: np.ndarray


class BatchDynamics(Protocol):
    """Batched M q̈ + C q̇ + G + R = τ + τ_ext over a leading batch axis of size B."""

    n: int

    def terms(self, q: np.ndarray, v: np.ndarray) -> BatchTerms:
        """M, C, G, R at positions q (B, n) and velocities v (B, n)."""

    def external(self, q: np.ndarray) -> np.ndarray:
        """Generalized contact forces τ_ext = Jᵀf on the robots, shape (B, n)."""

    def contact(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World contact force on the robots (B, 3) [N] and contact point (B, 3) [m]."""


def forward_dynamics(
    dynamics: BatchDynamics, q: np.ndarray, v: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """q̈ = M⁻¹(τ + τ_ext − C q̇ − G − R) for every member, shape (B, n).

    Args:
        dynamics: The batched model.
        q: Positions, shape (B, n).
        v: Velocities, shape (B, n).
        tau: Actuator efforts, shape (B, n) [N or N m].
    """
    t = dynamics.terms(q, v)
    rhs = tau + dynamics.external(q) - np.einsum("bij,bj->bi", t.C, v) - t.g - t.friction
    return np.linalg.solve(t.M, rhs[..., None])[..., 0]


# --------------------------------------------------------------------------- batched CARE
@dataclass(frozen=True)
class BatchCareSolution:
    """Stabilising CARE solutions of a batch.

    Attributes:
        X: Solutions, shape (B, m, m), exactly symmetric.
        iterations: Newton–Kleinman steps per member, shape (B,) (of the fallback's
            polishing for members that fell back).
        residual: Relative residuals as in :class:`controllers.riccati.CareSolution`, (B,).
        fallback: Members solved by :func:`controllers.riccati.solve_care` one by one
            because the vectorised Newton run did not converge for them, shape (B,).
    """

    X: np.ndarray
    iterations: np.ndarray
    residual: np.ndarray
    fallback: np.ndarray

    def __post_init__(self) -> None:
        if self.X.ndim != 3 or self.X.shape[1] != self.X.shape[2]:
            raise StateShapeError("BatchCareSolution.X", ("B", "m", "m"), self.X.shape)


def _fro(a: np.ndarray) -> np.ndarray:
    """Frobenius norms of a stack, shape (B,)."""
    return np.sqrt(np.einsum("bij,bij->b", a, a))


def _lyapunov_batch(neg_a_cl: np.ndarray, rhs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Solve Mᵀ D + D M = rhs for symmetric D over a stack; M = −A_cl, shapes (b, m, m).

    Returns:
        D, shape (b, m, m), and a mask (b,) of members whose solve succeeded.
    """
    from controllers.riccati import _kronecker_plan

    b, m, _ = neg_a_cl.shape
    plan = _kronecker_plan(m)
    p = plan.upper.size
    ext = np.zeros((b, m * m + 1))
    ext[:, :-1] = neg_a_cl.reshape(b, m * m)
    op_t = ext[:, plan.gather[0]] + ext[:, plan.gather[1]]  # (b, p·p), transposed rows
    op = op_t.reshape(b, p, p).transpose(0, 2, 1)
    rhs_upper = rhs.reshape(b, m * m)[:, plan.upper]
    ok = np.ones(b, dtype=bool)
    try:
        d = np.linalg.solve(op, rhs_upper[..., None])[..., 0]
    except np.linalg.LinAlgError:  # some member singular: solve one by one
        d = np.zeros((b, p))
        for i in range(b):
            try:
                d[i] = np.linalg.solve(op[i], rhs_upper[i])
            except np.linalg.LinAlgError:
                ok[i] = False
    ok &= np.all(np.isfinite(d), axis=1)
    return d[:, plan.unpack].reshape(b, m, m), ok


def solve_care_batch(
    A: np.ndarray,
    B: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    X0: np.ndarray | None = None,
    *,
    tol: float = 1e-10,
    max_iter: int = 8,
) -> BatchCareSolution:
    """Stabilising solutions of Aᵢᵀ X + X Aᵢ − X Bᵢ R⁻¹ Bᵢᵀ X + Q = 0 for a batch.

    Newton–Kleinman from ``X0`` for all members at once (each step one batched
    ``numpy.linalg.solve`` on the (B, p, p) symmetric Kronecker systems, p = m(m+1)/2);
    a member is accepted when its relative residual is at most ``tol`` and its closed
    loop is Hurwitz (batched eigenvalues). Members that are not accepted within
    ``max_iter`` steps, and all members when ``X0`` is None, are solved by
    :func:`controllers.riccati.solve_care` one by one (warm from their X0 when given).

    Args:
        A: State matrices, shape (B, m, m).
        B: Input matrices, shape (B, m, k).
        Q: State weight, shape (m, m), symmetric.
        R: Input weight, shape (k, k), symmetric positive definite.
        X0: Symmetric warm starts, shape (B, m, m), or None.
        tol: Relative residual to accept [dimensionless].
        max_iter: Newton steps of the vectorised run.

    Returns:
        The solutions and per-member diagnostics.

    Raises:
        StateShapeError: On inconsistent shapes.
        RiccatiError: If a member's fallback finds no stabilising solution.
    """
    from controllers.riccati import solve_care

    A = np.asarray(A, dtype=float)
    Bm = np.asarray(B, dtype=float)
    if A.ndim != 3 or A.shape[1] != A.shape[2]:
        raise StateShapeError("A", ("B", "m", "m"), A.shape)
    nb, m, _ = A.shape
    if Bm.ndim != 3 or Bm.shape[:2] != (nb, m):
        raise StateShapeError("B", (nb, m, "k"), Bm.shape)
    Q = 0.5 * (np.asarray(Q, dtype=float) + np.asarray(Q, dtype=float).T)
    R = np.asarray(R, dtype=float)
    iterations = np.zeros(nb, dtype=int)
    residual = np.full(nb, np.inf)
    accepted = np.zeros(nb, dtype=bool)
    if X0 is None:
        X = np.zeros((nb, m, m))
    else:
        X = np.array(X0, dtype=float)
        if X.shape != (nb, m, m):
            raise StateShapeError("X0", (nb, m, m), X.shape)
        S = Bm @ np.linalg.solve(R, Bm.transpose(0, 2, 1))  # B R⁻¹ Bᵀ, (B, m, m)
        q_norm = float(np.linalg.norm(Q))
        active = np.arange(nb)
        for it in range(max_iter + 1):
            Xa, Aa, Sa = X[active], A[active], S[active]
            sx = Sa @ Xa
            xsx = Xa @ sx
            xa = Xa @ Aa
            lyap = xa + xa.transpose(0, 2, 1)
            res = lyap - xsx + Q
            scale = np.maximum.reduce([np.full(active.size, q_norm), _fro(lyap), _fro(xsx)])
            rel = _fro(res) / np.maximum(scale, 1e-300)
            done = rel <= tol
            if np.any(done):
                eig = np.linalg.eigvals(Aa[done] - sx[done])
                stable = np.all(np.isfinite(eig), axis=1) & (np.max(eig.real, axis=1) < 0.0)
                idx = active[done][stable]
                accepted[idx] = True
                residual[idx] = rel[done][stable]
                iterations[idx] = it
            keep = ~done & np.isfinite(rel)
            if it == max_iter or not np.any(keep):
                break
            active = active[keep]
            d, ok = _lyapunov_batch(sx[keep] - Aa[keep], res[keep])
            X[active[ok]] += d[ok]
            active = active[ok]
            if active.size == 0:
                break
    fallback = ~accepted
    for i in np.flatnonzero(fallback):
        sol = solve_care(A[i], Bm[i], Q, R, None if X0 is None else X0[i], tol=tol)
        X[i], iterations[i], residual[i] = sol.X, sol.iterations, sol.residual
    return BatchCareSolution(X, iterations, residual, fallback)


# ----------------------------------------------------------------------- batched control
class BatchOutput(NamedTuple):
    """A batch of commands and their parts, each shape (B, n) [N or N m]."""

    u: np.ndarray
    unsaturated: np.ndarray
    feedback: np.ndarray
    robust: np.ndarray
    learning: np.ndarray
    compensation: np.ndarray


class BatchPdSdre:
    """The final law (26) for B plants: −K_SP e − K_SD ė − K_d sat(Φ⁻¹s) + H(t) + u_add.

    Equal to :class:`controllers.pd_sdre.PdSdre` member by member (same Q, R, SMC, ILC
    rule, saturation); the Riccati solutions are warm-started by quadratic extrapolation
    of the last three ticks, as :class:`controllers.sdre.RiccatiGain` does.

    Args:
        dynamics: The controller's batched model (M, C, G, R and τ_ext for u_add).
        Q: State weight, shape (2n, 2n) or its diagonal (2n,).
        R: Input weight, shape (n, n) or its diagonal (n,).
        effort_limit: Saturation limits, shape (n,) [N or N m].
        sliding_mode: The robust term's Γ, K_d, Φ, or None.
        times: ILC grid over one trial [s], shape (N,) uniform, or None for no ILC.
        desired: D_d on that grid, shape (N, n), shared by all members.
        alpha: ILC learning rate α, 0 < α < 1.
        batch: Number of members B (needed with ILC to size H).

    Attributes:
        H: Learned feedforward per member, shape (B, N, n), or None.
        fallbacks: Member solves that needed :func:`~controllers.riccati.solve_care`.
    """

    def __init__(
        self,
        dynamics: BatchDynamics,
        Q,
        R,
        effort_limit,
        *,
        sliding_mode: SlidingMode | None = None,
        times: np.ndarray | None = None,
        desired: np.ndarray | None = None,
        alpha: float = 0.7,
        batch: int = 1,
    ) -> None:
        n = dynamics.n
        self.dynamics = dynamics
        self.n = n
        Q = np.asarray(Q, dtype=float)
        R = np.asarray(R, dtype=float)
        self.Q = np.diag(Q) if Q.ndim == 1 else Q
        self.R = np.diag(R) if R.ndim == 1 else R
        if self.Q.shape != (2 * n, 2 * n) or self.R.shape != (n, n):
            raise StateShapeError("Q, R", ((2 * n, 2 * n), (n, n)), (self.Q.shape, self.R.shape))
        self.R_inv = np.linalg.inv(self.R)
        self.effort_limit = np.broadcast_to(np.asarray(effort_limit, dtype=float), (n,)).copy()
        self.sliding_mode = sliding_mode
        if (times is None) != (desired is None):
            raise ParameterError("ILC needs both times and desired (or neither)")
        if not 0.0 < alpha < 1.0:
            raise ParameterError(f"ILC learning rate alpha must be in (0, 1), got {alpha}")
        self.alpha = float(alpha)
        self.times = None if times is None else np.asarray(times, dtype=float)
        self.desired = None if desired is None else np.asarray(desired, dtype=float)
        if self.times is not None:
            dt = np.diff(self.times)
            if not np.allclose(dt, dt[0], rtol=1e-9, atol=0.0):
                raise ParameterError("the batched ILC needs a uniform time grid")
            self._dt = float(dt[0])
            self.H = np.zeros((batch, *self.desired.shape))
        else:
            self.H = None
        self.reset()

    def reset(self) -> None:
        """Forget the warm starts and counters (the learned H is kept)."""
        self._history: list[np.ndarray] = []
        self.fallbacks = 0

    def end_trial(self) -> None:
        """ILC rule (27) for every member: H ← H − α (H − D_d)."""
        if self.H is not None:
            self.H = self.H - self.alpha * (self.H - self.desired)

    def _predict(self) -> np.ndarray | None:
        h = self._history
        if not h:
            return None
        if len(h) == 1:
            return h[0]
        if len(h) == 2:
            return 2.0 * h[0] - h[1]
        return 3.0 * (h[0] - h[1]) + h[2]

    def _feedforward(self, t: float, nb: int) -> np.ndarray:
        if self.H is None:
            return np.zeros((nb, self.n))
        x = (t - self.times[0]) / self._dt
        k = math.floor(x)
        if k < 0:
            return self.H[:, 0].copy()
        if k >= self.times.size - 1:
            return self.H[:, -1].copy()
        w = x - k
        return (1.0 - w) * self.H[:, k] + w * self.H[:, k + 1]

    def command(
        self, t: float, q: np.ndarray, v: np.ndarray, r: np.ndarray, rd: np.ndarray
    ) -> BatchOutput:
        """The saturated commands at time t [s] for states q, v (B, n), reference r, ṙ (n,)."""
        n = self.n
        nb = q.shape[0]
        terms = self.dynamics.terms(q, v)
        M_inv = np.linalg.inv(terms.M)  # (B, n, n)
        A = np.zeros((nb, 2 * n, 2 * n))
        A[:, :n, n:] = np.eye(n)
        A[:, n:, n:] = -M_inv @ terms.C
        Bm = np.zeros((nb, 2 * n, n))
        Bm[:, n:, :] = M_inv
        sol = solve_care_batch(A, Bm, self.Q, self.R, self._predict())
        if self._history:
            self.fallbacks += int(np.count_nonzero(sol.fallback))
        K = sol.X
        self._history.insert(0, K)
        del self._history[3:]
        stacked = K[:, :, n:] @ M_inv  # [K12 M⁻¹; K22 M⁻¹] (K22 symmetric), (B, 2n, n)
        P, D = stacked[:, :n], stacked[:, n:]
        K_SP = self._pd_gain(P)
        K_SD = self._pd_gain(D)
        e = q - r
        e_dot = v - rd
        feedback = -(np.einsum("bij,bj->bi", K_SP, e) + np.einsum("bij,bj->bi", K_SD, e_dot))
        if self.sliding_mode is None:
            robust = np.zeros_like(e)
        else:
            smc = self.sliding_mode
            robust = -smc.k_d * np.clip((e_dot + smc.gamma * e) / smc.phi, -1.0, 1.0)
        learning = self._feedforward(t, nb)
        compensation = terms.g + terms.friction - self.dynamics.external(q)
        total = feedback + robust + learning + compensation
        u = np.clip(total, -self.effort_limit, self.effort_limit)
        return BatchOutput(u, total, feedback, robust, learning, compensation)

    def _pd_gain(self, P: np.ndarray) -> np.ndarray:
        """P R⁻¹ Pᵀ / ‖P‖₂ for a stack P (B, n, n), symmetrised."""
        Pt = P.transpose(0, 2, 1)
        gram = P @ Pt
        gram = 0.5 * (gram + gram.transpose(0, 2, 1))
        norm = np.sqrt(np.maximum(np.linalg.eigvalsh(gram)[:, -1], 0.0))
        G = P @ self.R_inv @ Pt / norm[:, None, None]
        return 0.5 * (G + G.transpose(0, 2, 1))


# --------------------------------------------------------------- batched integration
#: scipy's RK45 step-size controller constants (scipy.integrate._ivp.rk).
_SAFETY, _MIN_FACTOR, _MAX_FACTOR = 0.9, 0.2, 10.0


def rk45_interval(
    fun,
    y0: np.ndarray,
    t0: float,
    t1: float,
    first_step: float,
    rtol: float,
    atol: float,
    max_step: float | None = None,
) -> np.ndarray:
    """Integrate B autonomous systems over [t0, t1] as B separate ``solve_ivp`` RK45 runs.

    A vectorised replica of scipy's RK45 (Dormand–Prince 5(4), scipy's own tableau and
    step-size controller) with the error norm, the step acceptance and the step size kept
    per member, so every member takes the steps ``solve_ivp(..., method="RK45",
    first_step=first_step, max_step=max_step)`` would take for it alone; the result
    equals the serial runs to rounding. Members that finish early wait (their rows are
    evaluated but not updated).

    Args:
        fun: ``fun(y) -> ẏ`` for states y of shape (B, m) (time-invariant over the interval).
        y0: Initial states, shape (B, m).
        t0: Start time [s].
        t1: End time [s], > t0.
        first_step: Initial step [s].
        rtol: Relative tolerance.
        atol: Absolute tolerance.
        max_step: Largest step [s] (default ``first_step``).

    Returns:
        States at t1, shape (B, m).

    Raises:
        NonFiniteError: If a member's step size falls below scipy's minimum.
    """
    A_tab, B_tab, E_tab = RK45.A, RK45.B, RK45.E  # stage times unused: fun is autonomous
    exponent = -1.0 / (RK45.error_estimator_order + 1)
    max_step = first_step if max_step is None else max_step
    nb, m = y0.shape
    y = y0.copy()
    f = fun(y)
    t = np.full(nb, float(t0))
    h_abs = np.full(nb, float(first_step))
    running = t < t1
    rejected = np.zeros(nb, dtype=bool)
    K = np.empty((RK45.n_stages + 1, nb, m))
    while np.any(running):
        min_step = 10.0 * np.abs(np.nextafter(t, np.inf) - t)
        h_abs = np.where(rejected, h_abs, np.clip(h_abs, min_step, max_step))
        if np.any(running & (h_abs < min_step)):
            raise NonFiniteError("integration", f"t = {float(t.min()):.6f} s (step too small)")
        t_new = np.minimum(t + h_abs, t1)
        h = t_new - t  # (B,)
        hc = h[:, None]
        K[0] = f
        for s_i in range(1, RK45.n_stages):
            dy = np.tensordot(A_tab[s_i, :s_i], K[:s_i], axes=(0, 0)) * hc
            K[s_i] = fun(y + dy)
        y_new = y + hc * np.tensordot(B_tab, K[:-1], axes=(0, 0))
        f_new = fun(y_new)
        K[-1] = f_new
        scale = atol + np.maximum(np.abs(y), np.abs(y_new)) * rtol
        err = np.tensordot(E_tab, K, axes=(0, 0)) * hc / scale
        err_norm = np.linalg.norm(err, axis=1) / m**0.5
        accept = running & (err_norm < 1.0)
        reject = running & ~accept
        with np.errstate(divide="ignore", invalid="ignore"):  # finished rows: h = 0, err = 0
            power = _SAFETY * err_norm**exponent
            grow = np.where(err_norm == 0.0, _MAX_FACTOR, np.minimum(_MAX_FACTOR, power))
            grow = np.where(rejected, np.minimum(1.0, grow), grow)
            shrink = np.maximum(_MIN_FACTOR, power)
            h_abs = np.where(accept, h * grow, np.where(reject, h * shrink, h_abs))
        y[accept] = y_new[accept]
        f[accept] = f_new[accept]
        t[accept] = t_new[accept]
        rejected = np.where(accept, False, rejected | reject)
        running = t < t1
    return y


# ------------------------------------------------------------------------ batched run
@dataclass(frozen=True)
class BatchResult:
    """Time series of B closed-loop runs on a shared output grid.

    Attributes:
        t: Times [s], shape (N,).
        q, v: Positions and velocities, shape (B, N, n).
        r, rd: Reference, shape (N, n).
        u, unsaturated: Commands after and before saturation, shape (B, N, n).
        parts: Command parts by name, each (B, N, n).
        contact_force, contact_point: World contact force [N] and point [m], (B, N, 3).
        fallbacks: Member CARE solves that needed the serial solver.
        effort_limit: Saturation limits, shape (n,).
    """

    t: np.ndarray
    q: np.ndarray
    v: np.ndarray
    r: np.ndarray
    rd: np.ndarray
    u: np.ndarray
    unsaturated: np.ndarray
    parts: dict[str, np.ndarray]
    contact_force: np.ndarray
    contact_point: np.ndarray
    fallbacks: int
    effort_limit: np.ndarray
    joint_names: list[str] = field(default_factory=list)

    def member(self, i: int) -> SimulationResult:
        """Member ``i``'s run as a :class:`~rbc.simulation.SimulationResult` (for metrics)."""
        return SimulationResult(
            t=self.t, q=self.q[i], v=self.v[i], r=self.r, rd=self.rd, u=self.u[i],
            unsaturated=self.unsaturated[i],
            parts={k: val[i] for k, val in self.parts.items()},
            contact_force=self.contact_force[i], contact_point=self.contact_point[i],
            recoveries=0, evaluations=0, effort_limit=self.effort_limit,
            joint_names=list(self.joint_names),
        )


def simulate_batch(
    plant: BatchDynamics,
    controller: BatchPdSdre,
    reference,
    x0: np.ndarray,
    duration: float,
    *,
    control_period: float = 1e-3,
    output_dt: float = 1e-3,
    max_step: float = 1e-3,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    joint_names: list[str] | None = None,
) -> BatchResult:
    """B sampled closed loops (zero-order hold) stepped together, each member as serially.

    Each tick evaluates the batched controller once, then integrates the (B, 2n) states
    over the period with :func:`rk45_interval`: scipy's RK45 with per-member error
    control, step rejection and step size, starting with one step of
    min(max_step, period), so each member follows the steps
    :func:`rbc.simulation.simulate` takes for that plant alone (not one ``solve_ivp``
    on the stacked state, whose single RMS error norm would couple the members).

    Args:
        plant: The plants' batched dynamics (size B).
        controller: The batched controller (its ``reset`` is called first).
        reference: ``reference(t) -> (r, ṙ, r̈)`` each (n,), and ``evaluate(t_array)``.
        x0: Initial states, shape (B, 2n).
        duration: Length of the runs [s].
        control_period: Controller period [s].
        output_dt: Recording grid [s], a whole multiple of ``control_period``.
        max_step: Largest integrator step [s].
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
        joint_names: Recorded with the result.

    Raises:
        StateShapeError: If x0 is not (B, 2n).
        ParameterError: On a bad duration or period.
        NonFiniteError: When a state or command becomes NaN or Inf.
    """
    n = plant.n
    x0 = np.asarray(x0, dtype=float)
    if x0.ndim != 2 or x0.shape[1] != 2 * n:
        raise StateShapeError("initial states x0", ("B", 2 * n), x0.shape)
    if not duration > 0.0:
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    ratio = output_dt / control_period
    if not control_period > 0.0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ParameterError(
            f"output_dt ({output_dt} s) must be a whole multiple of control_period "
            f"({control_period} s)"
        )
    every = round(ratio)
    nb = x0.shape[0]
    controller.reset()
    steps = round(duration / control_period)

    def rhs_with(u: np.ndarray):
        def rhs(y: np.ndarray) -> np.ndarray:  # autonomous over a hold interval
            if not np.all(np.isfinite(y)):
                raise NonFiniteError("state", f"t = {t0:.6f} s")
            acc = forward_dynamics(plant, y[:, :n], y[:, n:], u)
            return np.concatenate([y[:, n:], acc], axis=1)

        return rhs

    states, outputs = [], []
    x = x0.copy()
    for k in range(steps + 1):
        t0 = k * control_period
        r, rd, _ = reference(t0)
        out = controller.command(t0, x[:, :n], x[:, n:], np.asarray(r), np.asarray(rd))
        if not np.all(np.isfinite(out.unsaturated)):
            raise NonFiniteError("command", f"t = {t0:.6f} s")
        if k % every == 0:
            states.append(x)
            outputs.append(out)
        if k == steps:
            break
        t1 = (k + 1) * control_period
        x = rk45_interval(rhs_with(out.u), x, t0, t1, min(max_step, t1 - t0), rtol, atol)
    t_out = np.linspace(0.0, duration, round(duration / output_dt) + 1)
    X = np.stack(states[: t_out.size], axis=1)  # (B, N, 2n)
    outs = outputs[: t_out.size]
    fields = {
        name: np.stack([getattr(o, name) for o in outs], axis=1) for name in BatchOutput._fields
    }
    force = np.zeros((nb, t_out.size, 3))
    point = np.zeros((nb, t_out.size, 3))
    for j in range(t_out.size):
        force[:, j], point[:, j] = plant.contact(X[:, j, :n])
    r_all, rd_all, _ = reference.evaluate(t_out)
    return BatchResult(
        t=t_out, q=X[..., :n].copy(), v=X[..., n:].copy(), r=r_all, rd=rd_all,
        u=fields["u"], unsaturated=fields["unsaturated"],
        parts={k: fields[k] for k in ("feedback", "robust", "learning", "compensation")},
        contact_force=force, contact_point=point, fallbacks=controller.fallbacks,
        effort_limit=controller.effort_limit.copy(), joint_names=list(joint_names or []),
    )
