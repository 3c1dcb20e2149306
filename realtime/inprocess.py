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
compared tick by tick with :func:`rbc.simulation.simulate` (``tests/rbc/test_tick.py``).

**Stalls.** :class:`VirtualClock` can stall the loop (``loop_stalls``: a wake-up due at or
after a time comes that much later — a host stall), and :class:`VirtualDevice` the device
(``stalls``: :class:`realtime.sim_device.DeviceStall` — as the device process, it sends
nothing from the stall's time until its end, then sends the sample it owed, carries the
plant over the ticks it missed with the held command at once and flags ``OVERRUN``, as
:class:`realtime.device_server.DeviceServer` does). A read with a deadline and no fresh
sample waits on the clock until the deadline, as :class:`realtime.link.DeviceLink` does.
The samples carry the device's stamps (stepped, sent): the tick's time, or the stall's end.

Not modelled: the device's command timeout, and the protocol's encoding beyond the counts
(the true state and the effort are passed as is).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from realtime.causes import SampleStamps
from realtime.device_server import IDLE_OFFSET_NS, Backend, sample_status
from realtime.interface import DeviceReading
from realtime.protocol import Status

__all__ = ["VirtualClock", "VirtualDevice"]

NO_STATUS = Status(0)


class VirtualClock:
    """A clock that moves only when someone sleeps (:class:`realtime.loop.LoopClock`).

    Args:
        start_ns: The time at construction [ns].
        loop_stalls: (at [ns], length [ns]) pairs: the first wake-up due at or after
            ``at`` comes ``length`` late (a host stall of the loop's process).
    """

    def __init__(
        self, start_ns: int = 1_000_000_000, loop_stalls: Sequence[tuple[int, int]] = ()
    ) -> None:
        self.t = int(start_ns)
        self.loop_stalls = sorted((int(a), int(b)) for a, b in loop_stalls)

    def now_ns(self) -> int:
        """The virtual time [ns]."""
        return self.t

    def sleep_until(self, deadline_ns: int, spin_ns: int = 0) -> int:
        """Jump to ``deadline_ns`` (if it is ahead, plus a due stall); returns the time [ns]."""
        deadline_ns = int(deadline_ns)
        if self.loop_stalls and deadline_ns >= self.loop_stalls[0][0]:
            deadline_ns += self.loop_stalls.pop(0)[1]
        self.t = max(self.t, deadline_ns)
        return self.t

    def wait_until(self, deadline_ns: int) -> None:
        """Let time pass just past ``deadline_ns`` (a wait on a socket that timed out)."""
        self.t = max(self.t, int(deadline_ns) + 1)


class VirtualDevice:
    """A :class:`realtime.interface.DeviceInterface` ticking ``backend`` on ``clock``.

    Args:
        backend: The device's backend (e.g. :class:`realtime.sim_device.SimulatedBackend`).
        period: Device tick period [s].
        clock: The clock the loop runs on (a :class:`VirtualClock`).
        stalls: Device stalls (:class:`realtime.sim_device.DeviceStall`, device time [s]).

    Attributes:
        n: Number of joints.
        period: Tick period [s].
        pid: None (no process).
    """

    def __init__(
        self, backend: Backend, period: float, clock: VirtualClock, stalls: Sequence = ()
    ) -> None:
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
        self.stalls = sorted(stalls, key=lambda s: s.time)
        self.pending_stalls: list = []
        self.stamps = SampleStamps()
        self.overruns = 0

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
            tick = self.next_tick
            stall = self.pending_stalls[0] if self.pending_stalls else None
            if stall is not None and tick * self.period_ns >= round(stall.time * 1e9):
                resume = self.start_ns + round((stall.time + stall.duration) * 1e9)
                if now < resume:
                    return  # hung: nothing is sent until the stall's end
                self.pending_stalls.pop(0)
                self._device_tick(tick, now, resume)  # the sample it owed, sent late
                self._catch_up(tick + 1, resume)
                continue
            self._device_tick(tick, now)
            self.next_tick += 1

    def _catch_up(self, tick: int, now: int) -> None:
        """After a stall: carry the plant over the ticks missed since ``tick`` in one step."""
        P = self.period_ns
        behind = (now - (self.start_ns + tick * P)) // P
        if behind < 1:
            self.next_tick = tick
            return
        u, _ = self._command_for(tick)
        self.backend.actuate(tick * P * 1e-9, (tick + behind) * P * 1e-9, u, False)
        self.next_tick = tick + behind
        self.overruns += 1
        self._device_tick(self.next_tick, now, now, Status.OVERRUN, stepped=now)
        self.next_tick += 1

    def _device_tick(self, tick, now, sent=None, extra=NO_STATUS, stepped=None) -> None:
        """Device tick ``tick``: sent at its time or ``sent``, stepped by then or ``stepped``."""
        frozen = tick < 0 or not self.started
        t = tick * self.period_ns * 1e-9
        u, status = self._command_for(tick)
        stamp, counts, valid, tau, truth, fault = self.backend.sample(tick, t, frozen)
        status |= sample_status(self.enabled, frozen, fault) | extra
        q, stamp = counts * self.backend.lsb, round(stamp * 1e9) * 1e-9  # as the link decodes
        scheduled = self.start_ns + tick * self.period_ns
        sent = scheduled if sent is None else sent
        stepped = scheduled if stepped is None else stepped
        reading = (tick, stamp, q, valid, status, True, max(now, sent), tau, truth)
        self.latest = DeviceReading(*reading, self.command_seq, stepped, sent)
        self.stamps.add(tick, stepped, sent, max(now, sent))
        self.backend.actuate(t, (tick + 1) * self.period_ns * 1e-9, u, frozen)

    def stamps_of(self, seq: int) -> tuple[int, int, int] | None:
        """The device's (stepped, sent, received) [ns] of sample ``seq``, or None."""
        self._run_due()
        return self.stamps.of(seq)

    def read(self, wait_until_ns: int | None = None, *, spin: bool = False) -> DeviceReading:
        """The newest sample due by now (fresh when not read before).

        With ``wait_until_ns`` and no fresh sample, time passes until then (a socket's wait;
        ``spin`` is the same on the virtual clock).
        """
        self._run_due()
        stale = self.latest is None or self.latest.seq == self.last_read_seq
        if wait_until_ns is not None and stale:
            self.clock.wait_until(wait_until_ns)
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
        self.pending_stalls = list(self.stalls)
        self.stamps.clear()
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
