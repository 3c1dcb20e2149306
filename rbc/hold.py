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

import math
from collections.abc import Callable
from typing import NamedTuple, Protocol, runtime_checkable

import numba
import numpy as np
from scipy.integrate import BDF, RK45, Radau, solve_ivp

from rbc.device import Actuator, ActuatorHold
from rbc.exceptions import ChoiceError, NonFiniteError
from rbc.jit import F8, IN_VECTOR, VECTOR, jit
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
        m, n = 2 * plant.n, plant.n  # RK4's buffers: the state, three slopes, the stage
        self.buffers = np.zeros((5, m)) if method == FIXED_STEP else None
        if self.buffers is not None:
            y, stage = self.buffers[0], self.buffers[4]
            self._views = ((y[:n], y[n:]), (stage[:n], stage[n:]))
            self._profile_times: dict[int, np.ndarray] = {}
            self._acceleration = getattr(plant, "acceleration_unchecked", None) or (
                lambda q, v, tau: np.asarray(plant.acceleration(q, v, tau), dtype=float)
            )

    def advance(
        self,
        t0: float,
        t1: float,
        x: np.ndarray,
        u: np.ndarray,
        actuator: Actuator | None = None,
        out: np.ndarray | None = None,
    ) -> np.ndarray:
        """The state at ``t1`` from ``x`` at ``t0`` [s] under the command ``u`` (n,) held.

        Args:
            t0: Start of the interval [s].
            t1: End [s], > t0.
            x: State (q, q̇) at t0, shape (2n,).
            u: The held command [N or N m].
            actuator: The device's actuators (advanced to t1 here), or None: the plant
                feels ``u`` as is.
            out: Under RK4, an array of shape (2n,) the state at t1 is written to (it may
                be ``x``) and returned; None: a new array.

        Raises:
            NonFiniteError: The state became NaN or Inf, or the integration failed.
        """
        hold = ActuatorHold(u, u) if actuator is None else actuator.hold(u)
        if self.buffers is not None and self.own is None:
            x1, end = self._rk4(t0, t1, x, hold, out)
            if actuator is not None:
                actuator.advance(hold, t1 - t0, end)
            return x1
        effort = HeldEffort(hold, t0)
        if self.own is not None:
            disturbance = self.disturbance
            felt = (
                effort
                if disturbance is None
                else lambda t, x: effort(t, x) + disturbance(t, x[: self.plant.n])
            )
            x1 = np.asarray(self.own(t0, t1, x, felt), dtype=float)
        else:
            x1 = self._solve(t0, t1, x, effort)
        if not np.isfinite(x1).all():
            raise NonFiniteError("state", f"t = {t1:.6f} s")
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

    def _rk4(
        self, t0: float, t1: float, x: np.ndarray, hold: ActuatorHold, out: np.ndarray | None
    ) -> tuple[np.ndarray, float]:
        """Classical RK4 over [t0, t1] in ⌈(t1 − t0) / max_step⌉ equal steps, on the buffers.

        The held effort depends on time only, so it is evaluated once per step's start,
        middle and end, all of them (and the interval's end, for the actuators) in one call
        (:meth:`rbc.device.ActuatorHold.profile`). Each stage is one call of the plant's
        acceleration between two compiled updates of the buffers (:func:`rk4_slope`,
        :func:`rk4_finish`).

        Returns:
            The state at ``t1`` (in ``out`` when given, else a new array) and the effort's
            row of the interval's end in the profile (for :meth:`Actuator.advance`).
        """
        y, k1, k2, k3, stage = self.buffers
        (yq, yv), (sq, sv) = self._views
        steps = max(math.ceil((t1 - t0) / self.max_step - 1e-9), 1)
        h = (t1 - t0) / steps
        half, sixth = 0.5 * h, h / 6.0
        times = self._times(steps)
        for i in range(steps):  # the same float arithmetic as τ(t) at each stage's time
            t = t0 + i * h
            times[2 * i + 1] = t + half - t0
            times[2 * i + 2] = t + h - t0
        times[-1] = t1 - t0
        efforts = hold.profile(times)
        accel, disturbance = self._acceleration, self.disturbance
        y[:] = x
        for i in range(steps):
            tau, tau_mid, tau_end = efforts[2 * i], efforts[2 * i + 1], efforts[2 * i + 2]
            t = t0 + i * h
            if disturbance is not None:
                tau = tau + disturbance(t, yq)
            rk4_slope(k1, y, accel(yq, yv, tau), y, half, stage)
            if disturbance is not None:
                tau_mid = efforts[2 * i + 1] + disturbance(t + half, sq)
            rk4_slope(k2, stage, accel(sq, sv, tau_mid), y, half, stage)
            if disturbance is not None:
                tau_mid = efforts[2 * i + 1] + disturbance(t + half, sq)
            rk4_slope(k3, stage, accel(sq, sv, tau_mid), y, h, stage)
            if disturbance is not None:
                tau_end = tau_end + disturbance(t + h, sq)
            if not rk4_finish(y, k1, k2, k3, stage, accel(sq, sv, tau_end), sixth):
                raise NonFiniteError("state", f"t = {t + h:.6f} s")
        if out is None:
            return y.copy(), efforts[-1]
        out[:] = y
        return out, efforts[-1]

    def _times(self, steps: int) -> np.ndarray:
        """The profile's times buffer for ``steps`` steps (made once per step count)."""
        times = self._profile_times.get(steps)
        if times is None:
            times = self._profile_times[steps] = np.zeros(2 * steps + 2)
        return times


@jit(numba.void(VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, F8, VECTOR))
def rk4_slope(
    k: np.ndarray, state: np.ndarray, a: np.ndarray, y: np.ndarray, c: float, out: np.ndarray
) -> None:
    """One RK4 slope and the next stage's state (compiled): k = (q̇, q̈), out = y + c k.

    Args:
        k: The slope, written: (``state``'s velocities, ``a``), shape (2n,).
        state: The stage's state (q, q̇), shape (2n,) (may be ``out``: read first).
        a: The stage's accelerations q̈, shape (n,).
        y: The step's initial state, shape (2n,).
        c: The next stage's fraction of the step [s] (h / 2 or h).
        out: The next stage's state, written, shape (2n,): (k c) + y, as numpy rounds it.
    """
    n = a.shape[0]
    for j in range(n):
        k[j] = state[n + j]
        k[n + j] = a[j]
    for j in range(2 * n):
        out[j] = k[j] * c + y[j]


@jit(numba.boolean(VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, F8))
def rk4_finish(
    y: np.ndarray,
    k1: np.ndarray,
    k2: np.ndarray,
    k3: np.ndarray,
    state: np.ndarray,
    a: np.ndarray,
    sixth: float,
) -> bool:
    """The RK4 step's end (compiled): y += (((k₂ + k₃) · 2 + k₁) + k₄) · h/6; all finite?

    Args:
        y: The state, updated in place, shape (2n,).
        k1: The first slope, shape (2n,).
        k2: The second, shape (2n,).
        k3: The third, shape (2n,).
        state: The last stage's state (its velocities are k₄'s first half), shape (2n,).
        a: The last stage's accelerations (k₄'s second half), shape (n,).
        sixth: h / 6 [s].

    Returns:
        Whether every entry of the new state is finite.
    """
    n = a.shape[0]
    finite = True
    for j in range(2 * n):
        k4 = state[j + n] if j < n else a[j - n]
        y[j] += (((k2[j] + k3[j]) * 2.0 + k1[j]) + k4) * sixth
        finite &= np.isfinite(y[j])
    return finite
