"""Device-aware gains: the rule of :mod:`app.tuning` with bounds from the device.

The PD-SDRE + SMC + ILC structure and every step of :func:`app.tuning.default_tuning`
stay; only the target natural frequencies ω_i (rule step 3) are capped by what the device
allows. Each joint is treated as the decoupled loop the rule designs (inertia m_i,
K_SP = m ω², K_SD = 2 ζ m ω, ζ = 1) seen through the device:

    L_i(s) = (2 ζ ω s + ω²) / s² · ω_a / (s + ω_a) · e^(−s τ),   τ = d T + T/2 + τ_e

(ω_a the actuator's torque bandwidth, d the delay in ticks, T/2 the zero-order hold's
average delay, τ_e what the state estimator adds: its ``added_delay``, 0 for the filters
that predict across the delay — the device's d T is still counted for them, which only
adds margin — and T/2 + the low-pass's group delay for the filtered difference). The
caps:

1. Phase margin: the largest ω whose loop keeps a phase margin ≥ :data:`PHASE_MARGIN`
   (45°). Without lag and delay the ζ = 1 loop crosses over at ω_c = √(2 + √5) ω ≈ 2.06 ω
   with 76° of margin; the lag costs atan(ω_c / ω_a), the delay ω_c τ.
2. Resolution: encoder quantisation (σ_q = Δ / √12) must not drive the feedback by more
   than :data:`NOISE_EFFORT` (1 %) of the effort limit: m σ_q (ω² + 2 ζ ω ω_c) ≤ 0.01 τ_max,
   taking the velocity noise as σ_q ω_c, the least any estimator leaves at the loop's
   bandwidth.
3. The rule's own bounds (0.2 / T, the effort-based choice, 5 rad/s) still apply.

:func:`loop_margins` reports, per joint, ω, the crossover ω_c, the phase margin and the
gain margin of L_i for a tuning on a device.

**A lagging velocity estimate and trial-wise learning.** An estimator whose q̂̇ lags the
truth by τ_v (the filtered difference: its ``delay``, 9.0 ms on the OSL-class device; the
model-based filters predict to the present: 0) makes the derivative feedback act on
ė ≈ (q̇ − ṙ) − τ_v q̈, so it carries a feedforward K_SD τ_v r̈ = 2 ζ ω τ_v · m r̈ of its own:
38 % of the inertial feedforward at ω = 21 rad/s. Rule (27) of the ILC drives H towards the
full D_d = M r̈ + C ṙ whatever the errors, so the total overshoots to ≈ 1.38 M r̈ as the
trials go on, and the best trial is the one whose H is nearest (1 − 2 ζ ω τ_v) D_d — the
second (H = 0.7 D_d) for the filtered difference, after which tracking gets worse and
settles. :func:`lag_feedforward` gives the share per joint; the commands say it
(:func:`lag_note`).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from scipy.optimize import brentq

from app.tuning import OMEGA_MIN, ZETA, Tuning, default_tuning
from rbc.device import DeviceModel
from rbc.model import RobotModel

#: Smallest phase margin of each joint's loop [deg].
PHASE_MARGIN = 45.0

#: Largest share of the effort limit that quantisation noise may drive [-].
NOISE_EFFORT = 0.01


class LoopMargins(NamedTuple):
    """Margins of the decoupled loops L_i (module docstring), one entry per joint.

    Attributes:
        omega: Natural frequency ω_i of the design [rad/s].
        crossover: Gain-crossover frequency ω_c [rad/s].
        phase_margin: Phase margin [deg].
        gain_margin: Gain margin [-] (inf when the phase never reaches −180°).
        phase_crossover: Frequency where the phase is −180° [rad/s] (inf if none).
    """

    omega: np.ndarray
    crossover: np.ndarray
    phase_margin: np.ndarray
    gain_margin: np.ndarray
    phase_crossover: np.ndarray

    def describe(self) -> str:
        """One line: ω, crossover, phase and gain margin of every joint, with units."""
        return (
            "omega = "
            + ", ".join(f"{w:.3g}" for w in self.omega)
            + " rad/s; crossover "
            + ", ".join(f"{w:.3g}" for w in self.crossover)
            + " rad/s; phase margin "
            + ", ".join(f"{p:.0f}" for p in self.phase_margin)
            + " deg; gain margin "
            + ", ".join(f"{g:.2g}" for g in self.gain_margin)
        )


def effective_delay(device: DeviceModel, added: float = 0.0) -> float:
    """τ = d T + T/2 + τ_e [s]: the device's delay, the zero-order hold's, the estimator's."""
    return device.delay_ticks * device.period + 0.5 * device.period + added


