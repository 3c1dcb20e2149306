"""The loop's end of the protocol: a :class:`DeviceInterface` over UDP on 127.0.0.1.

:meth:`DeviceLink.start` starts a device program (the simulated device or the SDK bridge)
as a child process with the loop's port on its command line and an optional payload on
its stdin, and waits for its HELLO. The child's stdin stays open: when this process dies,
the device sees the end of its stdin and disables itself. The link then

* reads: drains the socket and keeps the newest SAMPLE (a late datagram never overwrites a
  newer one); with a deadline it waits on the socket for a fresh sample until then; the
  device's stamps of every sample that came are kept by seq (:meth:`DeviceLink.stamps_of`,
  for the cause of a late tick: :mod:`realtime.causes`);
  positions are counts × the resolution the device model gives (checked against the
  device's HELLO);
* writes a COMMAND per loop tick, ENABLE with tick 0's wall-clock time, DISABLE commands
  until the device's samples confirm it, and CLOSE.

A refused datagram (the device's socket is gone) or an exited process raises
:class:`rbc.exceptions.DeviceLostError`.
"""

from __future__ import annotations

import os
import select
import subprocess
import sys
import tempfile
from collections.abc import Sequence

import numpy as np

from rbc.exceptions import DeviceLostError, DeviceStartError
from realtime.causes import SampleStamps
from realtime.clock import keep_off_cpu, now_ns
from realtime.interface import DeviceReading
from realtime.protocol import (
    HOST,
    MAX_DATAGRAM,
    Codec,
    Hello,
    Mode,
    ProtocolError,
    Sample,
    Status,
    local_socket,
    peek_joints,
)

#: Environment of device processes: one BLAS thread (they share the machine with the loop).
CHILD_ENV = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def _tail(stderr) -> str:
    stderr.seek(0)
    text = stderr.read().decode("utf-8", "replace").strip()
    return text.splitlines()[-1] if text else "no message"


