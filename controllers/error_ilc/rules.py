"""Update rules of the stride-indexed memory, applied once per finished stride.

A rule turns the learned feedforward H of the stride that just ended (its memory, shape
(N, n) on the phase grid) and what was recorded during that stride (:class:`StrideSignals`)
into the feedforward of the next stride.

* :class:`ErrorRule` — error-driven PD-type ILC with a robustness filter (the new law):

      H_{k+1}(φ_i) = Q[ λ H_k(φ_i) − γ L (F ε_k)(φ_{i+δ}) ],

  ε_k = (e, ė) the stored tracking errors of stride k (e = q − r; by default ė is the
  derivative of the stored e over the stride, not the measured velocity's error: see
  :data:`VELOCITY_SOURCES`), F a zero-phase low-pass on them, L = [K_p K_d] (n × 2n) the
  learning operator, γ the learning gain, δ a phase lead in grid bins, λ ∈ (0, 1] a
  forgetting factor and Q the zero-phase robustness filter. Its convergence condition is
  in :mod:`controllers.error_ilc.design`.
* :class:`PaperRule` — the paper's rule (27) applied per stride, H ← H − α (H − D_d),
  with D_d = M(r) r̈ + C(r, ṙ) ṙ of the stride's reference, by phase. It ignores the
  errors, as printed; :class:`controllers.ilc.IterativeLearning` is the trial-wise original.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controllers.error_ilc.memory import ZeroPhaseFilter
from rbc.exceptions import ChoiceError, ParameterError, StateShapeError
from rbc.model import RobotModel
from rbc.trajectory import ReferenceSample

#: Where :class:`ErrorRule` takes the error's rate ė from. ``"positions"`` (the default):
#: the derivative of the stored position error over the stride (central differences on
#: the periodic phase grid at the stride's own spacing T_k / N: zero-phase, no lag), so the
#: learning acts on what the sensors measure; ``"measured"``: the stored velocity error
#: q̇ − ṙ as the law saw it. An estimated velocity can carry a lag that repeats every stride
#: (on the OSL-class device the EKF's is ≈ half a tick, q̇̂ ≈ q̇ − (Δ/2) r̈); the memory
#: cannot tell it from error, and its fixed point K_p e + K_d ė = 0 then holds a real
#: position error e = −(K_p + jωK_d)⁻¹ K_d b for that velocity bias b.
VELOCITY_SOURCES = ("positions", "measured")


class StrideSignals(NamedTuple):
    """One finished stride on the phase grid.

    Attributes:
        errors: Stored tracking errors (e, ė) = (q − r, q̇ − ṙ), shape (N, 2n).
        extra: The rule's own per-tick signal on the grid, shape (N, m), or None.
        duration: Length of the stride [s].
    """

    errors: np.ndarray
    extra: np.ndarray | None
    duration: float


class ErrorRule:
    """Error-driven PD-type ILC with Q-filter, zero-phase error filter, lead and forgetting.

    Args:
        operator: L = [K_p K_d], shape (n, 2n) [N/m, N s/m or N m/rad, N m s/rad]: maps the
            stored error (e, ė) to a force. The closed loop's own feedback gains
            (:attr:`controllers.error_ilc.design.SampledLoop.feedback`) make L G ≈ I below
            the loop's bandwidth.
        sample_period: Phase-grid spacing Δ = nominal period / bins [s].
        gain: Learning gain γ > 0 [-] (chosen by :func:`~controllers.error_ilc.design.choose_gain`).
        lead: Phase lead δ in grid bins, ≥ 0.
        q_cutoff: Cutoff of the robustness filter Q [Hz] (None: Q = 1).
        error_cutoff: Cutoff of the stored-error filter F [Hz] (None: F = 1).
        order: Butterworth order of both one-way filters.
        forgetting: λ ∈ (0, 1]; 1 keeps everything learned.
        weights: Norm weights w, shape (n,), > 0: the learning signal's norm is
            ‖diag(w) s‖ (joints in N and N m made commensurable); None: all 1. They change
            no update, only the norm the convergence condition and the monitor measure.
        velocity: Where ė comes from, one of :data:`VELOCITY_SOURCES`.
    """

    name = "error"

    def __init__(
        self,
        operator: np.ndarray,
        sample_period: float,
        *,
        gain: float = 0.5,
        lead: int = 0,
        q_cutoff: float | None = 15.0,
        error_cutoff: float | None = 15.0,
        order: int = 4,
        forgetting: float = 1.0,
        weights: np.ndarray | None = None,
        velocity: str = "positions",
    ) -> None:
        if velocity not in VELOCITY_SOURCES:
            raise ChoiceError("ILC velocity source", velocity, VELOCITY_SOURCES)
        operator = np.asarray(operator, dtype=float)
        if operator.ndim != 2 or operator.shape[1] != 2 * operator.shape[0]:
            raise StateShapeError("ILC learning operator L", (-1, -1), operator.shape)
        if not np.all(np.isfinite(operator)):
            raise ParameterError("ILC learning operator L must be finite")
        if not (math.isfinite(gain) and gain > 0.0):
            raise ParameterError(f"ILC learning gain must be a finite number > 0, got {gain}")
        if int(lead) != lead or lead < 0:
            raise ParameterError(f"ILC phase lead must be a whole number of bins >= 0, got {lead}")
        if not 0.0 < forgetting <= 1.0:
            raise ParameterError(f"ILC forgetting factor must be in (0, 1], got {forgetting}")
        self.operator = operator
        self.n = operator.shape[0]
        self.gain = float(gain)
        self.lead = int(lead)
        self.forgetting = float(forgetting)
        self.q_filter = ZeroPhaseFilter(q_cutoff, order, sample_period)
        self.error_filter = ZeroPhaseFilter(error_cutoff, order, sample_period)
        self.sample_period = float(sample_period)
        w = np.ones(self.n) if weights is None else np.asarray(weights, dtype=float)
        if w.shape != (self.n,) or not np.all(np.isfinite(w) & (w > 0.0)):
            raise ParameterError(f"ILC norm weights must be {self.n} finite numbers > 0, got {w}")
        self.weights = w
        self.velocity = velocity

    def extra(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> None:
        """No signal beyond the errors."""
        del t, q, v, ref

    def stored_error(self, errors: np.ndarray, duration: float | None = None) -> np.ndarray:
        """ε = (e, ė) the rule learns from, shape (N, 2n) [m or rad, m/s or rad/s].

        Args:
            errors: The stored (e, ė) on the phase grid, shape (N, 2n).
            duration: The stride's length [s] (the grid's spacing is duration / N);
                None: the nominal N Δ.
        """
        errors = np.asarray(errors, dtype=float)
        if self.velocity == "measured":
            return errors
        N = errors.shape[0]
        spacing = self.sample_period if duration is None else float(duration) / N
        e = errors[:, : self.n]
        rate = (np.roll(e, -1, axis=0) - np.roll(e, 1, axis=0)) / (2.0 * spacing)  # periodic
        return np.hstack([e, rate])

    def response(self, omega: np.ndarray) -> np.ndarray:
        """The learning operator on the loop's stored (e, ė) at ``omega`` [rad/s], (F, n, 2n).

        L itself for measured velocities; for ``"positions"`` the central difference's
        j sin(ωΔ)/Δ on e in place of ė: [K_p + j sin(ωΔ)/Δ K_d, 0].
        """
        omega = np.asarray(omega, dtype=float)
        L = np.broadcast_to(self.operator, (omega.size, *self.operator.shape)).astype(complex)
        if self.velocity == "measured":
            return L
        n, dt = self.n, self.sample_period
        rate = 1j * np.sin(omega * dt) / dt  # (F,)
        out = np.zeros_like(L)
        out[:, :, :n] = L[:, :, :n] + rate[:, None, None] * L[:, :, n:]
        return out

    def learning_signal(self, errors: np.ndarray, duration: float | None = None) -> np.ndarray:
        """The learning signal s = L F ε (the error as a force), shape (N, n) [N or N m].

        Args:
            errors: The stored (e, ė) on the phase grid, shape (N, 2n).
            duration: The stride's length [s] (:meth:`stored_error`).
        """
        return self.error_filter.apply(self.stored_error(errors, duration)) @ self.operator.T

    def error_norm(self, stride: StrideSignals) -> float:
        """‖s‖ = sqrt(mean_i |diag(w) s_i|²) [N or N m]: the convergence condition's norm."""
        s = self.learning_signal(stride.errors, stride.duration) * self.weights
        return float(np.sqrt(np.mean(np.sum(s**2, axis=1))))

    def update(self, H: np.ndarray, stride: StrideSignals) -> np.ndarray:
        """H_{k+1} = Q[λ H_k − γ s(φ + δ)], shape (N, n)."""
        s = self.learning_signal(stride.errors, stride.duration)
        if self.lead:
            s = np.roll(s, -self.lead, axis=0)  # s(φ_{i+δ}), periodic
        return self.q_filter.apply(self.forgetting * H - self.gain * s)


