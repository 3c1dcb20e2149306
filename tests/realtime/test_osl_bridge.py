"""The Open Source Leg SDK bridge, against the SDK's own offline actuators.

The SDK (``opensourceleg`` 3.5, NumPy < 2) lives in its own environment, ``.venv-osl``,
which ``.ci/run`` makes. The test skips, saying why, only where that environment is
absent and CI is not running; under CI a missing environment is a failure.
"""

from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

import urdf
from estimators import FilteredDifference
from rbc.model import RobotModel
from realtime.bridge import osl_python, start_osl_bridge
from realtime.loop import LoopConfig
from realtime.safety import SafetyConfig
from realtime.session import run_session
from tests import realtime_fixtures as fx

#: Retried (twice at most; assertions unchanged) for one external cause only: the other jobs
#: on this 2-core VM stall even a bare SCHED_FIFO sleeper for 17-34 ms at times (load 4-5)
#: and a test's loop or device process for up to 100 ms, which trips the watchdog, the
#: device's 50 ms command timeout or loop_overrun before the rule a test asks for. The
#: tests' own timing assumptions (an unstable law racing the velocity limit, a fixed wait
#: before SIGINT, tick 0 logged under device seq -1) are gone.
pytestmark = pytest.mark.flaky(reruns=2)

PYTHON = osl_python()

if PYTHON is None:
    if os.environ.get("CI"):
        raise RuntimeError("CI must provide .venv-osl (opensourceleg 3.5); see .ci/run")
    pytest.skip(
        "no Open Source Leg SDK environment (.venv-osl or $RBC_OSL_PYTHON); .ci/run makes it",
        allow_module_level=True,
    )


def test_bridge_drives_offline_dephy_actuators(tmp_path):
    """The bridge gives the SDK exactly the torques the loop sends.

    Through the bridge the loop enables two offline Dephy actuators, every command it
    sends is the torque the SDK was given (reported back by its seq), and the run ends
    disabled with the actuators stopped.
    """
    robot = RobotModel.from_urdf(urdf.path("double_pendulum"))
    device = start_osl_bridge(
        robot,
        fx.DEVICE,
        ["/dev/ttyACM0", "/dev/ttyACM1"],
        [41.5, 41.5],
        offline=True,
        python=PYTHON,
        priority=fx.PRIORITY,
    )
    log = tmp_path / "bridge.parquet"
    law = fx.PushedLaw(robot, 0.5)  # offline positions read 0: a small, steady command
    result = run_session(
        device,
        law,
        fx.reference(robot),
        robot,
        fx.DEVICE,
        LoopConfig(period=fx.PERIOD, duration=0.2, priority=fx.PRIORITY),
        estimator=FilteredDifference(robot, fx.DEVICE),
        safety=SafetyConfig(watchdog=0.1),
        log_path=log,
    )
    s = result.summary
    assert [t["rule"] for t in s.trips] == ["end"] and s.disabled
    assert device.process.returncode == 0  # CLOSE: zero torque, stop(), exit
    frame = pd.read_parquet(log)
    fresh = frame[frame["fresh"]].set_index("meas_seq")
    sent = frame.set_index("tick")[["u.shoulder", "u.elbow"]]
    # the effort in a sample is the one acting at its instant: the command of the previous
    # device tick, named by that tick's command seq
    pairs = [
        (j, fresh.loc[j - 1, "command_seq"])
        for j in fresh.index
        if j - 1 in fresh.index and fresh.loc[j - 1, "command_seq"] >= 0
    ]
    assert len(pairs) > 10
    applied = np.array([fresh.loc[j, ["tau.shoulder", "tau.elbow"]] for j, _ in pairs], float)
    commanded = sent.loc[[c for _, c in pairs]].to_numpy()
    np.testing.assert_array_equal(applied, commanded)
    assert np.all(frame["q_meas.shoulder"] == 0.0)  # the SDK's offline position
    assert np.all(np.isnan(frame["q_true.shoulder"]))  # a real device has no true state
