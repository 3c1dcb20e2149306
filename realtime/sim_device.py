"""The simulated device: a plant integrated in wall-clock time in its own process.

``python -m realtime.sim_device --port P`` (started by :func:`start_simulated_device`, which
writes the pickled :class:`SimulatedDeviceSpec` on its stdin) runs a
:class:`realtime.device_server.DeviceServer` around :class:`SimulatedBackend`:

* the plant is any :class:`rbc.simulation.Plant` — a URDF robot with its joint friction and
  a plane contact (:class:`rbc.simulation.RigidBodyPlant`), MuJoCo's engine of the same URDF
  (:class:`rbc.mujoco_plant.MujocoPlant`: pickled to this process, where MuJoCo recompiles
  the URDF and steps each tick itself, ``--plant mujoco``), or another model — integrated
  over each device tick by the hold-interval integrator of :func:`rbc.simulation.simulate`
  (:class:`rbc.hold.HoldIntegrator`) under the command held over the tick, seen through the
  device model's actuators (effort limit and first-order lag, exact within the tick:
  :class:`rbc.device.ActuatorHold`). The method is the spec's (:data:`DEVICE_METHODS`): by
  default ``"fixed"`` — the fixed-step RK4 (:data:`rbc.hold.FIXED_STEP`, one step of
  min(max_step, period), about 4 times cheaper than RK45 and without its step rejections),
  or, for a stiff plant (:func:`rbc.hold.choose_integrator` at x₀), Radau; ``"auto"`` is
  :func:`rbc.simulation.simulate`'s own choice (RK45 or Radau, its tolerances). Before tick
  0 the plant is held at x₀.
* The measurement is :meth:`rbc.device.Device.sample` of the device model — encoder
  resolution, noise, spikes, stuck encoders, dropped samples — sent as encoder counts. Its
  delay line holds ``delay_ticks − 1`` samples: the loop's read–compute–write cycle is the
  first tick of delay (:mod:`realtime.device_server`), so the loop sees the model's delay in
  total, as :func:`rbc.simulation.simulate` does. A model with ``delay_ticks = 0`` still
  gets that one tick: no real loop acts on a sample in the instant it is taken.
* Each sample also carries the true state (q, q̇), for the flight log and the tracking error.
* :class:`DeviceStall` makes the process stop for a while at a device time (a hung device).
"""

from __future__ import annotations

import argparse
import pickle
import sys
import time
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from rbc.device import DeviceModel, SampleState
from rbc.exceptions import ChoiceError, NonFiniteError, ParameterError
from rbc.hold import FIXED_STEP, INTEGRATORS, HoldIntegrator, IntegratorChoice, choose_integrator
from rbc.model import RobotModel
from rbc.simulation import Plant
from realtime.clock import SPIN_NS, pin_to_cpu, set_fifo_priority
from realtime.device_server import DeviceServer
from realtime.link import DeviceLink, python_module
from realtime.protocol import PROTOCOL_LSB, encode_counts

#: The simulated device's integrators: ``fixed`` (RK4, Radau for a stiff plant),
#: :data:`rbc.hold.INTEGRATORS` and RK4 itself.
DEVICE_METHODS = ("fixed", *INTEGRATORS, FIXED_STEP)


@dataclass(frozen=True)
class DeviceStall:
    """The device process stops answering for ``duration`` seconds at device time ``time``.

    Attributes:
        time: Device time of the stall [s], ≥ 0.
        duration: Length [s], > 0.
    """

    time: float
    duration: float = 0.2

    def __post_init__(self) -> None:
        if not (np.isfinite(self.time) and self.time >= 0.0):
            raise ParameterError(f"stall time must be >= 0 s, got {self.time}")
        if not (np.isfinite(self.duration) and self.duration > 0.0):
            raise ParameterError(f"stall duration must be > 0 s, got {self.duration}")


