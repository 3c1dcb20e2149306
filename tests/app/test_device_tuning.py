"""Device-aware gains, the device options of the commands, and the shipped human gait."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.device_tuning import (
    PHASE_MARGIN,
    device_tuning,
    joint_margins,
    loop_margins,
)
from app.tuning import default_tuning
from estimators import FilteredDifference
from rbc.device import IDEAL, OSL
from rbc.feasibility import feasibility_report
from rbc.model import RobotModel
from rbc.trajectory import load_csv
from robots.prosthesis import run as run_cli
from robots.prosthesis.human_gait import (
    CSV_PATH,
    PEAK_PENETRATION,
    STRIDE_PERIOD,
    foot_depth,
    human_reference,
)
from robots.prosthesis.parameters import NOMINAL
from tests.utils import LEG_URDF


@pytest.fixture(scope="module")
def leg() -> RobotModel:
    return RobotModel.from_urdf(LEG_URDF)


Q0 = np.array([0.0258, 1.131, 0.0876])


def test_device_gains_keep_the_phase_margin(leg):
    """On the OSL device every joint keeps ≥ 45° of phase margin and a gain margin > 2."""
    tuning = device_tuning(leg, Q0, OSL)
    m = loop_margins(tuning, OSL)
    assert np.all(m.phase_margin >= PHASE_MARGIN - 1e-6)
    assert np.all(m.gain_margin > 2.0)
    rule = loop_margins(default_tuning(leg, Q0, control_period=1e-3), OSL)
    assert rule.phase_margin.min() < PHASE_MARGIN  # the plain rule does not survive the device
    assert np.all(np.asarray(tuning.omega) <= np.asarray(rule.omega) + 1e-9)


def test_ideal_device_leaves_the_rule_alone(leg):
    """Without lag or delay beyond the hold, the caps do not bind: the rule's own ω."""
    fast = IDEAL.with_(period=1e-4)
    np.testing.assert_allclose(
        device_tuning(leg, Q0, fast).omega, default_tuning(leg, Q0, control_period=1e-4).omega
    )


def test_margins_match_the_loop(leg):
    """|L(jω_c)| = 1 at the reported crossover and the phase there is −180° + margin."""
    w_c, pm, gm, w_p = joint_margins(60.0, 1.0, 2 * np.pi * 50, 1.5e-3)
    s = 1j * w_c
    L = (2 * 60 * s + 3600) / s**2 * (2 * np.pi * 50) / (s + 2 * np.pi * 50) * np.exp(-s * 1.5e-3)
    assert abs(abs(L) - 1.0) < 1e-9
    s = 1j * w_p
    L = (2 * 60 * s + 3600) / s**2 * (2 * np.pi * 50) / (s + 2 * np.pi * 50) * np.exp(-s * 1.5e-3)
    assert abs(1.0 / abs(L) - gm) < 1e-9 and abs(np.angle(L)) > np.pi - 1e-6
    assert 40.0 < pm < 50.0


def test_estimator_delay_softens_the_gains(leg):
    """The filtered difference's stated delay lowers the device-aware bandwidths."""
    extra = FilteredDifference(leg, OSL).added_delay
    soft = device_tuning(leg, Q0, OSL, added_delay=extra)
    assert np.all(np.asarray(soft.omega) < np.asarray(device_tuning(leg, Q0, OSL).omega))
    assert np.all(loop_margins(soft, OSL, extra).phase_margin >= PHASE_MARGIN - 1e-6)


def test_human_gait_fits_the_belt(leg):
    """The shipped human stride: touch-down at t = 0, 2.0 cm deepest penetration, within limits."""
    from robots.prosthesis.experiment import belt

    ref = human_reference(strides=1)
    t = np.linspace(0.0, STRIDE_PERIOD, 2001)
    depth = foot_depth(ref.evaluate(t)[0]) - NOMINAL.S_z
    assert abs(depth.max() - PEAK_PENETRATION) < 1e-6
    assert abs(depth[0]) < 1e-9 and depth[5] > 0.0  # touching down at t = 0
    report = feasibility_report(leg, human_reference(strides=2), belt(leg))
    assert report.within_limits
    shipped = load_csv(CSV_PATH, leg.joint_names, periodic=True)
    np.testing.assert_allclose(shipped.evaluate(t[::50])[0], ref.evaluate(t[::50])[0], atol=2e-4)


def test_run_with_device_and_estimator_reports_the_estimator(capsys):
    """--device osl --estimator ekf --gains device: the JSON has the estimator's errors."""
    code = run_cli.main(
        [
            "--device",
            "osl",
            "--estimator",
            "ekf",
            "--gains",
            "device",
            "--iterations",
            "1",
            "--duration",
            "0.25",
            "--json",
            "--reference",
            "human",
            "--drop-rate",
            "0.1",
        ]
    )
    assert code == 0
    metrics = json.loads(capsys.readouterr().out)
    assert metrics["estimator"] == "ekf" and metrics["gains"] == "device"
    assert len(metrics["estimator_rmse_q"]) == 3 and max(metrics["estimator_rmse_q"]) < 1e-3
    assert metrics["faults_injected"] > 0 and metrics["faults_flagged"] > 0
    assert metrics["device_tuning"]["phase_margin"][2] >= PHASE_MARGIN - 1e-6


def test_device_knobs_need_a_device(capsys):
    """--encoder-bits without --device is a one-line error (exit 2)."""
    assert run_cli.main(["--encoder-bits", "12"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "--encoder-bits" in err[0] and "give --device 'osl'" in err[0]
