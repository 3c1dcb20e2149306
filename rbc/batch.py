"""Many independent plants stepped together: batched dynamics, RK45 and closed loop.

For sweeps (Monte Carlo over plant parameters or initial states) the per-tick Python
overhead of B serial runs is paid once for the batch: the dynamics and the plant
integration (:func:`rk45_interval`, B RK45 integrations advanced
together) are NumPy operations over a leading batch axis. Robot-specific dynamics come
in through :class:`BatchDynamics` (e.g. ``robots.prosthesis.batch_leg.BatchLeg``);
nothing here knows a robot or a control law: the batched laws (``controllers.batch``)
follow the contract of :mod:`rbc.control` with a leading batch axis.

The closed loop is the serial one of :func:`rbc.simulation.simulate` with
``control_period`` set: a sampled controller with zero-order hold and, per tick, RK45
steps starting with one of min(max_step, period). The integration is not one
``solve_ivp`` on the stacked (B·2n,) state: that would control one RMS error over the
whole batch, so a step that one member alone would reject could be accepted (and a
stiff member would shrink every member's step). :func:`rk45_interval` is instead a
vectorised copy of scipy's RK45 (its Dormand–Prince tableau ``RK45.A``, ``RK45.B``,
``RK45.E`` and its step-size controller) that keeps the error norm, the step acceptance
or rejection and the step size per member, so each member takes exactly the steps
``solve_ivp(..., method="RK45")`` would take for it alone. ``tests/rbc/test_batch.py``
checks it against one ``solve_ivp`` per member to 1e-13 (also with rejected steps) and
the batched closed loop against the serial runs.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple, Protocol

import numpy as np
from scipy.integrate import RK45

from rbc.control import ControlLaw, ControlOutput, Measurement
from rbc.exceptions import NonFiniteError, ParameterError, StateShapeError
from rbc.simulation import MAX_STEP, OUTPUT_DT, SimulationResult
from rbc.tick import ControlTick
from rbc.trajectory import ReferenceSample

__all__ = [
    "BatchDynamics",
    "BatchResult",
    "BatchTerms",
    "forward_dynamics",
    "rk45_interval",
    "simulate_batch",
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
class BatchResult(SimulationResult):
    """Time series of B closed-loop runs on a shared output grid.

    The fields of :class:`~rbc.simulation.SimulationResult` with a leading batch axis on
    the members' series: q, v, u, unsaturated and the parts have shape (B, N, n), the
    contact force and point (B, N, 3); t (N,), r and ṙ (N, n) are shared; ``recoveries``
    counts member CARE solves that needed the serial solver, ``evaluations`` the ticks.
    """

    def member(self, i: int) -> SimulationResult:
        """Member ``i``'s run as a :class:`~rbc.simulation.SimulationResult` (for metrics)."""
        return SimulationResult(
            t=self.t,
            q=self.q[i],
            v=self.v[i],
            r=self.r,
            rd=self.rd,
            u=self.u[i],
            unsaturated=self.unsaturated[i],
            parts={k: val[i] for k, val in self.parts.items()},
            contact_force=self.contact_force[i],
            contact_point=self.contact_point[i],
            recoveries=0,
            evaluations=0,
            effort_limit=self.effort_limit,
            joint_names=list(self.joint_names),
        )


def simulate_batch(
    plant: BatchDynamics,
    controller: ControlLaw,
    reference,
    x0: np.ndarray,
    duration: float,
    *,
    control_period: float = 1e-3,
    output_dt: float = OUTPUT_DT,
    max_step: float = MAX_STEP,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    joint_names: list[str] | None = None,
) -> BatchResult:
    """B sampled closed loops (zero-order hold) stepped together, each member as serially.

    Each tick (:class:`rbc.tick.ControlTick`, as serially) takes the batched law's command
    and runs its update once, then integrates
    the (B, 2n) states over the period with :func:`rk45_interval`: scipy's RK45 with
    per-member error control, step rejection and step size, starting with one step of
    min(max_step, period), so each member follows the steps
    :func:`rbc.simulation.simulate` takes for that plant alone (not one ``solve_ivp``
    on the stacked state, whose single RMS error norm would couple the members).

    Args:
        plant: The plants' batched dynamics (size B).
        controller: The batched law (:class:`rbc.control.ControlLaw` over (B, n)); the
            caller resets it between trials, as for :func:`rbc.simulation.simulate`.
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
    steps = round(duration / control_period)

    def rhs_with(u: np.ndarray):
        def rhs(y: np.ndarray) -> np.ndarray:  # autonomous over a hold interval
            if not np.all(np.isfinite(y)):
                raise NonFiniteError("state", f"t = {t0:.6f} s")
            acc = forward_dynamics(plant, y[:, :n], y[:, n:], u)
            return np.concatenate([y[:, n:], acc], axis=1)

        return rhs

    states, outputs = [], []
    tick = ControlTick(controller)  # the serial loop's tick, over a leading batch axis
    valid = np.ones((nb, n), dtype=bool)
    x = x0.copy()
    for k in range(steps + 1):
        t0 = k * control_period
        r, rd, rdd = reference(t0)
        ref = ReferenceSample(np.asarray(r), np.asarray(rd), np.asarray(rdd))
        measurement = Measurement(t0, x[:, :n], x[:, n:], valid)  # the true states
        out = tick.run(t0, measurement, None, ref).output
        if k % every == 0:
            states.append(x)
            outputs.append(out)
        if k == steps:
            break
        t1 = (k + 1) * control_period
        x = rk45_interval(rhs_with(out.u), x, t0, t1, min(max_step, t1 - t0), rtol, atol)
    t_out = np.linspace(0.0, duration, round(duration / output_dt) + 1)
    return _batch_result(plant, controller, reference, t_out, states, outputs, tick, joint_names)


def _batch_result(plant, controller, reference, t_out, states, outputs, tick, joint_names):
    """The :class:`BatchResult` of the recorded (B, 2n) states and batched outputs."""
    n, N = plant.n, t_out.size
    X = np.stack(states[:N], axis=1)  # (B, N, 2n)
    outs = outputs[:N]
    fields = {
        name: np.stack([getattr(o, name) for o in outs], axis=1) for name in ControlOutput._fields
    }
    nb = X.shape[0]
    force, point = np.zeros((nb, N, 3)), np.zeros((nb, N, 3))
    for j in range(N):
        force[:, j], point[:, j] = plant.contact(X[:, j, :n])
    recoveries, limit = controller.recoveries, controller.effort_limit
    return BatchResult.from_series(
        t_out, X, fields, reference, (force, point), recoveries, tick.evaluations, limit,
        joint_names,
    )  # fmt: skip
