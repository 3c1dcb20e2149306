"""The automatic reference: within position limits and a fraction of every effort limit."""

from __future__ import annotations

import numpy as np
import pytest

from rbc.auto_reference import (
    AMPLITUDE,
    EDGE_MARGIN,
    EFFORT_FRACTION,
    HOLD_FRACTION,
    POSITION_MARGIN,
    auto_reference,
    hold_fraction,
    hold_pose,
)
from rbc.exceptions import InfeasibleReferenceError, ParameterError
from rbc.feasibility import feasibility_report
from rbc.model import RobotModel
from tests.utils import PUBLIC_URDF


def _robot(name: str) -> RobotModel:
    return RobotModel.from_urdf(PUBLIC_URDF / f"{name}.urdf")


@pytest.mark.parametrize("name", ["panda", "kinova_j2s6s200", "talos_left_arm"])
def test_reference_is_within_position_and_effort_limits(name):
    """Inverse dynamics ≤ 80 % of every limit, positions ≥ 5 % of the range inside, periodic."""
    robot = _robot(name)
    auto = auto_reference(robot)
    report = feasibility_report(robot, auto.trajectory)
    assert report.within_limits and report.within_position_limits
    assert np.all(report.effort_peak <= EFFORT_FRACTION * robot.effort_limit + 1e-9)
    bounded = np.isfinite(robot.lower)
    span = (robot.upper - robot.lower)[bounded]
    assert np.all(report.position_min[bounded] >= robot.lower[bounded] + EDGE_MARGIN * span - 1e-9)
    assert np.all(report.position_max[bounded] <= robot.upper[bounded] - EDGE_MARGIN * span + 1e-9)
    caps = np.array([AMPLITUDE[kind] for kind in robot.joint_types])
    assert np.all(auto.amplitude <= caps + 1e-12) and np.all(auto.amplitude > 0)
    r0, rd0, _ = auto.trajectory(0.0)
    rT, rdT, _ = auto.trajectory(auto.trajectory.period)
    np.testing.assert_allclose(np.r_[rT, rdT], np.r_[r0, rd0], atol=1e-12)
    assert list(auto.trajectory.joint_names) == robot.joint_names


def test_hold_pose_moves_only_when_the_middle_is_too_heavy():
    """Talos' arm needs 97 % of a limit at mid-range: the pose found needs ≤ 50 %; Panda stays."""
    talos = _robot("talos_left_arm")
    middle = 0.5 * (talos.lower + talos.upper)
    assert hold_fraction(talos, middle).max() > HOLD_FRACTION
    pose = hold_pose(talos)
    assert hold_fraction(talos, pose).max() <= HOLD_FRACTION
    span = talos.upper - talos.lower
    assert np.all(pose >= talos.lower + POSITION_MARGIN * span - 1e-9)
    assert np.all(pose <= talos.upper - POSITION_MARGIN * span + 1e-9)
    panda = _robot("panda")
    np.testing.assert_array_equal(hold_pose(panda), 0.5 * (panda.lower + panda.upper))


def test_continuous_joints_are_centred_at_zero():
    """An unbounded joint holds at 0 rad and moves by the full amplitude."""
    robot = _robot("double_pendulum_continuous")
    robot.set_effort_limit([5.0, 5.0])
    auto = auto_reference(robot)
    np.testing.assert_array_equal(auto.pose, [0.0, 0.0])
    np.testing.assert_array_equal(auto.amplitude, [AMPLITUDE["continuous"]] * 2)


def test_friction_heavy_hand_gets_smaller_amplitudes():
    """The allegro hand's friction (10–12 N m of a 15 N m limit) halves the amplitudes."""
    robot = _robot("allegro_right_hand")
    auto = auto_reference(robot)
    assert auto.scale == 0.5
    assert auto.report.margin.max() <= EFFORT_FRACTION


def test_too_weak_robot_is_refused_naming_the_joint():
    """Effort limits that cannot hold UR10 against gravity: one line naming the worst joint."""
    robot = _robot("ur10")
    robot.set_effort_limit(np.full(robot.n, 1.0))
    with pytest.raises(InfeasibleReferenceError, match=r"needs \d+ % of joint '(\w+)'") as info:
        auto_reference(robot)
    assert "\n" not in str(info.value)
    named = str(info.value).split("of joint '")[1].split("'")[0]
    assert named in ("shoulder_lift_joint", "elbow_joint")  # the joints gravity loads
    with pytest.raises(ParameterError, match="period"):
        auto_reference(_robot("panda"), period=0.0)
