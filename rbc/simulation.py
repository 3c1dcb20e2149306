"""Closed-loop simulation of a plant under a controller tracking a reference.

Two ways to run the loop, both integrated by ``scipy.integrate.solve_ivp``:

* ``control_period=None`` (default): the controller lives inside the integrator — the
  command is a continuous function of (t, x), as in a continuous-time SDRE design; the
  integrator's adaptive step (bounded by ``max_step``) sets the resolution.
* ``control_period=T``: a sampled controller at 1/T Hz with the command held between ticks
  (zero-order hold); the plant is integrated over each hold interval.

Either way the time series are recorded on a fixed output grid (``output_dt``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from scipy.integrate import solve_ivp

from rbc.contact import ContactForce, PlaneContact
from rbc.exceptions import DivergenceError, NonFiniteError, ParameterError, StateShapeError
from rbc.faults import SensorModel
from rbc.model import RobotModel
from rbc.trajectory import ReferenceSample


class Plant(Protocol):
    """What the simulator integrates: q̈ = f(q, q̇, τ), plus the contact it feels."""

    n: int

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """Joint accelerations, shape (n,), under actuator efforts ``tau`` (n,)."""

    def contact_force(self, q: np.ndarray) -> ContactForce | None:
        """The contact at ``q`` (None without contact)."""


class RigidBodyPlant:
    """A URDF robot (with its joint friction) and an optional plane contact.

    Args:
        robot: The plant's model (may differ from the controller's).
        contact: Penalty contact of a frame against a plane, or ``None``.
    """

    def __init__(self, robot: RobotModel, contact: PlaneContact | None = None) -> None:
        self.robot = robot
        self.contact = contact
        self.n = robot.n

    def contact_force(self, q: np.ndarray) -> ContactForce | None:
        """The plane contact at ``q``, or None."""
        return None if self.contact is None else self.contact.force(q)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹(τ + Jᵀf − C q̇ − G − R), shape (n,)."""
        contact = self.contact_force(q)
        ext = None if contact is None else contact.generalized
        return self.robot.forward_dynamics(q, v, tau, ext)


