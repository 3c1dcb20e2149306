"""The device interface the real-time loop talks to (robot-agnostic).

A device reports, once per tick, a :class:`DeviceReading` — its time stamp, the joint
positions (the encoder counts converted by the device model's resolution), which joints
are valid and a :class:`realtime.protocol.Status` — and accepts joint efforts, an enable
(with the wall-clock time of tick 0) and a disable. :class:`realtime.link.DeviceLink`
implements it over the local protocol for the simulated device
(:mod:`realtime.sim_device`) and the Open Source Leg SDK bridge (:mod:`realtime.osl_bridge`).
"""

from __future__ import annotations

from typing import NamedTuple, Protocol, runtime_checkable

import numpy as np

from realtime.protocol import Status


class DeviceReading(NamedTuple):
    """The newest sample of a device.

    Attributes:
        seq: Device tick j of the sample.
        t: Time stamp of the measurement [s] on the device's clock (tick 0 at 0; a delayed
            sample carries the time it was taken).
        q: Joint positions, shape (n,) [m or rad]: counts × resolution.
        valid: Per-joint flags, shape (n,) bool: False where the sample is missing.
        status: The device's status bits.
        fresh: A new sample since the previous read (False: the previous one again).
        received_ns: When it arrived (shared clock) [ns].
        tau: Effort acting at the sample's instant, shape (n,) [N or N m] (a simulated
            device: its actuators' lag state; the SDK bridge: the torque it gave the SDK
            at the previous tick).
        truth: True state (q, q̇) from a simulated device, shape (2n,); NaN otherwise.
        command_seq: The loop tick whose command the device applied at this tick.
        stepped_ns: When the device finished its step over the previous tick (shared
            clock) [ns]; 0 if it does not say.
        sent_ns: When the device sent this sample (shared clock) [ns]; 0 if it does not say.
    """

    seq: int
    t: float
    q: np.ndarray
    valid: np.ndarray
    status: Status
    fresh: bool
    received_ns: int
    tau: np.ndarray
    truth: np.ndarray
    command_seq: int
    stepped_ns: int = 0
    sent_ns: int = 0


@runtime_checkable
class DeviceInterface(Protocol):
    """What the loop needs of a device.

    Attributes:
        n: Number of joints.
        period: Tick period [s].
    """

    n: int
    period: float

    def read(self, wait_until_ns: int | None = None, *, spin: bool = False) -> DeviceReading:
        """The newest sample; waits until ``wait_until_ns`` (shared clock) for a fresh one.

        ``spin``: wait by polling, without sleeping (a sleeping process's wake-up on a
        virtual machine costs tens to hundreds of µs; polling costs the CPU time instead).

        Raises:
            DeviceLostError: The device is gone (process exited, socket closed).
        """

    def write(self, tick: int, u: np.ndarray) -> None:
        """Send the efforts ``u`` (n,) [N or N m] for loop tick ``tick``."""

    def enable(self, start_ns: int, timeout: float = 1.0) -> None:
        """Enable the actuators with device tick 0 at ``start_ns`` (shared clock) [ns]."""

    def disable(self, tick: int, timeout: float = 0.1) -> bool:
        """Disable the actuators; True when the device confirmed it within ``timeout`` [s]."""

    def close(self) -> None:
        """Disable, stop the device (its process) and release the link."""
