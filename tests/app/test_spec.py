"""The experiment specification: validated once, built and run as the commands run it."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app import ExperimentSpec, build, run, validate
from app.cli import realtime as realtime_cli
from app.cli import track as track_cli
from app.realtime import parts
from app.spec import (
    ControllerSpec,
    DeviceSpec,
    LearningSpec,
    OutputSpec,
    ReferenceSpec,
    RobotSpec,
    TimingSpec,
)
from estimators.ekf import RigidBodyEkf
from rbc.exceptions import ParameterError
from robots.double_pendulum.urdf_gen import SHIPPED as PENDULUM
from robots.prosthesis import realtime as leg_realtime
from robots.prosthesis.definition import LEG

URDF = RobotSpec(urdf=str(PENDULUM.urdf_path))
CSV = ReferenceSpec(str(PENDULUM.reference_path), duration=0.2)


def test_every_problem_is_named_in_one_error():
    """Three bad fields give one ParameterError naming each and the valid choices."""
    spec = ExperimentSpec(
        URDF,
        ReferenceSpec("auto", duration=-1.0),
        ControllerSpec(gains="rule", gain_hold=0),
        DeviceSpec(encoder_bits=12),
    )
    with pytest.raises(ParameterError) as info:
        validate(spec)
    message = str(info.value)
    for needle in (
        "reference.duration",
        "controller.gains 'rule' is not one of 'nominal', 'device'",
        "controller.gain_hold",
        "device.encoder_bits change a device",
    ):
        assert needle in message, message
    assert "\n" not in message


def test_a_robot_definition_checks_its_laws():
    """An unknown law for the leg lists the leg's laws (Table 3's), not the URDF robots'."""
    with pytest.raises(ParameterError, match="integral-sdre-smc"):
        validate(ExperimentSpec(RobotSpec(definition=LEG), controller=ControllerSpec("mpc")))


def test_the_command_runs_the_spec_of_its_options(tmp_path, capsys):
    """``app.track --json`` prints what ``run`` of the same spec gives; ``write`` the same."""
    argv = ["--urdf", str(PENDULUM.urdf_path), "--reference", str(PENDULUM.reference_path)]
    argv += ["--duration", "0.2", "--iterations", "2", "--gain-timing", "deferred", "--json"]
    assert track_cli.main(argv) == 0
    printed = json.loads(capsys.readouterr().out)
    spec = ExperimentSpec(
        URDF,
        CSV,
        ControllerSpec("ilc-pd-sdre-smc", gain_timing="deferred"),
        learning=LearningSpec(iterations=2),
        output=OutputSpec(normalisation=1.0),
    )
    assert track_cli.spec_from_args(track_cli.build_parser().parse_args(argv)) == spec
    result = run(spec)
    assert json.loads(result.to_json()) == printed
    assert printed["gain_timing"] == {"gain_timing": "deferred", "gain_hold": 1}
    written = result.write(tmp_path / "out")
    assert [p.name for p in written] == ["metrics.json", "timeseries.csv"]
    assert json.loads((tmp_path / "out" / "metrics.json").read_text()) == printed
    rows = np.loadtxt(tmp_path / "out" / "timeseries.csv", delimiter=",", skiprows=1)
    np.testing.assert_allclose(rows[:, 0], result.final_result.t, rtol=1e-8)


def test_build_assembles_what_the_spec_says():
    """Gain timing, device model, estimator and period reach the law, the device, the plant."""
    spec = ExperimentSpec(
        URDF,
        CSV,
        ControllerSpec(gains="device", gain_timing="deferred", gain_hold=2),
        DeviceSpec("osl"),
        timing=TimingSpec(control_period=2e-3),
    )
    e = build(spec)
    assert e.law.defer_gain and e.law.gain_hold == 2
    assert e.device.period == 2e-3 and e.margins is not None
    assert e.simulate_kwargs["control_period"] == 2e-3 and "device" in e.simulate_kwargs


def test_realtime_defaults_build_the_deferred_law_on_the_osl_model():
    """The leg's real-time command: device model osl, EKF, device gains, deferred gain."""
    args = leg_realtime.build_parser().parse_args(["--duration", "0.5"])
    spec = leg_realtime.spec_from_args(args)
    assert (spec.device.model, spec.estimator.name, spec.controller.gains) == (
        "osl",
        "ekf",
        "device",
    )
    loop = parts(spec)
    assert loop.law.defer_gain and isinstance(loop.estimator, RigidBodyEkf)
    assert loop.model.period == realtime_cli.loop_period(args) == 1e-3
    np.testing.assert_array_equal(loop.x0, LEG.initial_state(spec, loop.reference, loop.robot))
