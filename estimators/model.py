"""The model the estimators predict with, and the documented rules for their covariances.

:class:`PredictionModel` is the rigid-body dynamics of a :class:`rbc.model.RobotModel`
(its forward dynamics and their derivatives, in the robot's own coordinates: mimic and
continuous joints included), the modelled plane contact
(:class:`rbc.contact.PlaneContact`), the URDF joint friction, the device's actuator
(effort limit and first-order lag, solved exactly over each tick:
:class:`rbc.device.LagInterval`) and an unknown generalized force d, held constant over a
tick:

    q̈ = FD(q, q̇, τ_act(t) + d + Jᵀf(q)),   ḋ = white noise,

FD the model's forward dynamics (friction R(q̇) included).

State z = (q, q̇, d), shape (3n,). d absorbs what the model does not know (a wrong mass,
friction, the belt) and so keeps the velocity estimate unbiased under model error.

:class:`Uncertainty` turns the device and the robot into covariances by fixed rules (no
number is tuned for a run):

* measurement: the encoder's quantisation error is uniform on ±Δ/2, variance Δ²/12, plus
  any noise σ_q² (:meth:`rbc.device.DeviceModel.position_variance`), floored at
  (1e-7)² so that an ideal device still gives a well-posed update;
* white generalized force: σ_w = ``white`` × τ_max per joint (τ_max the URDF effort
  limit; default 0.2 %: 2.4 N, 1.8 N m, 0.8 N m on the leg — the integration error and
  the neglected ∂J/∂q · f of the contact), piecewise constant over a tick, entering as
  M⁻¹ w (Q_qq = M⁻¹Σ_wM⁻¹ T⁴/4, Q_qv = … T³/2, Q_vv = … T²);
* slowly varying generalized force d: size σ_d = ``bias`` × τ_max (default 10 %: 120 N,
  90 N m, 40 N m — a 30 % error in the leg's masses changes the hip's gravity load by
  ≈ 150 N) changing by that much over ``bias_time`` (1 s, about one stride: model errors
  vary with the gait), i.e. a random walk with variance σ_d² T / bias_time per tick;
* initial state: positions as the measurement, velocities ``initial_speed`` (0.1 m/s or
  rad/s), d as σ_d.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from typing import NamedTuple

import numpy as np

from estimators import kernels
from rbc.contact import PlaneContact
from rbc.device import ActuatorHold, DeviceModel, LagInterval, lag_end, lag_mean
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.validation import positive_fields

#: Integrators of the prediction, cheapest first.
INTEGRATORS = ("euler", "heun", "rk4")

#: Ticks of consecutive rejection of a live encoder before its reading is re-acquired.
REACQUIRE = 10

#: Smallest measurement variance [m² or rad²].
VARIANCE_FLOOR = 1e-14

#: ``tuple.__new__``: a NamedTuple from a tuple without its Python-level ``__new__`` (per tick).
_new = tuple.__new__


@dataclass(frozen=True)
class Uncertainty:
    """The covariance rules of the module docstring.

    Attributes:
        white: σ of the white generalized force per tick, as a fraction of the effort limit.
        bias: σ of the slowly varying generalized force d, as a fraction of the limit.
        bias_time: Time over which d may change by σ_d [s].
        initial_speed: σ of the initial velocity error [m/s or rad/s].
        gate: A measurement whose innovation exceeds ``gate`` standard deviations is
            rejected (and counted as flagged).
    """

    white: float = 0.002
    bias: float = 0.10
    bias_time: float = 1.0
    initial_speed: float = 0.1
    gate: float = 5.0

    def __post_init__(self) -> None:
        positive_fields(self, tuple(f.name for f in fields(self)), "uncertainty")


def force_scale(robot: RobotModel) -> np.ndarray:
    """τ_max per joint [N or N m], shape (n,); 100 where the URDF gives no finite limit."""
    tau = np.asarray(robot.effort_limit, dtype=float)
    return np.where(np.isfinite(tau) & (tau > 0.0), tau, 100.0)


class PredictionModel:
    """ż = f(z, τ_act(t)) of the module docstring, one tick at a time.

    Args:
        robot: The estimator's model (may differ from the plant).
        device: The device (period, actuator).
        contact: The modelled contact, or None.
        integrator: ``"euler"`` (1 evaluation per tick), ``"heun"`` (2) or ``"rk4"`` (4).
    """

    def __init__(
        self,
        robot: RobotModel,
        device: DeviceModel,
        contact: PlaneContact | None = None,
        integrator: str = "euler",
    ) -> None:
        if integrator not in INTEGRATORS:
            raise ParameterError(
                f"integrator must be one of {list(INTEGRATORS)}, got {integrator!r}"
            )
        self.robot = robot
        self.device = device
        self.contact = contact
        self.integrator = integrator
        self.n = robot.n
        self.T = float(device.period)
        if contact is not None:  # e = β t̂ + ẑ, the contact force's direction, and −k
            self.frame_id = robot.frame_id(contact.frame)
            self.force_direction = contact.friction_coefficient * contact.belt_direction
            self.force_direction[2] += 1.0
            self.neg_stiffness = -contact.stiffness
        # the actuator's lag over one tick, as ActuatorHold.mean / .torque compute it
        self.omega = device.actuator(robot).omega  # (n,) [rad/s] or None
        self.lag = None if self.omega is None else LagInterval.of(self.omega, self.T)

    # ------------------------------------------------------------------ dynamics
    def external(self, q: np.ndarray):
        """The contact's generalized force Jᵀf(q), (n,), and the contact state; None without."""
        if self.contact is None:
            return None, None
        force = self.contact.force(q)
        return force.generalized, force

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ under generalized force ``tau`` (actuators + d), with contact and friction, (n,)."""
        return self.robot.forward_dynamics_unchecked(q, v, tau, self.external(q)[0])

    def advance(self, q: np.ndarray, v: np.ndarray, d: np.ndarray, hold: ActuatorHold):
        """The state one tick later under the effort profile ``hold`` and constant d.

        ``"euler"``: semi-implicit Euler with the tick's mean effort (one evaluation);
        ``"heun"``: the trapezoidal predictor–corrector (two); ``"rk4"`` (four).

        Returns:
            (q, v) at the end of the tick, each (n,).
        """
        T = self.T
        if self.integrator == "euler":
            v1 = v + T * self.acceleration(q, v, hold.mean(T) + d)
            return q + T * v1, v1
        if self.integrator == "heun":
            a0 = self.acceleration(q, v, hold.torque(0.0) + d)
            q1, v1 = q + T * v, v + T * a0
            a1 = self.acceleration(q1, v1, hold.torque(T) + d)
            return q + 0.5 * T * (v + v1), v + 0.5 * T * (a0 + a1)
        h = 0.5 * T
        k1q, k1v = v, self.acceleration(q, v, hold.torque(0.0) + d)
        k2q = v + h * k1v
        k2v = self.acceleration(q + h * k1q, k2q, hold.torque(h) + d)
        k3q = v + h * k2v
        k3v = self.acceleration(q + h * k2q, k3q, hold.torque(h) + d)
        k4q = v + T * k3v
        k4v = self.acceleration(q + T * k3q, k4q, hold.torque(T) + d)
        return (
            q + T / 6.0 * (k1q + 2 * k2q + 2 * k3q + k4q),
            v + T / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v),
        )

    def linearised_step(self, q: np.ndarray, v: np.ndarray, d: np.ndarray, hold: ActuatorHold):
        """One tick on, and F = ∂ż/∂z of the augmented state at the start, (3n, 3n).

        ∂q̈/∂q and ∂q̈/∂q̇ come from the model's
        :meth:`~rbc.dynamics.JointSpaceDynamics.forward_derivatives` with the contact force
        Jᵀf(q) and friction in the applied force (the tick's mean effort + d); the contact's
        stiffness adds M⁻¹ ∂(Jᵀf)/∂q = −k M⁻¹ Jᵀ e J_z (e = β t̂ + ẑ, the force direction;
        ∂J/∂q · f is left out; J at q) and friction
        −M⁻¹ ∂R/∂q̇; ∂q̈/∂d = M⁻¹. With the ``"euler"`` integrator the acceleration of the
        derivative call is the step's (one evaluation).

        Returns:
            (q, v, F) after one tick.
        """
        T = self.T
        tau = hold.mean(T) + d
        ext, force = self.external(q)
        F, ddq = self.transition(q, v, tau, ext, self.contact_jacobian(q, force))
        if self.integrator == "euler":
            v1 = v + T * ddq
            return q + T * v1, v1, F
        q1, v1 = self.advance(q, v, d, hold)
        return q1, v1, F

    def contact_jacobian(self, q: np.ndarray, force) -> np.ndarray | None:
        """The contact frame's linear Jacobian (3, n) at q, world axes; None out of contact.

        ``force`` is :meth:`external`'s contact state at q (its Jacobian, when it has one).
        """
        if force is None or not force.normal > 0.0:
            return None
        return self.frame_jacobian(q) if force.jacobian is None else force.jacobian

    def frame_jacobian(self, q: np.ndarray) -> np.ndarray:
        """The contact frame's linear Jacobian at q, world axes, (3, n)."""
        return self.robot.frame_jacobian_unchecked(q, self.frame_id)[:3]

    def transition(
        self,
        q: np.ndarray,
        v: np.ndarray,
        tau: np.ndarray,
        external: np.ndarray | None,
        J: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """F = ∂ż/∂z (3n, 3n) of :meth:`linearised_step` under ``tau`` (actuators + d), and q̈.

        The model's forward-dynamics derivatives with the contact's generalized force
        ``external`` (n,) held, assembled by :func:`estimators.kernels.transition_into`;
        with the contact Jacobian ``J`` (3, n) of :meth:`contact_jacobian` the contact's
        stiffness −k M⁻¹ Jᵀ e J_z is added.

        Returns:
            F and q̈ at the state, (n,).
        """
        d = self.robot.forward_derivatives_unchecked(q, v, tau, external)
        F = np.empty((3 * self.n, 3 * self.n))
        kernels.transition_into(F, d.M_inv, d.ddq_dq, d.ddq_dv_rigid, d.friction_slope)
        if J is not None:
            kernels.add_contact_stiffness_into(F, J, self.force_direction, self.neg_stiffness)
        return F, d.ddq

    def lookahead(
        self,
        q: np.ndarray,
        v: np.ndarray,
        d: np.ndarray,
        u: np.ndarray,
        tau0: np.ndarray,
        linearise: bool,
        defer_contact: bool = False,
    ) -> Lookahead:
        """One tick on under command u (n,, within the limits) from effort tau0 (n,).

        The same numbers as :meth:`advance` — with ``linearise`` and the Euler integrator
        those of :meth:`linearised_step` (the derivative call's q̈, equal to the forward
        dynamics' to rounding; ``q``/``v`` are then the very arrays ``q_lin``/``v_lin``) — on
        ``ActuatorHold(u, tau0, ω)``, from one contact
        evaluation, with the lag's constants computed once. With ``defer_contact`` the
        contact's stiffness is left out of F (``stiffness_jacobian`` holds the J it is due at) for
        :meth:`add_contact_stiffness` to add when F is used; with an integrator other than
        ``"euler"`` F is then not computed at all (None: :meth:`linearised_step` later).
        """
        T = self.T
        if self.lag is None:
            mean = end = u
        else:
            lag = self.lag
            mean = lag_mean(u, tau0, lag.w, lag.rise)
            end = lag_end(u, tau0, lag.decay)
        if self.integrator != "euler":
            hold = ActuatorHold(u, tau0, self.omega)
            q1, v1 = self.advance(q, v, d, hold)
            if linearise and not defer_contact:
                return Lookahead(q1, v1, end, *self.linearised_step(q, v, d, hold), None)
            return Lookahead(q1, v1, end, None, None, None, None)  # F left to the prediction
        tau = mean + d
        if not linearise:
            return _new(Lookahead, (*self.euler_end(q, v, tau), end, None, None, None, None))
        ext, force = self.external(q)
        J = self.contact_jacobian(q, force)
        F, ddq = self.transition(q, v, tau, ext, None if defer_contact else J)
        v1 = v + T * ddq  # the derivative call's q̈: the step's and F's
        q1 = q + T * v1
        return _new(Lookahead, (q1, v1, end, q1, v1, F, J if defer_contact else None))

    def carry_gain(
        self, q: np.ndarray, F: np.ndarray, K: np.ndarray, scales: np.ndarray
    ) -> tuple[np.ndarray, float, np.ndarray]:
        """How one tick's end moves with a correction z + K ν, per unit ν, and the contact.

        G (2n, n) = J K with J the Euler step's Jacobian from F at the state
        (:func:`estimators.kernels.carry_gain_into`), plus what F leaves out
        (:meth:`linearised_step`): in contact the contact frame Jacobian's turn under the
        force, ∂Jᵀ/∂q · f, by its secant along each column of K over ``scales`` s_a — it
        moves the tick's end to first order in the correction
        (``tests/estimators/test_linear_carry.py``). Euler integrator only.

        Args:
            q: The positions the tick starts from, (n,).
            F: ∂ż/∂z there with the contact's stiffness, (3n, 3n) (:meth:`lookahead`'s).
            K: The correction's gain, (3n, n).
            scales: s_a, (n,), > 0 (the innovations' σ).

        Returns:
            G; the contact's penetration at q [m] (< 0: above it; −inf without a contact)
            and its rate per unit ν, (n,): the penetration after the correction is
            depth + rate · ν to first order.
        """
        n = self.n
        G = np.empty((2 * n, n))
        turn = np.zeros((n, n))
        if self.contact is None:
            kernels.carry_gain_into(G, F, K, turn, self.T)
            return G, -np.inf, np.zeros(n)
        force = self.contact.force(q)
        J = self.frame_jacobian(q) if force.jacobian is None else force.jacobian
        if force.normal > 0.0:
            for a in range(n):
                turned = self.frame_jacobian(q + scales[a] * K[:n, a])
                turn[:, a] = (turned - J).T @ force.force_world / scales[a]
        kernels.carry_gain_into(G, F, K, turn, self.T)
        depth = self.contact.height - float(force.position[2])
        return G, depth, -(J[2] @ K[:n])

    def euler_end(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray):
        """One semi-implicit Euler step from (q, v) under ``tau`` (actuators + d) held, (n,).

        v₁ = v + T q̈(q, v, tau) with the contact at q, q₁ = q + T v₁: :meth:`lookahead`'s
        step without F.

        Returns:
            (q₁, v₁), each (n,).
        """
        T = self.T
        v1 = v + T * self.robot.forward_dynamics_unchecked(q, v, tau, self.external(q)[0])
        return q + T * v1, v1

    def add_contact_stiffness(self, F: np.ndarray, J: np.ndarray) -> None:
        """Add the contact's M⁻¹ ∂(Jᵀf)/∂q = −k M⁻¹ Jᵀ e J_z to F in place.

        F (3n, 3n) as :meth:`lookahead` left it with ``defer_contact``; J (3, n) is the
        contact frame's Jacobian at F's state (:meth:`contact_jacobian`, the lookahead's
        ``stiffness_jacobian``).
        """
        kernels.add_contact_stiffness_into(F, J, self.force_direction, self.neg_stiffness)


class Lookahead(NamedTuple):
    """One tick on from a state under one command (:meth:`PredictionModel.lookahead`).

    Attributes:
        q: Positions one tick on (:meth:`PredictionModel.advance`; with F and the Euler
            integrator :meth:`PredictionModel.linearised_step`'s, the same array as
            ``q_lin``), (n,).
        v: Velocities one tick on, (n,).
        tau: The actuator's effort at the end of the tick, (n,) [N or N m].
        q_lin: Positions of :meth:`PredictionModel.linearised_step`, (n,), or None.
        v_lin: Its velocities, (n,), or None.
        F: Its ∂ż/∂z at the start, (3n, 3n), or None.
        stiffness_jacobian: The contact Jacobian (3, n) at the start when F still lacks the
            contact's stiffness (see :meth:`PredictionModel.add_contact_stiffness`), else None.
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    q_lin: np.ndarray | None
    v_lin: np.ndarray | None
    F: np.ndarray | None
    stiffness_jacobian: np.ndarray | None


def process_noise(
    M_inv: np.ndarray, period: float, white: np.ndarray, bias: np.ndarray, bias_time: float
) -> np.ndarray:
    """Q of one tick for z = (q, q̇, d), shape (3n, 3n), by the rules of the module docstring.

    Computed by :func:`estimators.kernels.process_noise_into` (the filters call it there).

    Args:
        M_inv: M⁻¹ at the state, (n, n).
        period: Tick T [s].
        white: σ_w per joint [N or N m], (n,).
        bias: σ_d per joint [N or N m], (n,).
        bias_time: Time for d to change by σ_d [s].
    """
    M_inv = np.asarray(M_inv, dtype=float)
    n = M_inv.shape[0]
    Q = np.empty((3 * n, 3 * n))
    white = np.broadcast_to(np.asarray(white, dtype=float), (n,))
    bias_var = bias_variance(bias, period, bias_time, n)
    kernels.process_noise_into(Q, M_inv, float(period), white, bias_var)
    return Q


def bias_variance(bias: np.ndarray, period: float, bias_time: float, n: int) -> np.ndarray:
    """Variance of d's random walk over one tick, σ_d² T / bias_time per joint, (n,).

    ``bias`` is σ_d per joint (n,) or one value for all.
    """
    sigma = np.broadcast_to(np.asarray(bias, dtype=float), (n,))
    return sigma**2 * (period / bias_time)
