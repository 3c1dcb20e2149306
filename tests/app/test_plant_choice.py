"""The plant choice: ``PlantSpec`` (Pinocchio or MuJoCo) in the spec and ``--plant`` per command.

The spec validates the plant's fields once (every problem in one message, valid choices
listed); the leg's nominal run on MuJoCo with the belt as a force reproduces the Pinocchio
run, and on MuJoCo's own contact completes and tracks; every offline command takes
``--plant`` and either completes on MuJoCo or refuses it in one line saying why.
"""

from __future__ import annotations

import json
import pickle
from dataclasses import replace

import numpy as np
import pytest

from app.build import run
from app.realtime import parts
from app.spec import (
    DeviceSpec,
    ExperimentSpec,
    LearningSpec,
    PlantSpec,
    ReferenceSpec,
    RobotSpec,
    validate,
)
from rbc.exceptions import ParameterError
from rbc.hold import HoldIntegrator
from rbc.mujoco_plant import MujocoPlant
from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
from robots.double_pendulum.urdf_gen import SHIPPED as PENDULUM
from robots.prosthesis.definition import LEG
from robots.prosthesis.parameters import NOMINAL
from tests.utils import run_module

#: The nominal leg, one trial of 0.6 s (the first ILC trial: no feedforward yet).
NOMINAL_RUN = ExperimentSpec(
    RobotSpec(definition=LEG), ReferenceSpec(duration=0.6), learning=LearningSpec(iterations=1)
)


def test_every_plant_problem_is_listed_at_once():
    """An unknown engine lists the engines; MuJoCo's bad fields all in one message."""
    with pytest.raises(ParameterError, match="'pinocchio', 'mujoco'"):
        validate(replace(NOMINAL_RUN, plant=PlantSpec(engine="bullet")))
    bad = PlantSpec("mujoco", "glue", "Verlet", 0.0, "sticky", -1.0)
    spec = replace(NOMINAL_RUN, robot=RobotSpec(definition=LEG, perturbation={"P1": 1.3}))
    with pytest.raises(ParameterError) as err:
        validate(replace(spec, plant=bad))
    message = str(err.value)
    assert "\n" not in message
    for needle in (
        "plant.contact 'glue'",
        "'force', 'mujoco'",
        "plant.integrator 'Verlet'",
        "'RK4'",
        "plant.friction 'sticky'",
        "'smooth'",
        "plant.timestep must be a finite number > 0",
        "plant.damping_ratio must be a finite number >= 0",
        "robot.perturbation",
    ):
        assert needle in message, needle


def test_mujoco_options_need_the_mujoco_engine():
    """MuJoCo's fields with the Pinocchio plant are refused, naming them."""
    plant = PlantSpec(contact="force", timestep=1e-3)
    with pytest.raises(ParameterError, match=r"plant.contact, plant.timestep .*'mujoco'"):
        validate(replace(NOMINAL_RUN, plant=plant))
    assert PlantSpec("mujoco").contact_mode == "mujoco"  # MuJoCo's own contact by default
    assert PlantSpec("mujoco", "force").contact_mode == "force"


@pytest.fixture(scope="module")
def pinocchio_run():
    """The nominal leg's first trial on the Pinocchio plant."""
    return run(NOMINAL_RUN).final_result


def rmse(result) -> np.ndarray:
    """Tracking RMSE per joint, shape (3,) [m, rad, rad]."""
    return np.sqrt(np.mean((result.q - result.r) ** 2, axis=0))


def test_mujoco_with_the_belt_as_a_force_reproduces_the_pinocchio_run(pinocchio_run):
    """Same equations, another integrator: q within 1e-7 (measured 1.3e-9), u within 0.1."""
    result = run(replace(NOMINAL_RUN, plant=PlantSpec("mujoco", "force"))).final_result
    np.testing.assert_allclose(result.q, pinocchio_run.q, atol=1e-7, rtol=0)
    np.testing.assert_allclose(result.u, pinocchio_run.u, atol=0.1, rtol=0)
    np.testing.assert_allclose(result.contact_force, pinocchio_run.contact_force, atol=1e-2)
    assert pinocchio_run.contact_force[:, 2].max() > 500.0  # it stands on the belt


