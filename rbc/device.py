"""The device between plant and controller: encoders, delay, actuators and sensor faults.

Robot-agnostic. A :class:`DeviceModel` is the frozen description; :meth:`DeviceModel.device`
makes the stateful :class:`Device` of one run, which the sampled loop calls once per
controller tick:

* :meth:`Device.sample` turns the true state x(t_k) into the :class:`rbc.control.Measurement`
  the controller side receives at tick k: per-joint position encoders of a given resolution
  (bits per revolution for a revolute joint, a step in m for a prismatic one), optional
  Gaussian noise, optional velocity sensing (off by default: positions only), a delay of
  ``delay_ticks`` ticks (the sample of tick k − d arrives at tick k, stamped with its own
  time), and sensor faults: dropped samples (``valid`` False, the last delivered value held),
  a spike of some encoder steps on one joint at one instant, an encoder stuck at its reading
  for a while.
* :class:`Actuator` turns the command u_k held over [t_k, t_k+1) into the effort that
  reaches the joints: u is clipped to the URDF effort limit and passed through a
  first-order lag τ̇ = ω (u − τ) per joint. Within one zero-order-hold interval the lag is
  solved exactly, τ(t) = u + (τ_k − u) exp(−ω (t − t_k)) (:meth:`ActuatorHold.torque`), so
  the simulator integrates the plant with the true effort profile and no extra ODE states.

Randomness comes from two generators seeded by ``seed``: one draws the noise (positions
then velocities, every tick, as :class:`rbc.faults.SensorModel` does), the other the
dropped samples, so enabling drops leaves the noise sequence unchanged. Measurement
order per tick: noise, quantisation, faults, delay line.

:data:`OSL` is a preset for an Open Source Leg–class device; each number is documented
there.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import NamedTuple

import numpy as np

from rbc.control import Measurement, saturate
from rbc.exceptions import ChoiceError, ParameterError
from rbc.model import RobotModel, joint_kinds
from rbc.validation import nonnegative_per_joint, positive_per_joint

__all__ = [
    "IDEAL",
    "OSL",
    "PRESETS",
    "Actuator",
    "ActuatorHold",
    "Device",
    "DeviceModel",
    "LagInterval",
    "SampleState",
    "Spike",
    "StuckEncoder",
    "joint_kinds",
    "lag_decay",
    "lag_end",
    "lag_mean",
    "preset",
]


@dataclass(frozen=True)
class Spike:
    """One corrupted encoder sample: ``steps`` encoder steps added at ``time``.

    Attributes:
        joint: Index of the joint (0-based).
        time: Time of the corrupted sample [s] (the first tick at or after it).
        steps: Size of the spike in encoder steps (signed).
    """

    joint: int
    time: float
    steps: float = 100.0


@dataclass(frozen=True)
class StuckEncoder:
    """An encoder that repeats its reading for ``duration`` seconds from ``time``.

    Attributes:
        joint: Index of the joint (0-based).
        time: Start [s].
        duration: Length [s], > 0.
    """

    joint: int
    time: float
    duration: float = 0.05


@dataclass(frozen=True)
class DeviceModel:
    """What the controller side can measure and command (frozen; one per experiment).

    Attributes:
        encoder_bits: Resolution of the revolute joints' encoders in bits per revolution
            (step 2π / 2^bits rad); ``None``: no quantisation of revolute joints.
        linear_step: Resolution of the prismatic joints' encoders [m]; 0: none.
        resolution: Per-joint steps [m or rad], shape (n,) or scalar, instead of the two
            above (``rbc.faults.SensorModel``'s ``quantization``).
        noise_q: Standard deviation of Gaussian position noise [m or rad], scalar or (n,).
        velocity_sensor: The device measures velocities (true velocity plus ``noise_v``);
            False (default): positions only, ``Measurement.v`` is None.
        noise_v: Standard deviation of the velocity noise [m/s or rad/s].
        delay_ticks: Samples arrive this many controller ticks late (≥ 0).
        period: Controller (sampling) period [s] the device runs at.
        actuator_bandwidth: First-order torque bandwidth ω of the actuators [rad/s],
            scalar or (n,); ``None``: ideal actuators (the command is the effort).
        drop_rate: Probability that a joint's sample is lost at a tick, in [0, 1).
        spikes: Corrupted samples (:class:`Spike`).
        stuck: Stuck encoders (:class:`StuckEncoder`).
        load_cell: The device measures the contact force at the foot (module docstring).
        force_noise: Standard deviation of the load cell's noise per axis [N].
        force_step: The load cell's resolution per axis [N]; 0: none.
        seed: Seed of the noise and fault generators.
        name: Label for reports.
    """

    encoder_bits: int | None = None
    linear_step: float = 0.0
    resolution: float | Sequence[float] | None = None
    noise_q: float | Sequence[float] = 0.0
    velocity_sensor: bool = False
    noise_v: float | Sequence[float] = 0.0
    delay_ticks: int = 0
    period: float = 1e-3
    actuator_bandwidth: float | Sequence[float] | None = None
    drop_rate: float = 0.0
    spikes: tuple[Spike, ...] = ()
    stuck: tuple[StuckEncoder, ...] = ()
    load_cell: bool = False
    force_noise: float = 0.0
    force_step: float = 0.0
    seed: int = 0
    name: str = "custom"

    def __post_init__(self) -> None:
        if self.encoder_bits is not None and (
            int(self.encoder_bits) != self.encoder_bits or not 1 <= self.encoder_bits <= 32
        ):
            raise ParameterError(
                f"encoder bits must be a whole number in 1..32, got {self.encoder_bits}"
            )
        if not (math.isfinite(self.linear_step) and self.linear_step >= 0.0):
            raise ParameterError(f"linear encoder step must be >= 0 m, got {self.linear_step}")
        if int(self.delay_ticks) != self.delay_ticks or self.delay_ticks < 0:
            raise ParameterError(
                f"delay must be a whole number of ticks >= 0, got {self.delay_ticks}"
            )
        if not (math.isfinite(self.period) and self.period > 0.0):
            raise ParameterError(f"device period must be > 0 s, got {self.period}")
        if not (0.0 <= self.drop_rate < 1.0):
            raise ParameterError(f"drop rate must be in [0, 1), got {self.drop_rate}")
        for what, value in (("noise", self.force_noise), ("step", self.force_step)):
            if not (math.isfinite(value) and value >= 0.0):
                raise ParameterError(f"load-cell {what} must be >= 0 N, got {value}")
        for stuck in self.stuck:
            if not stuck.duration > 0.0:
                raise ParameterError(f"stuck-encoder duration must be > 0 s, got {stuck.duration}")

    @property
    def ideal(self) -> bool:
        """True when the device hands over the true state and applies the command as is."""
        return (
            self.encoder_bits is None
            and not self.linear_step
            and (self.resolution is None or not np.any(self.resolution))
            and not np.any(self.noise_q)
            and not np.any(self.noise_v)
            and self.delay_ticks == 0
            and self.actuator_bandwidth is None
            and not self.drop_rate
            and not self.spikes
            and not self.stuck
        )

    def with_(self, **changes) -> DeviceModel:
        """A copy with some fields changed (``dataclasses.replace``)."""
        return replace(self, **changes)

    def steps(self, robot: RobotModel) -> np.ndarray:
        """Encoder step per joint [m or rad], shape (n,); 0 where positions are not quantised."""
        n = robot.n
        if self.resolution is not None:
            return nonnegative_per_joint("encoder resolution", self.resolution, n)
        rev = 0.0 if self.encoder_bits is None else 2.0 * math.pi / 2.0**self.encoder_bits
        return np.array([self.linear_step if k == "prismatic" else rev for k in joint_kinds(robot)])

    def position_variance(self, robot: RobotModel) -> np.ndarray:
        """Variance of the position measurement error [m² or rad²], shape (n,).

        Quantisation error is uniform on ±step/2 (variance step² / 12), plus the noise's σ².
        """
        noise = nonnegative_per_joint("noise_q", self.noise_q, robot.n)
        return self.steps(robot) ** 2 / 12.0 + noise**2

    def bandwidth(self, n: int) -> np.ndarray | None:
        """Actuator bandwidths ω [rad/s], shape (n,), or None for ideal actuators."""
        if self.actuator_bandwidth is None:
            return None
        return positive_per_joint("actuator bandwidth", self.actuator_bandwidth, n)

    def device(self, robot: RobotModel) -> Device:
        """A fresh stateful device for one run of ``robot``."""
        return Device(self, robot)

    def actuator(self, robot: RobotModel) -> Actuator:
        """A fresh actuator model of ``robot`` (effort limits from the URDF)."""
        return Actuator(self.bandwidth(robot.n), robot.effort_limit)

    def describe(self) -> dict:
        """The device's numbers as a JSON-ready dict."""
        bandwidth = self.actuator_bandwidth
        return {
            "name": self.name,
            "encoder_bits": self.encoder_bits,
            "linear_step_m": self.linear_step,
            "resolution": None
            if self.resolution is None
            else np.atleast_1d(self.resolution).tolist(),
            "noise_q": np.atleast_1d(self.noise_q).tolist(),
            "velocity_sensor": self.velocity_sensor,
            "noise_v": np.atleast_1d(self.noise_v).tolist(),
            "delay_ticks": self.delay_ticks,
            "period_s": self.period,
            "actuator_bandwidth_rad_s": None
            if bandwidth is None
            else np.atleast_1d(bandwidth).tolist(),
            "drop_rate": self.drop_rate,
            "spikes": [vars(s) for s in self.spikes],
            "stuck": [vars(s) for s in self.stuck],
            "load_cell": self.load_cell,
            "force_noise_n": self.force_noise,
            "force_step_n": self.force_step,
            "seed": self.seed,
        }


class SampleState(NamedTuple):
    """What :meth:`Device.sample` and :meth:`Device.read_force` change, as it was at one time.

    :meth:`Device.sample_state` takes it, :meth:`Device.restore_sample_state` puts it back
    (a simulated device that took a sample ahead and did not send it undoes it so).

    Attributes:
        rng: State of the noise generator.
        fault_rng: State of the dropped-sample generator.
        force_rng: State of the load cell's noise generator.
        line: The delay line's samples, oldest first.
        held: The last delivered positions (n,), or None.
        stuck_at: Held position per stuck-encoder fault.
        spiked: The spikes already applied.
        faults: Samples corrupted so far.
    """

    rng: dict
    fault_rng: dict
    force_rng: dict
    line: tuple[Measurement, ...]
    held: np.ndarray | None
    stuck_at: dict[int, float]
    spiked: frozenset[int]
    faults: int


class Device:
    """The stateful device of one run: noise generators, delay line, held samples.

    Args:
        model: The description.
        robot: The robot whose joints are sensed (kinds, effort limits).
    """

    def __init__(self, model: DeviceModel, robot: RobotModel) -> None:
        n = robot.n
        self.model = model
        self.n = n
        self.step = model.steps(robot)  # (n,) [m or rad]
        self.noise_q = nonnegative_per_joint("noise_q", model.noise_q, n)
        self.noise_v = nonnegative_per_joint("noise_v", model.noise_v, n)
        for fault in (*model.spikes, *model.stuck):
            if not 0 <= fault.joint < n:
                raise ParameterError(
                    f"sensor fault on joint {fault.joint}: the robot has joints 0..{n - 1}"
                )
        for spike in model.spikes:
            if not self.step[spike.joint] > 0.0:
                raise ParameterError(
                    f"a spike is given in encoder steps, but joint "
                    f"{spike.joint} has no encoder resolution"
                )
        self.actuator = model.actuator(robot)
        self._noisy = bool(np.any(self.noise_q) or np.any(self.noise_v))
        self._quantised = self.step > 0.0  # (n,): the joints with an encoder step
        self._every_step = bool(self._quantised.all())
        self._safe_step = np.where(self._quantised, self.step, 1.0)
        self.reset()

    def reset(self) -> None:
        """Start a new run: generators re-seeded, delay line and held samples emptied."""
        self.rng = np.random.default_rng(self.model.seed)
        self.fault_rng = np.random.default_rng([self.model.seed, 1])
        self.force_rng = np.random.default_rng([self.model.seed, 2])
        self.line: deque[Measurement] = deque(maxlen=self.model.delay_ticks + 1)
        self.held: np.ndarray | None = None  # last delivered positions (n,)
        self.stuck_at: dict[int, float] = {}
        self.spiked: set[int] = set()
        self.faults = 0  # samples corrupted, dropped or stuck so far
        self.actuator.reset()

    def sample_state(self) -> SampleState:
        """The measurement model's state now (its arrays are never written in place)."""
        return SampleState(
            self.rng.bit_generator.state,
            self.fault_rng.bit_generator.state,
            self.force_rng.bit_generator.state,
            tuple(self.line),
            self.held,
            dict(self.stuck_at),
            frozenset(self.spiked),
            self.faults,
        )

    def restore_sample_state(self, state: SampleState) -> None:
        """Put the measurement model back to ``state`` (:meth:`sample_state`'s)."""
        self.rng.bit_generator.state = state.rng
        self.fault_rng.bit_generator.state = state.fault_rng
        self.force_rng.bit_generator.state = state.force_rng
        self.line.clear()
        self.line.extend(state.line)
        self.held = state.held
        self.stuck_at = dict(state.stuck_at)
        self.spiked = set(state.spiked)
        self.faults = state.faults

    def quantise(self, q: np.ndarray) -> np.ndarray:
        """Positions rounded to the encoder steps (unchanged where the step is 0), (n,)."""
        if self._every_step:  # (the same numbers as the general case, fewer operations)
            rounded = q / self.step
            np.round(rounded, out=rounded)
            rounded *= self.step
            return rounded
        return np.where(self._quantised, np.round(q / self._safe_step) * self.step, q)

    def read_force(self, force: np.ndarray | None) -> np.ndarray | None:
        """The load cell's reading of the true force (3,) [N]: noise, then its resolution.

        None without a load cell or without a true force (the caller has none).
        """
        if not self.model.load_cell or force is None:
            return None
        f = np.asarray(
            force, dtype=float
        ) + self.model.force_noise * self.force_rng.standard_normal(3)
        step = self.model.force_step
        return np.round(f / step) * step if step > 0.0 else f

    def sample(self, t: float, x: np.ndarray, force: np.ndarray | None = None) -> Measurement:
        """The measurement delivered at the tick at time ``t`` [s] for true state x (2n,).

        Call once per tick, in order. The returned sample is the one taken ``delay_ticks``
        ticks ago (early on, the oldest one taken), stamped with its own time.

        Args:
            t: Time of the tick [s].
            x: The true state (q, q̇), shape (2n,).
            force: The plant's true contact force on the robot at the contact frame, world
                axes, shape (3,) [N] (:func:`rbc.plant.foot_force`), read by the load cell;
                None: no reading (``Measurement.force`` None).
        """
        n, model = self.n, self.model
        if self._noisy:
            q = x[:n] + self.noise_q * self.rng.standard_normal(n)
            v = x[n:] + self.noise_v * self.rng.standard_normal(n)
        else:  # without noise the draws change nothing: the generator only makes noise
            q, v = x[:n], x[n:].copy()
        q = self.quantise(q)
        valid = np.ones(n, dtype=bool)
        for i, spike in enumerate(model.spikes):
            if i not in self.spiked and t >= spike.time - 1e-12:
                self.spiked.add(i)
                q[spike.joint] += spike.steps * self.step[spike.joint]
                self.faults += 1
        for i, stuck in enumerate(model.stuck):
            if stuck.time - 1e-12 <= t < stuck.time + stuck.duration - 1e-12:
                held = self.stuck_at.setdefault(i, float(q[stuck.joint]))
                q[stuck.joint] = held
                self.faults += 1
        if model.drop_rate > 0.0:
            drop = self.fault_rng.random(n) < model.drop_rate
            if drop.any():
                previous = q if self.held is None else self.held
                q = np.where(drop, previous, q)
                valid = ~drop
                self.faults += int(drop.sum())
        self.held = q
        reading = None if force is None else self.read_force(force)
        self.line.append(Measurement(t, q, v if model.velocity_sensor else None, valid, reading))
        return self.line[0]


@dataclass(frozen=True)
class ActuatorHold:
    """The effort over one zero-order-hold interval starting at t_k.

    Attributes:
        u: Command after the effort limit, shape (n,) [N or N m].
        tau0: Effort at t_k, shape (n,).
        omega: Bandwidths ω [rad/s], shape (n,), or None (ideal: the effort is u).
    """

    u: np.ndarray
    tau0: np.ndarray
    omega: np.ndarray | None = field(default=None)

    def torque(self, s: float) -> np.ndarray:
        """τ(t_k + s) = u + (τ_k − u) exp(−ω s), shape (n,), for 0 ≤ s ≤ period."""
        if self.omega is None or s == 0.0:
            return self.u if self.omega is None else self.tau0
        return lag_end(self.u, self.tau0, lag_decay(self.omega, s))

    def profile(self, s: np.ndarray) -> np.ndarray:
        """τ(t_k + s) at each of the times ``s`` (m,) [s], shape (m, n), in one evaluation.

        Row i is :meth:`torque` (s_i), the same numbers: :func:`lag_end` of
        :func:`lag_decay`, τ_k where s_i = 0, u for ideal actuators.
        """
        u = self.u
        if self.omega is None:
            rows = np.empty((s.shape[0], u.shape[0]))
            rows[:] = u
            return rows
        rows = lag_end(u, self.tau0, lag_decay(self.omega, s[:, None]))
        for i, si in enumerate(s.tolist()):  # (Python floats: cheaper than a mask for a few)
            if si == 0.0:
                rows[i] = self.tau0
        return rows

    def mean(self, s: float) -> np.ndarray:
        """Average effort over [t_k, t_k + s], shape (n,) (exact integral of the lag)."""
        if self.omega is None or s <= 0.0:
            return self.u if self.omega is None else self.tau0
        lag = LagInterval.of(self.omega, s)
        return lag_mean(self.u, self.tau0, lag.w, lag.rise)


def lag_decay(omega: np.ndarray, s: float) -> np.ndarray:
    """exp(−ω s): what is left of the lag's initial error after ``s`` seconds, (n,)."""
    return np.exp(-omega * s)


def lag_end(u: np.ndarray, tau0: np.ndarray, decay: np.ndarray) -> np.ndarray:
    """The lag's effort after an interval: u + (τ₀ − u) · decay, (n,) (τ̇ = ω (u − τ))."""
    return u + (tau0 - u) * decay


def lag_mean(u: np.ndarray, tau0: np.ndarray, w: np.ndarray, rise: np.ndarray) -> np.ndarray:
    """The lag's mean effort over an interval: u + (τ₀ − u) · rise / w, (n,).

    Args:
        u: Command, (n,).
        tau0: Effort at the start, (n,).
        w: ω s, (n,).
        rise: 1 − exp(−w), (n,) (:attr:`LagInterval.rise`).
    """
    return u + (tau0 - u) * rise / w


class LagInterval(NamedTuple):
    """The constants of the actuator's lag over an interval of length s (computed once).

    Attributes:
        w: ω s, (n,).
        rise: 1 − exp(−ω s) by ``expm1``, (n,).
        decay: exp(−ω s), (n,).
    """

    w: np.ndarray
    rise: np.ndarray
    decay: np.ndarray

    @classmethod
    def of(cls, omega: np.ndarray, s: float) -> LagInterval:
        """The constants for bandwidths ω (n,) [rad/s] over ``s`` seconds."""
        w = omega * s
        return cls(w, -np.expm1(-w), lag_decay(omega, s))

    def end(self, u: np.ndarray, tau0: np.ndarray) -> np.ndarray:
        """:func:`lag_end` over this interval."""
        return lag_end(u, tau0, self.decay)

    def mean(self, u: np.ndarray, tau0: np.ndarray) -> np.ndarray:
        """:func:`lag_mean` over this interval."""
        return lag_mean(u, tau0, self.w, self.rise)


class Actuator:
    """First-order torque lag and effort limit of every joint (state: the current effort τ).

    Args:
        bandwidth: ω per joint [rad/s], shape (n,), or None for ideal actuators.
        effort_limit: Limits, shape (n,) [N or N m]; ``inf`` disables.
    """

    def __init__(self, bandwidth: np.ndarray | None, effort_limit: np.ndarray) -> None:
        self.omega = None if bandwidth is None else np.asarray(bandwidth, dtype=float)
        self.limit = np.asarray(effort_limit, dtype=float)
        self.reset()

    @property
    def ideal(self) -> bool:
        """True when the command is the effort."""
        return self.omega is None

    def reset(self, tau0: np.ndarray | None = None) -> None:
        """Start a run with effort ``tau0`` (n,); None: at rest under the first command.

        A run begins with the actuators already holding the first command (the leg is
        held, not dropped): the first :meth:`hold` starts from τ = u₀ unless ``tau0`` is
        given. The plant's and every estimator's actuator follow the same convention.
        """
        self.fresh = tau0 is None
        self.tau = np.zeros(self.limit.shape) if tau0 is None else np.array(tau0, dtype=float)

    def hold(self, u: np.ndarray) -> ActuatorHold:
        """The effort profile for the interval that starts now under command ``u`` (n,)."""
        u = saturate(u, self.limit)
        if self.fresh:
            self.fresh = False
            self.tau = u.copy()
        return ActuatorHold(u, self.tau.copy(), self.omega)

    def advance(self, hold: ActuatorHold, s: float, end: np.ndarray | None = None) -> np.ndarray:
        """End the interval after ``s`` seconds: the effort becomes τ(t_k + s); returns it.

        Args:
            hold: The interval's effort profile.
            s: Length of the interval [s].
            end: ``hold.torque(s)`` when the caller has it already (e.g. a row of
                :meth:`ActuatorHold.profile`), shape (n,); copied.
        """
        self.tau = (hold.torque(s) if end is None else end).copy()
        return self.tau


#: Open Source Leg–class device. Each number and where it comes from:
#:
#: * 14-bit absolute joint encoders (2π / 16384 = 3.83e-4 rad per step): the OSL's joint
#:   encoders are AMS AS5048A/B magnetic rotary encoders, "14-bit resolution" (OSL
#:   hardware datasheet list, opensourceleg.org ``lib/datasheets.ts``; the OSL Python SDK's
#:   ``AS5048B.ENC_RESOLUTION = 2**14``, neurobionics/opensourceleg
#:   ``opensourceleg/sensors/encoder.py``).
#: * 1 kHz loop: the SDK's actuator tutorials run ``FREQUENCY = 1000`` Hz (Dephy actuator
#:   examples, neurobionics.github.io/opensourceleg tutorials).
#: * One tick (1 ms) of delay: reading the encoders and actuators over the bus and
#:   computing the command take one loop period before the command is applied (the SDK
#:   reads sensors, then writes commands, within one ``SoftRealtimeLoop`` tick).
#: * Linear encoder of the hip slide: 5 µm steps, "a few µm" (a magnetic linear
#:   encoder; the OSL itself has no prismatic joint — the slide is the test robot's).
#: * Actuator torque bandwidth 50 Hz (ω = 314 rad/s) on every joint: an assumption. No
#:   measured joint-torque bandwidth of the OSL was found in the sources available here;
#:   50 Hz sits between the 17 Hz closed-loop torque bandwidth measured for a tethered
#:   prosthesis emulator (Caputo & Collins 2014, J. Biomech. Eng.) and the kHz current
#:   loops of the BLDC drives (torque = 0.14 N m/A × 41.5:1, opensourceleg.org hardware
#:   specs). ``actuator_bandwidth`` changes it.
#: * No velocity sensing and no added noise: the encoders' own error is the quantisation.
#: * A foot load cell: the OSL carries a six-axis load cell (SRI M3564F) read by Dephy's
#:   strain amplifier, a 12-bit ADC at gain 125 and 5 V excitation (the OSL SDK's
#:   ``DephyLoadcellAmplifier``: ``ADC_RANGE = 2**12 - 1``, ``amp_gain=125``; its tutorial's
#:   M3564F calibration matrix, neurobionics/opensourceleg ``opensourceleg/sensors/loadcell.py``
#:   and ``tutorials/sensors/reading_loadcell_data.py``). One count is
#:   5 V / 4095 · 1000 / (5 · 125) = 1.95e-3 mV/V, times the matrix's ≈ 1050 N per mV/V of a
#:   channel in F_z: ≈ 2 N, the resolution taken here per axis; the noise, σ = 2 N (one
#:   count), is an assumption (no noise figure in the sources available here). The reading
#:   is in world axes (the real cell reads in the shank's frame; the rotation by the
#:   measured joint angles is left out) and shares the encoders' one-tick delay.
OSL = DeviceModel(
    encoder_bits=14,
    linear_step=5e-6,
    delay_ticks=1,
    period=1e-3,
    actuator_bandwidth=2.0 * math.pi * 50.0,
    load_cell=True,
    force_noise=2.0,
    force_step=2.0,
    name="osl",
)

#: The ideal device: true state, no delay, ideal actuators (today's behaviour).
IDEAL = DeviceModel(name="ideal")

#: Named presets (``--device NAME``).
PRESETS: dict[str, DeviceModel] = {"ideal": IDEAL, "osl": OSL}


def preset(name: str) -> DeviceModel:
    """The device preset called ``name``; raises ChoiceError listing the presets."""
    try:
        return PRESETS[name]
    except KeyError:
        raise ChoiceError("device", name, sorted(PRESETS)) from None
