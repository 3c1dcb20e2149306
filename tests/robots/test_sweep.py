"""The Monte Carlo sweep: seeded samples, Dask equals serial, summary statistics."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from app import tasks
from rbc.exceptions import ParameterError
from robots.prosthesis.metrics import METRICS
from robots.prosthesis.sweep import cli
from robots.prosthesis.sweep.running import SweepRow, run_batch, run_sample
from robots.prosthesis.sweep.sampling import specs
from robots.prosthesis.sweep.statistics import summarise
from tests.utils import run_module


def _one_line(err: str, *needles: str) -> str:
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]
    return lines[0]


def test_samples_do_not_depend_on_the_number_of_samples():
    """Sample k's factors are the same in a sweep of 3 and of 5, and within ±spread."""
    a = specs(3, 7, 0.3, "pd-sdre-smc", 1.0, 1)
    b = specs(5, 7, 0.3, "pd-sdre-smc", 1.0, 1)
    for x, y in zip(a, b[:3], strict=True):
        np.testing.assert_array_equal(x.factors(), y.factors())
    f = np.array([s.factors() for s in b])
    assert np.all(f >= 0.7) and np.all(f <= 1.3) and np.unique(f).size == f.size


def test_dask_sweep_equals_serial_sweep():
    """The same seeds on a real 2-worker LocalCluster and in-process give equal rows."""
    samples = specs(2, 11, 0.3, "pd-sdre-smc", 0.4, 1, strides=1)
    serial = tasks.run_tasks(run_sample, samples, serial=True, progress=False)
    dask = tasks.run_tasks(run_sample, samples, workers=2, progress=False)
    assert [r.index for r in dask] == [0, 1]
    for a, b in zip(serial, dask, strict=True):
        assert a.refused is None
        assert a.factors == b.factors
        for key in METRICS:
            assert np.isfinite(a.metrics[key])
            np.testing.assert_allclose(b.metrics[key], a.metrics[key], rtol=1e-12, atol=0)


def test_summary_statistics_and_counts():
    """Median, 95th percentile and worst follow numpy; refused and saturated are counted."""
    rows = [
        SweepRow(k, (1.0,) * 8, None, {m: float(k) for m in METRICS}, k == 3, int(k == 1))
        for k in range(4)
    ]
    rows.append(SweepRow(4, (1.0,) * 8, "indefinite", {}, False, 0))
    s = summarise(rows)
    assert (s.runs, s.refused, s.saturated, s.recovered) == (5, 1, 1, 1)
    assert s.median["rmse2"] == 1.5 and s.worst["rmse2"] == 3.0
    assert s.p95["rmse2"] == np.percentile([0, 1, 2, 3], 95)


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--seed", "-1"], ["--seed", ">= 0", "-1"]),
        (["--out", "FILE"], ["--out", "is a file"]),
        (["--duration", "inf"], ["--duration", "finite"]),
        (["--spread", "nan"], ["--spread", "[0, 1)"]),
    ],
)
def test_bad_options_are_one_line_before_any_run(tmp_path, capsys, monkeypatch, extra, needles):
    """A negative seed, --out naming a file, Inf duration, NaN spread: exit 2, one line."""
    file = tmp_path / "sweep.txt"
    file.write_text("keep\n")
    monkeypatch.setattr(tasks, "run_tasks", _must_not_run)
    argv = [str(file) if a == "FILE" else a for a in extra]
    assert cli.main(["--serial", "--quiet", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == ""
    _one_line(captured.err, *needles)
    assert file.read_text() == "keep\n"


def _must_not_run(*args, **kwargs):
    raise AssertionError("the sweep started before its options were checked")


def test_negative_seed_is_refused_by_the_api():
    """specs() refuses seed < 0 (numpy's SeedSequence would raise a bare ValueError)."""
    with pytest.raises(ParameterError, match="seed must be >= 0"):
        specs(2, -1, 0.3, "pd-sdre-smc", 1.0, 1)


def test_unreachable_scheduler_is_an_rbc_error_naming_the_address(monkeypatch):
    """Nothing listens on port 1: ParameterError naming --scheduler and the address."""
    monkeypatch.setattr(tasks, "CONNECT_TIMEOUT", 0.5)
    with pytest.raises(ParameterError, match=r"--scheduler 'tcp://127\.0\.0\.1:1'"):
        tasks.run_tasks(abs, [1], scheduler="tcp://127.0.0.1:1", progress=False)


def test_bad_scheduler_address_via_subprocess_is_one_line():
    """The real command with --scheduler 'no port': exit 2, one line, no traceback."""
    proc = run_module(
        "robots.prosthesis.sweep",
        "--scheduler",
        "no port",
        "--samples",
        "1",
        "--duration",
        "0.1",
        "--iterations",
        "1",
        "--quiet",
        timeout=120,
    )
    assert proc.returncode == 2, proc.stderr
    _one_line(proc.stderr, "--scheduler 'no port'", "cannot connect")


def test_batch_sweep_equals_the_serial_sweep():
    """--batch (all plants stepped together) gives each serial row's metrics to 1e-9."""
    samples = specs(3, 5, 0.3, "ilc-pd-sdre-smc", 0.4, 2)
    batch = run_batch(samples)
    for got, task in zip(batch, samples, strict=True):
        want = run_sample(task)
        assert got.refused == want.refused and got.index == want.index
        for key, value in want.metrics.items():
            assert got.metrics[key] == pytest.approx(value, rel=1e-9), key


def test_batch_sweep_refuses_other_controllers():
    """--batch with a controller the batch mode lacks lists the ones it has."""
    from rbc.exceptions import ChoiceError

    with pytest.raises(ChoiceError, match="ilc-pd-sdre-smc"):
        run_batch(specs(1, 0, 0.3, "lqr", 0.1, 1))


def _free_port() -> int:
    import socket

    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_sweep_on_an_existing_cluster_equals_the_serial_sweep(tmp_path):
    """--scheduler ADDRESS: a separately started dask scheduler + worker gives serial's rows."""
    import json
    import time

    # the `dask scheduler` / `dask worker` commands, run with this interpreter
    scheduler_cli = [sys.executable, "-m", "distributed.cli.dask_scheduler"]
    worker_cli = [sys.executable, "-m", "distributed.cli.dask_worker"]
    port = _free_port()
    address = f"tcp://127.0.0.1:{port}"
    common = {"stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    scheduler = subprocess.Popen(
        [*scheduler_cli, "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
        **common,
    )
    worker = None
    try:
        time.sleep(1.0)
        worker = subprocess.Popen(
            [
                *worker_cli,
                address,
                "--nworkers",
                "1",
                "--nthreads",
                "1",
                "--no-dashboard",
                "--host",
                "127.0.0.1",
            ],
            **common,
        )
        args = [
            "--samples",
            "2",
            "--seed",
            "3",
            "--duration",
            "0.3",
            "--iterations",
            "1",
            "--quiet",
        ]
        out = tmp_path / "cluster"
        proc = run_module(
            "robots.prosthesis.sweep",
            *args,
            "--scheduler",
            address,
            "--out",
            str(out),
            timeout=180,
        )
        assert proc.returncode == 0, proc.stderr
    finally:
        for p in (worker, scheduler):
            if p is not None:
                p.terminate()
                p.wait(timeout=30)
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    for row, task in zip(rows, specs(2, 3, 0.3, "ilc-pd-sdre-smc", 0.3, 1), strict=True):
        want = run_sample(task)
        for key, value in want.metrics.items():
            assert row["metrics"][key] == pytest.approx(value, rel=1e-12), key
