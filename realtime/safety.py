"""The safety supervisor between the controller and the device.

Every tick the loop hands it the device's reading, the estimate and the law's command; it
passes the command on (clipped to the URDF's effort limits) while all rules hold. The first
rule that fails **trips** it: the trip is recorded (:class:`Trip`: tick, time, the rule,
what it saw) and the supervisor leaves ``run`` for the safe mode,

1. ``damp`` for ``damp_time``: joint damping u = −D q̇ with D = effort limit / velocity
   limit per joint (the damping that uses the whole effort at the velocity limit), clipped
   to the effort limits; q̇ from its own filtered difference of the measured positions
   (:class:`estimators.FilteredDifference`), started at the estimate's velocity when that
   is finite — the estimator may be what failed;
2. ``disabled``: the device is disabled (zero effort) and stays so.

A device that is gone (``device_lost``) goes to ``disabled`` at once: there is no one to
damp. The rules (:class:`Rule`), checked in this order each tick:

* ``watchdog`` — no fresh sample from the device for ``watchdog`` seconds (default 20 ms);
* ``device_lost`` — the device's process exited or its socket closed (the loop reports it);
* ``device_fault`` — the device reports FAULT or COMMAND_TIMEOUT, or is not enabled
  while it should be;
* ``non_finite`` — NaN or Inf in the measurement, the estimate, the reference or any part
  of the command (the detail names which);
* ``position_limit`` — a valid measured position outside the URDF's limits (plus
  ``position_margin`` × range);
* ``velocity_limit`` — an estimated velocity above the URDF's velocity limit;
* ``estimator_divergence`` — the estimate farther from the fresh measurement than
  ``residual`` × the joint's range, or the estimator rejecting samples on
  ``divergence_ticks`` ticks in a row (a measurement stamped after the tick — read late,
  the device having ticked on — is not compared with the tick's estimate: it is of a
  later time, and the estimator folds it in at its own tick);
* ``torque_limit`` — a joint's command at its effort limit for ``saturation_time`` in a row
  (the command is always clipped to the limit; lasting saturation means lost authority);
* ``loop_overrun`` — the loop fell more than ``watchdog`` behind its schedule (the loop
  reports it);
* ``exception`` — the estimator, the law or the reference raised (the detail has the
  error; the loop reports it and carries on with the safe stop);
* ``signal`` — SIGINT or SIGTERM: a safe stop (the loop reports it);
* ``end`` — the run's duration is over: the same stop, not counted as a fault.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass
from typing import NamedTuple

import numba
import numpy as np

from estimators import FilteredDifference
from rbc.control import ControlOutput, Estimate, Measurement
from rbc.device import DeviceModel
from rbc.exceptions import ParameterError
from rbc.jit import IN_VECTOR, jit
from rbc.model import RobotModel
from rbc.validation import outside_limits, positive_fields
from realtime.interface import DeviceReading
from realtime.protocol import Status

_FAULT, _COMMAND_TIMEOUT, _ENABLED = (
    int(Status.FAULT),
    int(Status.COMMAND_TIMEOUT),
    int(Status.ENABLED),
)


#: Integer vectors (the saturation counters), written to.
_COUNTS = numba.int64[:]


# The per-tick tests of the rules, compiled (public for their tests): each says only
# whether a rule may have fired (numbers compared as numpy compares them); the supervisor
# then names the joint and part, on the rare tick that needs it. About 1 µs each instead
# of 5–10 µs of small numpy calls. Every array is one joint vector of one length n, that
# of the limits: each kernel checks the lengths first and returns −1, having read and
# written nothing, when one differs (Numba does not check bounds); its dispatcher refuses
# (TypeError) anything but a 1-D float64 array. The supervisor calls a kernel with the
# vectors as they come and converts them (:meth:`SafetySupervisor._joint_vector`: a
# conversion, or the error naming the wrong shape) only when it refuses them.
@jit(numba.int64(IN_VECTOR, IN_VECTOR, IN_VECTOR))
def reading_flags(q, lower, upper):
    """1: a NaN or Inf in q; 2: a position outside [lower, upper]; 0: neither; −1: lengths."""
    if q.size != lower.size or upper.size != lower.size:
        return -1
    flags = 0
    for j in range(q.size):
        if not np.isfinite(q[j]):
            return 1
        if q[j] < lower[j] or q[j] > upper[j]:
            flags = 2
    return flags


@jit(numba.int64(IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR, IN_VECTOR))
def estimate_flags(q_hat, v, v_limit, q, residual):
    """1: a NaN or Inf in (q̂, v); else bit 2: |v| > v_limit, bit 4: |q̂ − q| > residual.

    −1: a length differs from ``v_limit``'s.
    """
    n = v_limit.size
    if q_hat.size != n or v.size != n or q.size != n or residual.size != n:
        return -1
    for j in range(q_hat.size):
        if not (np.isfinite(q_hat[j]) and np.isfinite(v[j])):
            return 1
    flags = 0
    for j in range(q_hat.size):
        if abs(v[j]) > v_limit[j]:
            flags |= 2
        if abs(q_hat[j] - q[j]) > residual[j]:
            flags |= 4
    return flags


@jit(
    numba.int64(
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        _COUNTS,
        numba.int64,
        numba.float64[:],
    )
)
def command_flags(
    u, unsaturated, feedback, robust, learning, compensation, limit, at_limit, saturated, ticks, out
):
    """1: a NaN or Inf in a part (nothing written); else 2 if a counter reached ``ticks``.

    Otherwise 0; in both cases ``out`` = u clipped to ±limit and the counters of ticks at
    the limit advanced (reset where below it). −1: a length differs from ``limit``'s
    (nothing written).
    """
    n = limit.size
    if at_limit.size != n or saturated.size != n or out.size != n:
        return -1
    for part in (u, unsaturated, feedback, robust, learning, compensation):
        if part.size != n:
            return -1
    for part in (u, unsaturated, feedback, robust, learning, compensation):
        for j in range(part.size):
            if not np.isfinite(part[j]):
                return 1
    flags = 0
    for j in range(u.size):
        x = min(max(u[j], -limit[j]), limit[j])
        out[j] = x
        saturated[j] = saturated[j] + 1 if abs(x) >= at_limit[j] else 0
        if saturated[j] >= ticks:
            flags = 2
    return flags


# (str, Enum), not StrEnum: str() of a member stays "Rule.NAME" for code that prints it
class Rule(str, enum.Enum):  # noqa: UP042
    """The supervisor's rules (the module docstring says what each checks)."""

    WATCHDOG = "watchdog"
    DEVICE_LOST = "device_lost"
    DEVICE_FAULT = "device_fault"
    NON_FINITE = "non_finite"
    POSITION_LIMIT = "position_limit"
    VELOCITY_LIMIT = "velocity_limit"
    ESTIMATOR_DIVERGENCE = "estimator_divergence"
    TORQUE_LIMIT = "torque_limit"
    LOOP_OVERRUN = "loop_overrun"
    EXCEPTION = "exception"
    SIGNAL = "signal"
    END = "end"


