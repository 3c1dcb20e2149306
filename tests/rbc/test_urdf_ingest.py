"""URDF ingestion: descriptions valid by the format load; every problem is named at once."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rbc.exceptions import (
    FloatingBaseError,
    LockedJointError,
    MasslessJointError,
    RobotDescriptionError,
    SingularMotionError,
    URDFParseError,
)
from rbc.model import RobotModel
from rbc.urdf_ingest import INERTIA_TOLERANCE
from tests.utils import PUBLIC_URDF, assert_close


def _load(name: str, **kwargs) -> RobotModel:
    return RobotModel.from_urdf(PUBLIC_URDF / f"{name}.urdf", **kwargs)


def _renamed(tmp_path, name: str, renames: dict[str, str]) -> RobotModel:
    """The fixture with joints renamed (every occurrence of the quoted name)."""
    text = (PUBLIC_URDF / f"{name}.urdf").read_text()
    for old, new in renames.items():
        text = text.replace(f'"{old}"', f'"{new}"')
    path = tmp_path / f"{name}_renamed.urdf"
    path.write_text(text)
    return RobotModel.from_urdf(path)


def _states(robot: RobotModel, count: int = 5, seed: int = 3):
    rng = np.random.default_rng(seed)
    for _ in range(count):
        q = rng.uniform(robot.lower, robot.upper)
        yield q, rng.uniform(-1.0, 1.0, robot.n)


@pytest.mark.parametrize(
    ("name", "renames"),
    [
        ("mimic_order", {"a_follow": "c_follow"}),
        ("nao_hand_like", {"RFinger11": "SFinger11", "RThumb1": "SThumb1"}),
    ],
)
def test_mimic_joint_before_its_driver_is_the_same_robot_as_after(tmp_path, name, renames):
    """A mimic whose name sorts before its driver's: the dynamics of the renamed file, exactly."""
    robot = _load(name)
    after = _renamed(tmp_path, name, renames)
    assert robot.joint_names == after.joint_names
    for q, v in _states(robot):
        assert_close(robot.mass_matrix(q), after.mass_matrix(q), 1e-12, "M")
        assert_close(robot.gravity(q), after.gravity(q), 1e-12, "G")
        assert_close(robot.coriolis_matrix(q, v), after.coriolis_matrix(q, v), 1e-12, "C")


def test_mimic_multiplier_and_offset_are_exact():
    """a_follow = 2 b_drive + 0.1 rad: its link's frame turns by exactly that angle."""
    robot = _load("mimic_order")
    assert robot.mimics[0].multiplier == 2.0 and robot.mimics[0].offset == 0.1
    for q, _ in _states(robot):
        rotation = robot.frame_placement(q, "link_a").rotation
        expected = pin.utils.rotate("y", 2.0 * q[0] + 0.1)
        assert_close(rotation, expected, 1e-15, "link_a's rotation")
    nao = _load("nao_hand_like")
    assert {m.multiplier for m in nao.mimics} == {0.999899}
    assert nao.joint_names == ["RWristYaw", "RHand"]


def test_a_mimic_of_a_mimic_is_coupled_to_the_last_driver(tmp_path):
    """q_c = 3 (2 q_b + 0.1) − 0.2: multipliers and offsets composed exactly."""
    text = (PUBLIC_URDF / "mimic_order.urdf").read_text()
    chained = text.replace(
        "</robot>",
        '<link name="link_c"><inertial><mass value="0.1"/><inertia ixx="1e-4" iyy="1e-4" '
        'izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial></link><joint name="c_chain" '
        'type="revolute"><parent link="link_a"/><child link="link_c"/><axis xyz="0 1 0"/>'
        '<limit lower="-9" upper="9" effort="1" velocity="1"/><mimic joint="a_follow" '
        'multiplier="3" offset="-0.2"/></joint></robot>',
    )
    path = tmp_path / "chain.urdf"
    path.write_text(chained)
    robot = RobotModel.from_urdf(path)
    chain = {m.name: m for m in robot.mimics}["c_chain"]
    assert chain.driver == "b_drive"
    assert chain.multiplier == 6.0
    assert chain.offset == pytest.approx(0.1, abs=1e-15)  # 3 · 0.1 − 0.2


