"""Closed-loop simulation of a plant under a control law tracking a reference.

The law follows the contract of :mod:`rbc.control`, run tick by tick through the one
:class:`rbc.tick.ControlTick`. Two ways to run the loop, both integrated by scipy (RK45, or
an implicit method for a stiff plant, see below):

* ``control_period=T`` (default 1 ms, the commands' 1 kHz): a sampled controller at 1/T Hz
  with the command held between ticks (zero-order hold); per tick the sensor is read, the
  estimator (if any) folds it in, the law's ``command`` is taken and its ``update`` runs
  once, then the plant is integrated over the hold interval by the one hold-interval
  integrator (:class:`rbc.hold.HoldIntegrator`, which the simulated device uses too). A
  :class:`rbc.device.Device` there supplies the measurement (encoders, delay, faults) and
  the actuators: the plant feels the held command through the device's first-order lag,
  solved exactly within the interval.
* ``control_period=None``: the controller lives inside the integrator — the command is a
  continuous function of (t, x), as in a continuous-time SDRE design, evaluated at every
  Runge–Kutta stage (``command`` is pure); ``update`` runs once per accepted step. The
  integrator's adaptive step (bounded by ``max_step``) sets the resolution.

Either way the time series are recorded on a fixed output grid (``output_dt``), with the
command the law gave at each recorded instant.

**Stiff plants.** Joint damping and friction make the velocity relax at the rate
ρ = max |λ(M⁻¹ ∂R/∂q̇)| [1/s]; an explicit RK45 step h is stable only for ρ h ≲ 3.3, so a
hand with inertias ≈ 1e-6 kg m² and damping 3–10 N m s (ρ ≈ 4e6 1/s) needs steps below
1 µs. ``method="auto"`` (:func:`choose_integrator`) measures ρ at the initial state and
takes scipy's ``Radau`` (implicit, L-stable, order 5, with the plant's analytic Jacobian
when it has ``state_jacobian``) when ρ h > :data:`STIFF_RATIO`, RK45 otherwise; the choice
is recorded in :attr:`SimulationResult.integrator`. Under the implicit method velocities
are kept to :data:`STIFF_VELOCITY_ATOL` (positions to ``atol``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from tqdm.auto import tqdm

from rbc.control import PARTS, ControlLaw, ControlOutput, Measurement, StateEstimator
from rbc.device import Device
from rbc.exceptions import DivergenceError, NonFiniteError, ParameterError, StateShapeError
from rbc.faults import SensorModel
from rbc.hold import (
    INTEGRATORS,
    SOLVERS,
    STIFF_RATIO,
    STIFF_VELOCITY_ATOL,
    HoldIntegrator,
    IntegratorChoice,
    choose_integrator,
    state_derivative,
    state_jacobian,
    tolerances,
)
from rbc.plant import Plant, RigidBodyPlant, foot_force
from rbc.tick import ControlTick, check_finite
from rbc.trajectory import ReferenceSample
from rbc.validation import outside_limits

__all__ = [
    "CONTROL_PERIOD",
    "INTEGRATORS",
    "MAX_STEP",
    "OUTPUT_DT",
    "STIFF_RATIO",
    "STIFF_VELOCITY_ATOL",
    "IntegratorChoice",
    "Plant",
    "RigidBodyPlant",
    "SimulationResult",
    "choose_integrator",
    "simulate",
]

#: Default recording grid [s]; a sampled controller's period must divide it.
OUTPUT_DT = 1e-3

#: Default controller period [s]: the 1 kHz every command runs at.
CONTROL_PERIOD = 1e-3

#: Default largest integrator step [s] (the convergence knob of the RK45).
MAX_STEP = 1e-3


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one closed-loop run, on the output grid.

    Attributes:
        t: Times [s], shape (N,).
        q, v: Measured positions and velocities, shape (N, n).
        r, rd: Reference positions and velocities, shape (N, n).
        u: Command after saturation, shape (N, n) [N or N m].
        unsaturated: Command before saturation, shape (N, n).
        parts: Command parts by name (:data:`rbc.control.PARTS`), shape (N, n) each.
        contact_force: World force on the robot at the contact point, shape (N, 3) [N].
        contact_point: World position of the contact frame, shape (N, 3) [m].
        recoveries: Riccati solves that needed a fallback during the run.
        evaluations: Controller evaluations during the integration.
        effort_limit: Saturation limits used, shape (n,).
        joint_names: Names of the joints, length n.
        integrator: The method that integrated the plant (see :func:`choose_integrator`).
        estimate_q, estimate_v: What the law acted on at each recorded instant, shape
            (N, n) (the estimator's output, or the measurement), or None when the law saw
            the true state.
        flagged: Measurements the estimator rejected or repaired during the run.
        faults: Samples the device corrupted, dropped or froze during the run.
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
    recoveries: int
    evaluations: int
    effort_limit: np.ndarray
    joint_names: list[str] = field(default_factory=list)
    integrator: str = "RK45"
    estimate_q: np.ndarray | None = None
    estimate_v: np.ndarray | None = None
    flagged: int = 0
    faults: int = 0

    def __post_init__(self) -> None:
        N = self.t.shape[0]
        for name in ("q", "v", "r", "rd", "u", "unsaturated"):
            arr = getattr(self, name)
            if arr.ndim < 2 or arr.shape[-2] != N:  # (N, n), or (B, N, n) for a batch
                raise StateShapeError(f"{type(self).__name__}.{name}", (N, -1), arr.shape)

    @classmethod
    def from_series(
        cls,
        t: np.ndarray,
        X: np.ndarray,
        commands: dict[str, np.ndarray],
        reference,
        contact: tuple[np.ndarray, np.ndarray],
        recoveries: int,
        evaluations: int,
        effort_limit: np.ndarray,
        joint_names: list[str] | None,
        **extra,
    ) -> SimulationResult:
        """A result from the recorded states and commands of a run (or of a batch of runs).

        Args:
            t: Output times [s], shape (N,).
            X: States (q, q̇) there, shape (N, 2n) — (B, N, 2n) for a batch.
            commands: The command's fields by :class:`rbc.control.ControlOutput` name,
                each (N, n) — (B, N, n).
            reference: The tracked trajectory (r, ṙ are evaluated on ``t``).
            contact: World contact force [N] and point [m], each (N, 3) — (B, N, 3).
            recoveries: Numerical fallbacks of the law during the run.
            evaluations: Law evaluations during the run.
            effort_limit: Saturation limits, shape (n,).
            joint_names: Names of the joints.
            **extra: The optional fields (estimates, flags, faults).
        """
        n = X.shape[-1] // 2
        r_all, rd_all, _ = reference.evaluate(t)
        return cls(
            t=t,
            q=X[..., :n].copy(),
            v=X[..., n:].copy(),
            r=r_all,
            rd=rd_all,
            u=commands["u"],
            unsaturated=commands["unsaturated"],
            parts={k: commands[k] for k in PARTS},
            contact_force=contact[0],
            contact_point=contact[1],
            recoveries=recoveries,
            evaluations=evaluations,
            effort_limit=np.asarray(effort_limit, dtype=float).copy(),
            joint_names=list(joint_names or []),
            **extra,
        )

    @property
    def error(self) -> np.ndarray:
        """Tracking error q − r, shape (N, n)."""
        return self.q - self.r


class _DivergenceGuard:
    """Stops a run whose positions leave the joint limits by more than a margin."""

    def __init__(self, limits, margin: float, names: list[str]) -> None:
        lower, upper = (np.asarray(a, dtype=float) for a in limits)
        span = np.where(np.isfinite(upper - lower), upper - lower, np.inf)
        self.lower = lower - margin * span
        self.upper = upper + margin * span
        self.limits = (lower, upper)
        self.margin = margin
        self.names = names

    def check(self, t: float, q: np.ndarray) -> None:
        bad = np.nonzero(outside_limits(q, self.lower, self.upper))[0]
        if bad.size:
            j = int(bad[0])
            name = self.names[j] if j < len(self.names) else f"joint {j}"
            raise DivergenceError(
                f"simulation diverged at t = {t:.4f} s: {name} = {q[j]:.4g}, beyond its "
                f"limits [{self.limits[0][j]:.4g}, {self.limits[1][j]:.4g}] by more than "
                f"{100 * self.margin:.0f} % of the range"
            )


def simulate(
    plant: Plant,
    controller: ControlLaw,
    reference,
    x0: np.ndarray,
    duration: float,
    *,
    output_dt: float = OUTPUT_DT,
    control_period: float | None = CONTROL_PERIOD,
    max_step: float = MAX_STEP,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    joint_names: list[str] | None = None,
    sensor: SensorModel | None = None,
    device: Device | None = None,
    estimator: StateEstimator | None = None,
    disturbance: Callable[[float, np.ndarray], np.ndarray] | None = None,
    position_limits: tuple[np.ndarray, np.ndarray] | None = None,
    divergence_margin: float = 0.5,
    method: str = "auto",
    progress: bool = False,
) -> SimulationResult:
    """Run the closed loop from ``x0`` for ``duration`` seconds.

    Args:
        plant: The simulated robot (see :class:`Plant`).
        controller: A control law (:class:`rbc.control.ControlLaw`).
        reference: A trajectory: ``reference(t) -> (r, ṙ, r̈)`` each (n,), and
            ``evaluate(t_array)`` for arrays (N, n).
        x0: Initial state (q, q̇), shape (2n,).
        duration: Length of the run [s].
        output_dt: Recording grid spacing [s].
        control_period: Sampled controller period [s] with zero-order hold (default
            :data:`CONTROL_PERIOD`, the commands' 1 kHz), or ``None`` for the controller
            inside the integrator.
        max_step: Largest integrator step [s] (the convergence knob).
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
        joint_names: Recorded with the result.
        sensor: What the controller measures (noise, quantisation, delay); sampled
            mode only. ``None``: the true state.
        device: The device between plant and law (:class:`rbc.device.Device`, reset at the
            start): its measurement replaces ``sensor``'s, its actuators shape the effort
            the plant feels; sampled mode only. Without an estimator the law gets the
            true state (the ideal-estimator case) through the device's actuators.
        estimator: Between sensor and law (:class:`rbc.control.StateEstimator`): the law
            acts on its estimate; sampled mode only. ``None``: on the measurement.
        disturbance: Extra generalized force on the plant, τ_d(t, q) of shape (n,)
            (e.g. :func:`rbc.faults.push_disturbance`).
        position_limits: (lower, upper), each (n,): a run whose positions leave them by
            more than ``divergence_margin`` × range stops with a DivergenceError.
        divergence_margin: Fraction of each joint's range allowed beyond its limits.
        method: Integrator, one of :data:`INTEGRATORS` (``"auto"``: see the module).
        progress: A progress bar of the trial on stderr (shown after 2 s).

    Raises:
        NonFiniteError: A NaN or Inf appears in the state, reference or command; the
            message names the signal and the tick or time.
        DivergenceError: The state left the position limits by more than the margin.
        ChoiceError: For an unknown ``method``.
    """
    n = plant.n
    x0 = np.asarray(x0, dtype=float)
    sampled = _check_arguments(
        n, x0, duration, output_dt, control_period, sensor, device, estimator
    )
    # the recorded grid: whole output steps only (a duration of 1.2004 s runs 1.200 s), so
    # that states, reference and commands are compared at the same instants
    t_out = np.arange(int(np.floor(duration / output_dt + 1e-9)) + 1) * output_dt
    duration = float(t_out[-1])
    guard = (
        None
        if position_limits is None
        else _DivergenceGuard(position_limits, divergence_margin, list(joint_names or []))
    )
    step = max_step if not sampled else min(max_step, control_period)
    choice = choose_integrator(plant, x0, step, method)
    tick = ControlTick(controller, estimator)
    loop = _Loop(plant, tick, reference, guard, disturbance, choice.method)
    loop.bar = _progress_bar(duration, progress)
    if not sampled:
        atol_x = tolerances(n, atol, choice.method)
        X, outputs = loop.continuous(x0, t_out, max_step, rtol, atol_x)
    else:
        hold = HoldIntegrator(
            plant, choice.method, max_step=max_step, rtol=rtol, atol=atol, disturbance=disturbance
        )
        every = _ticks_per_output(output_dt, control_period)
        X, outputs = loop.sampled(x0, t_out, control_period, every, hold, sensor, device)
    loop.bar.close()
    seen = loop.seen[: t_out.size] if loop.seen else None
    faults = 0 if device is None else device.faults
    return _record(
        plant, reference, t_out, X, outputs, controller.recoveries, tick.evaluations,
        controller.effort_limit, joint_names, seen, tick.flagged, faults, choice.method,
    )  # fmt: skip


def _check_arguments(n, x0, duration, output_dt, control_period, sensor, device, estimator):
    """One-line errors for a run that cannot be; returns whether the controller is sampled."""
    if x0.shape != (2 * n,):
        raise StateShapeError("initial state x0", 2 * n, x0.shape)
    if not duration > 0.0:
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    if not 0.0 < output_dt <= duration:
        raise ParameterError(f"output_dt must be in (0, duration], got {output_dt}")
    sampled = control_period is not None and control_period > 0.0
    if sensor is not None and not sensor.ideal and not sampled:
        raise ParameterError("sensor faults need a sampled controller (give control_period)")
    if estimator is not None and not sampled:
        raise ParameterError("a state estimator needs a sampled controller (give control_period)")
    if device is not None and not sampled:
        raise ParameterError("a device needs a sampled controller (give control_period)")
    if device is not None and sensor is not None and not sensor.ideal:
        raise ParameterError("give either a sensor model or a device, not both")
    check_finite("initial state", 0.0, x0)
    return sampled


def _ticks_per_output(output_dt: float, control_period: float) -> int:
    """Controller ticks per recorded instant; output_dt must be a whole multiple of the period."""
    ratio = output_dt / control_period
    if abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
        raise ParameterError(
            f"output_dt ({output_dt} s) must be a whole multiple of control_period "
            f"({control_period} s)"
        )
    return round(ratio)


def _progress_bar(duration: float, progress: bool):
    return tqdm(
        total=round(duration, 9),
        desc="trial",
        unit="s",
        leave=False,
        delay=2.0,
        disable=not progress,
        bar_format="{l_bar}{bar}| {n:.2f}/{total:.2f} s [{elapsed}<{remaining}]",
    )


class _Loop:
    """One run's closed loop: the tick, reference, guards and the plant's integration."""

    def __init__(self, plant, tick: ControlTick, reference, guard, disturbance, method) -> None:
        self.plant = plant
        self.method = method
        self.bar = None
        self.n = plant.n
        self.tick = tick
        self.reference = reference
        self.guard = guard
        self.disturbance = disturbance
        self.seen: list[np.ndarray] = []  # (q, v) the law acted on, at recorded ticks

    def check_state(self, t: float, x: np.ndarray, tick=None) -> None:
        check_finite("state", t, x, tick)
        if self.guard is not None:
            self.guard.check(t, x[: self.n])

    def reference_at(self, t: float, tick=None) -> ReferenceSample:
        r, rd, rdd = self.reference(t)
        check_finite("reference", t, np.concatenate([r, rd, rdd]), tick)
        return ReferenceSample(r, rd, rdd)

    def advance(self, t: float) -> None:
        """Move the progress bar to ``t`` [s]."""
        if self.bar is not None and not self.bar.disable:
            self.bar.update(t - self.bar.n)

    def continuous(self, x0, t_out, max_step, rtol, atol):
        """The law inside the integrator: stepped by hand, ``update`` per accepted step.

        Returns the states on ``t_out`` (dense output, as ``solve_ivp(t_eval=...)``) and
        the commands there.
        """
        n, tick = self.n, self.tick

        def u(t: float, x: np.ndarray) -> np.ndarray:
            self.check_state(t, x)
            return tick.command(t, x[:n], x[n:], self.reference_at(t)).u

        jac = state_jacobian(self.plant, u, self.method)
        options = {} if self.method == "RK45" else {"jac": jac}
        solver = SOLVERS[self.method](
            state_derivative(self.plant, u, self.disturbance),
            0.0,
            x0,
            float(t_out[-1]),
            max_step=max_step,
            rtol=rtol,
            atol=atol,
            **options,
        )
        states, outputs = [], []
        i = 0
        while solver.status == "running":
            message = solver.step()
            if solver.status == "failed":
                raise NonFiniteError("integration", f"t = {solver.t:.6f} s ({message})")
            t, x = solver.t, solver.y
            i_new = int(np.searchsorted(t_out, t, side="right"))
            if i_new > i:
                dense = solver.dense_output()
                for t_k in t_out[i:i_new]:
                    x_k = dense(t_k)
                    states.append(x_k)
                    outputs.append(tick.command(t_k, x_k[:n], x_k[n:], self.reference_at(t_k)))
                i = i_new
            ref = self.reference_at(t)
            out = tick.command(t, x[:n], x[n:], ref)
            tick.update(t, x[:n], x[n:], ref, out)
            self.advance(t)
        return np.array(states), outputs

    def sampled(self, x0, t_out, period, every, hold: HoldIntegrator, sensor, device):
        """Zero-order-hold loop: one controller tick, then the plant over the hold interval.

        Returns the states and the controller outputs on ``t_out`` (every ``every``-th tick).
        """
        n, tick = self.n, self.tick
        measure = None if sensor is None or sensor.ideal else sensor.sensor(n).measure
        tick.reset(0.0, x0[:n].copy(), x0[n:].copy())
        if device is not None:
            device.reset()
        steps = round(float(t_out[-1]) / period)
        # the reference on the whole tick grid at once (vectorised), checked once
        t_ticks = np.arange(steps + 1) * period
        ticks = self.reference.evaluate(t_ticks)
        bad = ~np.all(np.isfinite(np.hstack(ticks)), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            check_finite("reference", float(t_ticks[k]), np.array([np.nan]), k)
        actuator = None if device is None or device.actuator.ideal else device.actuator
        record_seen = tick.estimator is not None or measure is not None
        valid = np.ones(n, dtype=bool)
        states, outputs = [], []
        x = x0
        u_applied = np.zeros(n)
        for k in range(steps + 1):
            t0 = k * period
            self.check_state(t0, x, k)
            ref = ReferenceSample(ticks[0][k], ticks[1][k], ticks[2][k])
            if device is not None:  # without an estimator the law gets the true state
                force = foot_force(self.plant, x[:n]) if device.model.load_cell else None
                measurement, truth = device.sample(t0, x, force), x
            else:
                y = x if measure is None else measure(x)
                measurement, truth = Measurement(t0, y[:n], y[n:], valid), None
            estimate, out = tick.run(t0, measurement, u_applied, ref, truth, k)
            u_applied = out.u
            if k % every == 0:
                states.append(x)
                outputs.append(out)
                if record_seen:
                    self.seen.append(np.concatenate([estimate.q, estimate.v]))
            if k == steps:
                break
            t1 = (k + 1) * period
            x = hold.advance(t0, t1, x, out.u, actuator)
            self.advance(t1)
        return np.array(states)[: t_out.size], outputs[: t_out.size]


def _record(
    plant,
    reference,
    t_out,
    X,
    outputs,
    recoveries,
    evaluations,
    limit,
    joint_names,
    seen=None,
    flagged=0,
    faults=0,
    integrator="RK45",
):
    """Collect the recorded series of one run."""
    n = plant.n
    N = t_out.size
    fields = {name: np.array([getattr(o, name) for o in outputs]) for name in ControlOutput._fields}
    force, point = np.zeros((N, 3)), np.zeros((N, 3))
    for k, x in enumerate(X):
        contact = plant.contact_force(x[:n])
        if contact is not None:
            force[k] = contact.force_world
            point[k] = contact.position
    return SimulationResult.from_series(
        t_out,
        X,
        fields,
        reference,
        (force, point),
        recoveries,
        evaluations,
        limit,
        joint_names,
        estimate_q=None if seen is None else np.array(seen)[:, :n],
        estimate_v=None if seen is None else np.array(seen)[:, n:],
        flagged=int(flagged),
        faults=int(faults),
        integrator=integrator,
    )
