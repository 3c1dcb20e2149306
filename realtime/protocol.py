"""The local wire protocol between the real-time loop and a device process.

Both ends run on one machine and talk over UDP datagrams on 127.0.0.1 only (a datagram per
message, no framing, no head-of-line blocking: a late message never delays a newer one).
Every message is one fixed little-endian struct; the header is the same for all:

=========  ======================================================================
field      meaning
=========  ======================================================================
magic      ``b"RBRT"``
version    :data:`VERSION`
kind       :class:`Kind`
n          number of joints
seq        HELLO: 0; SAMPLE: the device tick j; COMMAND: the loop tick k it is for
=========  ======================================================================

Bodies (``n`` joints):

* HELLO (device → loop, on start): period [ns], the resolution of each joint's counts
  (``lsb``, [m or rad] per count, float64 × n), the device's process id.
* SAMPLE (device → loop, once per device tick): the sample's device time [ns] (negative
  before the start), :class:`Status` bits, a bit mask of valid joints, the seq of the
  command applied at this tick, the encoder counts (int64 × n: position = counts × lsb),
  the effort acting at the sample's instant [N or N m] (float64 × n) and, from a
  simulated device only, the true state (q, q̇) (float64 × 2n; NaN from a real device),
  then the device's own time stamps on the shared clock [ns]: when it finished its step
  over the previous tick (``stepped_ns``; 0 if it does not say) and when it sent this
  sample (``sent_ns``) — so a late sample says whether the device was late.
* COMMAND (loop → device, once per loop tick): :class:`Mode` and the efforts (float64 × n).
* ENABLE (loop → device): the wall-clock time of device tick 0 (``CLOCK_MONOTONIC`` [ns],
  which both ends share) and the period [ns]; the device re-phases its ticks onto it.
* CLOSE (loop → device): stop and exit.

This module needs the standard library and NumPy only (any version): the Open Source Leg
SDK's bridge imports it from an environment with NumPy < 2 and without the rest of the
framework, so its errors are its own :class:`ProtocolError`.
"""

from __future__ import annotations

import enum
import socket
import struct
from typing import NamedTuple

import numpy as np

#: First bytes of every message.
MAGIC = b"RBRT"

#: Protocol version; a message of another version is refused.
VERSION = 2

#: The only interface either end binds or sends to.
HOST = "127.0.0.1"

#: Resolution of the counts of a joint without encoder quantisation [m or rad per count].
PROTOCOL_LSB = 2.0**-40

#: Largest datagram read [bytes] (far above any message for n ≤ 64).
MAX_DATAGRAM = 8192

_HEADER = "<4sBBHq"


class ProtocolError(ValueError):
    """A datagram that is not a message of this protocol (wrong magic, version, size)."""


class Kind(enum.IntEnum):
    """Message kinds."""

    HELLO = 1
    SAMPLE = 2
    COMMAND = 3
    ENABLE = 4
    CLOSE = 5


class Mode(enum.IntEnum):
    """What a COMMAND asks: apply the efforts, or disable the actuators (zero effort)."""

    TORQUE = 0
    DISABLE = 1


class Status(enum.IntFlag):
    """Status bits of a SAMPLE.

    Attributes:
        ENABLED: The actuators apply the loop's commands.
        FROZEN: The plant is held at its initial state (before tick 0 of a simulated device).
        COMMAND_LATE: No command for this tick had arrived: the previous one was held.
        COMMAND_TIMEOUT: The device disabled itself: no command for its command timeout.
        OVERRUN: The device fell behind its own schedule (it stalled or was starved).
        FAULT: The device reports a hardware or backend fault.
        CLOSING: The device is shutting down; this is its last sample.
    """

    ENABLED = 1
    FROZEN = 2
    COMMAND_LATE = 4
    COMMAND_TIMEOUT = 8
    OVERRUN = 16
    FAULT = 32
    CLOSING = 64


class Hello(NamedTuple):
    """A device's greeting: ``n`` joints, period [ns], count resolution ``lsb`` (n,), pid."""

    n: int
    period_ns: int
    lsb: np.ndarray
    pid: int