def test_a_link_welded_to_the_world_with_a_bad_inertia_is_a_notice(tmp_path):
    """TIAGo's 1 mg antenna (eigenvalues ±3.5e-8) does not enter the dynamics: one notice."""
    robot = _load("tiago_antenna_like")
    assert len(robot.notices) == 1
    assert "'base_antenna_left_link'" in robot.notices[0]
    assert "welded to the world" in robot.notices[0]
    text = (PUBLIC_URDF / "tiago_antenna_like.urdf").read_text()
    path = tmp_path / "zeroed.urdf"
    path.write_text(text.replace('ixy="3.5e-08"', 'ixy="0"'))
    zeroed = RobotModel.from_urdf(path)
    assert not zeroed.notices
    for q, _ in _states(robot):
        assert_close(robot.mass_matrix(q), zeroed.mass_matrix(q), 0.0, "M")


def _arm_with_link_inertia(tmp_path, ixy: float, fixed: bool) -> str:
    """The mimic fixture plus a 1 g link of the given ixy, welded to link_b or turning about z."""
    parent = '<parent link="link_b"/><child link="extra_link"/>'
    if fixed:
        joint = f'<joint name="extra" type="fixed">{parent}</joint>'
    else:
        joint = (
            f'<joint name="extra" type="revolute">{parent}<axis xyz="0 0 1"/>'
            '<limit lower="-1" upper="1" effort="1" velocity="1"/></joint>'
        )
    text = (PUBLIC_URDF / "mimic_order.urdf").read_text()
    text = text.replace(
        "</robot>",
        '<link name="extra_link"><inertial><mass value="0.001"/><inertia ixx="0" iyy="0" '
        f'izz="1e-9" ixy="{ixy!r}" ixz="0" iyz="0"/></inertial></link>{joint}</robot>',
    )
    path = tmp_path / "extra.urdf"
    path.write_text(text)
    return str(path)


def test_body_inertias_are_checked_after_merging_with_a_relative_tolerance(tmp_path):
    """Merged into a sound body: a notice; a body's tiny defect clipped, a big one refused."""
    merged = RobotModel.from_urdf(_arm_with_link_inertia(tmp_path, 3.5e-8, fixed=True))
    assert (
        len(merged.notices) == 1 and "merged into the body of joint 'b_drive'" in merged.notices[0]
    )
    scale = float(np.linalg.eigvalsh(_load("mimic_order").model.inertias[1].inertia)[-1])
    tiny = 0.1 * INERTIA_TOLERANCE * scale
    clipped = RobotModel.from_urdf(_arm_with_link_inertia(tmp_path, tiny, fixed=False))
    assert len(clipped.notices) == 1 and "clipped to 0" in clipped.notices[0]
    body = clipped.model.inertias[clipped.model.getJointId("extra")].inertia
    assert np.linalg.eigvalsh(body)[0] >= -1e-18
    with pytest.raises(URDFParseError, match=r"'extra_link'.*correct the <inertia>"):
        RobotModel.from_urdf(_arm_with_link_inertia(tmp_path, 1e-4, fixed=False))


def test_bullet_limits_are_named_and_read_as_unlimited_on_request():
    """Lower > upper and no lower/upper: both named at once with the option; unlimited with it."""
    with pytest.raises(RobotDescriptionError) as info:
        _load("bullet_limits")
    message = str(info.value)
    assert "\n" not in message and "2 problems" in message
    assert "'shoulder'" in message and "'elbow'" in message
    assert message.count("--joint-limits bullet") == 2
    robot = _load("bullet_limits", joint_limits="bullet")
    assert robot.joint_types == ["continuous", "continuous"]
    assert np.all(np.isinf(robot.lower)) and np.all(np.isinf(robot.upper))


def test_equal_limits_stay_locked_with_bullet_limits(tmp_path):
    """Lower = upper given explicitly: Bullet locks the joint too; no Bullet hint."""
    text = (PUBLIC_URDF / "bullet_limits.urdf").read_text()
    path = tmp_path / "locked.urdf"
    path.write_text(text.replace('lower="1" upper="0"', 'lower="0.5" upper="0.5"'))
    with pytest.raises(LockedJointError) as info:
        RobotModel.from_urdf(path, joint_limits="bullet")
    assert "'shoulder'" in str(info.value) and "bullet" not in str(info.value)


