"""The device side of the protocol: a clocked server around a backend (simulator or SDK).

A :class:`DeviceServer` runs in the device's own process. It ticks at absolute deadlines
t₀ + j T on the shared clock (:mod:`realtime.clock`); at device tick j it

1. takes the newest COMMAND whose seq is ≤ j — the loop's command for tick j, sent during
   the previous tick — or, if that command has not arrived, holds the previous one and
   flags ``COMMAND_LATE``;
2. sends the SAMPLE of tick j at once (:meth:`Backend.sample`: the encoder counts, the
   applied effort, for a simulator the true state, the seq of the command it applies
   from now on, so the loop knows what acted over [t_j, t_j+1], and its own time stamps:
   when its step over [t_j−1, t_j] ended and when it sent the sample); then
3. hands the command to :meth:`Backend.actuate` for the interval [t_j, t_j+1] (a simulator
   integrates its plant over it; the SDK bridge writes the torques); then
4. offers the backend to take the sample of tick j + 1 now, in the idle time before its
   deadline (:meth:`Backend.prepare_sample`): a simulator's depends only on the state at
   t_j+1, known once the step ended, so at the deadline only the command, the encoding
   and the send are left; the SDK bridge reads the hardware at the deadline. A prepared
   sample is sent only for exactly its tick (an ENABLE or an overrun in between: the
   backend discards it and samples at the deadline, its measurement numbers unchanged).

Between ticks the server sleeps on the timer, not in its socket (so that the loop's write
wakes no one), handles the messages that came once awake, and spins the last ``spin_ns``
to the deadline, where it drains the socket once more.

So a command computed from the sample of tick j − 1 acts from tick j on: the loop's own
read–compute–write cycle is one tick of real delay. Before ENABLE the ticks run on a
free phase (negative device times, the plant held: ``FROZEN``); ENABLE re-phases them onto
the loop's t₀. A DISABLE command, a CLOSE, the loop's socket going away or the parent
process dying (its stdin closes) disable the actuators; no COMMAND for
``command_timeout`` disables them too (``COMMAND_TIMEOUT``): the device's own watchdog,
as actuator firmware has. When the process falls a whole tick or more behind its schedule
(it stalled), the backend is carried over the missed interval with the held command in one
call and the sample says ``OVERRUN``.

Standard library and NumPy only (the SDK bridge runs it in its own environment).
"""

from __future__ import annotations

import os
import select
import sys
import time
from typing import Protocol

import numpy as np

from realtime.clock import SPIN_NS, PausedGc, now_ns, set_timer_slack
from realtime.protocol import (
    MAX_DATAGRAM,
    Close,
    Codec,
    Command,
    Enable,
    Mode,
    ProtocolError,
    Status,
    local_socket,
)

#: Device time of tick 0 before the loop's ENABLE: far in the future, so ticks run at
#: negative device times on a free phase [ns after start-up].
IDLE_OFFSET_NS = 3_600_000_000_000


class Backend(Protocol):
    """What a :class:`DeviceServer` drives: the plant (simulated) or the hardware (SDK).

    Attributes:
        n: Number of joints.
        lsb: Resolution of each joint's counts, shape (n,) [m or rad per count].
    """

    n: int
    lsb: np.ndarray

    def reset(self) -> None:
        """ENABLE arrived: the device's time starts again (tick 0 at the loop's t₀)."""

    def sample(self, tick: int, t: float, frozen: bool):
        """The sample of tick ``tick`` at device time ``t`` [s].

        Returns:
            (stamp [s], counts (n,) int, valid (n,) bool, effort applied (n,), true state
            (2n,) or NaN, fault flag).
        """

    def prepare_sample(self, tick: int, t: float, frozen: bool) -> bool:
        """Take the sample of ``tick`` at device time ``t`` [s] now, before its deadline.

        :meth:`sample` then returns it for the same (tick, t, frozen) if neither
        :meth:`actuate` nor :meth:`reset` came in between; otherwise the backend discards
        it as if never taken (a simulator's noise and delay line unchanged) and samples
        then. A backend that must read its sensors at the deadline does nothing.

        Returns:
            Whether the sample of ``tick`` is prepared.
        """

    def actuate(self, t0: float, t1: float, u: np.ndarray | None, frozen: bool) -> None:
        """Apply ``u`` (n,) over [t0, t1] [s]; None: actuators disabled; frozen: hold the plant."""

    def close(self) -> None:
        """Release the hardware (or nothing)."""


#: No status bit.
NO_STATUS = Status(0)

