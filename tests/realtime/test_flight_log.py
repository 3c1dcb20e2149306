"""The flight log: what the loop appends is what pandas reads back, also after a crash."""

from __future__ import annotations

import json
import os
import time

import numpy as np
import pandas as pd
import pytest

from rbc.exceptions import OutputError
from realtime.causes import CAUSE_NAMES
from realtime.flight_log import SCALARS, VECTORS, FlightLog, columns, read_metadata
from realtime.safety import RULE_NAMES, STATE_NAMES

JOINTS = ["a", "b"]


def _rows(count, seed=0):
    rng = np.random.default_rng(seed)
    for k in range(count):
        scalars = [
            k,
            k * 1e-3,
            *rng.integers(0, 10**9, 7),
            np.nan if k % 5 == 0 else k * 1e6,
            k * 1e6 + 7,
            k % 2,
            0,
            0,
            k % 4 == 1,
            k % len(CAUSE_NAMES),
            k - 1,
            k * 1e-3,
            1,
            5,
            k - 1,
            k % 3,
            k % 3,
            (k // 7) % len(RULE_NAMES),
        ]
        vectors = [rng.normal(size=2) if s != "valid" else np.array([1.0, k % 2]) for s in VECTORS]
        yield scalars, vectors


def test_rows_read_back_with_pandas(tmp_path):
    """Every appended row comes back in order with its values, types and names.

    Every appended row comes back in order with its values, types and names; the
    footer holds the metadata given at the start and at the close.
    """
    path = tmp_path / "log.parquet"
    log = FlightLog(path, JOINTS, {"robot": "test"}, chunk=100)
    rows = list(_rows(2345))
    for scalars, vectors in rows:
        log.append(scalars, vectors)
    report = log.close({"trips": [{"rule": "end"}]})
    assert report == {"rows": 2345, "lost_rows": 0}
    frame = pd.read_parquet(path)
    assert list(frame.columns) == [name for name, _ in columns(JOINTS)]
    assert len(frame) == 2345 and frame["tick"].tolist() == list(range(2345))
    assert frame["tick"].dtype == np.int64 and frame["late"].dtype == bool
    assert frame["shed"].dtype == bool and frame["shed"].tolist()[:3] == [False, True, False]
    np.testing.assert_array_equal(frame["q_meas.b"], [v[0][1] for _, v in rows])
    np.testing.assert_array_equal(frame["valid.b"], [bool(k % 2) for k in range(2345)])
    assert list(frame["state"].cat.categories) == list(STATE_NAMES)
    assert frame["state"].iloc[4] == STATE_NAMES[4 % 3]
    assert frame["rule"].iloc[7] == RULE_NAMES[1]
    assert frame["cause"].iloc[3] == CAUSE_NAMES[3]
    assert np.isnan(frame["dev_stepped_ns"].iloc[5]) and frame["dev_sent_ns"].iloc[5] == 5e6 + 7
    meta = read_metadata(path)
    assert meta["robot"] == "test" and json.loads(meta["trips"]) == [{"rule": "end"}]
    assert not os.path.exists(log.ring_path)
    assert len(SCALARS) + 2 * len(VECTORS) == frame.shape[1]


def test_writer_closes_the_file_when_the_loop_dies(tmp_path):
    """A loop that dies without closing the log still leaves every committed row.

    If the loop's process goes away without closing the log (its end of the writer's
    stdin closes), the writer still writes every committed row and a valid footer.
    """
    path = tmp_path / "crash.parquet"
    log = FlightLog(path, JOINTS, chunk=1000)
    for scalars, vectors in _rows(1500):
        log.append(scalars, vectors)
    log.process.stdin.close()  # what the kernel does when the loop's process dies
    assert log.process.wait(timeout=60) == 0
    frame = pd.read_parquet(path)
    assert len(frame) == 1500
    assert "ended" in read_metadata(path)


def test_unwritable_folder_is_refused(tmp_path):
    """A log in a folder that does not exist is refused before the run, naming the file."""
    with pytest.raises(OutputError, match=r"nowhere\.parquet"):
        FlightLog(tmp_path / "missing" / "nowhere.parquet", JOINTS)


def _writer_threads(pid: int) -> list[int]:
    return [int(tid) for tid in os.listdir(f"/proc/{pid}/task")]


@pytest.mark.skipif(
    not hasattr(os, "sched_getaffinity") or len(os.sched_getaffinity(0)) < 2,
    reason="needs CPU affinity and two CPUs",
)
def test_the_writer_is_kept_off_the_loops_cpu(tmp_path):
    """Every thread of the writer leaves the loop's CPU; the other CPUs stay its own."""
    allowed = os.sched_getaffinity(0)
    cpu = max(allowed)
    log = FlightLog(tmp_path / "f.parquet", JOINTS)
    try:
        assert log.avoid_cpu(None) is None
        assert cpu in os.sched_getaffinity(log.process.pid)  # inherited from this process
        assert log.avoid_cpu(cpu) == allowed - {cpu}
        for tid in _writer_threads(log.process.pid):
            assert os.sched_getaffinity(tid) == allowed - {cpu}
        for scalars, vectors in _rows(5):
            log.append(scalars, vectors)
    finally:
        report = log.close()
    assert report["rows"] == 5  # it still writes, on its CPUs


def test_the_writer_leaves_a_real_time_scheduler_it_inherits(tmp_path):
    """Started by a SCHED_FIFO process, the writer runs on the normal scheduler."""
    from realtime.clock import current_scheduler, restore_scheduler, set_fifo_priority

    previous = current_scheduler()
    if not set_fifo_priority(1):
        pytest.skip("SCHED_FIFO is not permitted here")
    try:
        log = FlightLog(tmp_path / "f.parquet", JOINTS)
    finally:
        restore_scheduler(previous)
    try:
        assert os.sched_getscheduler(log.process.pid) == os.SCHED_FIFO  # inherited at first
        deadline = time.monotonic() + 60.0
        while os.sched_getscheduler(log.process.pid) != os.SCHED_OTHER:
            assert time.monotonic() < deadline, "the writer stayed on SCHED_FIFO"
            time.sleep(0.05)
    finally:
        log.close()


def test_appended_rows_take_merged_neighbouring_signals(tmp_path):
    """A row's vectors may come merged (q_true and v_true as one (2n,) array): same file."""
    path_a, path_b = tmp_path / "a.parquet", tmp_path / "b.parquet"
    a, b = FlightLog(path_a, JOINTS), FlightLog(path_b, JOINTS)
    try:
        for scalars, vectors in _rows(4):
            a.append(scalars, vectors)
            i = VECTORS.index("q_true")
            merged = [*vectors[:i], np.concatenate(vectors[i : i + 2]), *vectors[i + 2 :]]
            b.append(scalars, merged)
    finally:
        a.close()
        b.close()
    pd.testing.assert_frame_equal(pd.read_parquet(path_a), pd.read_parquet(path_b))
