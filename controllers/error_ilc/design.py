"""The learning gain from a convergence condition on the linearised, sampled closed loop.

Linearised about the reference at one instant and sampled at the controller's period Δ
with the command held (zero-order hold), the closed loop from the learned feedforward u to
the stored error ε = (e, ė) is x_{k+1} = A x_k + B u_k, ε_k = x_k, with the transfer
matrix G(z) = (zI − A)⁻¹ B (2n × n). For the rule of
:class:`~controllers.error_ilc.rules.ErrorRule`, H_{k+1} = Q[λ H_k − γ z^δ L F ε_k], the
stored learning signal s_k = L F ε_k (the error as a force) obeys in the periodic steady
state of walking, at every harmonic ω of the stride,

    s_{k+1} − s* = E(ω) (s_k − s*),   E(ω) = Q(ω) [λ I − γ e^{jωδΔ} F(ω) L G(e^{jωΔ})],

(Q, F are zero-phase, so real scalars; they commute with everything; L is the operator
as it acts on the loop's (e, ė): with the rate taken from the stored positions, the rule's
default, [K_p + j sin(ωΔ)/Δ K_d, 0], :meth:`~controllers.error_ilc.rules.ErrorRule.response`).
Hence the
**convergence condition**

    ρ = max over the linearisations and 0 < ω ≤ π/Δ of σ̄(E(ω)) < 1

guarantees that ‖s_k − s*‖ decreases monotonically, by at least ρ per stride (the same
holds for the feedforward error ‖H_k − H*‖, whose contraction is the same E(ω)).
:func:`choose_gain` takes the γ of a grid that minimises ρ over the linearisations at
several phases of the gait (the loop is state dependent), and refuses when none gives
ρ < 1; :func:`choose_design` also chooses the filters' cutoff and the lead, searches
wider when its grid holds no ρ < 1 (:func:`norm_weights`: the same guarantee in a
weighted norm; lower cutoffs and gains, a longer lead) and says when nothing converges,
for the caller to fall back to a safe law. The linearisation uses only what the
controller knows (its own model as the plant), so the margin 1 − ρ is what covers the
real plant's difference.

**Strides of different pace.** With the pace-aware memory
(:class:`~controllers.error_ilc.pace.PacedMemory`: stride k played as A + d_k B) the rule
above acts on the played feedforward H_k = A + d_k B and its step is shared between A and
B by a projection, so A + d_k B after the update is exactly the rule's H_{k+1}. For a
stride the condition is unchanged: the played stride's learning error contracts by E(ω),
ρ as above. Over strides of different pace the error of (A, B) from a correction
A* + d B* is non-increasing in the norm ‖A‖² + δ² ‖B‖² at every stride (the step is
orthogonal there to what it does not play) and falls by ρ along each played (1, d_k), so
it converges when the strides' paces differ; the ρ reported is the rule's.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import NamedTuple

import numpy as np
from scipy.linalg import expm
from scipy.optimize import minimize

from rbc.exceptions import ParameterError
from rbc.trajectory import ReferenceSample

#: Learning gains γ tried by :func:`choose_gain`.
GAIN_GRID = (0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1.0, 1.2, 1.5)

#: Frequencies per loop in the condition (log-spaced, 0.1 rad/s to Nyquist: 1.2 % apart at
#: 1 kHz, well inside the half-width ζω of a resonance with ζ ≥ 0.05).
POINTS = 800

#: Finite-difference step of the linearisation [m, rad, m/s, rad/s].
STEP = 1e-6


class SampledLoop(NamedTuple):
    """The closed loop linearised about the reference and sampled with zero-order hold.

    The loop's state ξ holds the plant's (e, ė), then the actuators' efforts when they
    lag the command, then the d past (e, ė) the law acts on when the device delays them.

    Attributes:
        A: State transition, shape (m, m).
        B: Input matrix of the learned feedforward (and any added force), shape (m, n).
        dt: Controller period Δ [s].
        feedback: The law's feedback operator there, −∂u/∂x = [K_p K_d], shape (n, 2n)
            [N/m, N s/m or N m/rad, N m s/rad]: the loop's stiffness and damping as the
            law applies them; the learning operator L of
            :class:`~controllers.error_ilc.rules.ErrorRule` makes L G ≈ I below the loop's
            bandwidth.
        C: The stored error (what the law and its learning see: (e, ė) d ticks ago)
            from ξ, shape (2n, m).
    """

    A: np.ndarray
    B: np.ndarray
    dt: float
    feedback: np.ndarray
    C: np.ndarray

    def response(self, omega: np.ndarray) -> np.ndarray:
        """G(e^{jωΔ}) = C (e^{jωΔ} I − A)⁻¹ B at ``omega`` [rad/s], shape (F, 2n, n)."""
        omega = np.asarray(omega, dtype=float)
        m = self.A.shape[0]
        z = np.exp(1j * omega * self.dt)[:, None, None]
        X = np.linalg.solve(
            z * np.eye(m) - self.A, np.broadcast_to(self.B, (omega.size, *self.B.shape))
        )
        return self.C @ X


def _jacobian(f: Callable[[np.ndarray], np.ndarray], x: np.ndarray, step: float) -> np.ndarray:
    """Central-difference Jacobian of f at x, shape (len f(x), len x)."""
    columns = []
    for i in range(x.size):
        dx = np.zeros_like(x)
        dx[i] = step
        columns.append((f(x + dx) - f(x - dx)) / (2.0 * step))
    return np.column_stack(columns)


def linearise_loop(
    dynamics: Callable[[np.ndarray, np.ndarray], np.ndarray],
    control: Callable[[np.ndarray], np.ndarray],
    x: np.ndarray,
    dt: float,
    step: float = STEP,
    *,
    actuator_bandwidth=None,
    delay: int = 0,
) -> SampledLoop:
    """The sampled closed loop linearised about the state x (the reference at one instant).

    Args:
        dynamics: ẋ = f(x, τ) of the plant, x (2n,), τ (n,) → (2n,).
        control: The law's command u(x) at that instant and reference, shape (n,).
        x: Linearisation state, shape (2n,).
        dt: Controller period Δ [s]; the command is held over it.
        step: Finite-difference step.
        actuator_bandwidth: First-order actuator lag τ̇ = ω (u − τ) [rad/s], scalar or
            (n,) (:class:`rbc.device.DeviceModel`'s); None: the command is the effort.
        delay: The law acts on (e, ė) of this many ticks ago (the device's delay).
    """
    if not dt > 0.0:
        raise ParameterError(f"controller period must be > 0 s, got {dt}")
    if int(delay) != delay or delay < 0:
        raise ParameterError(f"delay must be a whole number of ticks >= 0, got {delay}")
    x = np.asarray(x, dtype=float)
    u = np.asarray(control(x), dtype=float)
    m, n = x.size, u.size
    A_c = _jacobian(lambda y: dynamics(y, u), x, step)  # (2n, 2n)
    B_c = _jacobian(lambda w: dynamics(x, w), u, 1e-3)  # (2n, n), linear in τ
    K = -_jacobian(control, x, step)  # (n, 2n)
    if actuator_bandwidth is not None:  # z = (x, τ): ż = [[A, B], [0, −Ω]] z + [[0], [Ω]] u
        omega = np.broadcast_to(np.asarray(actuator_bandwidth, dtype=float), (n,))
        A_c = np.block([[A_c, B_c], [np.zeros((n, m)), -np.diag(omega)]])
        B_c = np.vstack([np.zeros((m, n)), np.diag(omega)])
    p = A_c.shape[0]
    block = np.zeros((p + n, p + n))
    block[:p, :p], block[:p, p:] = A_c, B_c
    zoh = expm(block * dt)
    A_d, B_d = zoh[:p, :p], zoh[:p, p:]  # (p, p), (p, n)
    # ξ = (z_k, x_{k−1}, …, x_{k−d}); u_k = −K x_{k−d} + u_ff
    size = p + delay * m
    A = np.zeros((size, size))
    A[:p, :p] = A_d
    seen = slice(p + (delay - 1) * m, size) if delay else slice(0, m)  # x_{k−d}
    A[:p, seen] -= B_d @ K
    if delay:
        A[p : p + m, :m] = np.eye(m)  # x_{k−1} ← x_k
        for i in range(1, delay):
            A[p + i * m : p + (i + 1) * m, p + (i - 1) * m : p + i * m] = np.eye(m)
    B = np.zeros((size, n))
    B[:p] = B_d
    C = np.zeros((m, size))
    C[:, seen] = np.eye(m)
    return SampledLoop(A, B, float(dt), K, C)


def loop_gain(loop: SampledLoop, operator: np.ndarray, omega: np.ndarray) -> np.ndarray:
    """L G(e^{jωΔ}) at ``omega`` [rad/s], shape (F, n, n): the loop seen by the learning.

    Args:
        loop: The sampled closed loop.
        operator: L, shape (n, 2n), or its response per frequency, shape (F, n, 2n)
            (:meth:`~controllers.error_ilc.rules.ErrorRule.response`).
        omega: Frequencies [rad/s], shape (F,).
    """
    operator = np.asarray(operator)
    if operator.ndim == 2:
        return np.einsum("ij,fjk->fik", operator, loop.response(omega))
    return np.einsum("fij,fjk->fik", operator, loop.response(omega))


def rule_operator(rule, omega: np.ndarray) -> np.ndarray:
    """What the rule's operator does to the loop's stored (e, ė): (F, n, 2n) or (n, 2n)."""
    response = getattr(rule, "response", None)
    return rule.operator if response is None else response(omega)


def linearise_law(plant, law, reference, t: float, dt: float, **options) -> SampledLoop:
    """The sampled closed loop of ``law`` on ``plant`` about the reference at time ``t``.

    Args:
        plant: Has ``acceleration(q, v, tau) -> (n,)`` (an :class:`rbc.simulation.Plant`;
            for a design, the controller's own model).
        law: A :class:`rbc.control.ControlLaw` used for the design only: it is advanced
            by one ``update`` at the reference (a warm-started Riccati law then solves the
            perturbed states in one or two Newton steps), so give a copy without learning.
        reference: ``reference(t) -> (r, ṙ, r̈)``.
        t: Instant [s].
        dt: Controller period [s].
        **options: ``step``, ``actuator_bandwidth`` and ``delay``, passed to
            :func:`linearise_loop` (which documents and checks them).
    """
    r, rd, rdd = reference(t)
    n = r.size
    sample = ReferenceSample(r, rd, rdd)
    x = np.concatenate([r, rd])

    def dynamics(y: np.ndarray, tau: np.ndarray) -> np.ndarray:
        return np.concatenate([y[n:], plant.acceleration(y[:n], y[n:], tau)])

    def control(y: np.ndarray) -> np.ndarray:
        return law.command(t, y[:n], y[n:], sample).unsaturated

    law.update(t, r, rd, sample, law.command(t, r, rd, sample))
    return linearise_loop(dynamics, control, x, dt, **options)


def contraction(
    loop: SampledLoop, rule, omega: np.ndarray, LG: np.ndarray | None = None
) -> np.ndarray:
    """σ̄(E(ω)) of the module docstring for one loop and an ErrorRule, shape (F,).

    Args:
        loop: The sampled closed loop.
        rule: An :class:`~controllers.error_ilc.rules.ErrorRule`.
        omega: Frequencies [rad/s], shape (F,).
        LG: :func:`loop_gain` of the loop with the rule's operator, if already computed.
    """
    omega = np.asarray(omega, dtype=float)
    if LG is None:
        LG = loop_gain(loop, rule_operator(rule, omega), omega)
    lead = np.exp(1j * omega * rule.lead * rule.sample_period)  # z^δ
    weight = rule.gain * lead * rule.error_filter.gain(omega)  # (F,)
    E = rule.forgetting * np.eye(rule.n) - weight[:, None, None] * LG
    E *= rule.q_filter.gain(omega)[:, None, None]
    w = getattr(rule, "weights", None)
    if w is not None and np.any(w != 1.0):  # the norm ‖W s‖: W E W⁻¹
        E = w[None, :, None] * E / w[None, None, :]
    return np.linalg.norm(E, 2, axis=(1, 2))


class Convergence(NamedTuple):
    """The convergence factor ρ of a rule over a set of loops.

    Attributes:
        factor: ρ = max σ̄(E(ω)) [-]; < 1 means monotone convergence.
        omega: Frequency of the maximum [rad/s].
        loop: Index of the loop where it occurs.
    """

    factor: float
    omega: float
    loop: int


def frequencies(dt: float, points: int = POINTS) -> np.ndarray:
    """Log-spaced frequencies from 0.1 rad/s to the Nyquist frequency π/Δ [rad/s], (points,)."""
    return np.geomspace(0.1, np.pi / dt, points)


def convergence_factor(
    loops: Sequence[SampledLoop], rule, points: int = POINTS, cache: dict | None = None
) -> Convergence:
    """ρ of the module docstring over ``loops`` (at least one), on ``points`` frequencies.

    Args:
        loops: Linearised loops.
        rule: An :class:`~controllers.error_ilc.rules.ErrorRule`.
        points: Frequencies per loop.
        cache: A dict kept between calls whose rules share the operator L: L G per loop
            is computed once (only the gain, filters or lead then change).
    """
    if not loops:
        raise ParameterError("the convergence condition needs at least one linearised loop")
    best = Convergence(-np.inf, 0.0, 0)
    for k, loop in enumerate(loops):
        omega = frequencies(loop.dt, points)
        LG = None if cache is None else cache.get(k)
        if LG is None:
            LG = loop_gain(loop, rule_operator(rule, omega), omega)
            if cache is not None:
                cache[k] = LG
        sigma = contraction(loop, rule, omega, LG)
        i = int(np.argmax(sigma))
        if sigma[i] > best.factor:
            best = Convergence(float(sigma[i]), float(omega[i]), k)
    return best


class GainChoice(NamedTuple):
    """The learning gain chosen by :func:`choose_gain`.

    Attributes:
        gain: γ [-].
        factor: Its ρ over the loops.
        table: (γ, ρ) for every gain tried.
    """

    gain: float
    factor: float
    table: tuple[tuple[float, float], ...]


def choose_gain(
    loops: Sequence[SampledLoop],
    make_rule: Callable[[float], object],
    gains: Sequence[float] = GAIN_GRID,
    points: int = POINTS,
) -> GainChoice:
    """The γ of ``gains`` with the smallest ρ over ``loops`` (ties: the smaller γ).

    Args:
        loops: Linearised loops at several phases of the gait.
        make_rule: γ → the ErrorRule with that gain (everything else fixed).
        gains: Candidates.
        points: Frequencies per loop.

    Raises:
        ParameterError: If no candidate gives ρ < 1 (the table is in the message).
    """
    cache: dict = {}  # L G per loop: only γ changes between the candidates
    table = tuple(
        (float(g), convergence_factor(loops, make_rule(g), points, cache).factor) for g in gains
    )
    gain, factor = min(table, key=lambda row: (row[1], row[0]))
    if not factor < 1.0:
        rows = ", ".join(f"{g:g}: {r:.3g}" for g, r in table)
        raise ParameterError(
            f"no learning gain satisfies the convergence condition rho < 1 ({rows}); lower "
            "the Q-filter cutoff or add a phase lead"
        )
    return GainChoice(gain, factor, table)


#: Q- and error-filter cutoffs tried by :func:`choose_design` [Hz], highest first.
CUTOFF_GRID = (15.0, 10.0, 7.0, 5.0, 3.0, 2.0)

#: Phase leads tried by :func:`choose_design` [grid bins], smallest first.
LEAD_GRID = (0, 1, 2, 5, 10, 20)

#: Largest convergence factor :func:`choose_design` accepts before it lowers the cutoff.
TARGET = 0.9

#: The wider search when the grid holds no ρ < 1 in the plain norm: lower cutoffs [Hz],
#: lower gains and a longer lead [bins], with the norm weights of :func:`norm_weights`.
WIDE_CUTOFFS = (*CUTOFF_GRID, 1.0, 0.5)
WIDE_GAINS = (0.02, 0.05, *GAIN_GRID)
WIDE_LEADS = (*LEAD_GRID, 50)

#: Frequencies per loop while the norm weights are fitted (the result is checked on POINTS).
WEIGHT_POINTS = 200


def norm_weights(
    loops: Sequence[SampledLoop], rule, points: int = WEIGHT_POINTS, cache: dict | None = None
) -> np.ndarray:
    """Diagonal norm weights w (n,) that minimise ρ of ``rule`` in the norm ‖diag(w) s‖.

    The learning signal s has one entry per joint, in N for a slide and N m for a
    revolute joint: the plain norm adds them as if 1 N were 1 N m, and a loop whose
    joints couple strongly (a hip force that follows the knee's error) can contract in
    no such norm although every joint converges. Any fixed w > 0 gives a norm in which
    ρ < 1 is the same guarantee (monotone convergence of ‖diag(w)(s_k − s*)‖ by ρ per
    stride, E(ω) → W E(ω) W⁻¹). w is fitted by Nelder–Mead on log w (w_0 = 1), from
    w_j = sqrt(L_jj⁻¹ L_00) (the joints' position gains equalised).

    Args:
        loops: Linearised loops.
        rule: An :class:`~controllers.error_ilc.rules.ErrorRule` (its own weights ignored).
        points: Frequencies per loop.
        cache: As :func:`convergence_factor`'s, for ``points`` frequencies.
    """
    n = rule.n
    cache = {} if cache is None else cache
    K = np.abs(np.diag(rule.operator[:, :n]))
    start = 0.5 * np.log(np.where(K > 0, K[0] / np.where(K > 0, K, 1.0), 1.0))[1:]

    def factor(logw: np.ndarray) -> float:
        rule.weights = np.exp(np.concatenate([[0.0], logw]))
        return convergence_factor(loops, rule, points, cache).factor

    saved = rule.weights
    try:
        best = minimize(factor, start, method="Nelder-Mead",
                        options={"xatol": 1e-3, "fatol": 1e-4, "maxfev": 400})  # fmt: skip
        x = best.x if best.fun < factor(start) else start
    finally:
        rule.weights = saved
    return np.exp(np.concatenate([[0.0], x]))


class DesignChoice(NamedTuple):
    """Filter cutoff, lead and gain chosen by :func:`choose_design`.

    Attributes:
        gain: γ [-].
        cutoff: Q- and error-filter cutoff [Hz].
        lead: Phase lead δ [grid bins].
        factor: ρ of the choice over the loops (≥ 1 when ``converged`` is False).
        tried: (cutoff, lead, best γ, its ρ) for every (cutoff, lead) evaluated.
        converged: True when ρ < 1.
        omega: Frequency where ρ is reached [rad/s] (what bounds it).
        loop: Index of the linearised loop where ρ is reached.
        weights: Norm weights w (n,) of the norm ρ is measured in (all 1: the plain norm).
        search: ``"grid"`` (the plain norm on the grid) or ``"wide"`` (norm weights,
            lower cutoffs and gains, a longer lead).
    """

    gain: float
    cutoff: float
    lead: int
    factor: float
    tried: tuple[tuple[float, int, float, float], ...]
    converged: bool = True
    omega: float = float("nan")
    loop: int = 0
    weights: tuple[float, ...] = ()
    search: str = "grid"


def _search(loops, make_rule, gains, cutoffs, leads, target, points, weights):
    """(tried, the first (cutoff, lead) with ρ ≤ target or the best found) of a grid."""
    cache: dict = {}  # L G per loop: the same operator for every candidate
    tried, best = [], None
    for cutoff in cutoffs:
        for lead in leads:
            row = None
            for g in gains:
                rule = make_rule(g, cutoff, lead)
                if weights is not None:
                    rule.weights = weights
                c = convergence_factor(loops, rule, points, cache)
                if row is None or c.factor < row[0].factor:
                    row = (c, float(g))
            c, gain = row
            tried.append((float(cutoff), int(lead), gain, c.factor))
            if best is None or c.factor < best[0].factor:
                best = (c, gain, float(cutoff), int(lead))
            if c.factor <= target:
                return tried, (c, gain, float(cutoff), int(lead))
    return tried, best


def choose_design(
    loops: Sequence[SampledLoop],
    make_rule: Callable[[float, float, int], object],
    gains: Sequence[float] = GAIN_GRID,
    cutoffs: Sequence[float] = CUTOFF_GRID,
    leads: Sequence[int] = LEAD_GRID,
    target: float = TARGET,
    points: int = POINTS,
    wide: bool = True,
) -> DesignChoice:
    """The widest learning band that converges: the highest cutoff with ρ ≤ ``target``.

    For each cutoff (highest first) and lead (smallest first) the γ of ``gains`` with the
    smallest ρ is found; the first (cutoff, lead) whose ρ ≤ ``target`` is chosen (a wide
    Q-filter learns more of the error; a slow or lagging loop needs a lower one). When no
    pair reaches ``target`` the smallest ρ < 1 found is taken. When the grid holds no
    ρ < 1 at all, the search goes wider (``wide``): the norm weights of
    :func:`norm_weights`, :data:`WIDE_CUTOFFS`, :data:`WIDE_GAINS` and :data:`WIDE_LEADS`,
    the same rule of choice.

    Args:
        loops: Linearised loops at several phases of the gait.
        make_rule: (γ, cutoff [Hz], lead [bins]) → the ErrorRule (everything else fixed).
        gains: Candidate gains.
        cutoffs: Candidate cutoffs [Hz], tried in this order.
        leads: Candidate leads [bins], tried in this order.
        target: Acceptable ρ.
        points: Frequencies per loop.
        wide: Search wider when the grid holds no convergent design.

    Returns:
        The choice; ``converged`` False (and the smallest ρ found) when nothing converges:
        the caller falls back to a safe law.
    """
    tried, (c, gain, cutoff, lead) = _search(
        loops, make_rule, gains, cutoffs, leads, target, points, None
    )
    search, weights = "grid", None
    if not c.factor < 1.0 and wide:
        probe = make_rule(float(np.median(WIDE_GAINS)), min(cutoffs), 0)
        weights = norm_weights(loops, probe)
        more, found = _search(
            loops, make_rule, WIDE_GAINS, WIDE_CUTOFFS, WIDE_LEADS, target, points, weights
        )
        tried += more
        if found[0].factor < c.factor:
            (c, gain, cutoff, lead), search = found, "wide"
    n = loops[0].feedback.shape[0]
    w = tuple(float(x) for x in (np.ones(n) if search == "grid" else weights))
    return DesignChoice(
        gain, cutoff, lead, c.factor, tuple(tried), c.factor < 1.0, c.omega, c.loop, w, search
    )