class DeviceLink:
    """A running device program and the socket to it (see the module docstring).

    Use :meth:`start`; the constructor takes an already greeted socket.

    Args:
        sock: UDP socket connected to the device.
        hello: The device's greeting.
        period: Tick period [s].
        process: The device's process (None if someone else runs it).
        stderr: File receiving the process's stderr.
        name: Label for messages.

    Attributes:
        n: Number of joints.
        lsb: Resolution of the counts, shape (n,) [m or rad].
        pid: The device's process id (from its HELLO).
        last: The newest reading so far, or None.
        stamps: The device's stamps of the samples received (:class:`SampleStamps`).
    """

    def __init__(
        self, sock, hello: Hello, period: float, process=None, stderr=None, name: str = "device"
    ) -> None:
        self.sock = sock
        self.n = hello.n
        self.codec = Codec(hello.n)
        self.lsb = np.asarray(hello.lsb, dtype=float)
        self.pid = hello.pid
        self.period = float(period)
        self.process = process
        self.stderr = stderr
        self.name = name
        self.last: DeviceReading | None = None
        self.closed = False
        self.stamps = SampleStamps()
        self.pending: tuple[Sample, int] | None = None  # drained, not yet read
        # after a datagram, whether another is queued: a poll, not a receive that raises
        self.poller = select.poll()
        self.poller.register(sock, select.POLLIN)

    # ------------------------------------------------------------------ start
    @classmethod
    def start(
        cls,
        argv: Sequence[str],
        lsb: np.ndarray,
        period: float,
        *,
        payload: bytes | None = None,
        timeout: float = 60.0,
        name: str = "device",
        env: dict[str, str] | None = None,
    ) -> DeviceLink:
        """Start the device program ``argv`` (``--port P`` is appended) and wait for HELLO.

        Args:
            argv: Command line of the device program.
            lsb: The resolution the loop's device model expects per joint, shape (n,).
            period: Tick period [s].
            payload: Bytes written to the program's stdin (8-byte length first).
            timeout: Longest wait for HELLO [s] (imports take seconds on a busy machine).
            name: Label for messages.
            env: Extra environment variables of the program.

        Raises:
            DeviceStartError: The program exited or did not greet in time, or its joint
                count or resolution differ from the device model's.
        """
        lsb = np.asarray(lsb, dtype=float)
        sock = local_socket()
        port = sock.getsockname()[1]
        stderr = tempfile.TemporaryFile()
        process = subprocess.Popen(
            [*argv, "--port", str(port)],
            stdin=subprocess.PIPE,
            stdout=subprocess.DEVNULL,
            stderr=stderr,
            env={**os.environ, **CHILD_ENV, **(env or {})},
        )
        try:
            if payload is not None:
                process.stdin.write(len(payload).to_bytes(8, "little") + payload)
            process.stdin.flush()
            hello, address = cls._await_hello(sock, process, stderr, timeout, name)
        except BaseException:
            cls._stop(process)
            sock.close()
            stderr.close()
            raise
        if hello.n != lsb.size or not np.allclose(hello.lsb, lsb, rtol=1e-12, atol=0.0):
            cls._stop(process)
            sock.close()
            stderr.close()
            raise DeviceStartError(
                f"{name}: the device reports {hello.n} joints at resolution "
                f"{hello.lsb.tolist()}, the device model {lsb.size} at {lsb.tolist()}"
            )
        sock.connect(address)
        return cls(sock, hello, period, process, stderr, name)

    @staticmethod
    def _await_hello(sock, process, stderr, timeout: float, name: str):
        deadline = now_ns() + int(timeout * 1e9)
        while True:
            remaining = (deadline - now_ns()) * 1e-9
            if process.poll() is not None:
                raise DeviceStartError(
                    f"{name} exited with status {process.returncode} before greeting: "
                    f"{_tail(stderr)}"
                )
            if remaining <= 0:
                raise DeviceStartError(f"{name} did not greet within {timeout:g} s")
            readable, _, _ = select.select([sock], [], [], min(remaining, 0.1))
            if not readable:
                continue
            data, address = sock.recvfrom(MAX_DATAGRAM)
            if address[0] != HOST:
                continue
            try:
                message = Codec(peek_joints(data)).decode(data)
            except ProtocolError:
                continue
            if isinstance(message, Hello):
                return message, address

    # --------------------------------------------------------------- messages
    def _lost(self, why: str) -> DeviceLostError:
        status = None if self.process is None else self.process.poll()
        if status is not None:
            why = f"its process exited with status {status}"
        return DeviceLostError(f"{self.name} lost: {why}")

    def _drain(self) -> tuple[Sample, int] | None:
        """The newest SAMPLE that came (newer than the last read) and when, or None."""
        newest, self.pending = self.pending, None
        last_seq = -(2**62) if self.last is None else self.last.seq
        stamps, recv, decode = self.stamps, self.sock.recv, self.codec.decode
        poll = self.poller.poll
        while True:
            try:
                data = recv(MAX_DATAGRAM)
            except BlockingIOError:
                return newest
            except ConnectionRefusedError:
                raise self._lost("its socket is closed") from None
            try:
                message = decode(data)
            except ProtocolError:
                message = None
            if isinstance(message, Sample):
                received = now_ns()
                stamps.add(message.seq, message.stepped_ns, message.sent_ns, received)
                if message.seq > last_seq and (newest is None or message.seq > newest[0].seq):
                    newest = (message, received)
            if not poll(0):  # nothing more queued (an error would show: receive it)
                return newest

    def stamps_of(self, seq: int) -> tuple[int, int, int] | None:
        """The device's (stepped, sent, received) [ns] of sample ``seq``, or None if not come.

        Takes what has come on the socket first, without reading it (the next
        :meth:`read` returns it).
        """
        self.pending = self._drain()
        return self.stamps.of(seq)

    def read(self, wait_until_ns: int | None = None, *, spin: bool = False) -> DeviceReading:
        """The newest sample; waits until ``wait_until_ns`` [ns] for a fresh one.

        Waits in ``select`` or, with ``spin``, by polling the socket. Returns the previous
        reading with ``fresh=False`` if none came.

        Raises:
            DeviceLostError: The process exited or the socket was refused.
        """
        sample = self._drain()
        while sample is None and wait_until_ns is not None:
            remaining = wait_until_ns - now_ns()
            if remaining <= 0:
                break
            if spin:
                sample = self._drain()
                continue
            readable, _, _ = select.select([self.sock], [], [], remaining * 1e-9)
            if readable:
                sample = self._drain()
        if sample is None:
            if self.process is not None and self.process.poll() is not None:
                raise self._lost("")
            if self.last is None:
                raise self._lost("no sample yet")
            return self.last._replace(fresh=False)
        sample, received = sample
        seq, t_ns, status, valid, command_seq, counts, tau, truth, stepped, sent = sample
        reading = DeviceReading(
            seq, t_ns * 1e-9, counts * self.lsb, valid, status, True, received, tau, truth,
            command_seq, stepped, sent,
        )  # fmt: skip
        self.last = reading
        return reading

    def _send(self, data: bytes) -> None:
        try:
            self.sock.send(data)
        except ConnectionRefusedError:
            raise self._lost("its socket is closed") from None

    def write(self, tick: int, u: np.ndarray) -> None:
        """Send the efforts ``u`` (n,) [N or N m] for loop tick ``tick``."""
        self._send(self.codec.command(tick, Mode.TORQUE, u))

    def enable(self, start_ns: int, timeout: float = 1.0) -> None:
        """Send ENABLE (tick 0 at ``start_ns``) and wait for an ENABLED sample.

        Raises:
            DeviceStartError: No ENABLED sample within ``timeout`` [s].
            DeviceLostError: The device went away.
        """
        self.stamps.clear()  # the device's ticks start again at 0
        self._send(self.codec.enable(start_ns, round(self.period * 1e9)))
        deadline = now_ns() + int(timeout * 1e9)
        while now_ns() < deadline:
            reading = self.read(min(deadline, now_ns() + 10_000_000))
            if reading.fresh and reading.status & Status.ENABLED:
                return
        raise DeviceStartError(f"{self.name} did not confirm ENABLE within {timeout:g} s")

    def disable(self, tick: int, timeout: float = 0.1) -> bool:
        """Send DISABLE until a sample confirms it; True if confirmed within ``timeout`` [s]."""
        deadline = now_ns() + int(timeout * 1e9)
        zeros = np.zeros(self.n)
        try:
            while True:
                self._send(self.codec.command(tick, Mode.DISABLE, zeros))
                reading = self.read(min(deadline, now_ns() + int(2 * self.period * 1e9)))
                if reading.fresh and not reading.status & Status.ENABLED:
                    return True
                if now_ns() >= deadline:
                    return False
        except DeviceLostError:
            return False

    def avoid_cpu(self, cpu: int | None) -> set[int] | None:
        """Keep the device's process off CPU ``cpu`` — the loop's — unless pinned there.

        :func:`realtime.clock.keep_off_cpu`: a device given its own CPU keeps it; one
        given none leaves the loop's. Returns its CPUs now, or None if unchanged.
        """
        return None if self.process is None else keep_off_cpu(self.process.pid, cpu)

    @property
    def alive(self) -> bool:
        """Whether the device's process still runs (True when not ours)."""
        return self.process is None or self.process.poll() is None

    def close(self) -> None:
        """Disable, ask the device to close, stop its process and release the socket."""
        if self.closed:
            return
        self.closed = True
        try:
            self.sock.send(self.codec.close())
        except OSError:
            pass
        if self.process is not None:
            self._stop(self.process, grace=2.0)
        self.sock.close()
        if self.stderr is not None:
            self.stderr.close()

    @property
    def stderr_tail(self) -> str:
        """The last line the device wrote to stderr."""
        return "" if self.stderr is None or self.stderr.closed else _tail(self.stderr)

    @staticmethod
    def _stop(process, grace: float = 0.5) -> None:
        if process.stdin is not None and not process.stdin.closed:
            try:
                process.stdin.close()
            except OSError:
                pass
        try:
            process.wait(timeout=grace)
        except subprocess.TimeoutExpired:
            process.terminate()
            try:
                process.wait(timeout=2.0)
            except subprocess.TimeoutExpired:
                process.kill()
                process.wait()


def python_module(module: str, python: str | None = None) -> list[str]:
    """The command line running ``python -m module`` (this interpreter by default)."""
    return [python or sys.executable, "-m", module]