#: :func:`sample_status` of each (enabled, frozen, fault), made once (an or of two
#: ``IntFlag`` members costs ≈ 0.7 µs, at the deadline).
SAMPLE_STATUS = {
    (enabled, frozen, fault): Status(
        enabled * Status.ENABLED | frozen * Status.FROZEN | fault * Status.FAULT
    )
    for enabled in (False, True)
    for frozen in (False, True)
    for fault in (False, True)
}


def sample_status(enabled: bool, frozen: bool, fault: bool) -> Status:
    """A sample's state bits: ENABLED, FROZEN (the plant held), FAULT (the backend's flag)."""
    return SAMPLE_STATUS[bool(enabled), bool(frozen), bool(fault)]


class DeviceServer:
    """The clocked device loop of the module docstring.

    Args:
        backend: The simulator or the SDK bridge.
        loop_port: UDP port of the loop on 127.0.0.1.
        period_ns: Tick period [ns] (ENABLE may change it).
        command_timeout_ns: Disable after this long without a command [ns].
        spin_ns: Busy wait before each tick [ns].
        watch_stdin: Treat the end of stdin as the parent's death.
    """

    def __init__(
        self,
        backend: Backend,
        loop_port: int,
        period_ns: int,
        command_timeout_ns: int = 50_000_000,
        spin_ns: int = SPIN_NS,
        watch_stdin: bool = True,
    ) -> None:
        self.backend = backend
        self.codec = Codec(backend.n)
        self.sock = local_socket()
        self.sock.connect(("127.0.0.1", int(loop_port)))
        self.period_ns = int(period_ns)
        self.command_timeout_ns = int(command_timeout_ns)
        self.spin_ns = int(spin_ns)
        self.stdin = sys.stdin.buffer if watch_stdin else None
        self.start_ns = now_ns() + IDLE_OFFSET_NS
        self.enabled = False
        self.started = False
        self.sticky = Status(0)
        self.commands: list[Command] = []
        self.u = np.zeros(backend.n)
        self.command_seq = -1
        self.last_command_ns = 0
        self.running = True
        self.overruns = 0
        self.late_commands = 0
        self.stepped_ns = 0  # when the last backend step ended (shared clock)

    # -------------------------------------------------------------- messages
    def handle(self, data: bytes) -> None:
        """One datagram from the loop."""
        try:
            message = self.codec.decode(data)
        except ProtocolError:
            return  # not ours: ignore (only the loop's socket can reach us anyway)
        if isinstance(message, Command):
            if message.mode is Mode.DISABLE:
                self.enabled = False
            else:
                self.commands.append(message)
                self.last_command_ns = now_ns()
        elif isinstance(message, Enable):
            self.start_ns = int(message.start_ns)
            self.period_ns = int(message.period_ns)
            self.enabled = True
            self.started = True
            self.sticky = Status(0)
            self.commands.clear()
            self.command_seq = -1
            self.last_command_ns = max(self.start_ns, now_ns())  # the first is due at tick 0
            self.backend.reset()
        elif isinstance(message, Close):
            self.running = False

    def drain(self) -> None:
        """Handle every datagram waiting on the socket."""
        while True:
            try:
                data = self.sock.recv(MAX_DATAGRAM)
            except BlockingIOError:
                return
            except ConnectionRefusedError:  # the loop's socket is gone
                self.running = False
                return
            self.handle(data)

    def wait(self, deadline_ns: int) -> None:
        """Sleep until ``spin_ns`` before ``deadline_ns``, take the messages, spin to it.

        The sleep watches the parent's stdin only, not the socket: a datagram to a process
        asleep in the socket has the sender wake it — the loop's write then costs twice as
        much (≈ 15 against 7 µs p50 on loopback between two CPUs of a VM), on its deadline's
        path. The messages that came are handled once awake, before the spin; the server
        drains again at the deadline for a command sent in the spin.
        """
        stdin = [self.stdin] if self.stdin is not None else None
        while self.running:
            remaining = deadline_ns - now_ns() - self.spin_ns
            if remaining <= 0:
                break
            if stdin is None:
                time.sleep(remaining * 1e-9)
                break
            if select.select(stdin, [], [], remaining * 1e-9)[0] and not os.read(
                self.stdin.fileno(), 4096
            ):
                self.running = False  # the parent closed our stdin: it is gone
        self.drain()
        while now_ns() < deadline_ns:
            pass

    def command_for(self, tick: int) -> tuple[np.ndarray | None, Status]:
        """The effort for ``tick`` (None: disabled) and the status bits it implies."""
        status = NO_STATUS
        since = max(self.last_command_ns, self.start_ns)  # commands are due from tick 0
        if self.enabled and now_ns() - since > self.command_timeout_ns:
            self.enabled = False
            self.sticky |= Status.COMMAND_TIMEOUT
        if not self.enabled:
            self.commands.clear()
            return None, status
        due = [c for c in self.commands if c.seq <= tick]
        if due:
            newest = max(due, key=lambda c: c.seq)
            self.u, self.command_seq = newest.u, newest.seq
            self.commands = [c for c in self.commands if c.seq > tick]
        if self.command_seq != tick:
            status = Status.COMMAND_LATE
            self.late_commands += tick >= 0
        return self.u, status

    # -------------------------------------------------------------------- loop
    def serve(self) -> int:
        """Run until CLOSE, the loop's socket closing or the parent dying; returns 0 or 1.

        The heap is frozen first (:class:`realtime.clock.PausedGc` without disabling): a
        full collection of the imported modules' ≈ 60 000 objects takes 20–50 ms on a
        2-core VM, beyond the loop's 20 ms watchdog, and CPython 3.11 runs one after ten
        middle collections once the objects promoted since the last full one exceed a
        quarter of it — the backend's per-tick reference cycles (scipy's integrator) bring
        a middle collection every ≈ 0.6 s, so that was ≈ 4.5 s into every run. Frozen,
        the young generations still collect the cycles, and a full collection sees only
        what was made after the freeze.
        """
        with PausedGc(disable=False):
            return self._serve()

    def _serve(self) -> int:
        set_timer_slack()
        P = self.period_ns
        tick = -((self.start_ns - now_ns()) // P)
        last = None
        self.hello()
        try:
            while self.running:
                start = self.start_ns
                deadline = start + tick * self.period_ns
                if now_ns() < deadline:  # the coming tick's sample, in the idle time
                    self.backend.prepare_sample(tick, tick * P * 1e-9, tick < 0 or not self.started)
                self.wait(deadline)
                self.drain()
                if self.start_ns != start or self.period_ns != P:  # ENABLE re-phased us
                    P = self.period_ns  # (also one handled at the deadline: not an overrun)
                    tick = -((self.start_ns - now_ns()) // P)
                    continue
                overrun = 0
                behind = (now_ns() - (self.start_ns + tick * P)) // P
                if behind >= 1:  # stalled: carry the plant over the missed ticks at once
                    u, _ = self.command_for(tick)
                    self.backend.actuate(
                        tick * P * 1e-9, (tick + behind) * P * 1e-9, u, tick < 0 or not self.started
                    )
                    self.stepped_ns = now_ns()
                    tick += behind
                    overrun = int(Status.OVERRUN)
                    self.overruns += 1
                frozen = tick < 0 or not self.started
                t = tick * P * 1e-9
                u, command_status = self.command_for(tick)  # its seq goes with the sample
                stamp, counts, valid, tau, truth, fault = self.backend.sample(tick, t, frozen)
                state = sample_status(self.enabled, frozen, fault)
                status = overrun | int(command_status) | int(self.sticky) | int(state)  # (ints)
                last = (tick, round(stamp * 1e9), valid, counts, tau, truth)
                self.send(tick, round(stamp * 1e9), status, valid, counts, tau, truth)
                self.backend.actuate(t, (tick + 1) * P * 1e-9, u, frozen)
                self.stepped_ns = now_ns()
                tick += 1
        finally:
            self.enabled = False
            try:
                self.backend.actuate(0.0, 0.0, None, True)  # actuators off before we go
                if last is not None:
                    tick, stamp, valid, counts, tau, truth = last
                    status = self.sticky | Status.CLOSING
                    self.send(tick, stamp, status, valid, counts, tau, truth)
            finally:
                self.backend.close()
                self.sock.close()
        return 0

    def send(self, tick, stamp_ns, status, valid, counts, tau, truth) -> None:
        """Send one SAMPLE (a loop that went away ends the service)."""
        data = self.codec.sample(
            tick, stamp_ns, status, valid, self.command_seq, counts, tau, truth,
            self.stepped_ns, now_ns(),
        )  # fmt: skip
        try:
            self.sock.send(data)
        except ConnectionRefusedError:
            self.running = False

    def hello(self) -> None:
        """Greet the loop (n, period, resolution, pid)."""
        self.sock.send(self.codec.hello(self.period_ns, self.backend.lsb, os.getpid()))
