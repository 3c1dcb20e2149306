"""The flight log: one row per loop tick, written to Parquet by a separate process.

A row (:func:`columns`) holds the tick's timing (release, wake-up, sample arrival, estimate
made, command ready, command sent, end; on the shared clock, ns after the device's tick 0),
the device's own stamps of the sample the tick waited for (its step's end and its send,
NaN if it had not come), whether it was late or missed its deadline and why (``cause``:
:mod:`realtime.causes`), the measurement (seq, time stamp, status bits, positions, valid flags, the
applied effort, and the true state from a simulated device), the estimate, the reference,
the command sent and its parts before the supervisor (``unsaturated`` and
:data:`rbc.control.PARTS`), and the supervisor's state and the rule that fired at the tick.
Vector signals have one column per joint, named ``signal.joint``.

:meth:`FlightLog.append` copies the row into a ring buffer in shared memory (a memory-mapped
file in ``/dev/shm``; a few µs) and bumps the committed count; the writer process
(:mod:`realtime.log_writer`) turns full seconds into Parquet row groups. :meth:`close`
hands over the run's metadata (trips, timing summary) for the file's footer and waits for
the writer. Read a log with ``pandas.read_parquet(path)``; :func:`read_metadata` returns
the footer's key–values.
"""

from __future__ import annotations

import json
import os
import subprocess
import tempfile
from collections.abc import Sequence

import numpy as np
import pyarrow.parquet as pq

from rbc.control import PARTS
from rbc.exceptions import LogWriterError, OutputError
from realtime.causes import CAUSE_NAMES
from realtime.clock import keep_off_cpu
from realtime.link import CHILD_ENV, python_module
from realtime.log_writer import HEADER
from realtime.safety import RULE_NAMES, STATE_NAMES

#: Per-tick scalar columns and their kinds (see :mod:`realtime.log_writer`), in row order.
SCALARS: tuple[tuple[str, str], ...] = (
    ("tick", "i8"),
    ("t", "f8"),
    ("release_ns", "i8"),
    ("wake_ns", "i8"),
    ("sample_ns", "i8"),
    ("estimate_ns", "i8"),
    ("command_ns", "i8"),
    ("sent_ns", "i8"),
    ("end_ns", "i8"),
    ("dev_stepped_ns", "f8"),
    ("dev_sent_ns", "f8"),
    ("late", "bool"),
    ("missed", "bool"),
    ("skipped", "i8"),
    ("shed", "bool"),
    ("cause", "dict:" + ",".join(CAUSE_NAMES)),
    ("meas_seq", "i8"),
    ("meas_t", "f8"),
    ("fresh", "bool"),
    ("status", "status"),
    ("command_seq", "i8"),
    ("flagged", "i8"),
    ("state", "dict:" + ",".join(STATE_NAMES)),
    ("rule", "dict:" + ",".join(RULE_NAMES)),
)

#: Per-joint signals, in row order after the scalars (kind f8 unless listed).
VECTORS: tuple[str, ...] = (
    "q_meas",
    "valid",
    "tau",
    "q_true",
    "v_true",
    "q_est",
    "v_est",
    "r",
    "rd",
    "u",
    "unsaturated",
    *PARTS,
)

#: Rows per second of a 1 kHz loop: one Parquet row group.
CHUNK = 1000


def columns(joint_names: Sequence[str]) -> list[tuple[str, str]]:
    """(name, kind) of every column for a robot with ``joint_names``."""
    cols = list(SCALARS)
    for signal in VECTORS:
        kind = "bool" if signal == "valid" else "f8"
        cols += [(f"{signal}.{name}", kind) for name in joint_names]
    return cols


def _ring_dir() -> str:
    return "/dev/shm" if os.path.isdir("/dev/shm") else tempfile.gettempdir()


