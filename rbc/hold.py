"""The plant over one hold interval: zero-order hold, actuator lag, RK45, Radau or fixed RK4.

One implementation, used by :func:`rbc.simulation.simulate` (sampled: one interval per
controller tick) and by the simulated device (``realtime.sim_device``: one per device tick):
:class:`HoldIntegrator` integrates x = (q, q̇) over [t₀, t₁] under the command held over the
interval, seen through the device's actuators when there are any (effort limit and
first-order lag, exact within the interval: :meth:`rbc.device.Actuator.hold`,
:meth:`rbc.device.ActuatorHold.torque`, :meth:`rbc.device.Actuator.advance`), by scipy's
``solve_ivp`` with a first step of min(max_step, t₁ − t₀) — or, with :data:`FIXED_STEP`
(``"RK4"``), by the classical fixed-step Runge–Kutta of order 4 with ⌈(t₁ − t₀) / max_step⌉
equal steps on buffers allocated once (:meth:`HoldIntegrator.advance`): four right-hand
sides per step and no step control, for a device that must cost microseconds per tick
(the simulated device, ``realtime.sim_device``). On the leg with its belt (1 ms, one step
per tick) it differs from RK45 at rtol 1e-7 by ≤ 1e-9 rad over a tick (``bench`` in
``tests/realtime/test_device_step.py``); it is explicit, so not for a stiff plant.

**The method** is the run's :func:`choose_integrator`: scipy's ``Radau`` (implicit, with the
plant's analytic ``state_jacobian`` when it has one, velocities kept to
:data:`STIFF_VELOCITY_ATOL`) for a stiff plant, RK45 otherwise (see :mod:`rbc.simulation`).

**A plant that steps itself** (a physics engine with its own stepper) offers
``hold_interval(t0, t1, x, effort)`` (:class:`SelfSteppingPlant`): the integrator then hands
it the interval and the effort profile τ(t, x) instead of calling scipy.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np
from scipy.integrate import BDF, RK45, Radau, solve_ivp

from rbc.device import Actuator, ActuatorHold
from rbc.exceptions import ChoiceError, NonFiniteError
from rbc.plant import Plant
from rbc.tick import check_finite

__all__ = [
    "FIXED_STEP",
    "HOLD_METHODS",
    "INTEGRATORS",
    "SOLVERS",
    "STIFF_RATIO",
    "STIFF_VELOCITY_ATOL",
    "HeldEffort",
    "HoldIntegrator",
    "IntegratorChoice",
    "SelfSteppingPlant",
    "choose_integrator",
    "state_derivative",
    "state_jacobian",
    "tolerances",
]

#: An effort profile over an interval: τ(t, x) [N or N m], shape (n,).
Effort = Callable[[float, np.ndarray], np.ndarray]


#: Integrators of :func:`rbc.simulation.simulate`: ``auto`` picks RK45 or Radau
#: (:func:`choose_integrator`).
INTEGRATORS = ("auto", "RK45", "Radau", "BDF")

#: ρ h above which ``auto`` takes the implicit Radau method (RK45's real-axis limit is 3.3).
STIFF_RATIO = 2.0

#: Absolute tolerance of the velocities under an implicit method [m/s or rad/s]. On the
#: allegro hand (0.3 s, 1 kHz) it changes q by ≤ 1.7e-7 rad against 1e-8 (tracking RMSE
#: 1.2e-5 rad) for 6 times fewer right-hand-side evaluations than 1e-6.
STIFF_VELOCITY_ATOL = 1e-4

#: scipy's stepping solvers by name (the law inside the integrator steps one by hand).
SOLVERS = {"RK45": RK45, "Radau": Radau, "BDF": BDF}

#: The fixed-step method of :class:`HoldIntegrator` (classical RK4, no step control).
FIXED_STEP = "RK4"

#: Methods a :class:`HoldIntegrator` takes: scipy's steppers and :data:`FIXED_STEP`.
HOLD_METHODS = (*SOLVERS, FIXED_STEP)


class IntegratorChoice(NamedTuple):
    """Which integrator a run uses and why.

    Attributes:
        method: ``"RK45"``, ``"Radau"`` or ``"BDF"``.
        rate: ρ at the initial state [1/s] (0 if the plant cannot tell).
        step: The explicit step it was compared with [s].
        stiff: Whether ρ · step > :data:`STIFF_RATIO`.
    """

    method: str
    rate: float
    step: float
    stiff: bool

    def describe(self) -> str:
        """One line for a log."""
        product = self.rate * self.step
        why = f"damping rate {self.rate:.3g} 1/s × step {self.step:.3g} s = {product:.3g}"
        if self.stiff:
            return f"integrator {self.method} (stiff plant: {why} > {STIFF_RATIO:g})"
        return f"integrator {self.method} ({why})"


def choose_integrator(
    plant: Plant, x0: np.ndarray, step: float, method: str = "auto"
) -> IntegratorChoice:
    """The integrator for ``plant`` from ``x0`` with explicit steps of ``step`` seconds.

    Args:
        plant: The plant; one without ``damping_rate`` counts as not stiff.
        x0: Initial state (q, q̇), shape (2n,).
        step: Largest explicit step the run would take [s] (``max_step`` or the period).
        method: One of :data:`INTEGRATORS`; anything but ``"auto"`` is kept.

    Raises:
        ChoiceError: For an unknown method.
    """
    if method not in INTEGRATORS:
        raise ChoiceError("integrator", method, list(INTEGRATORS))
    n = plant.n
    rate_of = getattr(plant, "damping_rate", None)
    rate = 0.0 if rate_of is None else rate_of(x0[:n], x0[n:])
    stiff = rate * step > STIFF_RATIO
    if method == "auto":
        method = "Radau" if stiff else "RK45"
    return IntegratorChoice(method, rate, step, stiff)


def tolerances(n: int, atol: float, method: str) -> float | np.ndarray:
    """The absolute tolerance of a run: ``atol``, or per state under an implicit method.

    The implicit method steps over each tick's stiff velocity transient (≈ 1 µs for a hand)
    instead of resolving it: velocities to :data:`STIFF_VELOCITY_ATOL`, positions to ``atol``.
    """
    if method == "RK45":
        return atol
    return np.concatenate([np.full(n, atol), np.full(n, max(atol, STIFF_VELOCITY_ATOL))])


def state_derivative(
    plant: Plant, effort: Effort, disturbance: Callable | None = None
) -> Callable[[float, np.ndarray], np.ndarray]:
    """ẋ(t, x) = (q̇, q̈) under ``effort`` (+ the disturbance τ_d(t, q)), checked finite.

    Args:
        plant: The plant.
        effort: τ(t, x), shape (n,) [N or N m].
        disturbance: Extra generalized force τ_d(t, q), shape (n,), or None.
    """
    n = plant.n

    def rhs(t: float, x: np.ndarray) -> np.ndarray:
        check_finite("state", t, x)
        tau = effort(t, x)
        if disturbance is not None:
            tau = tau + disturbance(t, x[:n])
        return np.concatenate([x[n:], plant.acceleration(x[:n], x[n:], tau)])

    return rhs


def state_jacobian(plant: Plant, effort: Effort, method: str):
    """∂ẋ/∂x(t, x) for an implicit method from the plant's ``state_jacobian``, or None.

    None under RK45, or for a plant without one (scipy then differences the rhs). The
    disturbance is left out of the Jacobian.
    """
    n, of = plant.n, getattr(plant, "state_jacobian", None)
    if of is None or method == "RK45":
        return None

    def jac(t: float, x: np.ndarray) -> np.ndarray:
        return of(x[:n], x[n:], effort(t, x))

    return jac


class HeldEffort(NamedTuple):
    """The effort of one hold interval from t₀: the held command through the actuators.

    A callable τ(t, x) = ``hold.torque(t − t0)`` (time only); a :class:`SelfSteppingPlant`
    may read ``hold`` (command u, effort τ₀ at t₀, bandwidths ω) to integrate the lag
    itself instead of calling back for τ at every stage.

    Attributes:
        hold: The interval's :class:`rbc.device.ActuatorHold` (ω None: the effort is u).
        t0: Start of the interval [s].
    """

    hold: ActuatorHold
    t0: float

    def __call__(self, t: float, x: np.ndarray) -> np.ndarray:
        """τ(t) [N or N m], shape (n,)."""
        return self.hold.torque(t - self.t0)


@runtime_checkable
class SelfSteppingPlant(Protocol):
    """A plant that integrates itself over a hold interval (its own stepper)."""

    n: int

    def hold_interval(self, t0: float, t1: float, x: np.ndarray, effort: Effort) -> np.ndarray:
        """The state at ``t1`` [s] from ``x`` (2n,) at ``t0`` under the effort τ(t, x) (n,)."""


class HoldIntegrator:
    """The plant over one hold interval after another (module docstring).

    Args:
        plant: The plant (a :class:`SelfSteppingPlant` steps itself).
        method: ``"RK45"``, ``"Radau"`` or ``"BDF"`` (:func:`choose_integrator`'s choice),
            or :data:`FIXED_STEP` (``"RK4"``: fixed steps, the tolerances unused).
        max_step: Largest step [s] (under RK4: the step, shortened to divide the interval).
        rtol: Relative tolerance.
        atol: Absolute tolerance (widened for the velocities by :func:`tolerances`).
        disturbance: Extra generalized force τ_d(t, q) on the plant, shape (n,), or None.
    """

    def __init__(
        self,
        plant: Plant,
        method: str = "RK45",
        *,
        max_step: float,
        rtol: float,
        atol: float,
        disturbance: Callable | None = None,
    ) -> None:
        if method not in HOLD_METHODS:
            raise ChoiceError("hold-interval integrator", method, list(HOLD_METHODS))
        self.plant = plant
        self.method = method
        self.max_step = max_step
        self.rtol = rtol
        self.atol = tolerances(plant.n, atol, method if method in SOLVERS else "RK45")
        self.disturbance = disturbance
        own = getattr(plant, "hold_interval", None)
        self.own = own if callable(own) else None
        m = 2 * plant.n  # RK4's buffers: the state, four slopes and the stage's state
        self.buffers = np.zeros((6, m)) if method == FIXED_STEP else None

    def advance(
        self,
        t0: float,
        t1: float,
        x: np.ndarray,
        u: np.ndarray,
        actuator: Actuator | None = None,
    ) -> np.ndarray:
        """The state at ``t1`` from ``x`` at ``t0`` [s] under the command ``u`` (n,) held.

        Args:
            t0: Start of the interval [s].
            t1: End [s], > t0.
            x: State (q, q̇) at t0, shape (2n,).
            u: The held command [N or N m].
            actuator: The device's actuators (advanced to t1 here), or None: the plant
                feels ``u`` as is.

        Raises:
            NonFiniteError: The state became NaN or Inf, or the integration failed.
        """
        hold = ActuatorHold(u, u) if actuator is None else actuator.hold(u)
        effort = HeldEffort(hold, t0)
        if self.own is not None:
            disturbance = self.disturbance
            felt = (
                effort
                if disturbance is None
                else lambda t, x: effort(t, x) + disturbance(t, x[: self.plant.n])
            )
            x1 = np.asarray(self.own(t0, t1, x, felt), dtype=float)
        elif self.buffers is not None:
            x1 = self._rk4(t0, t1, x, effort)
        else:
            x1 = self._solve(t0, t1, x, effort)
        if actuator is not None:
            actuator.advance(hold, t1 - t0)
        return x1

    def _solve(self, t0: float, t1: float, x: np.ndarray, effort: Effort) -> np.ndarray:
        step = min(self.max_step, t1 - t0)  # one RK45 step per tick unless the error asks more
        jac = state_jacobian(self.plant, effort, self.method)
        options = {} if self.method == "RK45" else {"jac": jac}
        sol = solve_ivp(
            state_derivative(self.plant, effort, self.disturbance),
            (t0, t1),
            x,
            method=self.method,
            max_step=step,
            first_step=step,
            rtol=self.rtol,
            atol=self.atol,
            **options,
        )
        if sol.status != 0:
            raise NonFiniteError("integration", f"t = {sol.t[-1]:.6f} s ({sol.message})")
        return sol.y[:, -1]

    def _slope(self, t: float, y: np.ndarray, tau: np.ndarray, out: np.ndarray) -> None:
        """ẋ(t, y) into ``out`` (2n,): (q̇, q̈) under the effort ``tau`` (+ the disturbance)."""
        n = self.plant.n
        if self.disturbance is not None:
            tau = tau + self.disturbance(t, y[:n])
        out[:n] = y[n:]
        out[n:] = self.plant.acceleration(y[:n], y[n:], tau)

    def _rk4(self, t0: float, t1: float, x: np.ndarray, effort: Effort) -> np.ndarray:
        """Classical RK4 over [t0, t1] in ⌈(t1 − t0) / max_step⌉ equal steps, on the buffers.

        The held effort depends on time only (:meth:`advance`), so it is evaluated once per
        step's start, middle and end.
        """
        y, k1, k2, k3, k4, stage = self.buffers
        steps = max(int(np.ceil((t1 - t0) / self.max_step - 1e-9)), 1)
        h = (t1 - t0) / steps
        y[:] = x
        slope = self._slope
        tau = effort(t0, y)
        for i in range(steps):
            t = t0 + i * h
            tau_mid, tau_end = effort(t + 0.5 * h, y), effort(t + h, y)
            slope(t, y, tau, k1)
            np.multiply(k1, 0.5 * h, out=stage)
            stage += y
            slope(t + 0.5 * h, stage, tau_mid, k2)
            np.multiply(k2, 0.5 * h, out=stage)
            stage += y
            slope(t + 0.5 * h, stage, tau_mid, k3)
            np.multiply(k3, h, out=stage)
            stage += y
            slope(t + h, stage, tau_end, k4)
            k2 += k3  # y += h/6 (k1 + 2 (k2 + k3) + k4)
            k2 *= 2.0
            k2 += k1
            k2 += k4
            k2 *= h / 6.0
            y += k2
            tau = tau_end
            if not np.isfinite(y).all():
                raise NonFiniteError("state", f"t = {t + h:.6f} s")
        return y.copy()
