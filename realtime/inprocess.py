"""The real-time loop without real time: a virtual clock and an in-process device.

:func:`realtime.loop.run_loop` with ``clock=VirtualClock()`` and a :class:`VirtualDevice`
runs the loop's own code — its scheduler, supervisor, estimator, law and flight log — on a
clock that moves only when the loop sleeps, against a device backend (the simulated
device's :class:`realtime.sim_device.SimulatedBackend`) ticked in this process by the rules
of :class:`realtime.device_server.DeviceServer`: at device tick j (at t₀ + j T) the newest
command whose seq is ≤ j is taken (else the previous one is held, ``COMMAND_LATE``), the
sample of tick j is taken, and the backend is actuated over [t_j, t_j+1]. Before ENABLE the
device runs on a free phase (negative ticks, the plant held: ``FROZEN``). No sockets, no
processes, no sleeping: every tick is on time and the run is deterministic, so it can be
compared tick by tick with :func:`rbc.simulation.simulate` (``tests/test_tick.py``).

Not modelled: the device's command timeout and stalls (no real time passes), and the
protocol's encoding beyond the counts (the true state and the effort are passed as is).
"""

from __future__ import annotations

import numpy as np

from realtime.device_server import IDLE_OFFSET_NS, Backend, sample_status
from realtime.interface import DeviceReading
from realtime.protocol import Status

__all__ = ["VirtualClock", "VirtualDevice"]


class VirtualClock:
    """A clock that moves only when someone sleeps (:class:`realtime.loop.LoopClock`).

    Args:
        start_ns: The time at construction [ns].
    """

    def __init__(self, start_ns: int = 1_000_000_000) -> None:
        self.t = int(start_ns)

    def now_ns(self) -> int:
        """The virtual time [ns]."""
        return self.t

    def sleep_until(self, deadline_ns: int, spin_ns: int = 0) -> int:
        """Jump to ``deadline_ns`` (if it is ahead); returns the time then [ns]."""
        self.t = max(self.t, int(deadline_ns))
        return self.t


class VirtualDevice:
    """A :class:`realtime.interface.DeviceInterface` ticking ``backend`` on ``clock``.

    Args:
        backend: The device's backend (e.g. :class:`realtime.sim_device.SimulatedBackend`).
        period: Device tick period [s].
        clock: The clock the loop runs on (a :class:`VirtualClock`).

    Attributes:
        n: Number of joints.
        period: Tick period [s].
        pid: None (no process).
    """

    def __init__(self, backend: Backend, period: float, clock: VirtualClock) -> None:
        self.backend = backend
        self.n = backend.n
        self.period = period
        self.clock = clock
        self.pid = None
        self.period_ns = round(period * 1e9)
        self.start_ns = clock.now_ns() + IDLE_OFFSET_NS
        self.next_tick = (clock.now_ns() - self.start_ns) // self.period_ns  # the last one
        self.enabled = self.started = False
        self.commands: dict[int, np.ndarray] = {}
        self.u = np.zeros(self.n)
        self.command_seq = -1
        self.latest: DeviceReading | None = None
        self.last_read_seq: int | None = None

    def _tick_at(self, now: int) -> int:
        """The first device tick at or after ``now`` [ns] (as the server re-phases)."""
        return -((self.start_ns - now) // self.period_ns)

    def _command_for(self, tick: int) -> tuple[np.ndarray | None, Status]:
        if not self.enabled:
            self.commands.clear()
            return None, Status(0)
        due = [seq for seq in self.commands if seq <= tick]
        if due:
            newest = max(due)
            self.u, self.command_seq = self.commands[newest], newest
            for seq in due:
                del self.commands[seq]
        return self.u, Status.COMMAND_LATE if self.command_seq != tick else Status(0)

    def _run_due(self) -> None:
        """Run every device tick whose time has come (the plant held ones at once)."""
        now = self.clock.now_ns()
        due = (now - self.start_ns) // self.period_ns
        frozen_until = -1 if self.started else due
        if self.next_tick < min(due, frozen_until):  # held ticks change nothing but the seq
            self.next_tick = min(due, frozen_until)
        while self.next_tick <= due:
            self._device_tick(self.next_tick, now)
            self.next_tick += 1

    def _device_tick(self, tick: int, now: int) -> None:
        frozen = tick < 0 or not self.started
        t = tick * self.period_ns * 1e-9
        u, status = self._command_for(tick)
        stamp, counts, valid, tau, truth, fault = self.backend.sample(tick, t, frozen)
        status |= sample_status(self.enabled, frozen, fault)
        q, stamp = counts * self.backend.lsb, round(stamp * 1e9) * 1e-9  # as the link decodes
        reading = (tick, stamp, q, valid, status, True, now, tau, truth, self.command_seq)
        self.latest = DeviceReading(*reading)
        self.backend.actuate(t, (tick + 1) * self.period_ns * 1e-9, u, frozen)

    def read(self, wait_until_ns: int | None = None) -> DeviceReading:
        """The newest sample due by now (fresh when not read before)."""
        self._run_due()
        reading = self.latest
        fresh = reading.seq != self.last_read_seq
        self.last_read_seq = reading.seq
        return reading if fresh else reading._replace(fresh=False)

    def write(self, tick: int, u: np.ndarray) -> None:
        """The command for loop tick ``tick`` (applied from device tick ``tick`` on)."""
        self._run_due()
        if self.enabled:
            self.commands[int(tick)] = np.array(u, dtype=float)

    def enable(self, start_ns: int, timeout: float = 1.0) -> None:
        """Enable with device tick 0 at ``start_ns`` (the backend reset, as at ENABLE)."""
        self._run_due()
        self.start_ns = int(start_ns)
        self.enabled = self.started = True
        self.commands.clear()
        self.command_seq = -1
        self.next_tick = self._tick_at(self.clock.now_ns())
        self.backend.reset()

    def disable(self, tick: int, timeout: float = 0.1) -> bool:
        """Disable the actuators (confirmed at once)."""
        self._run_due()
        self.enabled = False
        return True

    def close(self) -> None:
        """Disable and release the backend."""
        self.enabled = False
        self.backend.close()
