"""``--contact-force``: the spec field, its refusals, and the OSL run with the load cell."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from app.build import build
from app.cli.experiment import flag_names
from app.cli.spec import experiment_spec
from app.spec import ControllerSpec, DeviceSpec, RobotSpec, TimingSpec
from rbc.contact import MeasuredContact
from rbc.exceptions import ParameterError
from robots.prosthesis.device_table import Case, case_spec


def test_the_osl_load_cell_on_the_model_plant_tracks_like_the_model():
    """OSL device + EKF + device gains, one trial on the Pinocchio plant: RMSE within 5 %.

    The reading is the same force plus 2 N of noise and resolution, one tick late: the
    force changes by k_b ḋ T ≈ 37 kN/m × 0.1 m/s × 1 ms ≈ 4 N over the tick, ≈ 1 % of the
    stance force, and the first trial's error is the feedback's (the ILC has not learnt):
    measured 0.1 %, 1.0 %, 0.7 % apart (hip, thigh, knee).
    """
    spec = case_spec(Case("ekf", "device", iterations=1))
    rmse = []
    for contact_force in ("model", "measured"):
        controller = replace(spec.controller, contact_force=contact_force)
        rmse.append(build(replace(spec, controller=controller)).run().run.final.metrics.rmse)
    np.testing.assert_allclose(rmse[1], rmse[0], rtol=0.05)


def test_measured_contact_force_is_refused_where_it_cannot_work():
    """One line each: no load cell, no sampled controller, a law that cannot read it."""
    spec = case_spec(Case("ekf", "device", iterations=1))
    measured = replace(spec.controller, contact_force="measured")
    ideal = replace(spec, controller=measured, device=DeviceSpec(), estimator=spec.estimator)
    with pytest.raises(ParameterError, match=r"load cell.*'ideal' has none.*osl"):
        build(ideal)
    continuous = replace(spec, controller=measured, timing=TimingSpec(control_period=None))
    with pytest.raises(ParameterError, match="sampled controller"):
        build(continuous)
    law = replace(spec, controller=ControllerSpec("pd-gravity", contact_force="measured"))
    with pytest.raises(ParameterError, match=r"reads the load cell.*pd-gravity"):
        build(law)
    with pytest.raises(ParameterError, match=r"contact_force.*model.*measured"):
        build(replace(spec, controller=replace(spec.controller, contact_force="spring")))


def test_the_cli_option_reaches_the_spec_and_defaults_to_the_model():
    """``--contact-force measured`` sets the spec; without it the model's force (no change)."""
    from robots.prosthesis.run import build_parser

    parser = build_parser()
    for argv, expected in (([], "model"), (["--contact-force", "measured"], "measured")):
        args = parser.parse_args(argv)
        assert experiment_spec(args, RobotSpec()).controller.contact_force == expected
    assert flag_names("controller.contact_force") == "--contact-force"


def test_the_law_and_the_estimator_share_the_load_cells_contact():
    """Under 'measured' the law's u_add and the EKF's prediction read one MeasuredContact.

    It carries the belt model for the EKF's linearised stiffness; under 'model' both keep
    the belt model itself.
    """
    spec = case_spec(Case("ekf", "device", iterations=1))
    experiment = build(replace(spec, controller=replace(spec.controller, contact_force="measured")))
    contact = experiment.law.compensation.contact
    assert isinstance(contact, MeasuredContact) and contact.model is not None
    assert experiment.estimator.dynamics.contact is contact
    assert contact.stiffness == experiment.contact.stiffness
    default = build(spec)
    assert default.estimator.dynamics.contact is default.contact
    assert default.law.compensation.contact is default.contact