#: Rule names in code order (code 0 is "no rule"), for the flight log.
RULE_NAMES = ("", *(r.value for r in Rule))


class State(enum.IntEnum):
    """Supervisor state: passing commands, damping, or disabled."""

    RUN = 0
    DAMP = 1
    DISABLED = 2


# The states as plain globals for the per-tick tests: an Enum member's lookup through its
# class runs Python code (about a microsecond here), a global's does not.
_RUN, _DAMP, _DISABLED = State.RUN, State.DAMP, State.DISABLED

#: Rules that stop a run on purpose; every other rule is a fault.
STOPS = ("signal", "end")


#: State names in code order, for the flight log.
STATE_NAMES = tuple(s.name.lower() for s in State)


class Trip(NamedTuple):
    """One rule that fired.

    Attributes:
        tick: Loop tick.
        t: Control time [s].
        rule: The rule's name (:class:`Rule` value).
        detail: What it saw (signal, joint, value, limit).
    """

    tick: int
    t: float
    rule: str
    detail: str


@dataclass(frozen=True)
class SafetyLimits:
    """Per-joint limits from the URDF, each shape (n,).

    Attributes:
        names: Joint names.
        lower, upper: Position limits [m or rad].
        velocity: Velocity limits [m/s or rad/s] (inf where the URDF gives none).
        effort: Effort limits [N or N m].
    """

    names: tuple[str, ...]
    lower: np.ndarray
    upper: np.ndarray
    velocity: np.ndarray
    effort: np.ndarray

    @classmethod
    def from_robot(cls, robot: RobotModel) -> SafetyLimits:
        """The limits of ``robot``'s URDF (a velocity limit ≤ 0 counts as none)."""
        velocity = np.asarray(robot.model.velocityLimit, dtype=float).copy()
        velocity[~(velocity > 0.0)] = np.inf
        return cls(
            tuple(robot.joint_names),
            np.asarray(robot.lower, dtype=float).copy(),
            np.asarray(robot.upper, dtype=float).copy(),
            velocity,
            np.asarray(robot.effort_limit, dtype=float).copy(),
        )

    @property
    def span(self) -> np.ndarray:
        """The range upper − lower, shape (n,); 2π where it is not finite."""
        span = self.upper - self.lower
        return np.where(np.isfinite(span) & (span > 0.0), span, 2.0 * np.pi)


