"""Device-aware gains, the device options of the commands, and the shipped human gait."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from app.device_tuning import (
    PHASE_MARGIN,
    device_tuning,
    estimator_gains,
    joint_margins,
    lag_feedforward,
    lag_note,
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


@pytest.mark.parametrize("name", ["difference", "ekf", "sdre"])
def test_real_time_commands_design_the_gains_with_the_estimators_delay(name):
    """``robots.prosthesis.realtime`` and ``app.realtime``: the gains of estimator_gains.

    Both real-time commands build their parts through :func:`app.build.build`, so the law
    gets :func:`app.device_tuning.estimator_gains` for the estimator in the loop — for the
    filtered difference the lower bandwidth its delay allows — with the offline runs.
    """
    from app.build import build
    from app.cli import realtime as generic
    from app.spec import RobotSpec
    from robots.prosthesis import realtime as leg_command

    leg_args = leg_command.build_parser().parse_args(["--estimator", name, "--duration", "1"])
    ur5 = "tests/fixtures/urdf/ur5.urdf"
    ur5_args = generic.build_parser().parse_args(
        ["--urdf", ur5, "--reference", "auto", "--estimator", name, "--duration", "1"]
    )
    for spec in (
        leg_command.spec_from_args(leg_args),
        generic.spec_from_args(ur5_args, RobotSpec(urdf=ur5)),
    ):
        e = build(spec)
        gains = estimator_gains(e.robot, e.reference(0.0)[0], e.device, e.estimator)
        assert gains.added_delay == e.estimator.added_delay
        np.testing.assert_array_equal(e.tuning.omega, gains.tuning.omega)
        assert (name == "difference") == (gains.added_delay > 0.0)


def test_lag_feedforward_and_its_note(leg):
    """The difference's lagging velocity: 2 ζ ω τ_v per joint, said for ≥ 2 trials only."""
    est = FilteredDifference(leg, OSL)
    gains = estimator_gains(leg, Q0, OSL, est)
    share = lag_feedforward(gains.tuning, est)
    np.testing.assert_allclose(share, 2.0 * np.asarray(gains.tuning.omega) * est.delay)
    assert np.all((share > 0.3) & (share < 0.45))  # 21 rad/s x 9.0 ms
    assert "38, 38, 38 %" in lag_note(gains.tuning, est, 3)
    assert lag_note(gains.tuning, est, 1) is None
    ekf = estimator_gains(leg, Q0, OSL, None)
    assert lag_note(ekf.tuning, None, 10) is None
    stated = dataclasses.replace(gains.tuning, omega=None, zeta=None)  # as Table 2's
    assert lag_feedforward(stated, est) is None and lag_note(stated, est, 10) is None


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
