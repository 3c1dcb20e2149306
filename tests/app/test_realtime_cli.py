"""The real-time commands: SIGINT is a safe stop with a complete log; bad input is one line."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import pandas as pd
import pytest

import urdf
from realtime.flight_log import read_metadata
from robots.double_pendulum.urdf_gen import SHIPPED
from robots.prosthesis import realtime as realtime_command

#: Retried (twice at most; assertions unchanged) for one external cause only: the other jobs
#: on this 2-core VM stall even a bare SCHED_FIFO sleeper for 17-34 ms at times (load 4-5)
#: and a test's loop or device process for up to 100 ms, which trips the watchdog, the
#: device's 50 ms command timeout or loop_overrun before the rule a test asks for. The
#: tests' own timing assumptions (an unstable law racing the velocity limit, a fixed wait
#: before SIGINT, tick 0 logged under device seq -1) are gone.
pytestmark = pytest.mark.flaky(reruns=2)

REFERENCE_PATH = SHIPPED.reference_path

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
ENV = {**os.environ, "PYTHONPATH": ROOT, "OMP_NUM_THREADS": "1"}


def test_sigint_is_a_safe_stop(tmp_path):
    """Ctrl-C during a run is a safe stop with a complete log.

    The supervisor stops by the rule 'signal', the device is disabled, the command exits
    130 with its JSON summary, and the flight log has every tick.
    """
    log = tmp_path / "sigint.parquet"
    argv = [
        sys.executable,
        "-m",
        "app.realtime",
        "--urdf",
        str(urdf.path("double_pendulum")),
        "--reference",
        str(REFERENCE_PATH),
        "--periodic",
        "--duration",
        "60",
        "--period",
        "0.005",
        "--estimator",
        "ideal",
        "--controller",
        "pd-sdre",
        "--priority",
        "10",
        "--log",
        str(log),
        "--json",
    ]
    process = subprocess.Popen(
        argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV, cwd=ROOT
    )
    # the loop runs once the writer has added a row group (1000 ticks) to the file it made
    # at the start: the file is first empty, then holds Parquet's 4-byte magic before the
    # loop starts (a wait for any growth raced that 0 -> 4 step; a fixed wait, a slow start)
    deadline = time.monotonic() + 120
    while process.poll() is None and time.monotonic() < deadline:
        if log.exists() and log.stat().st_size > len(b"PAR1"):
            break
        time.sleep(0.05)
    process.send_signal(signal.SIGINT)
    out, err = process.communicate(timeout=60)
    assert process.returncode == 130, err
    summary = json.loads(out)
    assert summary["trips"][0]["rule"] == "signal" and summary["trips"][0]["detail"] == "SIGINT"
    assert summary["faults"] == [] and summary["state"] == "disabled" and summary["disabled"]
    frame = pd.read_parquet(log)
    assert len(frame) == summary["log_rows"] > 0
    assert frame["state"].iloc[-1] == "disabled" and "signal" in set(frame["rule"].astype(str))
    assert "realtime" in read_metadata(log)["command"] and "--log" in read_metadata(log)["command"]


def test_bad_input_is_one_line(capsys):
    """Bad options give one line on stderr naming the option, exit 2, no traceback."""
    for extra, words in (
        (["--duration", "-1"], "--duration"),
        (["--stall", "0.5", "--backend", "osl"], "--stall needs --backend 'sim'"),
        (["--estimator", "measured"], "velocity sensing"),
        (["--period", "1"], "--period"),
        (["--gain-hold", "0"], "--gain-hold"),
        (["--gain-hold", "2.5"], "--gain-hold"),
        (["--spin", "-1"], "--spin must be >= 0 s"),
        (["--spin", "0.002", "--duration", "0.01"], "spin 0.002 s must be shorter"),
    ):
        try:  # the parser's errors exit; the spec's validation returns 2
            code = realtime_command.main(extra)
        except SystemExit as exit_info:
            code = exit_info.code
        assert code == 2
        lines = capsys.readouterr().err.strip().splitlines()
        assert len(lines) == 1 and words in lines[0]


def test_table2_gains_in_real_time_come_with_a_notice(monkeypatch, capsys):
    """``--gains nominal`` (Table 2's) in real time: one notice line saying why it may trip."""
    monkeypatch.setattr(realtime_command.command, "run", lambda *args, **kwargs: 0)
    for gains, expected in (("nominal", 1), ("device", 0)):
        args = realtime_command.build_parser().parse_args(["--gains", gains])
        assert realtime_command.run(args) == 0
        lines = [x for x in capsys.readouterr().err.splitlines() if "Table 2's gains" in x]
        assert len(lines) == expected
