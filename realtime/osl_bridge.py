"""The Open Source Leg SDK bridge: ``opensourceleg`` 3.5 actuators behind the local protocol.

``opensourceleg`` 3.5 pins NumPy < 2 and Pinocchio needs NumPy ≥ 2, so the SDK cannot share
the framework's environment. This module is the device program that runs in the SDK's own
environment (``python -m realtime.osl_bridge --port P --joint knee,/dev/ttyACM0,41.5 ...``,
started by :func:`realtime.bridge.start_osl_bridge`); it imports the SDK, NumPy and the
framework's protocol modules only (:mod:`realtime.protocol`, :mod:`realtime.device_server`,
:mod:`realtime.clock`), and speaks the same protocol as the simulated device.

Mapping to the SDK (``opensourceleg.actuators.dephy.DephyActuator``, the OSL's Dephy
actuators; one per joint, in the robot's joint order):

==========================  ==============================================================
protocol / loop             SDK call
==========================  ==============================================================
process start               ``DephyActuator(tag=joint, port, gear_ratio, frequency=1/T,
                            offline)`` then ``start()`` (opens the port and streams),
                            ``set_control_mode(CONTROL_MODES.CURRENT)`` and
                            ``set_current_gains(**DEFAULT_CURRENT_GAINS)`` — the SDK's
                            torque path is current control
SAMPLE of tick j            ``update()`` (reads the streamed data, runs the SDK's thermal
                            and I²t checks), then ``output_position`` [rad] (motor encoder
                            / gear ratio) sent as counts of 2π / 2¹⁴ — the 14-bit
                            resolution of the OSL device model (its AS5048 joint encoders,
                            ``opensourceleg.sensors.encoder.AS5048B``, have the same);
                            the effort field is the torque the bridge gave the
                            SDK at the previous tick (offline, the SDK reads 0)
COMMAND torque u_j          ``set_output_torque(u_j)`` [N m at the joint]
COMMAND DISABLE / timeout   ``set_output_torque(0.0)``
CLOSE, loop gone            ``set_output_torque(0.0)`` then ``stop()`` (motor off, IDLE mode,
                            streaming stopped, port closed)
SDK exception in update()   FAULT status bit (the supervisor trips ``device_fault``)
==========================  ==============================================================

The SDK's own pieces the framework replaces: its ``SoftRealtimeLoop`` (by
:mod:`realtime.loop`: the same absolute deadlines, plus the late-tick rule), its safety
decorators on actuator limits (by :mod:`realtime.safety`, from the URDF), its CSV
``Logger`` (by the Parquet flight log). With ``--offline`` the SDK's offline mode stubs the
hardware calls (positions read 0, commands go nowhere): the bridge then exercises the
protocol, the mapping and the SDK calls without a leg — what the tests do.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import tempfile

import numpy as np
from opensourceleg.actuators.base import CONTROL_MODES
from opensourceleg.actuators.dephy import DEFAULT_CURRENT_GAINS, DephyActuator

from realtime.clock import SPIN_NS, pin_to_cpu, set_fifo_priority
from realtime.device_server import DeviceServer
from realtime.protocol import encode_counts

#: Resolution of the positions sent [rad per count]: the OSL device model's 14 bits.
OSL_LSB = 2.0 * math.pi / 2**14


def parse_joint(text: str) -> tuple[str, str, float]:
    """``NAME,PORT,GEAR_RATIO`` → (name, port, gear ratio)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected NAME,PORT,GEAR_RATIO, got {text!r}")
    try:
        ratio = float(parts[2])
    except ValueError:
        raise argparse.ArgumentTypeError(f"gear ratio must be a number in {text!r}") from None
    if not (math.isfinite(ratio) and ratio > 0):
        raise argparse.ArgumentTypeError(f"gear ratio must be > 0 in {text!r}")
    return parts[0], parts[1], ratio