class FlightLog:
    """The loop's side of the flight log (module docstring).

    Args:
        path: The Parquet file to write (its folder must exist).
        joint_names: The robot's joints, in order.
        metadata: String key–values for the footer known at the start.
        capacity: Rows the ring holds (default 10 s at 1 kHz).
        chunk: Rows per row group.

    Raises:
        OutputError: The folder of ``path`` does not exist or is not writable.
    """

    def __init__(
        self,
        path: str | os.PathLike,
        joint_names: Sequence[str],
        metadata: dict | None = None,
        capacity: int = 10_000,
        chunk: int = CHUNK,
    ) -> None:
        self.path = os.fspath(path)
        folder = os.path.dirname(os.path.abspath(self.path))
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
            raise OutputError(f"cannot write the flight log {self.path}: no writable folder")
        self.columns = columns(joint_names)
        self.n = len(joint_names)
        self.width = len(self.columns)
        self.scalars = len(SCALARS)
        self.capacity = int(capacity)
        handle, self.ring_path = tempfile.mkstemp(
            prefix="rbc-flight-", suffix=".ring", dir=_ring_dir()
        )
        os.close(handle)
        self.mapping = np.memmap(
            self.ring_path,
            dtype=np.float64,
            mode="w+",
            shape=(HEADER + self.capacity * self.width,),
        )
        # a plain ndarray view of the mapping: a memmap's own slices run Python code
        # (__array_finalize__) on every row, about half of the append's time
        self.data = self.mapping.view(np.ndarray)
        self.data[HEADER:] = 0.0  # touch every page now, not on a tick (one fault per page)
        self.data[:HEADER] = (0, self.capacity, self.width)
        self.rows = self.data[HEADER:].reshape(self.capacity, self.width)
        # each row's scalar and vector parts, made once: no slicing on a tick
        self.slots = [(row[: self.scalars], row[self.scalars :]) for row in self.rows]
        self.count = 0
        self.result: dict | None = None
        self.process = subprocess.Popen(
            [
                *python_module("realtime.log_writer"),
                "--ring",
                self.ring_path,
                "--out",
                self.path,
                "--chunk",
                str(int(chunk)),
            ],
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            env={**os.environ, **CHILD_ENV},
        )
        header = {"columns": self.columns, "metadata": metadata or {}}
        self._say(header)

    def _say(self, message: dict) -> None:
        try:
            self.process.stdin.write((json.dumps(message) + "\n").encode())
            self.process.stdin.flush()
        except (BrokenPipeError, OSError):
            pass  # the writer is gone: close() reports it

    def append(self, scalars: Sequence[float], vectors: Sequence[np.ndarray]) -> None:
        """Commit one row: the :data:`SCALARS` in order, then the :data:`VECTORS`' values.

        ``vectors``: the signals' (n,) arrays in :data:`VECTORS` order; neighbours may come
        as one array (e.g. the true state (2n,) for ``q_true`` and ``v_true``).
        """
        count = self.count
        head, tail = self.slots[count % self.capacity]
        head[:] = scalars
        np.concatenate(vectors, out=tail)
        self.count = count = count + 1
        self.data[0] = count

    def avoid_cpu(self, cpu: int | None) -> set[int] | None:
        """Keep the writer process off CPU ``cpu``, the loop's.

        (:func:`realtime.clock.keep_off_cpu`.) The writer starts with the affinity of the
        process that made the log, before the loop pins itself; left there, it may run on
        the loop's CPU and delay its wake-up.

        Returns:
            The writer's CPUs now, or None if unchanged.
        """
        return keep_off_cpu(self.process.pid, cpu)

    def close(self, metadata: dict | None = None, timeout: float = 60.0) -> dict:
        """Send the footer's metadata, let the writer finish and wait for it.

        Returns:
            The writer's report: ``rows`` written and ``lost_rows``.

        Raises:
            LogWriterError: The writer failed or did not finish within ``timeout`` [s].
        """
        if self.result is not None:
            return self.result
        if metadata:
            self._say(
                {
                    "metadata": {
                        k: v if isinstance(v, str) else json.dumps(v) for k, v in metadata.items()
                    }
                }
            )
        self._say({"close": True})
        try:
            out, err = self.process.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.process.kill()
            out, err = self.process.communicate()
            raise LogWriterError(
                f"the flight log writer did not finish {self.path} in {timeout:g} s"
            ) from None
        finally:
            del self.rows, self.slots, self.data, self.mapping  # unmapped with the last view
            if os.path.exists(self.ring_path):
                os.unlink(self.ring_path)
        if self.process.returncode != 0:
            tail = err.decode("utf-8", "replace").strip().splitlines()
            raise LogWriterError(
                f"the flight log writer failed on {self.path} (status "
                f"{self.process.returncode}): {tail[-1] if tail else 'no message'}"
            )
        self.result = json.loads(out.decode().strip().splitlines()[-1])
        return self.result


def read_metadata(path: str | os.PathLike) -> dict[str, str]:
    """The footer's key–values of a flight log (``trips``, ``summary``, ``rows``, ...)."""
    raw = pq.read_metadata(os.fspath(path)).metadata or {}
    return {k.decode(): v.decode() for k, v in raw.items() if not k.startswith(b"ARROW")}
