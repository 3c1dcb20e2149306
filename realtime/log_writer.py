"""The flight log's writer process: shared ring buffer → Parquet, without blocking the loop.

``python -m realtime.log_writer --ring FILE --out PATH`` is started by
:class:`realtime.flight_log.FlightLog`. It reads the column schema (one JSON line) on its
stdin, then every ``poll`` seconds copies the rows the loop has committed to the ring
(a memory-mapped file in ``/dev/shm``: a header with the row count, then ``capacity`` rows
of float64) and writes every full chunk (one second of ticks) as one Parquet row group
(zstd, float columns byte-stream split). Later stdin lines are ``{"metadata": {...}}``
(string key–values added to the file's footer) and ``{"close": true}``: then the remaining
rows are written, the footer too, and the ring file is removed.

It is a process, not a thread: the loop's process runs nothing else, so no writer can hold
its GIL (a Python thread may keep it for the 5 ms switch interval — five ticks). And it
outlives a loop that crashes or is killed: when its stdin ends without ``close`` it writes
everything committed so far, adds ``"ended"`` to the metadata and closes the file cleanly.
It runs on the normal scheduler (a real-time policy inherited from its parent is dropped),
and the loop keeps it off its own CPU (:meth:`realtime.flight_log.FlightLog.avoid_cpu`).
Only the rows of the tick in progress can be lost; rows the writer could not copy before
the ring wrapped around (more than ``capacity`` behind) are counted in ``"lost_rows"``.

Columns are stored as float64 in the ring and cast on writing by kind: ``f8``, ``i8``,
``bool``, ``status`` (int32 bits) and ``dict:<a,b,...>`` (codes → a dictionary-encoded
string column; pandas reads it as a categorical).
"""

from __future__ import annotations

import argparse
import json
import os
import select
import sys

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq

#: Header of the ring file: [committed row count, capacity, width] as float64.
HEADER = 3


def arrow_type(kind: str) -> pa.DataType:
    """The Parquet/Arrow type of a column kind."""
    if kind == "f8":
        return pa.float64()
    if kind == "i8":
        return pa.int64()
    if kind == "bool":
        return pa.bool_()
    if kind == "status":
        return pa.int32()
    if kind.startswith("dict:"):
        return pa.dictionary(pa.int8(), pa.string())
    raise ValueError(f"unknown column kind {kind!r}")


def to_arrow(kind: str, values: np.ndarray) -> pa.Array:
    """One column of a chunk, cast from the ring's float64."""
    if kind == "f8":
        return pa.array(values, type=pa.float64())
    if kind == "i8":
        return pa.array(values.astype(np.int64))
    if kind == "bool":
        return pa.array(values != 0.0)
    if kind == "status":
        return pa.array(values.astype(np.int32))
    names = kind[len("dict:") :].split(",")
    return pa.DictionaryArray.from_arrays(
        pa.array(values.astype(np.int8)), pa.array(names, type=pa.string())
    )


class RingReader:
    """The committed rows of the loop's ring file."""

    def __init__(self, path: str) -> None:
        head = np.memmap(path, dtype=np.float64, mode="r", shape=(HEADER,))
        self.capacity, self.width = int(head[1]), int(head[2])
        del head
        self.data = np.memmap(
            path, dtype=np.float64, mode="r", shape=(HEADER + self.capacity * self.width,)
        )
        self.rows = self.data[HEADER:].reshape(self.capacity, self.width)
        self.flushed = 0
        self.lost = 0

    @property
    def committed(self) -> int:
        """Rows the loop has finished."""
        return int(self.data[0])

    def take(self, limit: int | None = None) -> np.ndarray:
        """Copy the next committed rows (at most ``limit``), shape (m, width)."""
        committed = self.committed
        if committed - self.flushed > self.capacity:  # the ring wrapped past us
            self.lost += committed - self.flushed - self.capacity
            self.flushed = committed - self.capacity
        count = committed - self.flushed
        if limit is not None:
            count = min(count, limit)
        index = (self.flushed + np.arange(count)) % self.capacity
        rows = np.array(self.rows[index])
        self.flushed += count
        return rows


def normal_scheduler() -> None:
    """Put this process on the normal scheduler if it inherited a real-time one.

    The writer must never compete with the loop or the device: under ``SCHED_FIFO`` it
    would take a CPU from them for a whole row group's write.
    """
    if hasattr(os, "sched_getscheduler") and os.sched_getscheduler(0) != os.SCHED_OTHER:
        try:
            os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
        except OSError:  # pragma: no cover - lowering needs no privilege
            pass


def main(argv: list[str] | None = None) -> int:
    """Entry point (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m realtime.log_writer")
    parser.add_argument("--ring", required=True, help="the loop's ring file")
    parser.add_argument("--out", required=True, help="the Parquet file to write")
    parser.add_argument("--chunk", type=int, default=1000, help="rows per row group")
    parser.add_argument("--poll", type=float, default=0.2, help="seconds between polls")
    args = parser.parse_args(argv)
    normal_scheduler()
    stdin = sys.stdin.buffer
    buffer = b""
    while b"\n" not in buffer:  # the schema line (raw reads only: no hidden read-ahead)
        chunk = os.read(stdin.fileno(), 1 << 16)
        if not chunk:
            print("error: no schema on stdin", file=sys.stderr)
            return 2
        buffer += chunk
    line, buffer = buffer.split(b"\n", 1)
    header = json.loads(line)
    names = [c[0] for c in header["columns"]]
    kinds = [c[1] for c in header["columns"]]
    schema = pa.schema([(name, arrow_type(kind)) for name, kind in zip(names, kinds, strict=True)])
    ring = RingReader(args.ring)
    if ring.width != len(names):
        print(f"error: ring has {ring.width} columns, schema {len(names)}", file=sys.stderr)
        return 2
    metadata: dict[str, str] = {k: str(v) for k, v in header.get("metadata", {}).items()}
    floats = [name for name, kind in zip(names, kinds, strict=True) if kind == "f8"]
    others = [name for name in names if name not in floats]
    # byte-stream split + zstd: about 25 % smaller than zstd alone on a run's float columns
    writer = pq.ParquetWriter(
        args.out, schema, compression="zstd", use_byte_stream_split=floats, use_dictionary=others
    )
    rows_written = 0

    def write(rows: np.ndarray) -> None:
        nonlocal rows_written
        if rows.shape[0]:
            columns = [to_arrow(kind, rows[:, i]) for i, kind in enumerate(kinds)]
            writer.write_table(pa.Table.from_arrays(columns, schema=schema))
            rows_written += rows.shape[0]

    closed = False
    try:
        while not closed:
            if b"\n" not in buffer:
                readable, _, _ = select.select([stdin], [], [], args.poll)
                if readable:
                    chunk = os.read(stdin.fileno(), 1 << 16)
                    if not chunk:
                        metadata.setdefault(
                            "ended", "the loop's process ended without closing the log"
                        )
                        break
                    buffer += chunk
            *lines, buffer = buffer.split(b"\n")
            for line in lines:
                message = json.loads(line)
                if "metadata" in message:
                    metadata.update({k: str(v) for k, v in message["metadata"].items()})
                if message.get("close"):
                    closed = True
            while ring.committed - ring.flushed >= args.chunk:
                write(ring.take(args.chunk))
        write(ring.take())
        metadata["rows"] = str(rows_written)
        metadata["lost_rows"] = str(ring.lost)
        writer.add_key_value_metadata(metadata)
    finally:
        writer.close()
        try:
            os.unlink(args.ring)
        except FileNotFoundError:
            pass
    print(json.dumps({"rows": rows_written, "lost_rows": ring.lost}), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
