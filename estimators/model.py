"""The model the estimators predict with, and the documented rules for their covariances.

:class:`PredictionModel` is the rigid-body dynamics of a :class:`rbc.model.RobotModel`
(Pinocchio's ABA), the modelled plane contact (:class:`rbc.contact.PlaneContact`), the
URDF joint friction, the device's actuator (effort limit and first-order lag, solved
exactly over each tick) and an unknown generalized force d, held constant over a tick:

    q̈ = ABA(q, q̇, τ_act(t) + d + Jᵀf(q) − R(q̇)),   ḋ = white noise.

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

import functools
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
import pinocchio as pin

from rbc.contact import PlaneContact
from rbc.device import ActuatorHold, DeviceModel
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.validation import positive_fields

#: Integrators of the prediction, cheapest first.
INTEGRATORS = ("euler", "heun", "rk4")

#: Ticks of consecutive rejection of a live encoder before its reading is re-acquired.
REACQUIRE = 10

#: Smallest measurement variance [m² or rad²].
VARIANCE_FLOOR = 1e-14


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
        names = ("white", "bias", "bias_time", "initial_speed", "gate")
        positive_fields(self, names, "uncertainty")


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
        self.model, self.data = robot.model, robot.data
        self.friction = np.asarray(robot.friction, dtype=float)
        self.damping = np.asarray(robot.damping, dtype=float)
        n = self.n
        if contact is not None:  # e = β t̂ + ẑ, the contact force's direction, and −k
            self.force_direction = contact.friction_coefficient * contact.belt_direction
            self.force_direction[2] += 1.0
            self.neg_stiffness = -contact.stiffness
        self.F_template = np.zeros((3 * n, 3 * n))
        self.F_template[:n, n : 2 * n] = np.eye(n)
        # the actuator's lag over one tick, as ActuatorHold.mean / .torque compute it
        self.omega = device.actuator(robot).omega  # (n,) [rad/s] or None
        if self.omega is not None:
            self.lag_w = self.omega * self.T
            self.lag_mean = -np.expm1(-self.lag_w)
            self.lag_decay = np.exp(-self.omega * self.T)

    # ------------------------------------------------------------------ dynamics
    def applied(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray):
        """Total generalized force τ + Jᵀf(q) − R(q̇), (n,), and the contact state."""
        total = tau - self.friction * np.tanh(v)
        total -= self.damping * v
        if self.contact is None:
            return total, None
        force = self.contact.force(q)
        return total + force.generalized, force

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ under generalized force ``tau`` (actuators + d), with contact and friction, (n,)."""
        total, _ = self.applied(q, v, tau)
        return np.array(pin.aba(self.model, self.data, q, v, total))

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

        ∂q̈/∂q and ∂q̈/∂q̇ come from ``pin.computeABADerivatives`` with the contact force
        Jᵀf(q) and friction in the applied force (the tick's mean effort + d); the contact's
        stiffness adds M⁻¹ ∂(Jᵀf)/∂q = −k M⁻¹ Jᵀ e J_z (e = β t̂ + ẑ, the force direction;
        ∂J/∂q · f is left out; J as :meth:`add_contact_stiffness` says) and friction
        −M⁻¹ ∂R/∂q̇; ∂q̈/∂d = M⁻¹. With the ``"euler"`` integrator the acceleration of the
        derivative call is the step's (one evaluation).

        Returns:
            (q, v, F) after one tick.
        """
        T = self.T
        total, force = self.applied(q, v, hold.mean(T) + d)
        F = self.transition(q, v, total, self.contact_stiffness(force))
        if self.integrator == "euler":
            v1 = v + T * self.data.ddq
            return q + T * v1, v1, F
        q1, v1 = self.advance(q, v, d, hold)
        return q1, v1, F

    def contact_stiffness(self, force) -> np.ndarray | None:
        """∂(Jᵀf)/∂q = −k Jᵀ e J_z (n, n) right after :meth:`applied`; None out of contact."""
        if force is None or not force.normal > 0.0:
            return None
        return self._frame_stiffness()

    def _frame_stiffness(self) -> np.ndarray:
        """−k Jᵀ e J_z (n, n) from the frame Jacobian Pinocchio's data holds now.

        See :meth:`add_contact_stiffness` on which configuration's Jacobian that is.
        """
        J = pin.getFrameJacobian(
            self.model, self.data, self.contact.frame_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
        )[:3]  # (3, n)
        return self.neg_stiffness * ((J.T @ self.force_direction)[:, None] * J[2])

    def transition(
        self, q: np.ndarray, v: np.ndarray, total: np.ndarray, dtau_dq: np.ndarray | None
    ) -> np.ndarray:
        """F = ∂ż/∂z (3n, 3n) of :meth:`linearised_step` under the applied force ``total``.

        Calls ``pin.computeABADerivatives`` (its ``data.ddq`` is then q̈ at the state);
        ``dtau_dq`` is :meth:`contact_stiffness`'s.
        """
        n, data = self.n, self.data
        pin.computeABADerivatives(self.model, data, q, v, total)
        F = self.F_template.copy()  # (3n, 3n), the ∂q̇/∂q̇ identity in place
        rows = F[n : 2 * n]  # (n, 3n): ∂q̈/∂z, a view
        M_inv = rows[:, 2 * n :]
        M_inv[:] = data.Minv
        if M_inv[-1, 0] == 0.0 and M_inv[0, -1] != 0.0:  # only the upper triangle filled
            M_inv[:] = np.triu(M_inv) + np.triu(M_inv, 1).T
        rows[:, :n] = data.ddq_dq
        if dtau_dq is not None:
            rows[:, :n] += M_inv @ dtau_dq
        rows[:, n : 2 * n] = data.ddq_dv - M_inv * (self.friction / np.cosh(v) ** 2 + self.damping)
        return F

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

        The same numbers as :meth:`advance` (and, with ``linearise``, as
        :meth:`linearised_step`) on ``ActuatorHold(u, tau0, ω)``, from one contact
        evaluation, with the lag's constants computed once. With ``defer_contact`` the
        contact's stiffness is left out of F (``contact_at`` says where it is due) for
        :meth:`add_contact_stiffness` to add when F is used; with an integrator other than
        ``"euler"`` F is then not computed at all (None: :meth:`linearised_step` later).
        """
        T = self.T
        if self.omega is None:
            mean = end = u
        else:
            du = tau0 - u
            mean = u + du * self.lag_mean / self.lag_w
            end = u + du * self.lag_decay
        if self.integrator != "euler":
            hold = ActuatorHold(u, tau0, self.omega)
            q1, v1 = self.advance(q, v, d, hold)
            if linearise and not defer_contact:
                return Lookahead(q1, v1, end, *self.linearised_step(q, v, d, hold), None)
            return Lookahead(q1, v1, end, None, None, None, None)  # F left to the prediction
        total, force = self.applied(q, v, mean + d)
        dtau_dq = contact_at = None
        if linearise and defer_contact:
            contact_at = q.copy() if force is not None and force.normal > 0.0 else None
        elif linearise:
            dtau_dq = self.contact_stiffness(force)
        v1 = v + T * pin.aba(self.model, self.data, q, v, total)
        if not linearise:
            return Lookahead(q + T * v1, v1, end, None, None, None, None)
        F = self.transition(q, v, total, dtau_dq)
        v_lin = v + T * self.data.ddq
        return Lookahead(q + T * v1, v1, end, q + T * v_lin, v_lin, F, contact_at)

    def add_contact_stiffness(self, F: np.ndarray, q: np.ndarray) -> None:
        """Add the contact's M⁻¹ ∂(Jᵀf)/∂q at q (in contact) to F (3n, 3n) in place.

        As :meth:`linearised_step` does: the frame placed at q, then
        ``pin.getFrameJacobian`` on the joint Jacobians Pinocchio holds at this moment.
        Note: those are not q's — ``computeFrameJacobian`` (the contact's call) does not
        store them; they are from the last ``computeABADerivatives`` or
        ``computeCoriolisMatrix`` on this data (the previous linearisation's, or the
        law's when it shares the robot). Kept as it is so that the numbers do not move.
        """
        n = self.n
        pin.framesForwardKinematics(self.model, self.data, q)
        dtau_dq = self._frame_stiffness()
        rows = F[n : 2 * n]
        rows[:, :n] += rows[:, 2 * n :] @ dtau_dq


class Lookahead(NamedTuple):
    """One tick on from a state under one command (:meth:`PredictionModel.lookahead`).

    Attributes:
        q: Positions one tick on (:meth:`PredictionModel.advance`), (n,).
        v: Velocities one tick on, (n,).
        tau: The actuator's effort at the end of the tick, (n,) [N or N m].
        q_lin: Positions of :meth:`PredictionModel.linearised_step`, (n,), or None.
        v_lin: Its velocities, (n,), or None.
        F: Its ∂ż/∂z at the start, (3n, 3n), or None.
        contact_at: The start positions (n,) when F still lacks the contact's stiffness
            (see :meth:`PredictionModel.add_contact_stiffness`), else None.
    """

    q: np.ndarray
    v: np.ndarray
    tau: np.ndarray
    q_lin: np.ndarray | None
    v_lin: np.ndarray | None
    F: np.ndarray | None
    contact_at: np.ndarray | None


@functools.lru_cache(maxsize=8)
def white_noise_weights(period: float) -> np.ndarray:
    """[[T⁴/4, T³/2], [T³/2, T²]] (2, 2) for a tick T [s]: Q_qq, Q_qv, Q_vv per unit of S.

    Cached; read-only.
    """
    T = period
    weights = np.array([[T**4 / 4.0, T**3 / 2.0], [T**3 / 2.0, T**2]])
    weights.flags.writeable = False
    return weights


def process_noise(
    M_inv: np.ndarray, period: float, white: np.ndarray, bias: np.ndarray, bias_time: float
) -> np.ndarray:
    """Q of one tick for z = (q, q̇, d), shape (3n, 3n), by the rules of the module docstring.

    Args:
        M_inv: M⁻¹ at the state, (n, n).
        period: Tick T [s].
        white: σ_w per joint [N or N m], (n,).
        bias: σ_d per joint [N or N m], (n,).
        bias_time: Time for d to change by σ_d [s].
    """
    n = M_inv.shape[0]
    T = period
    G = M_inv * white  # (n, n): acceleration per unit of normalised force
    S = G @ G.T
    Q = np.zeros((3 * n, 3 * n))
    # blocks (a, b) of the (q, q̇) part: c_ab S, c = [[T⁴/4, T³/2], [T³/2, T²]]
    blocks = white_noise_weights(T)[:, None, :, None] * S[None, :, None, :]  # (2, n, 2, n)
    Q[: 2 * n, : 2 * n] = blocks.reshape(2 * n, 2 * n)
    Q.ravel()[2 * n * (3 * n + 1) :: 3 * n + 1] = bias**2 * (T / bias_time)  # Q_dd diagonal
    return Q