def _loop(w: float, omega: float, zeta: float, lag: float | None, tau: float) -> complex:
    s = 1j * w
    L = (2.0 * zeta * omega * s + omega**2) / s**2 * np.exp(-s * tau)
    if lag is not None:
        L *= lag / (s + lag)
    return complex(L)


def _phase(w: float, omega: float, zeta: float, lag: float | None, tau: float) -> float:
    """Unwrapped phase of L(jw) [rad]."""
    phase = -math.pi + math.atan2(2.0 * zeta * w, omega) - w * tau
    if lag is not None:
        phase -= math.atan(w / lag)
    return phase


def joint_margins(omega: float, zeta: float, lag: float | None, tau: float):
    """(ω_c, phase margin [deg], gain margin, phase crossover) of one loop."""
    w_c = omega * math.sqrt(2.0 * zeta**2 + math.sqrt(4.0 * zeta**4 + 1.0))  # |PD/s²| = 1
    if lag is not None:  # the lag lowers |L|: find the true crossover
        w_c = brentq(lambda w: abs(_loop(w, omega, zeta, lag, tau)) - 1.0, 1e-6 * omega, w_c)
    pm = math.degrees(_phase(w_c, omega, zeta, lag, tau) + math.pi)
    if lag is None and tau == 0.0:
        return w_c, pm, math.inf, math.inf
    hi = w_c
    while _phase(hi, omega, zeta, lag, tau) > -math.pi and hi < 1e9:
        hi *= 2.0
    if hi >= 1e9:
        return w_c, pm, math.inf, math.inf
    w_p = brentq(lambda w: _phase(w, omega, zeta, lag, tau) + math.pi, w_c, hi)
    return w_c, pm, 1.0 / abs(_loop(w_p, omega, zeta, lag, tau)), w_p


def phase_cap(device: DeviceModel, n: int, zeta: float, tau: float) -> np.ndarray:
    """Cap 1 per joint [rad/s], shape (n,): the largest ω whose loop keeps PHASE_MARGIN.

    Args:
        device: The device (its actuator bandwidth per joint).
        n: Number of joints.
        zeta: Damping ratio ζ of the rule.
        tau: The loop's effective delay [s] (:func:`effective_delay`).
    """
    lag = device.bandwidth(n)
    cap = np.empty(n)
    for i in range(n):
        a = None if lag is None else float(lag[i])

        def excess(w: float, a=a) -> float:
            return joint_margins(w, zeta, a, tau)[1] - PHASE_MARGIN

        hi = 1.0
        while excess(hi) > 0.0 and hi < 1e6:
            hi *= 2.0
        cap[i] = hi if hi >= 1e6 else brentq(excess, hi / 2.0, hi, xtol=1e-6)
    return cap


def noise_cap(robot: RobotModel, q0: np.ndarray, device: DeviceModel, zeta: float) -> np.ndarray:
    """Cap 2 per joint [rad/s], shape (n,): quantisation drives ≤ NOISE_EFFORT of τ_max.

    Args:
        robot: The controller's model (inertia at ``q0``, effort limits).
        q0: Configuration of the rule's inertia, (n,).
        device: The device (its encoder resolution).
        zeta: Damping ratio ζ of the rule.
    """
    m = 1.0 / np.diag(np.linalg.inv(robot.mass_matrix(q0)))
    sigma = np.sqrt(device.position_variance(robot))
    ratio = math.sqrt(2.0 * zeta**2 + math.sqrt(4.0 * zeta**4 + 1.0))  # ω_c / ω, no lag
    tau_max = np.asarray(robot.effort_limit, dtype=float)
    with np.errstate(divide="ignore", invalid="ignore"):
        cap = np.sqrt(NOISE_EFFORT * tau_max / (m * sigma * (1.0 + 2.0 * zeta * ratio)))
    return np.where(np.isfinite(cap), cap, np.inf)