class OslBackend:
    """Dephy actuators of the SDK as a :class:`realtime.device_server.Backend`.

    Args:
        joints: (name, port, gear ratio) per joint, in the robot's order.
        period: Tick period [s].
        offline: Use the SDK's offline mode (no hardware).

    Attributes:
        calls: SDK calls made, by name (for the tests and the log).
    """

    def __init__(self, joints: list[tuple[str, str, float]], period: float, offline: bool):
        self.n = len(joints)
        self.lsb = np.full(self.n, OSL_LSB)
        self.actuators = [
            DephyActuator(
                tag=name,
                port=port,
                gear_ratio=ratio,
                frequency=round(1.0 / period),
                offline=offline,
            )
            for name, port, ratio in joints
        ]
        self.tau = np.zeros(self.n)
        for actuator in self.actuators:
            actuator.start()
            actuator.set_control_mode(CONTROL_MODES.CURRENT)
            gains = DEFAULT_CURRENT_GAINS
            actuator.set_current_gains(kp=gains.kp, ki=gains.ki, kd=gains.kd, ff=gains.ff)

    def reset(self) -> None:
        """ENABLE: start from zero torque."""
        self._set(np.zeros(self.n))

    def _set(self, u: np.ndarray) -> None:
        for actuator, value in zip(self.actuators, u, strict=True):
            actuator.set_output_torque(float(value))
        self.tau = np.array(u, dtype=float)

    def sample(self, tick: int, t: float, frozen: bool):
        """update() each actuator and read its output position (see the module docstring)."""
        fault = False
        q = np.zeros(self.n)
        for j, actuator in enumerate(self.actuators):
            try:
                actuator.update()
                q[j] = actuator.output_position
            except Exception:  # thermal / I²t limit, lost stream: the loop must stop
                fault = True
                q[j] = np.nan
        valid = np.isfinite(q)
        counts = encode_counts(np.where(valid, q, 0.0), self.lsb)
        return t, counts, valid, self.tau.copy(), np.full(2 * self.n, np.nan), fault

    def prepare_sample(self, tick: int, t: float, frozen: bool) -> bool:
        """Nothing: the actuators are read at the tick's deadline (:meth:`sample`)."""
        return False

    def actuate(self, t0: float, t1: float, u: np.ndarray | None, frozen: bool) -> None:
        """set_output_torque per joint; zero when disabled."""
        self._set(np.zeros(self.n) if u is None else u)

    def close(self) -> None:
        """Zero torque and stop every actuator."""
        self._set(np.zeros(self.n))
        for actuator in self.actuators:
            actuator.stop()


def main(argv: list[str] | None = None) -> int:
    """Entry point of the bridge process."""
    parser = argparse.ArgumentParser(prog="python -m realtime.osl_bridge")
    parser.add_argument("--port", type=int, required=True, help="the loop's UDP port")
    parser.add_argument(
        "--joint",
        type=parse_joint,
        action="append",
        required=True,
        metavar="NAME,PORT,GEAR",
        help="one Dephy actuator per joint, in order",
    )
    parser.add_argument("--period", type=float, default=1e-3, help="tick period [s]")
    parser.add_argument("--offline", action="store_true", help="the SDK's offline mode")
    parser.add_argument("--command-timeout", type=float, default=0.05, metavar="S")
    parser.add_argument("--cpu", type=int, default=None)
    parser.add_argument("--priority", type=int, default=None)
    parser.add_argument(
        "--sdk-log-dir",
        default=None,
        metavar="DIR",
        help="where the SDK writes its own log files (default: a temp folder)",
    )
    args = parser.parse_args(argv)
    # the SDK's LOGGER writes logger_<date>.log into the working folder: not the caller's
    os.chdir(args.sdk_log_dir or tempfile.mkdtemp(prefix="osl-sdk-log-"))
    pin_to_cpu(args.cpu)
    set_fifo_priority(args.priority)
    backend = OslBackend(args.joint, args.period, args.offline)
    server = DeviceServer(
        backend,
        args.port,
        round(args.period * 1e9),
        command_timeout_ns=round(args.command_timeout * 1e9),
        spin_ns=SPIN_NS,  # under SCHED_FIFO too: its wake-ups are tens of µs late on a VM
    )
    return server.serve()


if __name__ == "__main__":
    sys.exit(main())