@dataclass(frozen=True)
class SimulatedDeviceSpec:
    """Everything the device process needs (pickled to it).

    Attributes:
        plant: The simulated robot (must pickle: :class:`rbc.simulation.RigidBodyPlant` does).
        robot: The plant's robot model (joint kinds and effort limits of the device).
        device: The device model (resolution, noise, delay, actuators, sensor faults).
        x0: Initial state (q, q̇), shape (2n,).
        command_timeout: The device disables itself after this long without a command [s].
        stall: An optional :class:`DeviceStall`.
        cpu: CPU the device process is pinned to, or None.
        priority: ``SCHED_FIFO`` priority of the device process (1–99), or None.
        max_step: Largest integrator step [s].
        rtol: Relative tolerance of the integrator.
        atol: Absolute tolerance of the integrator.
        method: Integrator, one of :data:`DEVICE_METHODS` (``"fixed"``: RK4, Radau for a
            stiff plant; ``"auto"``: Radau for a stiff plant, RK45 otherwise, as
            :func:`rbc.simulation.simulate` chooses).
    """

    plant: Plant
    robot: RobotModel
    device: DeviceModel
    x0: np.ndarray
    command_timeout: float = 0.05
    stall: DeviceStall | None = None
    cpu: int | None = None
    priority: int | None = None
    max_step: float = 1e-3
    rtol: float = 1e-7
    atol: float = 1e-9
    method: str = "fixed"

    def __post_init__(self) -> None:
        n = self.robot.n
        x0 = np.asarray(self.x0, dtype=float)
        if x0.shape != (2 * n,) or not np.all(np.isfinite(x0)):
            raise ParameterError(f"x0 must be {2 * n} finite values, got {x0.tolist()}")
        object.__setattr__(self, "x0", x0)
        if not self.command_timeout > 0.0:
            raise ParameterError(f"command timeout must be > 0 s, got {self.command_timeout}")
        if self.method not in DEVICE_METHODS:
            raise ChoiceError("device integrator", self.method, list(DEVICE_METHODS))

    @property
    def lsb(self) -> np.ndarray:
        """Resolution of the counts sent per joint [m or rad] (see :func:`count_resolution`)."""
        return count_resolution(self.robot, self.device)


def count_resolution(robot: RobotModel, device: DeviceModel) -> np.ndarray:
    """Counts' resolution per joint, shape (n,): the encoder step, or PROTOCOL_LSB without one."""
    steps = device.steps(robot)
    return np.where(steps > 0.0, steps, PROTOCOL_LSB)


def device_integrator(plant: Plant, x0: np.ndarray, step: float, method: str) -> IntegratorChoice:
    """The device's integrator for ``method`` (one of :data:`DEVICE_METHODS`).

    ``"fixed"`` is RK4 unless :func:`rbc.hold.choose_integrator` finds the plant stiff at
    ``x0`` with steps of ``step`` [s] (then its implicit method); ``"RK4"`` is RK4 always;
    the others are :func:`rbc.hold.choose_integrator`'s.
    """
    if method == FIXED_STEP:
        return choose_integrator(plant, x0, step, "RK45")._replace(method=FIXED_STEP)
    choice = choose_integrator(plant, x0, step, "auto" if method == "fixed" else method)
    if method == "fixed" and not choice.stiff:
        return choice._replace(method=FIXED_STEP)
    return choice


class PreparedSample(NamedTuple):
    """A sample taken ahead (:meth:`SimulatedBackend.prepare_sample`).

    Attributes:
        key: (tick, device time [s], frozen) it is the sample of.
        sample: The tuple :meth:`SimulatedBackend.sample` returns.
        checkpoint: The measurement model before it was taken
            (:meth:`rbc.device.Device.sample_state`; None: frozen, nothing drawn).
    """

    key: tuple[int, float, bool]
    sample: tuple
    checkpoint: SampleState | None