def test_mujocos_own_contact_completes_and_tracks(pinocchio_run):
    """MuJoCo's contact (the default with --plant mujoco): RMSE ≤ (30 mm, 8 mrad, 15 mrad).

    Measured (24 µm, 1.7 mrad, 0.86 mrad) against (7.3 µm, 93 µrad, 34 µrad) on the
    Pinocchio plant: MuJoCo's normal force is the belt's spring, its friction Coulomb's on
    the slip (the controller's model: β F_Z always) and its damped normal adds to the peak
    force (936 N against 760 N).
    """
    result = run(replace(NOMINAL_RUN, plant=PlantSpec("mujoco"))).final_result
    assert result.t[-1] == pytest.approx(0.6)
    assert np.all(rmse(result) <= [0.03, 0.008, 0.015]), rmse(result)
    assert np.all(rmse(pinocchio_run) < rmse(result))  # the independent plant is harder
    force = result.contact_force
    assert (force[:, 2] > 0.0).mean() > 0.5  # mostly standing on the belt
    tangential = np.hypot(force[:, 0], force[:, 1])
    assert np.all(tangential <= NOMINAL.beta * force[:, 2] * (1 + 1e-6) + 1e-9)  # the cone


def _one_line_refusal(proc, *needles: str) -> None:
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


@pytest.mark.parametrize(
    ("module", "args", "needles"),
    [
        ("robots.prosthesis.robustness", [], ["--plant mujoco", "P1…P8", "--plant pinocchio"]),
        ("robots.prosthesis.sweep", ["--batch"], ["--plant mujoco", "P1…P8"]),
        ("robots.prosthesis.sweep", [], ["--plant mujoco", "P1…P8"]),
        ("robots.prosthesis.device_table", [], ["--plant mujoco", "+30 %"]),
        ("robots.prosthesis.table3", ["--perturb", "all=1.3"], ["--perturb", "P1…P8"]),
        ("robots.prosthesis.walking", ["--perturb", "P1=1.3"], ["--perturb", "P1…P8"]),
        ("robots.prosthesis.run", ["--perturb", "P1=1.3"], ["--perturb", "--plant 'pinocchio'"]),
    ],
)
def test_commands_refuse_mujoco_in_one_line_where_it_has_no_meaning(module, args, needles):
    """The changed P1…P8 are the analytic plant's: refused before any run, the reason given."""
    _one_line_refusal(run_module(module, *args, "--plant", "mujoco"), *needles)


def test_a_mujoco_contact_without_mujoco_is_refused():
    """--mujoco-contact with the default Pinocchio plant names --plant."""
    proc = run_module("robots.prosthesis.run", "--mujoco-contact", "force", "--duration", "0.1")
    _one_line_refusal(proc, "--mujoco-contact", "--plant 'mujoco'")


def _json_metrics(proc) -> dict:
    assert proc.returncode == 0, proc.stderr[-2000:]
    return json.loads(proc.stdout)


def test_the_leg_run_and_its_walk_complete_on_mujoco():
    """robots.prosthesis.run on MuJoCo (trials and --walk): finite metrics, the help's default."""
    for extra in (["--iterations", "1", "--duration", "0.3"], ["--walk", "1"]):
        metrics = _json_metrics(
            run_module("robots.prosthesis.run", "--plant", "mujoco", "--json", "--quiet", *extra,
                       timeout=300)
        )  # fmt: skip
        assert metrics["plant"] == "mujoco (mujoco contact, RK4 at 0.0001 s, smooth friction)"
        rmse = metrics["final"]["rmse"] if "final" in metrics else metrics["rmse"]  # a walk
        assert np.all(np.isfinite(rmse)) and max(rmse) < 0.05, metrics
    help_text = " ".join(run_module("robots.prosthesis.run", "--help").stdout.split())
    assert "--plant {pinocchio,mujoco}" in help_text and "(default: pinocchio)" in help_text