@dataclass(frozen=True)
class SafetyConfig:
    """The supervisor's numbers (module docstring).

    Attributes:
        damp_time: Length of the damping phase before disabling [s].
        damping: Joint damping D [N s/m or N m s/rad], scalar or (n,); None: effort /
            velocity limit (a joint without a velocity limit gets effort / 1).
        watchdog: Longest time without a fresh sample [s].
        position_margin: Allowed excursion beyond the position limits, × range.
        residual: Largest |estimate − measurement|, × the joint's range.
        divergence_ticks: Ticks in a row with rejected samples that mean divergence.
        saturation_time: Longest time a joint may stay at its effort limit [s].
    """

    damp_time: float = 0.2
    damping: float | tuple[float, ...] | None = None
    watchdog: float = 0.02
    position_margin: float = 0.0
    residual: float = 0.05
    divergence_ticks: int = 50
    saturation_time: float = 0.25

    def __post_init__(self) -> None:
        positive_fields(self, ("damp_time", "watchdog", "residual", "saturation_time"), "safety")
        if not (np.isfinite(self.position_margin) and self.position_margin >= 0.0):
            raise ParameterError(f"safety position_margin must be >= 0, got {self.position_margin}")
        if int(self.divergence_ticks) != self.divergence_ticks or self.divergence_ticks < 1:
            raise ParameterError(
                f"safety divergence_ticks must be a whole number >= 1, got {self.divergence_ticks}"
            )