class Sample(NamedTuple):
    """One device tick: see the module docstring; ``valid`` is a bool array (n,)."""

    seq: int
    t_ns: int
    status: Status
    valid: np.ndarray
    command_seq: int
    counts: np.ndarray
    tau: np.ndarray
    truth: np.ndarray
    stepped_ns: int = 0
    sent_ns: int = 0


class Command(NamedTuple):
    """The loop's command for tick ``seq``: a :class:`Mode` and efforts ``u`` (n,)."""

    seq: int
    mode: Mode
    u: np.ndarray


class Enable(NamedTuple):
    """Start: device tick 0 at ``start_ns`` (CLOCK_MONOTONIC), ticks ``period_ns`` apart."""

    start_ns: int
    period_ns: int


class Close(NamedTuple):
    """Stop and exit."""


class Codec:
    """Packs and unpacks the messages of a device with ``n`` joints.

    Args:
        n: Number of joints, 1 … 64.
    """

    def __init__(self, n: int) -> None:
        if not 1 <= int(n) <= 64:
            raise ProtocolError(f"a device has 1 to 64 joints, got {n}")
        self.n = n = int(n)
        self._hello = struct.Struct(f"{_HEADER}q{n}dq")
        self._sample = struct.Struct(f"{_HEADER}qIIq{n}q{n}d{2 * n}dqq")
        self._command = struct.Struct(f"{_HEADER}II{n}d")
        self._enable = struct.Struct(f"{_HEADER}qq")
        self._close = struct.Struct(_HEADER)
        self._sizes = {
            Kind.HELLO: self._hello.size,
            Kind.SAMPLE: self._sample.size,
            Kind.COMMAND: self._command.size,
            Kind.ENABLE: self._enable.size,
            Kind.CLOSE: self._close.size,
        }
        self._sample_head = (MAGIC, VERSION, int(Kind.SAMPLE), n)
        self._command_head = (MAGIC, VERSION, int(Kind.COMMAND), n)
        # Status(bits) and the valid flags of a bit mask, made once per distinct value
        self._status: dict[int, Status] = {}
        self._valid: dict[int, np.ndarray] = {}

    def _head(self, kind: Kind, seq: int) -> tuple:
        return (MAGIC, VERSION, int(kind), self.n, int(seq))

    def hello(self, period_ns: int, lsb: np.ndarray, pid: int) -> bytes:
        """A HELLO message."""
        return self._hello.pack(*self._head(Kind.HELLO, 0), int(period_ns), *map(float, lsb), pid)

    def sample(
        self,
        seq: int,
        t_ns: int,
        status: int,
        valid: np.ndarray,
        command_seq: int,
        counts: np.ndarray,
        tau: np.ndarray,
        truth: np.ndarray,
        stepped_ns: int = 0,
        sent_ns: int = 0,
    ) -> bytes:
        """A SAMPLE message (``valid`` bool (n,), ``counts`` int (n,), ``truth`` (2n,)).

        ``stepped_ns``, ``sent_ns``: the device's time stamps [ns] (the module docstring).
        """
        bits = 0
        for j, ok in enumerate(np.asarray(valid).tolist()):  # (Python scalars: one call)
            if ok:
                bits |= 1 << j
        return self._sample.pack(
            *self._head(Kind.SAMPLE, seq),
            int(t_ns),
            int(status),
            bits,
            int(command_seq),
            *np.asarray(counts).astype(np.int64, copy=False).tolist(),
            *np.asarray(tau, dtype=float).tolist(),
            *np.asarray(truth, dtype=float).tolist(),
            int(stepped_ns),
            int(sent_ns),
        )

    def command(self, seq: int, mode: Mode, u: np.ndarray) -> bytes:
        """A COMMAND message."""
        return self._command.pack(*self._command_head, int(seq), int(mode), 0, *map(float, u))

    def enable(self, start_ns: int, period_ns: int) -> bytes:
        """An ENABLE message."""
        return self._enable.pack(*self._head(Kind.ENABLE, 0), int(start_ns), int(period_ns))

    def close(self) -> bytes:
        """A CLOSE message."""
        return self._close.pack(*self._head(Kind.CLOSE, 0))

    def decode(self, data: bytes) -> Hello | Sample | Command | Enable | Close:
        """The message in one datagram.

        Raises:
            ProtocolError: Wrong magic, version, joint count, kind or size.
        """
        if len(data) < self._close.size:
            raise ProtocolError(f"datagram of {len(data)} bytes is shorter than a header")
        magic, version, kind, n, seq = self._close.unpack_from(data)
        if (magic, version, kind, n) == self._sample_head and len(data) == self._sample.size:
            return self._decode_sample(data, seq)
        if magic != MAGIC or version != VERSION:
            raise ProtocolError(f"not a version-{VERSION} message (magic {magic!r}, v{version})")
        if n != self.n:
            raise ProtocolError(f"message for {n} joints on a {self.n}-joint link")
        try:
            kind = Kind(kind)
        except ValueError:
            raise ProtocolError(f"unknown message kind {kind}") from None
        if len(data) != self._sizes[kind]:
            raise ProtocolError(
                f"{kind.name} message of {len(data)} bytes, expected {self._sizes[kind]}"
            )
        n = self.n
        if kind is Kind.COMMAND:
            fields = self._command.unpack(data)[5:]
            return Command(seq, Mode(fields[0]), np.array(fields[2:], dtype=float))
        if kind is Kind.HELLO:
            fields = self._hello.unpack(data)[5:]
            return Hello(n, fields[0], np.array(fields[1 : 1 + n], dtype=float), fields[-1])
        if kind is Kind.ENABLE:
            fields = self._enable.unpack(data)[5:]
            return Enable(*fields)
        return Close()

    def _decode_sample(self, data: bytes, seq: int) -> Sample:
        """A SAMPLE datagram (its header and size checked): two arrays made from its values."""
        n = self.n
        fields = self._sample.unpack(data)
        t_ns, status, bits, command_seq = fields[5:9]
        counts = np.array(fields[9 : 9 + n], dtype=np.int64)
        floats = np.array(fields[9 + n : 9 + 4 * n], dtype=float)  # tau, then the truth
        flags = self._status.get(status)
        if flags is None:
            flags = Status(status)
            if len(self._status) < 256:
                self._status[status] = flags
        valid = self._valid.get(bits)
        if valid is None:
            valid = np.array([bool(bits >> j & 1) for j in range(n)])
            if len(self._valid) < 256:  # the usual few masks; never a table of every one
                self._valid[bits] = valid.copy()
        else:
            valid = valid.copy()
        return Sample(
            seq, t_ns, flags, valid, command_seq, counts, floats[:n], floats[n:],
            fields[-2], fields[-1],
        )  # fmt: skip