def test_fixed_base_by_default_with_a_notice_and_refused_on_request():
    """G1's dual arm (no floating joint, arms down from the root) loads; base='auto' refuses."""
    robot = _load("g1_dual_arm_like")
    assert robot.n == 8
    assert len(robot.notices) == 1 and "fixed to the world" in robot.notices[0]
    assert "--base auto" in robot.notices[0]
    with pytest.raises(FloatingBaseError, match="2 legs"):
        _load("g1_dual_arm_like", base="auto")


def test_massless_link_of_mass_zero_is_said_to_have_mass_zero():
    """The Bravo-like jaw and Romeo's fingers have an <inertial> of mass 0: said so."""
    with pytest.raises(MasslessJointError) as info:
        _load("bravo7_like")
    assert "have mass 0" in str(info.value) and "--armature" in str(info.value)
    with pytest.raises(MasslessJointError) as info:
        _load("romeo_left_arm")
    assert "have mass 0" in str(info.value) and "LFinger11Link" in str(info.value)


def test_every_problem_of_a_description_is_reported_at_once(tmp_path):
    """A locked joint, a negative mass and a massless joint: one error, three fixes."""
    text = (PUBLIC_URDF / "bravo7_like.urdf").read_text()
    text = text.replace('lower="-3" upper="3"', 'lower="3" upper="-3"')
    text = text.replace('<mass value="1.0"/>', '<mass value="-1.0"/>', 1)
    path = tmp_path / "three.urdf"
    path.write_text(text)
    with pytest.raises(RobotDescriptionError) as info:
        RobotModel.from_urdf(path)
    kinds = [type(p) for p in info.value.problems]
    assert kinds == [LockedJointError, URDFParseError, MasslessJointError]
    message = str(info.value)
    assert "\n" not in message and "3 problems" in message
    for needle in ("--joint-limits bullet", "mass -1.0 kg is negative", "--armature"):
        assert needle in message


def _point_mass_head(tmp_path) -> str:
    """Two intersecting axes (z, then x) turning a point mass at (0.1, 0, 0.1) [m]."""
    zero = '<inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>'
    limit = '<limit lower="-1" upper="1" effort="10" velocity="5"/>'
    text = f"""<robot name="neck">
  <link name="base"><inertial><mass value="2"/>
    <inertia ixx="0.1" ixy="0" ixz="0" iyy="0.1" iyz="0" izz="0.1"/></inertial></link>
  <link name="neck"><inertial><mass value="0.1"/>{zero}</inertial></link>
  <link name="head"><inertial><origin xyz="0.1 0 0.1"/><mass value="1.3"/>{zero}</inertial>
  </link>
  <joint name="yaw" type="revolute"><parent link="base"/><child link="neck"/>
    <axis xyz="0 0 1"/>{limit}</joint>
  <joint name="roll" type="revolute"><parent link="neck"/><child link="head"/>
    <axis xyz="1 0 0"/>{limit}</joint>
</robot>"""
    path = tmp_path / "neck.urdf"
    path.write_text(text)
    return str(path)


def test_joints_that_together_move_no_inertia_are_named_with_the_point_mass(tmp_path):
    """Yaw and roll each move the head, yet yaw + roll turns it about its own centre.

    The head is a point mass (an <inertia> of 0, as iCub's head), so M(0) is singular to
    rounding: refused naming the motion, the point-mass links and --armature; with rotor
    inertia the same file loads, and M is positive definite.
    """
    path = _point_mass_head(tmp_path)
    with pytest.raises(SingularMotionError) as info:
        RobotModel.from_urdf(path)
    message = str(info.value)
    assert "\n" not in message and "singular at q = 0" in message
    assert "the motion 0.71 yaw + 0.71 roll moves no inertia" in message
    assert "'head'" in message and "point masses" in message and "--armature" in message
    assert isinstance(info.value, MasslessJointError)  # caught as a singular M
    robot = RobotModel.from_urdf(path, armature=1e-4)
    values = np.linalg.eigvalsh(robot.mass_matrix(np.zeros(2)))
    assert values[0] > 1e-6 * values[-1]
    with pytest.raises(SingularMotionError, match="singular at q = \\(0, 0\\)"):
        RobotModel.inspect_urdf(path)[0].check_mass_matrix(np.zeros(2))