class PaperRule:
    """Rule (27) per stride: H ← H − α (H − D_d), D_d of the stride's reference by phase.

    Args:
        robot: The controller's model (D_d = M(r) r̈ + C(r, ṙ) ṙ by RNEA without gravity).
        alpha: Learning rate α ∈ (0, 1) (Table 2: 0.7).
    """

    name = "paper"

    def __init__(self, robot: RobotModel, alpha: float = 0.7) -> None:
        if not 0.0 < alpha < 1.0:
            raise ParameterError(f"ILC learning rate alpha must be in (0, 1), got {alpha}")
        self.robot = robot
        self.alpha = float(alpha)

    def extra(self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample) -> np.ndarray:
        """D_d(r, ṙ, r̈) at this tick, shape (n,) [N or N m]."""
        del t, q, v
        return self.robot.rnea(ref.r, ref.rd, ref.rdd, gravity=False)

    def error_norm(self, stride: StrideSignals) -> float:
        """RMS of |e| over the stride [m or rad] (reported; the rule does not use it)."""
        n = stride.errors.shape[1] // 2
        return float(np.sqrt(np.mean(np.sum(stride.errors[:, :n] ** 2, axis=1))))

    def update(self, H: np.ndarray, stride: StrideSignals) -> np.ndarray:
        """H − α (H − D_d), shape (N, n)."""
        if stride.extra is None:
            raise ParameterError("rule (27) needs the stride's D_d samples")
        return H - self.alpha * (H - stride.extra)