class SimulatedBackend:
    """The plant behind a :class:`~realtime.device_server.DeviceServer` (module docstring).

    Args:
        spec: The device's description.
    """

    def __init__(self, spec: SimulatedDeviceSpec) -> None:
        self.spec = spec
        self.n = spec.robot.n
        self.lsb = spec.lsb
        delay = max(spec.device.delay_ticks - 1, 0)
        self.device = spec.device.with_(delay_ticks=delay).device(spec.robot)
        self.actuator = self.device.actuator
        self.plant = spec.plant
        period = spec.device.period
        self.integrator = device_integrator(
            spec.plant, spec.x0, min(spec.max_step, period), spec.method
        )
        self.hold = HoldIntegrator(
            spec.plant,
            self.integrator.method,
            max_step=spec.max_step,
            rtol=spec.rtol,
            atol=spec.atol,
        )
        self.zero = np.zeros(self.n)  # the command while disabled (never written)
        self.reset()
        for k in range(5):  # warm up the integrator's first calls on a copy of x₀
            self.actuate(k * 1e-3, (k + 1) * 1e-3, np.zeros(self.n), False)
        self.reset()

    def reset(self) -> None:
        """Back to x₀ at rest in the rig, fresh generators and delay line."""
        self.device.reset()
        self.x = self.spec.x0.copy()
        self.stalled = False
        self.prepared: PreparedSample | None = None

    def _stall_due(self, t: float, frozen: bool) -> bool:
        """Whether the process hangs at the sample of device time ``t`` [s] (once)."""
        stall = self.spec.stall
        return stall is not None and not self.stalled and not frozen and t >= stall.time - 1e-12

    def _measure(self, t: float, frozen: bool) -> tuple:
        """The measurement model on the state now: the tuple of :meth:`sample`."""
        n = self.n
        if frozen:
            q, valid, stamp = self.device.quantise(self.x[:n]), np.ones(n, dtype=bool), t
        else:
            m = self.device.sample(t, self.x)
            q, valid, stamp = m.q, m.valid, m.t
        tau = self.actuator.tau if not self.actuator.fresh else self.zero
        return stamp, encode_counts(q, self.lsb), valid, tau, self.x.copy(), False

    def prepare_sample(self, tick: int, t: float, frozen: bool) -> bool:
        """Take the sample of ``tick`` at device time ``t`` [s] now, ahead of its deadline.

        The state at ``t`` is known as soon as the step to ``t`` ended, and the sample of a
        simulated device depends on nothing else; :meth:`sample` returns this one for the
        same (tick, t, frozen), the plant not stepped since. A tick at which the device
        hangs (:class:`DeviceStall`) is not prepared: it hangs at its deadline.

        Returns:
            Whether a sample of ``tick`` is prepared.
        """
        key = (tick, t, frozen)
        if self.prepared is not None:
            if self.prepared.key == key:
                return True
            self._discard()
        if self._stall_due(t, frozen):
            return False
        checkpoint = None if frozen else self.device.sample_state()
        self.prepared = PreparedSample(key, self._measure(t, frozen), checkpoint)
        return True

    def _discard(self) -> None:
        """Drop the prepared sample: the measurement model back to before it was taken."""
        prepared, self.prepared = self.prepared, None
        if prepared is not None and prepared.checkpoint is not None:
            self.device.restore_sample_state(prepared.checkpoint)

    def sample(self, tick: int, t: float, frozen: bool):
        """The measurement of tick ``tick`` (see :class:`realtime.device_server.Backend`).

        The one :meth:`prepare_sample` took for this (tick, t, frozen), or taken now (a
        prepared one for another tick is discarded first, as if never taken).
        """
        prepared = self.prepared
        if prepared is not None:
            if prepared.key == (tick, t, frozen):
                self.prepared = None
                return prepared.sample
            self._discard()
        if self._stall_due(t, frozen):
            self.stalled = True
            time.sleep(self.spec.stall.duration)  # a hung device: no samples, no commands read
        return self._measure(t, frozen)

    def actuate(self, t0: float, t1: float, u: np.ndarray | None, frozen: bool) -> None:
        """Integrate the plant over [t0, t1] [s] under ``u`` (None: zero) through the lag."""
        if frozen or t1 <= t0:
            return
        self._discard()  # a sample prepared for t0 or later is no longer the plant's
        u = self.zero if u is None else u
        try:  # (under RK4 in place: the state is only written once the step succeeded)
            self.x = self.hold.advance(t0, t1, self.x, u, self.actuator, out=self.x)
        except NonFiniteError as exc:
            detail = f"t = {t1:.6f} s ({exc.signal} at {exc.where})"
            raise NonFiniteError("simulated plant", detail) from None

    def close(self) -> None:
        """Nothing to release."""


def start_simulated_device(spec: SimulatedDeviceSpec, timeout: float = 60.0) -> DeviceLink:
    """Start the device process of ``spec`` and return the loop's link to it.

    Raises:
        DeviceStartError: The process failed or did not greet within ``timeout`` [s].
    """
    return DeviceLink.start(
        python_module("realtime.sim_device"),
        spec.lsb,
        spec.device.period,
        payload=pickle.dumps(spec),
        timeout=timeout,
        name="simulated device",
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point of the device process: the spec is pickled on stdin (length-prefixed)."""
    parser = argparse.ArgumentParser(prog="python -m realtime.sim_device")
    parser.add_argument("--port", type=int, required=True, help="the loop's UDP port")
    args = parser.parse_args(argv)
    stdin = sys.stdin.buffer
    size = int.from_bytes(stdin.read(8), "little")
    spec: SimulatedDeviceSpec = pickle.loads(stdin.read(size))  # from our parent only
    pin_to_cpu(spec.cpu)
    set_fifo_priority(spec.priority)
    backend = SimulatedBackend(spec)
    server = DeviceServer(
        backend,
        args.port,
        round(spec.device.period * 1e9),
        command_timeout_ns=round(spec.command_timeout * 1e9),
        spin_ns=SPIN_NS,  # under SCHED_FIFO too: its wake-ups are tens of µs late on a VM
    )
    try:
        return server.serve()
    except NonFiniteError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 3


if __name__ == "__main__":
    raise SystemExit(main())