def peek_joints(data: bytes) -> int:
    """The joint count in a datagram's header (to pick a :class:`Codec`).

    Raises:
        ProtocolError: Too short or not this protocol.
    """
    if len(data) < struct.calcsize(_HEADER):
        raise ProtocolError(f"datagram of {len(data)} bytes is shorter than a header")
    magic, version, _, n, _ = struct.unpack_from(_HEADER, data)
    if magic != MAGIC or version != VERSION:
        raise ProtocolError(f"not a version-{VERSION} message (magic {magic!r}, v{version})")
    return int(n)


def check_local(address: tuple[str, int]) -> tuple[str, int]:
    """``address`` if it is on 127.0.0.1 with a valid port; raises ProtocolError otherwise."""
    host, port = address
    if host != HOST:
        raise ProtocolError(f"devices talk on {HOST} only, not on {host!r}")
    if not 0 < int(port) < 65536:
        raise ProtocolError(f"port must be in 1..65535, got {port}")
    return host, int(port)


def local_socket() -> socket.socket:
    """A non-blocking UDP socket bound to an ephemeral port on 127.0.0.1."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind((HOST, 0))
    sock.setblocking(False)
    return sock


def encode_counts(q: np.ndarray, lsb: np.ndarray) -> np.ndarray:
    """Counts of positions ``q`` (n,) at resolution ``lsb`` (n,): round(q / lsb), int64."""
    return np.round(np.asarray(q, dtype=float) / lsb).astype(np.int64)
