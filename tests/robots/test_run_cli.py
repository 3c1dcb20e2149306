"""The main command: output contract and bad input."""

from __future__ import annotations

import importlib
import json
import subprocess

import pytest

from robots.prosthesis import run as run_cli
from tests.utils import run_module

KEYS = {"rmse", "rmse1_normalized", "rmsu", "rmsu_feedback", "iterations", "recoveries", "peak_grf"}


def _cli(*args: str, timeout: float = 300) -> subprocess.CompletedProcess:
    return run_module("robots.prosthesis.run", *args, timeout=timeout)


def _assert_clean_error(proc: subprocess.CompletedProcess, *needles: str) -> None:
    assert proc.returncode != 0
    assert "Traceback" not in proc.stderr
    lines = [ln for ln in proc.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_json_prints_only_the_metrics(tmp_path):
    """--json puts one JSON document on stdout with the documented keys, per iteration too."""
    proc = _cli("--iterations", "2", "--duration", "0.3", "--json", "--out", str(tmp_path))
    assert proc.returncode == 0, proc.stderr
    metrics = json.loads(proc.stdout)
    assert KEYS <= metrics.keys()
    assert len(metrics["iterations"]) == 2
    assert KEYS - {"iterations"} <= metrics["iterations"][0].keys()
    assert len(metrics["rmse"]) == 3 and len(metrics["rmsu_feedback"]) == 3
    on_disk = json.loads((tmp_path / "metrics.json").read_text())
    assert on_disk["rmse"] == metrics["rmse"]
    for name in (
        "timeseries.csv",
        "fig3_grf.png",
        "fig4_tracking.png",
        "fig5_control.png",
        "learning_curve.png",
    ):
        assert (tmp_path / name).stat().st_size > 0
    assert not list(tmp_path.glob(".staging-*"))


def _csv(path, text):
    path.write_text(text)
    return str(path)


GOOD = "t,hip_vertical,thigh,knee\n" + "".join(
    f"{0.1 * k:.1f},0.02,{1.2 + 0.01 * k:.2f},0.3\n" for k in range(6)
)


@pytest.mark.parametrize(
    ("name", "text", "needles"),
    [
        ("missing_column.csv", GOOD.replace(",knee", ",ankle"), ["missing_column.csv", "knee"]),
        ("nan.csv", GOOD.replace("0.2,0.02", "0.2,nan"), ["nan.csv", "row"]),
        ("time.csv", GOOD.replace("0.3,0.02", "0.1,0.02"), ["time.csv", "row"]),
        ("empty.csv", "", ["empty.csv"]),
    ],
)
def test_bad_reference_csv_gives_one_line_error(tmp_path, name, text, needles):
    """A bad CSV gives one line on stderr naming the file and the row/column, exit ≠ 0."""
    proc = _cli("--reference", _csv(tmp_path / name, text), "--iterations", "1")
    _assert_clean_error(proc, *needles)


def test_unreadable_reference_file(tmp_path):
    """A missing CSV path is a one-line error naming it."""
    _assert_clean_error(_cli("--reference", str(tmp_path / "absent.csv")), "absent.csv")


def test_bad_option_values_exit_non_zero(capsys):
    """--iterations 0 is refused by the spec's validation: one line naming the option, exit 2."""
    assert run_cli.main(["--iterations", "0", "--gain-hold", "0"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--iterations must be" in err[0] and "--gain-hold must be" in err[0]


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (("--gain-timing", "deferred", "--walk", "2"), ("--gain-timing", "not a --walk")),
        (("--gain-timing", "deferred", "--continuous"), ("--gain-timing", "--control-period")),
        (("--gain-hold", "2", "--continuous"), ("--gain-hold", "sampled controller")),
        (("--gain-hold", "0"), ("--gain-hold", "must be a whole number >= 1")),
    ],
)
def test_gain_timing_outside_the_sampled_trials_is_refused(extra, needles):
    """--gain-timing / --gain-hold with --walk or --continuous, or a hold < 1: one line."""
    _assert_clean_error(_cli(*extra), *needles)


def test_reference_in_degrees_is_refused(tmp_path):
    """A CSV in degrees leaves the URDF's limits: one line saying SI units are expected."""
    text = "t,hip_vertical,thigh,knee\n" + "".join(
        f"{0.1 * k:.1f},0.02,{70 + k},{10 + k}\n" for k in range(6)
    )
    proc = _cli("--reference", _csv(tmp_path / "deg.csv", text))
    _assert_clean_error(proc, "deg.csv", "'thigh'", "SI units")


def test_viz_serves_without_a_display_and_prints_its_url():
    """--viz with no DISPLAY serves on 127.0.0.1, prints the URL, plays and exits 0."""
    import os

    env = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    proc = run_module(
        "robots.prosthesis.run",
        "--iterations",
        "1",
        "--duration",
        "0.2",
        "--quiet",
        "--viz",
        timeout=120,
        env=env,
    )
    assert proc.returncode == 0, proc.stderr
    assert "http://127.0.0.1:" in proc.stdout


def test_viz_on_a_busy_port_is_a_one_line_error():
    """--viz --port P with P taken exits non-zero with one line naming the port."""
    import socket

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = _cli(
            "--iterations", "1", "--duration", "0.1", "--quiet", "--viz", "--port", str(port)
        )
    _assert_clean_error(proc, str(port), "in use")


def test_rbc_console_script_runs_every_subcommand(capsys):
    """``rbc`` lists its subcommands; each names a module with a main; bad input exits 2."""
    from robots import commands

    assert commands.main([]) == 0
    listing = capsys.readouterr().out
    for name, (module, _) in commands.COMMANDS.items():
        assert name in listing
        assert callable(importlib.import_module(module).main), module
    assert commands.main(["nope"]) == 2
    assert "unknown command 'nope'" in capsys.readouterr().err
    assert commands.main(["run", "--iterations", "0"]) == 2
    assert "--iterations must be" in capsys.readouterr().err
