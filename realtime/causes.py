"""Why a tick was late or missed its deadline: one cause per tick, from both ends' clocks.

Loop tick k is released at R = t₀ + (k − 1) T + φ T, is *late* when the device's sample of
tick k − 1 is not in hand by L = R + ``late_after`` T, and *misses* its deadline when its
command leaves after D = t₀ + k T (:mod:`realtime.loop`). Both processes stamp on the one
shared monotonic clock, and every SAMPLE carries the device's own stamps — when it finished
its step over the previous tick and when it sent the sample
(:mod:`realtime.protocol`) — so the cause of a late tick is a fact, not a guess:

=================  ==========================================================================
cause              meaning
=================  ==========================================================================
``none``           on time
``loop_busy``      the loop was still running its previous tick at this one's release R
                   (that tick ended after R — its row's ``end_ns``, stamped µs before its
                   end, tells by how much: its work after the write ran long, or it began
                   late itself), and the loop woke after L or had the sample, sent by L, in
                   hand only after L
``loop_wake``      the loop was idle at R, but woke after L (by wake − R, in the log); a loop
                   a whole period late skips ticks (counted as ``skipped``, their cause this
                   one)
``loop_read``      the loop was idle at R and the device sent the sample by L, but the loop
                   had it in hand only after L (its process was descheduled, or the socket
                   was slow)
``device_step``    the device's step over tick k − 2 … k − 1 ended after t_{k−1}: it could not
                   send on time (its integrator overran)
``device_send``    the device's step ended in time but it sent the sample after L (its
                   process woke late)
``device_silent``  no sample of tick k − 1 had come when the tick's row was written (the
                   device is behind or stalled; its previous sample's stamps are logged)
``compute``        the sample was in hand in time, the command was ready after D
``write``          the command was ready by D, the write returned after D
=================  ==========================================================================

:func:`tick_cause` decides it in the loop, after the write; :func:`cause_counts` counts a
flight log's (or a record's) causes. The log's ``cause`` is what was known when the row was
written; a ``device_silent`` tick's sample, when it comes later, tells whether the device's
step or its send was late: :class:`SilentTicks` resolves the loop's in-memory record (and so
the run's summary) from it.
"""

from __future__ import annotations

import enum

import numpy as np

__all__ = [
    "CAUSE_NAMES",
    "Cause",
    "SampleStamps",
    "SilentTicks",
    "cause_counts",
    "tick_cause",
]


class Cause(enum.IntEnum):
    """The cause of a late or missed tick (module docstring)."""

    NONE = 0
    LOOP_WAKE = 1
    LOOP_READ = 2
    DEVICE_STEP = 3
    DEVICE_SEND = 4
    DEVICE_SILENT = 5
    COMPUTE = 6
    WRITE = 7
    LOOP_BUSY = 8


#: The causes' names, by value (the flight log's ``cause`` column).
CAUSE_NAMES: tuple[str, ...] = tuple(c.name.lower() for c in Cause)


class SampleStamps:
    """The device's stamps of every sample a link received, by seq, in a preallocated ring.

    Args:
        capacity: Samples remembered (the newest ones).

    Attributes:
        rows: Per slot (seq (−1: empty), stepped, sent, received), shape (capacity, 4): the
            sample's seq, when the device finished its step, when it sent it, when the link
            received it [ns] — one row written per sample.
        seq, stepped, sent, received: The columns of ``rows``.
    """

    def __init__(self, capacity: int = 4096) -> None:
        self.capacity = int(capacity)
        self.rows = np.zeros((self.capacity, 4), dtype=np.int64)
        self.seq, self.stepped, self.sent, self.received = self.rows.T
        self.rows[:, 1:] = 0  # every page touched now, not on a tick
        self.seq[:] = -1

    def clear(self) -> None:
        """Forget every sample (the device's ticks start again)."""
        self.seq[:] = -1

    def add(self, seq: int, stepped_ns: int, sent_ns: int, received_ns: int) -> None:
        """Remember one sample's stamps (negative seqs, before the start, are not kept)."""
        if seq < 0:
            return
        self.rows[seq % self.capacity] = (seq, stepped_ns, sent_ns, received_ns)

    def of(self, seq: int) -> tuple[int, int, int] | None:
        """(stepped, sent, received) [ns] of sample ``seq``, or None if it never came."""
        if seq < 0:
            return None
        kept, stepped, sent, received = self.rows[seq % self.capacity].tolist()
        if kept != seq:
            return None
        return stepped, sent, received