@dataclass(frozen=True)
class SimulationResult:
    """Time series of one closed-loop run, on the output grid.

    Attributes:
        t: Times [s], shape (N,).
        q, v: Measured positions and velocities, shape (N, n).
        r, rd: Reference positions and velocities, shape (N, n).
        u: Command after saturation, shape (N, n) [N or N m].
        unsaturated: Command before saturation, shape (N, n).
        parts: Command parts by name (feedback, robust, learning, compensation), (N, n) each.
        contact_force: World force on the robot at the contact point, shape (N, 3) [N].
        contact_point: World position of the contact frame, shape (N, 3) [m].
        recoveries: Riccati solves that needed a fallback during the run.
        evaluations: Controller evaluations during the integration.
        effort_limit: Saturation limits used, shape (n,).
        joint_names: Names of the joints, length n.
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

    def __post_init__(self) -> None:
        N = self.t.shape[0]
        for name in ("q", "v", "r", "rd", "u", "unsaturated"):
            arr = getattr(self, name)
            if arr.shape[0] != N:
                raise StateShapeError(f"SimulationResult.{name}", (N, -1), arr.shape)

    @property
    def error(self) -> np.ndarray:
        """Tracking error q − r, shape (N, n)."""
        return self.q - self.r


def _check_finite(what: str, t: float, value: np.ndarray, tick: int | None = None) -> None:
    if not np.all(np.isfinite(value)):
        where = f"t = {t:.6f} s" if tick is None else f"tick {tick} (t = {t:.6f} s)"
        raise NonFiniteError(what, where)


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
        bad = np.nonzero((q < self.lower) | (q > self.upper))[0]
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
    controller,
    reference,
    x0: np.ndarray,
    duration: float,
    *,
    output_dt: float = 1e-3,
    control_period: float | None = None,
    max_step: float = 1e-3,
    rtol: float = 1e-7,
    atol: float = 1e-9,
    joint_names: list[str] | None = None,
    sensor: SensorModel | None = None,
    disturbance: Callable[[float, np.ndarray], np.ndarray] | None = None,
    position_limits: tuple[np.ndarray, np.ndarray] | None = None,
    divergence_margin: float = 0.5,
) -> SimulationResult:
    """Run the closed loop from ``x0`` for ``duration`` seconds.

    Args:
        plant: The simulated robot (see :class:`Plant`).
        controller: A :class:`controllers.base.Controller`.
        reference: A trajectory: ``reference(t) -> (r, ṙ, r̈)`` each (n,), and
            ``evaluate(t_array)`` for arrays (N, n).
        x0: Initial state (q, q̇), shape (2n,).
        duration: Length of the run [s].
        output_dt: Recording grid spacing [s].
        control_period: Sampled controller period [s] with zero-order hold, or ``None``
            for the controller inside the integrator.
        max_step: Largest integrator step [s] (the convergence knob).
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
        joint_names: Recorded with the result.
        sensor: What the controller measures (noise, quantisation, delay); sampled
            mode only. ``None``: the true state.
        disturbance: Extra generalized force on the plant, τ_d(t, q) of shape (n,)
            (e.g. :func:`rbc.faults.push_disturbance`).
        position_limits: (lower, upper), each (n,): a run whose positions leave them by
            more than ``divergence_margin`` × range stops with a DivergenceError.
        divergence_margin: Fraction of each joint's range allowed beyond its limits.

    Raises:
        NonFiniteError: A NaN or Inf appears in the state, reference or command; the
            message names the signal and the tick or time.
        DivergenceError: The state left the position limits by more than the margin.
    """
    n = plant.n
    x0 = np.asarray(x0, dtype=float)
    if x0.shape != (2 * n,):
        raise StateShapeError("initial state x0", 2 * n, x0.shape)
    if not duration > 0.0:
        raise ParameterError(f"duration must be > 0 s, got {duration}")
    if not 0.0 < output_dt <= duration:
        raise ParameterError(f"output_dt must be in (0, duration], got {output_dt}")
    if sensor is not None and not sensor.ideal and control_period is None:
        raise ParameterError("sensor faults need a sampled controller (give control_period)")
    _check_finite("initial state", 0.0, x0)
    # the recorded grid: whole output steps only (a duration of 1.2004 s runs 1.200 s), so
    # that states, reference and commands are compared at the same instants
    t_out = np.arange(int(np.floor(duration / output_dt + 1e-9)) + 1) * output_dt
    duration = float(t_out[-1])
    guard = (
        None
        if position_limits is None
        else _DivergenceGuard(position_limits, divergence_margin, list(joint_names or []))
    )
    measure = None if sensor is None or sensor.ideal else sensor.sensor(n).measure
    evaluations = 0

    ticks = None
    if control_period is not None and control_period > 0.0:
        # the reference on the whole tick grid at once (vectorised), checked once
        t_ticks = np.arange(round(duration / control_period) + 1) * control_period
        ticks = reference.evaluate(t_ticks)
        bad = ~np.all(np.isfinite(np.hstack(ticks)), axis=1)
        if bad.any():
            k = int(np.argmax(bad))
            _check_finite("reference", float(t_ticks[k]), np.array([np.nan]), k)

    def command(t: float, x: np.ndarray, tick: int | None = None):
        nonlocal evaluations
        evaluations += 1
        _check_finite("state", t, x, tick)
        if guard is not None:
            guard.check(t, x[:n])
        if ticks is not None and tick is not None:
            r, rd, rdd = ticks[0][tick], ticks[1][tick], ticks[2][tick]
        else:
            r, rd, rdd = reference(t)
            _check_finite("reference", t, np.concatenate([r, rd, rdd]), tick)
        y = x if measure is None or tick is None else measure(x)
        out = controller.command(t, y[:n], y[n:], ReferenceSample(r, rd, rdd))
        _check_finite("command", t, out.unsaturated, tick)
        return out

    def rhs_with(u):
        def rhs(t: float, x: np.ndarray) -> np.ndarray:
            _check_finite("state", t, x)
            tau = u(t, x)
            if disturbance is not None:
                tau = tau + disturbance(t, x[:n])
            return np.concatenate([x[n:], plant.acceleration(x[:n], x[n:], tau)])

        return rhs

    outputs = None
    if control_period is None:
        sol = solve_ivp(
            rhs_with(lambda t, x: command(t, x).u),
            (0.0, duration),
            x0,
            method="RK45",
            t_eval=t_out,
            max_step=max_step,
            rtol=rtol,
            atol=atol,
        )
        if sol.status != 0:
            raise NonFiniteError("integration", f"t = {sol.t[-1]:.6f} s ({sol.message})")
        X = sol.y.T
    else:
        ratio = output_dt / control_period
        if not control_period > 0.0 or abs(ratio - round(ratio)) > 1e-9 or round(ratio) < 1:
            raise ParameterError(
                f"output_dt ({output_dt} s) must be a whole multiple of control_period "
                f"({control_period} s)"
            )
        X, outputs = _simulate_sampled(
            rhs_with, command, x0, duration, control_period, round(ratio), max_step, rtol, atol
        )
        X, outputs = X[: t_out.size], outputs[: t_out.size]
    recoveries, integration_evaluations = controller.recoveries, evaluations
    return _record(
        plant,
        command,
        reference,
        t_out,
        X,
        outputs,
        recoveries,
        integration_evaluations,
        controller.effort_limit,
        joint_names,
    )


def _simulate_sampled(rhs_with, command, x0, duration, period, every, max_step, rtol, atol):
    """Zero-order-hold loop: one controller tick, then one integration over the period.

    Returns the states and the controller outputs at every ``every``-th tick.
    """
    steps = round(duration / period)
    states, outputs = [], []
    x = x0
    for k in range(steps + 1):
        t0 = k * period
        out = command(t0, x, k)
        if k % every == 0:
            states.append(x)
            outputs.append(out)
        if k == steps:
            break
        t1 = (k + 1) * period
        step = min(max_step, t1 - t0)  # one RK45 step per tick unless the error asks for more
        sol = solve_ivp(
            rhs_with(lambda t, x, u=out.u: u),
            (t0, t1),
            x,
            method="RK45",
            max_step=step,
            first_step=step,
            rtol=rtol,
            atol=atol,
        )
        if sol.status != 0:
            raise NonFiniteError("integration", f"t = {sol.t[-1]:.6f} s ({sol.message})")
        x = sol.y[:, -1]
    return np.array(states), outputs


def _record(
    plant, command, reference, t_out, X, outputs, recoveries, evaluations, limit, joint_names
):
    """Collect the recorded series; without ``outputs``, re-evaluate the controller."""
    n = plant.n
    N = t_out.size
    names = ("u", "unsaturated", "feedback", "robust", "learning", "compensation")
    if outputs is None:
        outputs = [command(t, x) for t, x in zip(t_out, X, strict=True)]
    fields = {name: np.array([getattr(o, name) for o in outputs]) for name in names}
    r_all, rd_all, _ = reference.evaluate(t_out)
    force, point = np.zeros((N, 3)), np.zeros((N, 3))
    for k, x in enumerate(X):
        contact = plant.contact_force(x[:n])
        if contact is not None:
            force[k] = contact.force_world
            point[k] = contact.position
    return SimulationResult(
        t=t_out,
        q=X[:, :n].copy(),
        v=X[:, n:].copy(),
        r=r_all,
        rd=rd_all,
        u=fields["u"],
        unsaturated=fields["unsaturated"],
        parts={k: fields[k] for k in ("feedback", "robust", "learning", "compensation")},
        contact_force=force,
        contact_point=point,
        recoveries=recoveries,
        evaluations=evaluations,
        effort_limit=np.asarray(limit, dtype=float).copy(),
        joint_names=list(joint_names or []),
    )