def device_tuning(
    robot: RobotModel,
    q0: np.ndarray,
    device: DeviceModel,
    *,
    zeta: float = ZETA,
    added_delay: float = 0.0,
) -> Tuning:
    """The rule of :func:`app.tuning.default_tuning` with ω capped by the device.

    Args:
        robot: The controller's model.
        q0: Configuration of the rule's inertia (the reference's first sample), (n,).
        device: The device (period, delay, actuator bandwidth, encoder resolution).
        zeta: Damping ratio ζ of the rule.
        added_delay: The state estimator's own delay τ_e [s] (its ``added_delay``).
    """
    rule = default_tuning(robot, q0, control_period=device.period, zeta=zeta)
    caps = np.minimum(
        phase_cap(device, robot.n, zeta, effective_delay(device, added_delay)),
        noise_cap(robot, q0, device, zeta),
    )
    omega = np.maximum(np.minimum(np.asarray(rule.omega), caps), OMEGA_MIN)
    return default_tuning(robot, q0, control_period=device.period, omega=omega, zeta=zeta)


def loop_margins(tuning: Tuning, device: DeviceModel, added_delay: float = 0.0) -> LoopMargins:
    """Crossover, phase and gain margins of each joint's loop for ``tuning`` on ``device``."""
    n = tuning.n
    lag = device.bandwidth(n)
    tau = effective_delay(device, added_delay)
    rows = [
        joint_margins(w, tuning.zeta, None if lag is None else float(lag[i]), tau)
        for i, w in enumerate(tuning.omega)
    ]
    cols = np.array(rows, dtype=float).T
    return LoopMargins(np.asarray(tuning.omega, dtype=float), *cols)


def added_delay(estimator) -> float:
    """The delay τ_e [s] a state estimator adds to the loop (0 without one)."""
    return float(getattr(estimator, "added_delay", 0.0)) if estimator is not None else 0.0


class EstimatorGains(NamedTuple):
    """The device-aware gains designed for one estimator on one device.

    Attributes:
        tuning: The gains (:func:`device_tuning` with the estimator's delay).
        margins: Their loops' margins on the device with that delay.
        added_delay: The estimator's own delay τ_e the design counted [s].
    """

    tuning: Tuning
    margins: LoopMargins
    added_delay: float


def estimator_gains(
    robot: RobotModel, q0: np.ndarray, device: DeviceModel, estimator, *, zeta: float = ZETA
) -> EstimatorGains:
    """The device-aware gains for ``estimator`` on ``device``: the one design of every command.

    The offline runs, the real-time loop (both through :func:`app.build.build`) and the
    device table all design their ``--gains device`` here, so an estimator that adds delay
    (the filtered difference: T/2 + its low-pass's group delay) always gets the lower
    bandwidth that delay allows.

    Args:
        robot: The controller's model.
        q0: Configuration of the rule's inertia (the reference's first sample), (n,).
        device: The device the loop runs on.
        estimator: The state estimator, or None (the true state: no added delay).
        zeta: Damping ratio ζ of the rule.
    """
    extra = added_delay(estimator)
    tuning = device_tuning(robot, q0, device, zeta=zeta, added_delay=extra)
    return EstimatorGains(tuning, loop_margins(tuning, device, extra), extra)


def lag_feedforward(tuning: Tuning, estimator) -> np.ndarray | None:
    """The inertial feedforward the derivative feedback adds on a lagging q̂̇, (n,) [-].

    2 ζ ω_i τ_v per joint (module docstring), τ_v the estimator's ``delay`` (the lag of its
    velocity estimate behind the truth [s]); 0 for an estimator without one (the
    model-based filters predict across the device's delay) or none. None for stated gains
    (Table 2's), which record no ω and ζ.
    """
    if tuning.omega is None or tuning.zeta is None:
        return None
    lag = float(getattr(estimator, "delay", 0.0)) if estimator is not None else 0.0
    return 2.0 * tuning.zeta * np.asarray(tuning.omega, dtype=float) * lag


def lag_note(tuning: Tuning, estimator, trials: int) -> str | None:
    """One line on why trial-wise learning may track worse later, or None when it cannot.

    Said when there are ≥ 2 trials and the lag's feedforward (:func:`lag_feedforward`) is
    at least 5 % of the inertial one on some joint.
    """
    share = lag_feedforward(tuning, estimator)
    if trials < 2 or share is None or share.size == 0 or share.max() < 0.05:
        return None
    return (
        f"note: the {getattr(estimator, 'name', 'state')} estimator's velocity lags "
        f"{1e3 * estimator.delay:.1f} ms, so the derivative feedback adds "
        + ", ".join(f"{100 * x:.0f}" for x in share)
        + " % of the inertial feedforward per joint (2 zeta omega lag); trial-wise learning "
        "moves H towards the full D_d regardless, so a later trial can track worse than "
        "an earlier one"
    )
