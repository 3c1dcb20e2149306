"""The shipped robots: generated files, kinematics, and tracking with the same controller."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

import controllers
import robots
import urdf
from app.registry import ControllerSetup, build_controller
from app.track import track
from app.tuning import default_tuning
from controllers.ilc import IterativeLearning
from controllers.pd_sdre import PdSdre
from controllers.sliding_mode import SlidingMode
from rbc.feasibility import feasibility_report
from rbc.model import RobotModel, joint_kinds
from rbc.trajectory import load_csv
from robots.arm6 import urdf_gen as arm6_gen
from robots.double_pendulum import urdf_gen as pendulum_gen
from robots.prosthesis.experiment import leg_controller
from robots.prr_mixed import urdf_gen as prr_gen
from tests.utils import leg

ROBOTS_DIR = Path(robots.__file__).resolve().parent
GENERATORS = {"double_pendulum": pendulum_gen, "arm6": arm6_gen, "prr_mixed": prr_gen}

#: Largest per-joint RMSE [m or rad] after 2 ILC trials of the first 1.0 s of each shipped
#: reference (default tuning, 1 kHz). Measured: 2.8e-4, 1.1e-4, 1.1e-4; bounds ≈ 2×.
RMSE_BOUND = {"double_pendulum": 6e-4, "arm6": 2.5e-4, "prr_mixed": 2.5e-4}

#: Trial length of the tracking tests [s] (short, to keep the suite fast).
DURATION = 1.0


def _robot(name: str) -> RobotModel:
    return RobotModel.from_urdf(urdf.path(name))


def _reference(name: str, robot: RobotModel):
    return load_csv(GENERATORS[name].SHIPPED.reference_path, robot.joint_names)


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_committed_files_equal_generator_output(name):
    """urdf/<name>.urdf and robots/<name>/data/reference.csv are what the generator writes."""
    shipped = GENERATORS[name].SHIPPED
    hint = f"regenerate with: python -m robots.{name}.urdf_gen"
    assert shipped.urdf_path == urdf.path(name)
    assert urdf.path(name).read_text(encoding="utf-8") == shipped.urdf_text(), hint
    assert shipped.reference_path.read_text(encoding="utf-8") == shipped.reference_text(), hint


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_reference_is_feasible_and_a_few_seconds(name):
    """Each shipped reference needs less effort than the URDF's limits and lasts 2–10 s."""
    robot = _robot(name)
    reference = _reference(name, robot)
    report = feasibility_report(robot, reference)
    assert report.within_limits and report.within_position_limits, report.summary()
    assert 2.0 <= reference.duration <= 10.0


def test_arm6_kinematics_match_the_dh_chain():
    """The URDF's tool frame equals the UR5 DH chain at random configurations (1e-12 m)."""
    robot = _robot("arm6")
    rng = np.random.default_rng(6)
    for q in rng.uniform(-np.pi, np.pi, (20, 6)):
        pose = robot.frame_placement(q, "tool0")
        dh = arm6_gen.dh_forward(q)
        np.testing.assert_allclose(pose.translation, dh[:3, 3], atol=1e-12)
        np.testing.assert_allclose(pose.rotation, dh[:3, :3], atol=1e-12)


def test_arm6_masses_and_efforts_are_the_ur5s():
    """Link masses and effort limits of arm6 are the UR5's published values."""
    robot = _robot("arm6")
    masses = [robot.model.inertias[j].mass for j in range(1, 7)]
    np.testing.assert_allclose(masses, [3.7, 8.393, 2.275, 1.219, 1.219, 0.1879])
    np.testing.assert_allclose(robot.effort_limit, [150, 150, 150, 28, 28, 28])
    assert robot.n == 6 and joint_kinds(robot) == ["revolute"] * 6


def test_prr_mixed_mixes_joint_kinds_with_non_parallel_axes():
    """prr_mixed has prismatic and revolute joints whose world axes are not all parallel."""
    robot = _robot("prr_mixed")
    assert joint_kinds(robot) == ["prismatic", "revolute", "revolute", "prismatic"]
    q = np.array([0.3, 0.4, 0.3, 0.1])
    J = robot.frame_jacobian(q, "tip")  # (6, n)
    # world directions of the joint motions: linear part for prismatic, angular for revolute
    axes = [J[:3, 0], J[3:, 1], J[3:, 2], J[:3, 3]]
    axes = [a / np.linalg.norm(a) for a in axes]
    crosses = [np.linalg.norm(np.cross(axes[i], axes[j])) for i in range(4) for j in range(i)]
    assert sum(c > 0.5 for c in crosses) >= 3


@pytest.mark.parametrize("name", sorted(GENERATORS))
def test_robot_tracks_its_reference(name):
    """ILC + PD-SDRE + SMC keeps each robot within RMSE_BOUND; the 2nd trial beats the 1st."""
    result = track(
        urdf.path(name), GENERATORS[name].SHIPPED.reference_path, iterations=2, duration=DURATION
    )
    first, final = (max(tr.metrics.rmse) for tr in result.run.trials)
    assert final <= RMSE_BOUND[name], f"{name}: RMSE {final:.3g} > {RMSE_BOUND[name]:.3g}"
    assert final < 0.5 * first  # ILC: (1 − α) = 0.3 of the first trial's feedforward error
    assert result.run.final.metrics.saturation_fraction == [0.0] * result.robot.n
    assert type(result.controller) is PdSdre


def test_same_controller_classes_for_every_robot():
    """The leg and every shipped robot get the very same PdSdre/SlidingMode/ILC classes."""
    built = []
    for name in sorted(GENERATORS):
        robot = _robot(name)
        reference = _reference(name, robot)
        tuning = default_tuning(robot, reference(0.0)[0])
        setup = ControllerSetup(robot, reference, 0.1, tuning)
        built.append(build_controller("ilc-pd-sdre-smc", setup))
    robot = leg()
    reference = load_csv(ROBOTS_DIR / "prosthesis/data/reference.csv", robot.joint_names)
    built.append(leg_controller(robot, reference, 0.1))
    for c in built:
        assert type(c) is controllers.pd_sdre.PdSdre
        assert type(c.sliding_mode) is SlidingMode
        assert type(c.learning) is IterativeLearning
