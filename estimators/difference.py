"""Baseline: backward difference of the encoder positions, low-passed (scipy.signal).

q̂ = the latest delivered position (no prediction); q̂̇ = a Butterworth low-pass of
(q_k − q_{k−1}) / T, designed by ``scipy.signal.butter`` as second-order sections and run
sample by sample with its state carried between ticks: the transposed direct form II
recursion of ``scipy.signal.sosfilt``, in its order of operations (the same numbers,
bit for bit; ``tests/estimators/test_estimators.py`` checks it against ``sosfilt``), on all
joints at once — one ``sosfilt`` call per 3-sample tick cost ≈ 35 µs of argument checks.

Its delay, stated (:attr:`FilteredDifference.delay`): the device's d T, plus T/2 for the
backward difference, plus the filter's group delay at low frequency (for the default
2nd-order 30 Hz filter at 1 kHz, 7.5 ms — so 9.0 ms in all on the OSL-class device; the
positions lag by d T = 1 ms).

Faults: a dropped sample keeps the last position and velocity (flagged); a sample that
implies a speed above the URDF velocity limit (or 20 rad/s / 5 m/s without one) since the
joint's last accepted sample is treated as a spike, replaced by the last value and
flagged. The bound grows with the time since that accepted sample, and the next accepted
sample is differenced over that whole time: a joint whose samples were dropped or rejected
is re-acquired as soon as its reading is again within reach of a joint at its velocity
limit (a one-sample spike is rejected; a joint that really moved is not locked out, and its
velocity is not the missed motion counted as one tick's). A stuck encoder cannot be told
from a joint at rest by this estimator: it reads as zero velocity and is not flagged.
"""

from __future__ import annotations

import numpy as np
from scipy import signal

from rbc.control import Estimate, Measurement
from rbc.device import DeviceModel
from rbc.exceptions import ParameterError
from rbc.model import RobotModel, joint_kinds

#: Default cutoff [Hz]: above the gait's content (12 harmonics of 0.83 Hz ≈ 10 Hz),
#: well below the 500 Hz Nyquist frequency of a 1 kHz loop.
CUTOFF_HZ = 30.0

#: Default filter order.
ORDER = 2

#: Plausibility bound without a URDF velocity limit: revolute [rad/s], prismatic [m/s].
FALLBACK_SPEED = {"revolute": 20.0, "prismatic": 5.0}


class FilteredDifference:
    """The baseline estimator of the module docstring.

    Args:
        robot: The robot (joint kinds and velocity limits).
        device: The device (period, delay, encoder steps).
        cutoff_hz: Low-pass cutoff [Hz], below the Nyquist frequency.
        order: Butterworth order ≥ 1.

    Attributes:
        delay: Total delay of the velocity estimate at low frequency [s].
        added_delay: What it adds to the device's delay: T/2 + the filter's [s].
        flagged_total: Samples dropped or rejected since :meth:`reset`.
    """

    name = "difference"

    def __init__(
        self,
        robot: RobotModel,
        device: DeviceModel,
        cutoff_hz: float = CUTOFF_HZ,
        order: int = ORDER,
    ) -> None:
        T = float(device.period)
        if not 0.0 < cutoff_hz < 0.5 / T:
            raise ParameterError(f"cutoff must be in (0, {0.5 / T:g}) Hz, got {cutoff_hz}")
        if int(order) != order or order < 1:
            raise ParameterError(f"filter order must be a whole number >= 1, got {order}")
        self.n = robot.n
        self.T = T
        self.sos = signal.butter(int(order), cutoff_hz, fs=1.0 / T, output="sos")
        self.sections = [tuple(float(c) for c in row) for row in self.sos]  # (b₀ b₁ b₂ a₀ a₁ a₂)
        b, a = signal.sos2tf(self.sos)
        _, gd = signal.group_delay((b, a), w=[1e-6], fs=1.0 / T)  # samples at ~DC
        self.filter_delay = float(gd[0]) * T
        self.added_delay = 0.5 * T + self.filter_delay
        self.delay = device.delay_ticks * T + self.added_delay
        limits = np.asarray(robot.model.velocityLimit, dtype=float)
        fallback = np.array([FALLBACK_SPEED[k] for k in joint_kinds(robot)])
        speed = np.where(np.isfinite(limits) & (limits > 0), limits, fallback)
        self.max_step = speed * T + 2.0 * device.steps(robot)  # (n,) plausible |Δq| per tick
        self.reset(0.0, np.zeros(self.n), np.zeros(self.n))

    def reset(self, t0: float, q0: np.ndarray, v0: np.ndarray) -> None:
        """Start at rest in the filter's state at velocity v0, position q0."""
        self.q = np.array(q0, dtype=float)
        self.t_last = None
        self.v_raw = np.array(v0, dtype=float)
        zi = signal.sosfilt_zi(self.sos)  # (sections, 2) for a unit step
        self.zi = zi[:, None, :] * self.v_raw[None, :, None]  # (sections, n, 2)
        self.v = self.v_raw.copy()
        self.since = np.zeros(self.n)  # ticks from each joint's last accepted sample
        self.flagged_total = 0

    def step(self, measurement: Measurement, u_applied: np.ndarray) -> Estimate:
        """Difference the new sample, filter, return (latest q, filtered q̇)."""
        del u_applied
        flagged = 0
        if self.t_last is None or measurement.t > self.t_last + 0.5 * self.T:
            ticks = 1 if self.t_last is None else round((measurement.t - self.t_last) / self.T)
            elapsed = self.since + max(ticks, 1)  # (n,) ticks since the accepted sample
            q_new = np.asarray(measurement.q, dtype=float)
            step = q_new - self.q
            jump = np.abs(step) > self.max_step * elapsed
            accept = np.asarray(measurement.valid, dtype=bool) & ~jump
            if accept.all():
                if self.t_last is not None:
                    self.v_raw = step / (elapsed * self.T)
                self.q = q_new.copy()
                self.since[:] = 0.0
            else:
                flagged = int((~accept).sum())
                if self.t_last is not None:
                    self.v_raw = np.where(accept, step / (elapsed * self.T), self.v_raw)
                self.q = np.where(accept, q_new, self.q)
                self.since = np.where(accept, 0.0, elapsed)
            self.v = self.filter(self.v_raw)
            self.t_last = measurement.t
        self.flagged_total += flagged
        return Estimate(self.q.copy(), self.v.copy(), flagged)

    def filter(self, x: np.ndarray) -> np.ndarray:
        """One sample x (n,) per joint through the low-pass, state advanced; the output (n,).

        Section s with state (z₀, z₁) per joint: y = b₀x + z₀, z₀ ← b₁x − a₁y + z₁,
        z₁ ← b₂x − a₂y, as ``sosfilt`` computes it; y feeds the next section.
        """
        for (b0, b1, b2, _, a1, a2), z in zip(self.sections, self.zi, strict=True):
            y = b0 * x + z[:, 0]
            z0 = b1 * x - a1 * y + z[:, 1]
            z[:, 1] = b2 * x - a2 * y
            z[:, 0] = z0
            x = y
        return x