@pytest.mark.parametrize("contact", [[], ["--contact-frame", "tip", "--plane-height", "-0.5"]])
def test_track_completes_on_mujoco_for_any_urdf(contact):
    """``python -m app.track`` on MuJoCo, with and without a contact plane: finite metrics."""
    metrics = _json_metrics(
        run_module(
            "app.track", "--urdf", str(PENDULUM.urdf_path), "--reference",
            str(PENDULUM.reference_path), "--iterations", "1", "--duration", "0.3",
            "--plant", "mujoco", "--json", "--quiet", *contact, timeout=300,
        )
    )  # fmt: skip
    assert np.all(np.isfinite(metrics["rmse"])), metrics


@pytest.mark.parametrize(
    ("module", "args"),
    [
        ("robots.prosthesis.table3",
         ["--controllers", "pd-gravity", "--iterations", "1", "--duration", "0.2", "--quiet"]),
        ("robots.prosthesis.walking", ["--laws", "computed-torque", "--strides", "1", "--quiet"]),
        ("robots.prosthesis.fault_campaign", ["--duration", "0.1", "--iterations", "1"]),
    ],
)  # fmt: skip
def test_leg_commands_complete_on_mujoco(module, args):
    """table3, walking and the fault campaign run on MuJoCo's own contact: exit 0, a table."""
    proc = run_module(module, *args, "--plant", "mujoco", timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "|" in proc.stdout and "nan" not in proc.stdout.split("|", 1)[1].lower()


@pytest.mark.parametrize(
    ("module", "refused"),
    [
        ("robots.prosthesis.run", False),
        ("robots.prosthesis.table3", False),
        ("robots.prosthesis.walking", False),
        ("robots.prosthesis.fault_campaign", False),
        ("app.track", False),
        ("robots.prosthesis.robustness", True),
        ("robots.prosthesis.sweep", True),
        ("robots.prosthesis.device_table", True),
    ],
)
def test_every_offline_command_states_the_plant_option(module, refused):
    """``--help``: --plant's choices and default, and whether the command refuses MuJoCo."""
    proc = run_module(module, "--help")
    assert proc.returncode == 0, proc.stderr
    text = " ".join(proc.stdout.split())
    assert "--plant {pinocchio,mujoco}" in text and "(default: pinocchio)" in text
    assert ("'mujoco' is refused here" in text) == refused


def test_the_simulated_device_steps_the_mujoco_plant():
    """The real-time loop's parts on ``--plant mujoco``: the device steps MuJoCo.

    The device's backend (the plant pickled to its process) steps it through the OSL-class
    lag as the offline hold does.
    """
    spec = replace(NOMINAL_RUN, device=DeviceSpec(model="osl"), plant=PlantSpec("mujoco"))
    run_parts = parts(spec)
    assert isinstance(run_parts.plant, MujocoPlant)
    device = SimulatedDeviceSpec(
        pickle.loads(pickle.dumps(run_parts.plant)), run_parts.plant_robot, run_parts.model,
        run_parts.x0,
    )  # fmt: skip
    backend = SimulatedBackend(device)
    u = np.array([500.0, 10.0, 2.0])
    for k in range(20):
        backend.actuate(k * 1e-3, (k + 1) * 1e-3, u, False)
    actuator = run_parts.model.actuator(run_parts.plant_robot)
    hold = HoldIntegrator(run_parts.plant, max_step=1e-3, rtol=1e-7, atol=1e-9)
    x = run_parts.x0
    for k in range(20):
        x = hold.advance(k * 1e-3, (k + 1) * 1e-3, x, u, actuator)
    np.testing.assert_allclose(backend.x, x, atol=1e-12, rtol=0)


def test_the_realtime_command_takes_the_plant_and_refuses_it_on_hardware():
    """``--plant`` is the simulated device's engine: with ``--backend osl`` one line."""
    proc = run_module(
        "robots.prosthesis.realtime", "--backend", "osl", "--osl-offline", "--plant", "mujoco"
    )
    _one_line_refusal(proc, "--plant mujoco", "--backend sim")
    text = " ".join(run_module("robots.prosthesis.realtime", "--help").stdout.split())
    assert "--plant {pinocchio,mujoco}" in text
