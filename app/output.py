"""Writing a run's results: JSON metrics, CSV time series, figures — never half-way.

Every file is first written into a staging folder beside the destination and then
moved into place with ``os.replace`` (atomic per file on POSIX), so an interrupted
run leaves the previous files or the complete new ones.
"""

from __future__ import annotations

import contextlib
import csv
import json
import math
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Callable, Iterable, Sequence
from pathlib import Path
from typing import NamedTuple

import numpy as np

from rbc.exceptions import OutputError
from rbc.simulation import SimulationResult


def timeseries_table(result: SimulationResult) -> tuple[list[str], np.ndarray]:
    """Header and rows (N, k) of a run's time series, one column per signal and joint."""
    names = result.joint_names or [f"joint{j}" for j in range(result.q.shape[1])]
    header = ["t"]
    columns = [result.t[:, None]]
    signals = {
        "q": result.q,
        "v": result.v,
        "r": result.r,
        "rd": result.rd,
        "u": result.u,
        "u_unsaturated": result.unsaturated,
        **result.parts,
    }
    for prefix, arr in signals.items():
        header += [f"{prefix}_{name}" for name in names]
        columns.append(arr)
    header += ["grf_x", "grf_y", "grf_z", "contact_x", "contact_y", "contact_z"]
    columns += [result.contact_force, result.contact_point]
    return header, np.hstack(columns)


def write_timeseries(path: str | os.PathLike, result: SimulationResult) -> None:
    """Write the time series of ``result`` as CSV (SI units, header row)."""
    header, rows = timeseries_table(result)
    np.savetxt(path, rows, delimiter=",", header=",".join(header), comments="", fmt="%.9g")