class SafetySupervisor:
    """The supervisor of the module docstring.

    Args:
        robot: The robot (limits, and the model of the fallback velocity filter).
        device: The device model (period, encoder steps).
        config: The numbers.

    Attributes:
        state: The current :class:`State`.
        trips: Every rule that fired, in order (the first one caused the safe mode).
        fired: The rule code (index in :data:`RULE_NAMES`) that fired at this tick, or 0.
    """

    def __init__(
        self, robot: RobotModel, device: DeviceModel, config: SafetyConfig | None = None
    ) -> None:
        self.config = config = config or SafetyConfig()
        self.limits = limits = SafetyLimits.from_robot(robot)
        self.n = robot.n
        self.shape = (robot.n,)
        self.period = float(device.period)
        margin = config.position_margin * limits.span
        self.lower, self.upper = limits.lower - margin, limits.upper + margin
        if config.damping is None:
            velocity = np.where(np.isfinite(limits.velocity), limits.velocity, 1.0)
            self.damping = limits.effort / velocity
        else:
            self.damping = np.broadcast_to(np.asarray(config.damping, float), (self.n,)).copy()
        self.residual = config.residual * limits.span
        self.watchdog_ns = int(config.watchdog * 1e9)
        self.damp_ticks = max(round(config.damp_time / self.period), 1)
        self.saturation_ticks = max(round(config.saturation_time / self.period), 1)
        self.at_limit = limits.effort * (1.0 - 1e-12)  # |u| at or above: at the limit
        self.fallback = FilteredDifference(robot, device)
        self.reset()

    def reset(self) -> None:
        """Back to ``run`` with no trips."""
        self.state = State.RUN
        self.trips: list[Trip] = []
        self.fired = 0
        self.damp_until = 0
        self.last_fresh_ns: int | None = None
        self.previous: DeviceReading | None = None
        self.reading: DeviceReading | None = None
        self.rejecting = 0
        self.saturated = np.zeros(self.n, dtype=np.int64)  # ticks at the effort limit
        self.u = np.zeros(self.n)

    # ----------------------------------------------------------------- trips
    @property
    def running(self) -> bool:
        """True while commands pass (state ``run``)."""
        return self.state is _RUN

    def trip(
        self, tick: int, t: float, rule: Rule, detail: str, estimate: Estimate | None = None
    ) -> None:
        """Record that ``rule`` fired; the first trip starts the safe mode.

        In the safe mode a rule that already fired is not recorded again (a silent device
        would otherwise add a watchdog trip every tick).
        """
        if self.state is not State.RUN and any(trip.rule == rule.value for trip in self.trips):
            return
        self.trips.append(Trip(tick, t, rule.value, detail))
        if not self.fired:
            self.fired = RULE_NAMES.index(rule.value)
        if rule is Rule.DEVICE_LOST:
            self.state = State.DISABLED
            return
        if self.state is State.RUN:
            self.state = State.DAMP
            self.damp_until = tick + self.damp_ticks
            self._start_fallback(estimate)

    def _trip_joint(self, tick, t, mask, rule: Rule, detail, estimate=None) -> bool:
        """Trip ``rule`` for the first joint where ``mask`` (n,) holds; whether it did.

        ``detail(j, name)`` words the trip for joint j (called only then).
        """
        hits = np.flatnonzero(mask)
        if hits.size == 0:
            return False
        j = int(hits[0])
        self.trip(tick, t, rule, detail(j, self.limits.names[j]), estimate)
        return True

    def _start_fallback(self, estimate: Estimate | None) -> None:
        """Seed the damping's velocity filter: the estimate, else a backward difference."""
        reading, previous = self.reading, self.previous
        if reading is None:
            self.fallback.reset(0.0, np.zeros(self.n), np.zeros(self.n))
            return
        v = None
        if estimate is not None and np.all(np.isfinite(estimate.v)):
            v = np.asarray(estimate.v, dtype=float)
        elif previous is not None and reading.t > previous.t:
            v = (reading.q - previous.q) / (reading.t - previous.t)
        if v is None or not np.all(np.isfinite(v)):
            v = np.zeros(self.n)
        self.fallback.reset(reading.t, reading.q, v)
        self.fallback.t_last = reading.t

    @property
    def first_trip(self) -> Trip | None:
        """The trip that started the safe mode, if any."""
        return self.trips[0] if self.trips else None

    # ---------------------------------------------------------------- checks
    def begin_tick(self) -> None:
        """Clear the per-tick record."""
        self.fired = 0

    def check_reading(
        self, tick: int, t: float, reading: DeviceReading, now: int, expect_enabled: bool = True
    ) -> None:
        """Watchdog, device status, finiteness and position limits of the reading."""
        if reading.fresh:
            self.last_fresh_ns = now
            self.previous, self.reading = self.reading, reading
        if self.last_fresh_ns is None:
            self.last_fresh_ns = now
        if self.state is _DISABLED:
            return
        silent = now - self.last_fresh_ns
        if silent > self.watchdog_ns:
            self.trip(
                tick,
                t,
                Rule.WATCHDOG,
                f"no fresh sample for {silent * 1e-6:.1f} ms (limit "
                f"{self.watchdog_ns * 1e-6:.1f} ms); last seq {reading.seq}",
            )
        if self.state is _RUN:
            status = int(reading.status)  # plain bits: IntFlag arithmetic costs ~1 µs a test
            if status & _FAULT:
                self.trip(tick, t, Rule.DEVICE_FAULT, f"device reports FAULT (seq {reading.seq})")
            elif status & _COMMAND_TIMEOUT:
                self.trip(
                    tick,
                    t,
                    Rule.DEVICE_FAULT,
                    f"device disabled itself: command timeout (seq {reading.seq})",
                )
            elif expect_enabled and not status & _ENABLED:
                self.trip(tick, t, Rule.DEVICE_FAULT, f"device not enabled (seq {reading.seq})")
        q = reading.q
        try:
            flags = reading_flags(q, self.lower, self.upper)
        except TypeError:  # not a float vector: convert it below
            flags = -1
        if flags < 0:
            q = self._joint_vector("measurement q", q)
            flags = reading_flags(q, self.lower, self.upper)
        if flags == 1:
            self.trip(tick, t, Rule.NON_FINITE, f"measurement q = {q.tolist()}")
            return
        if self.state is _RUN and flags:
            outside = outside_limits(q, self.lower, self.upper)
            self._trip_joint(
                tick,
                t,
                reading.valid & outside,
                Rule.POSITION_LIMIT,
                lambda j, name: (
                    f"{name} = {q[j]:.6g} outside [{self.lower[j]:.6g}, {self.upper[j]:.6g}]"
                ),
            )

    def check_estimate(
        self, tick: int, t: float, estimate: Estimate, reading: DeviceReading
    ) -> None:
        """Finiteness, velocity limits and divergence of the estimate."""
        if self.state is not _RUN:
            return
        q_hat, v, q = estimate.q, estimate.v, reading.q
        limit = self.limits.velocity
        try:
            flags = estimate_flags(q_hat, v, limit, q, self.residual)
        except TypeError:  # not float vectors: convert them below
            flags = -1
        if flags < 0:
            q_hat = self._joint_vector("estimate q", q_hat)
            v = self._joint_vector("estimate v", v)
            q = self._joint_vector("measurement q", q)
            flags = estimate_flags(q_hat, v, limit, q, self.residual)
        if flags == 1:
            for name, value in (("q", q_hat), ("v", v)):
                if not self.check_finite(tick, t, f"estimate {name}", value):
                    return
        if flags & 2 and self._trip_joint(
            tick,
            t,
            np.abs(v) > limit,
            Rule.VELOCITY_LIMIT,
            lambda j, name: f"{name} velocity {v[j]:.4g} beyond ±{limit[j]:.4g}",
            estimate,
        ):
            return
        self.rejecting = self.rejecting + 1 if estimate.flagged > 0 else 0
        if self.rejecting >= self.config.divergence_ticks:
            self.trip(
                tick,
                t,
                Rule.ESTIMATOR_DIVERGENCE,
                f"samples rejected on {self.rejecting} ticks in a row",
                estimate,
            )
            return
        if reading.fresh and flags & 4 and reading.t <= t + 0.5 * self.period:
            off = np.abs(q_hat - q) > self.residual
            self._trip_joint(
                tick,
                t,
                reading.valid & off,
                Rule.ESTIMATOR_DIVERGENCE,
                lambda j, name: (
                    f"{name} estimate {q_hat[j]:.6g} vs measured "
                    f"{q[j]:.6g} (limit ±{self.residual[j]:.4g})"
                ),
                estimate,
            )

    def _joint_vector(self, what: str, value) -> np.ndarray:
        """``value`` as a float vector of the n joints (the compiled tests read n of each).

        Raises:
            ValueError: Not of shape (n,).
        """
        x = np.asarray(value, dtype=float)
        if x.shape != self.shape:
            raise ValueError(f"{what} has shape {x.shape}, expected {self.shape}")
        return x

    def check_finite(self, tick: int, t: float, what: str, value: np.ndarray) -> bool:
        """Trip ``non_finite`` if ``value`` has a NaN or Inf; True when finite."""
        if np.isfinite(value).all():
            return True
        self.trip(tick, t, Rule.NON_FINITE, f"{what} = {np.asarray(value).tolist()}")
        return False

    def filter_command(self, tick: int, t: float, out: ControlOutput) -> np.ndarray | None:
        """The law's command clipped to the effort limits, or None if it tripped a rule."""
        limit, parts = self.limits.effort, out
        u = np.empty(self.n)
        try:
            flags = command_flags(
                *parts, limit, self.at_limit, self.saturated, self.saturation_ticks, u
            )
        except TypeError:  # not float vectors: convert them below
            flags = -1
        if flags < 0:
            parts = [
                self._joint_vector(f"command {name}", value)
                for name, value in zip(ControlOutput._fields, out, strict=True)
            ]
            flags = command_flags(
                *parts, limit, self.at_limit, self.saturated, self.saturation_ticks, u
            )
        if flags == 1:  # name the part only now
            for name, value in zip(ControlOutput._fields, parts, strict=True):
                if not self.check_finite(tick, t, f"command {name}", value):
                    return None
        if flags and self._trip_joint(
            tick,
            t,
            self.saturated >= self.saturation_ticks,
            Rule.TORQUE_LIMIT,
            lambda j, name: (
                f"{name} at its effort limit ±{limit[j]:.4g} for "
                f"{self.saturated[j] * self.period:.3g} s"
            ),
        ):
            return None
        self.u = u
        return u

    def safe_command(self, tick: int, u_applied: np.ndarray) -> np.ndarray | None:
        """The damping command in ``damp``; None once ``disabled``."""
        if self.state is State.DAMP and tick >= self.damp_until:
            self.state = State.DISABLED
        if self.state is not State.DAMP:
            return None
        reading = self.reading
        if reading is not None and reading.fresh:
            self.fallback.step(Measurement(reading.t, reading.q, None, reading.valid), u_applied)
        v = self.fallback.v if np.all(np.isfinite(self.fallback.v)) else np.zeros(self.n)
        limit = self.limits.effort
        return np.minimum(np.maximum(-self.damping * v, -limit), limit)
