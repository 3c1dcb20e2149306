"""Guards of the simulator and the result writer: clear stops, nothing half-written."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from app.output import write_json, write_results
from app.trials import CONTROL_PERIOD
from controllers.pd_sdre import PdSdre
from rbc.exceptions import DivergenceError, NonFiniteError
from rbc.simulation import RigidBodyPlant, simulate
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import X_INITIAL
from tests.utils import leg


class _Reference:
    """A constant reference that turns NaN after ``bad_after`` seconds."""

    def __init__(self, bad_after: float = np.inf) -> None:
        self.bad_after = bad_after

    def __call__(self, t):
        r = X_INITIAL[:3].copy()
        if t >= self.bad_after:
            r[1] = np.nan
        return r, np.zeros(3), np.zeros(3)

    def evaluate(self, t):
        rows = [self(x) for x in np.atleast_1d(t)]
        return tuple(np.array([row[i] for row in rows]) for i in range(3))


def test_nan_in_the_reference_stops_naming_tick_and_signal():
    """A NaN reference at t = 0.05 s raises NonFiniteError naming 'reference' and tick 50."""
    robot = leg()
    ctrl = PdSdre(robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    with pytest.raises(NonFiniteError, match=r"reference at tick 50 \(t = 0\.050000 s\)"):
        simulate(
            RigidBodyPlant(robot),
            ctrl,
            _Reference(0.05),
            X_INITIAL,
            0.2,
            control_period=CONTROL_PERIOD,
        )


def test_divergence_is_reported_not_propagated():
    """An unpowered leg without a belt falls; the run stops with a DivergenceError."""
    robot = leg()
    ctrl = PdSdre(robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R), effort_limit=np.zeros(3))
    with pytest.raises(DivergenceError, match="hip_vertical"):
        simulate(
            RigidBodyPlant(robot),
            ctrl,
            _Reference(),
            X_INITIAL,
            2.0,
            control_period=CONTROL_PERIOD,
            position_limits=(robot.lower, robot.upper),
            joint_names=robot.joint_names,
        )


def test_a_failing_writer_leaves_the_previous_results(tmp_path):
    """If one file cannot be written, none of the new files replace the old ones."""
    write_results(
        tmp_path,
        {"a.json": lambda p: write_json(p, {"v": 1}), "b.json": lambda p: write_json(p, {"v": 1})},
    )

    def broken(path):
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_results(tmp_path, {"a.json": lambda p: write_json(p, {"v": 2}), "b.json": broken})
    assert json.loads((tmp_path / "a.json").read_text()) == {"v": 1}
    assert json.loads((tmp_path / "b.json").read_text()) == {"v": 1}
    assert not list(tmp_path.glob(".staging-*"))


def test_ctrl_c_mid_run_keeps_the_previous_results(tmp_path):
    """SIGINT during a run: exit 130, a line saying so, the old metrics.json untouched."""
    old = {"old": True}
    (tmp_path / "metrics.json").write_text(json.dumps(old))
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "robots.prosthesis.run",
            "--iterations",
            "10",
            "--quiet",
            "--out",
            str(tmp_path),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        # a shell's background job (`pytest &`) ignores SIGINT, and a child inherits that:
        # the run would ignore the Ctrl-C and finish with 0
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    # wait until the trials are under way (the first learning-curve line is printed)
    deadline = time.monotonic() + 120.0
    while time.monotonic() < deadline:
        line = proc.stdout.readline()
        if not line or "iteration" in line:  # EOF (the run ended early) or under way
            break
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert "no new results were written" in err
    assert json.loads((tmp_path / "metrics.json").read_text()) == old
    assert not list(tmp_path.glob(".staging-*"))


def test_json_output_is_strict():
    """NaN and infinities are written as null: every JSON file the commands write parses."""
    from app.output import json_text

    text = json_text({"rmse": [float("nan"), 1.0], "peak": np.float64("inf"), "n": np.int64(3)})
    assert json.loads(text) == {"rmse": [None, 1.0], "peak": None, "n": 3}