def write_reference(path: str | os.PathLike, trajectory, dt: float) -> None:
    """A reference CSV of ``trajectory``'s positions from t = 0 to its duration, ends included.

    The samples are evenly spaced, at most ``dt`` apart, the last at exactly the duration, so
    a periodic reference's last row repeats its first and the file loads with ``periodic``
    (:func:`rbc.trajectory.load_csv`).

    Args:
        path: Output CSV file (overwritten); columns ``t`` and ``trajectory.joint_names``.
        trajectory: The reference (an :class:`rbc.trajectory.Trajectory`).
        dt: Largest step between samples [s].
    """
    steps = max(math.ceil(trajectory.duration / dt - 1e-9), 3)
    t = np.linspace(0.0, trajectory.duration, steps + 1)
    q = trajectory.evaluate(t)[0]
    with open(os.fspath(path), "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh, lineterminator="\n")
        w.writerow(["t", *trajectory.joint_names])
        w.writerows([f"{ti:.12g}", *(f"{x:.12g}" for x in qi)] for ti, qi in zip(t, q, strict=True))


class CsvColumn(NamedTuple):
    """One column of a results CSV: its header and how a row object gives its cell."""

    header: str
    cell: Callable[[object], object]


def write_columns(
    path: str | os.PathLike, columns: Sequence[CsvColumn], rows: Iterable[object]
) -> None:
    """A CSV file of ``columns``: their header row, then one row per object in ``rows``."""
    write_csv(path, [c.header for c in columns], ([c.cell(r) for c in columns] for r in rows))


def write_csv(path: str | os.PathLike, header: Sequence, rows: Iterable[Sequence]) -> None:
    """A CSV file: the ``header`` row, then ``rows`` (one list of cells each)."""
    with open(path, "w", newline="", encoding="utf-8") as fh:
        w = csv.writer(fh)
        w.writerow(header)
        w.writerows(rows)


def json_safe(data):
    """``data`` with every NaN or infinite float replaced by None (JSON ``null``)."""
    if isinstance(data, float):
        return data if math.isfinite(data) else None
    if isinstance(data, dict):
        return {k: json_safe(v) for k, v in data.items()}
    if isinstance(data, (list, tuple)):
        return [json_safe(v) for v in data]
    if isinstance(data, np.generic):
        return json_safe(data.item())
    if isinstance(data, np.ndarray):
        return json_safe(data.tolist())
    return data


def json_text(data: dict) -> str:
    """Strict JSON text of ``data`` (NaN and infinities written as null)."""
    return json.dumps(json_safe(data), indent=2, allow_nan=False)


def write_json(path: str | os.PathLike, data: dict) -> None:
    """Write ``data`` as indented strict JSON (NaN and infinities written as null)."""
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(json_text(data))
        fh.write("\n")


class ResultsWritten(KeyboardInterrupt):
    """A Ctrl-C that arrived while the results were moved in: they are complete."""

    def __init__(self, out_dir: Path) -> None:
        super().__init__(str(out_dir))
        self.out_dir = out_dir


def check_output_dir(path: str | os.PathLike, option: str = "--out") -> Path:
    """Check before a run that ``path`` is, or can be made, a writable folder.

    Raises:
        OutputError: Naming the option and the path, if it is a file, or cannot be
            created or written.
    """
    out = Path(path)
    if out.exists() and not out.is_dir():
        raise OutputError(f"{option} {str(out)!r} is a file, not a folder")
    probe = out
    while not probe.exists():
        probe = probe.parent
    if not probe.is_dir() or not os.access(probe, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {str(out)!r}: cannot write in {str(probe)!r}")
    return out


def check_output_file(path: str | os.PathLike, option: str) -> Path:
    """Check before a run that the file ``path`` can be written (its folder exists)."""
    out = Path(path)
    if out.is_dir():
        raise OutputError(f"{option} {str(out)!r} is a folder, not a file")
    folder = out.parent
    if not folder.is_dir():
        raise OutputError(f"{option} {str(out)!r}: folder {str(folder)!r} does not exist")
    if not os.access(folder, os.W_OK | os.X_OK):
        raise OutputError(f"{option} {str(out)!r}: cannot write in {str(folder)!r}")
    return out


def write_results(
    out_dir: str | os.PathLike,
    writers: dict[str, Callable[[Path], None]],
    announce: Callable[[str], None] | None = None,
) -> list[Path]:
    """Write every file through a staging folder, then move them into ``out_dir``.

    Args:
        out_dir: Destination folder (created if missing).
        writers: File name → function that writes that file at the path it is given.
        announce: If given, called with "results written to DIR/" once all are in place.

    Returns:
        The final paths, in the order of ``writers``.
    """
    out = check_output_dir(out_dir)
    try:
        out.mkdir(parents=True, exist_ok=True)
        stage = Path(tempfile.mkdtemp(prefix=".staging-", dir=out))
    except OSError as exc:
        raise OutputError(f"cannot write results in {str(out)!r}: {exc.strerror}") from exc
    try:
        for name, write in writers.items():
            write(stage / name)
        # the moves are quick: hold Ctrl-C until they are all done, so the folder holds
        # either the previous files or the complete new set
        finals: list[Path] = []
        try:
            with _signals_deferred():
                for name in writers:
                    os.replace(stage / name, out / name)
                    finals.append(out / name)
        except KeyboardInterrupt:
            if len(finals) == len(writers):
                raise ResultsWritten(out) from None
            raise
        if announce is not None:
            announce(f"results written to {out_dir}/")
        return finals
    finally:
        shutil.rmtree(stage, ignore_errors=True)


@contextlib.contextmanager
def _signals_deferred():
    """Block SIGINT and SIGTERM in this thread (POSIX main thread only) for the block."""
    can_block = hasattr(signal, "pthread_sigmask") and (
        threading.current_thread() is threading.main_thread()
    )
    if not can_block:
        yield
        return
    mask = {signal.SIGINT, signal.SIGTERM}
    old = signal.pthread_sigmask(signal.SIG_BLOCK, mask)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, old)
