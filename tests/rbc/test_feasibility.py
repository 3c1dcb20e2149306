"""Tests of rbc.feasibility: inverse dynamics of a reference with belt contact."""

from __future__ import annotations

import numpy as np
import pytest

import urdf
from rbc.contact import PlaneContact
from rbc.exceptions import TrajectoryError
from rbc.feasibility import FeasibilityReport, feasibility_report
from rbc.model import RobotModel
from rbc.trajectory import FourierTrajectory

NAMES = ["hip_vertical", "thigh", "knee"]
BELT = -0.905  # world z of the belt [m]
K_BELT = 37000.0  # [N/m]
LEG = 0.952  # l2 + l3 [m]


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_urdf(urdf.path("prosthesis"))


def constant(q, duration=0.5, names=NAMES):
    """A trajectory at rest at q."""
    q = np.asarray(q, dtype=float)
    return FourierTrajectory(1.0, q[:, None], names, duration)


def bouncing(amplitude, period=0.5, periods=3):
    """Vertical leg whose foot moves as clearance(t) = −amplitude · sin(2πt / period)."""
    coefficients = np.zeros((3, 3))
    # foot z = −q1 − LEG for a vertical straight leg, so q1 = −(BELT + LEG) + A sin ωt
    coefficients[0, 0] = -(BELT + LEG)
    coefficients[0, 2] = amplitude  # the sin ωt term of q1
    coefficients[1, 0] = np.pi / 2
    return FourierTrajectory(period, coefficients, NAMES, period * periods)


def test_static_pose_needs_gravity(robot):
    """At rest without contact the required effort is G(q): peak = RMS = |G|, margin = |G|/limit."""
    q = np.array([0.02, 1.2, 0.3])
    report = feasibility_report(robot, constant(q), dt=0.01)
    g = robot.gravity(q)
    assert isinstance(report, FeasibilityReport)
    np.testing.assert_allclose(report.effort, np.tile(g, (report.t.size, 1)), atol=1e-9)
    np.testing.assert_allclose(report.effort_peak, np.abs(g), atol=1e-9)
    np.testing.assert_allclose(report.effort_rms, np.abs(g), atol=1e-9)
    np.testing.assert_allclose(report.margin, np.abs(g) / robot.effort_limit, atol=1e-12)
    assert report.within_limits and report.within_position_limits and report.feasible
    assert report.normal_force is None and report.stance_fraction is None


def test_static_pose_in_belt_subtracts_contact(robot):
    """Pressed into the belt, u = G − Jᵀf with F_Z = k · penetration and stance fraction 1."""
    depth = 0.01
    q = np.array([-(BELT + LEG) + depth, np.pi / 2, 0.0])  # vertical leg 1 cm into the belt
    contact = PlaneContact(robot, "foot", BELT, K_BELT, 0.2)
    report = feasibility_report(robot, constant(q), contact, dt=0.01)
    c = contact.force(q)
    assert c.normal == pytest.approx(K_BELT * depth, rel=1e-9)
    np.testing.assert_allclose(report.effort[0], robot.gravity(q) - c.generalized, atol=1e-9)
    assert report.peak_normal_force == pytest.approx(K_BELT * depth, rel=1e-9)
    assert report.stance_fraction == 1.0 and report.touchdowns == 0
    # hip: the belt pushes up by 370 N, gravity pulls down by m g
    assert report.effort[0, 0] == pytest.approx(robot.gravity(q)[0] + K_BELT * depth, rel=1e-9)


def test_bouncing_foot_contact_figures(robot):
    """A foot moving as −A sin ωt gives peak force k A, stance ½ and clearances A and A·sin(π/4)."""
    amplitude = 0.02
    contact = PlaneContact(robot, "foot", BELT, K_BELT, 0.0)
    report = feasibility_report(robot, bouncing(amplitude), contact, dt=1e-3)
    assert report.peak_normal_force == pytest.approx(K_BELT * amplitude, rel=1e-3)
    assert report.stance_fraction == pytest.approx(0.5, abs=0.01)
    assert report.touchdowns == 3
    assert report.swing_count == 2  # the first and last swings are cut by the run's ends
    assert report.peak_swing_clearance == pytest.approx(amplitude, rel=1e-3)
    assert report.min_swing_clearance == pytest.approx(amplitude * np.sin(np.pi / 4), rel=0.02)
    np.testing.assert_allclose(
        report.clearance, -amplitude * np.sin(2 * np.pi * report.t / 0.5), atol=1e-9
    )


def test_joint_order_does_not_matter(robot):
    """A trajectory with its joints in another order gives the same efforts in robot order."""
    rng = np.random.default_rng(7)
    coefficients = 0.05 * rng.normal(size=(3, 5)) + np.array([[0.0], [1.3], [0.4]])
    ordered = FourierTrajectory(1.0, coefficients, NAMES, 1.0)
    perm = [2, 0, 1]
    permuted = FourierTrajectory(1.0, coefficients[perm], [NAMES[i] for i in perm], 1.0)
    a = feasibility_report(robot, ordered, dt=0.01)
    b = feasibility_report(robot, permuted, dt=0.01)
    np.testing.assert_allclose(a.effort, b.effort, atol=1e-9)
    assert b.joint_names == NAMES


def test_limits_are_flagged(robot):
    """Efforts or positions beyond the limits clear within_limits or within_position_limits."""
    fast = FourierTrajectory(0.2, np.array([[0.0, 0.0, 0.2], [1.5, 0, 0], [0.3, 0, 0]]), NAMES)
    assert not feasibility_report(robot, fast, dt=1e-3).within_limits  # 0.2 m at 5 Hz: ~10 kN
    beyond = constant([0.0, 1.5, 2.5])  # knee upper limit is 2.2 rad
    report = feasibility_report(robot, beyond, dt=0.1)
    assert not report.within_position_limits and not report.feasible


def test_mismatched_joints_raise(robot):
    """A trajectory over other joints raises TrajectoryError listing both sets."""
    with pytest.raises(TrajectoryError, match="robot's joints"):
        feasibility_report(robot, constant([0.0, 1.5], names=["hip_vertical", "ankle"]))


def test_summary_is_a_table(robot):
    """summary() has a line per joint with its peak effort and unit, and the contact figures."""
    contact = PlaneContact(robot, "foot", BELT, K_BELT, 0.2)
    report = feasibility_report(robot, bouncing(0.01), contact, dt=2e-3)
    text = report.summary()
    lines = text.splitlines()
    assert len(lines) >= 7
    for name, unit in zip(NAMES, ["N", "N m", "N m"], strict=True):
        line = next(line for line in lines if line.startswith(name))
        assert f" {unit}" in line
    assert "peak normal force" in text and "swing clearance" in text
    assert "within limits: yes" in text