def tick_cause(
    late: bool,
    missed: bool,
    wake_ns: int,
    late_ns: int,
    scheduled_ns: int,
    expected: tuple[int, int, int] | None,
    command_ns: int,
    deadline_ns: int,
    busy: bool = False,
) -> Cause:
    """The cause of one tick (module docstring), on the shared clock [ns].

    Args:
        late: The tick was late.
        missed: Its command left after the deadline.
        wake_ns: When the loop woke.
        late_ns: The tick's late time L.
        scheduled_ns: The device's tick k − 1, t₀ + (k − 1) T.
        expected: The device's stamps (stepped, sent, ...) of the sample of tick k − 1 as
            far as the link knows when the row is written (:meth:`SampleStamps.of`), or None.
        command_ns: When the command was ready to write.
        deadline_ns: The deadline D.
        busy: The loop's previous tick was still running at this tick's release R.
    """
    if late:
        if wake_ns > late_ns:
            return Cause.LOOP_BUSY if busy else Cause.LOOP_WAKE
        if expected is None or expected[1] == 0:  # not come, or a device without stamps
            return Cause.DEVICE_SILENT
        stepped, sent = expected[0], expected[1]
        if sent <= late_ns:
            return Cause.LOOP_BUSY if busy else Cause.LOOP_READ
        return Cause.DEVICE_STEP if stepped > scheduled_ns else Cause.DEVICE_SEND
    if missed:
        return Cause.COMPUTE if command_ns > deadline_ns else Cause.WRITE
    return Cause.NONE


def cause_counts(cause: np.ndarray, skipped: np.ndarray) -> dict[str, int]:
    """Late or missed ticks per cause (``none`` left out), and ``skipped`` ticks.

    Args:
        cause: Per-row :class:`Cause` codes, or their names (the flight log's column).
        skipped: Per-row ticks skipped before the row (their cause: ``loop_wake``).
    """
    values = np.asarray(cause)
    if values.dtype.kind not in "iu":
        values = np.array([CAUSE_NAMES.index(str(v)) for v in values], dtype=np.int64)
    counts = {name: int((values == c).sum()) for c, name in enumerate(CAUSE_NAMES) if c}
    counts["skipped"] = int(np.asarray(skipped, dtype=np.int64).sum())
    return counts


class SilentTicks:
    """Ticks whose sample had not come by their row, resolved once the sample's stamps come.

    The loop adds each ``device_silent`` tick (:meth:`add`) and, on later ticks, calls
    :meth:`resolve`: the sample's stamps then tell ``device_step``, ``device_send`` or (sent
    by the late time, yet in hand after it) ``loop_read``; a sample that never comes within
    ``patience`` ticks (superseded unseen, or lost) leaves the tick ``device_silent``.
    """

    def __init__(self) -> None:
        self.pending: list[tuple[int, int, int, int, bool]] = []  # (row, tick, L, t_{k−1}, busy)

    def add(self, row: int, tick: int, late_ns: int, scheduled_ns: int, busy: bool = False):
        """A silent tick: its record row, its late time L and the device's tick k − 1 [ns].

        ``busy``: the loop's previous tick was still running at this tick's release.
        """
        self.pending.append((row, tick, late_ns, scheduled_ns, busy))

    def resolve(self, now_tick: int, stamps_of, causes: np.ndarray, patience: int = 64) -> None:
        """Resolve the pending ticks whose samples came (or waited ``patience`` ticks).

        Args:
            now_tick: The loop's tick now.
            stamps_of: The device's ``stamps_of(seq)`` (:meth:`SampleStamps.of`'s answer).
            causes: The record's per-row causes, updated in place.
            patience: Ticks to wait for a sample before leaving the tick silent.
        """
        pending = self.pending
        while pending and now_tick - pending[0][1] >= 1:
            row, tick, late_ns, scheduled_ns, busy = pending[0]
            expected = stamps_of(tick - 1)
            if expected is None and now_tick - tick < patience:
                return
            pending.pop(0)
            if expected is not None and expected[1] and row < causes.shape[0]:
                causes[row] = tick_cause(
                    True, False, 0, late_ns, scheduled_ns, expected, 0, 0, busy
                )
