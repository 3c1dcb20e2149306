"""The default tuning rule and its TOML overrides."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pinocchio as pin
import pytest

import robots
import urdf
from app.tuning import (
    BANDWIDTH_PERIOD_PRODUCT,
    VALID_KEYS,
    closed_loop_modes,
    default_tuning,
    effort_limit_override,
    load_overrides,
    resolve_tuning,
)
from rbc.exceptions import MasslessJointError, ParameterError
from rbc.model import RobotModel
from rbc.trajectory import load_csv
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import X_INITIAL
from tests.utils import PUBLIC_URDF, leg

ROBOTS = ("double_pendulum", "arm6", "prr_mixed", "prosthesis")
ROBOTS_DIR = Path(robots.__file__).resolve().parent
REFERENCES = {name: ROBOTS_DIR / name / "data" / "reference.csv" for name in ROBOTS}


def _setup(name: str):
    robot = RobotModel.from_urdf(urdf.path(name))
    r, rd, _ = load_csv(REFERENCES[name], robot.joint_names)(0.0)
    return robot, r, rd


@pytest.mark.parametrize("name", ROBOTS)
def test_proportional_gain_is_the_rules_stiffness_at_every_state(name):
    """With R = ρI, the PD-SDRE K_SP equals diag(m ω²) exactly, at random states too."""
    robot, q0, _ = _setup(name)
    tuning = default_tuning(robot, q0)
    k = np.array(tuning.inertia) * np.array(tuning.omega) ** 2
    rng = np.random.default_rng(1)
    for _ in range(3):
        q = q0 + rng.normal(0.0, 0.1, robot.n)
        v = rng.normal(0.0, 1.0, robot.n)
        modes = closed_loop_modes(robot, tuning, q, v)
        np.testing.assert_allclose(modes.K_SP, np.diag(k), rtol=1e-6, atol=1e-6 * k.max())


@pytest.mark.parametrize("name", ROBOTS)
def test_closed_loop_modes_are_damped_and_within_the_sampling_bandwidth(name):
    """At the first sample the PD-SDRE modes are damped and slow enough for 1 kHz.

    K_SD's diagonal is 0.8–1.5 × 2ζmω, every mode has ζ ≥ 0.7 and |λ| T ≤ 0.5 at T = 1 ms
    (the target cap is 0.2).
    """
    robot, q0, v0 = _setup(name)
    tuning = default_tuning(robot, q0, control_period=1e-3)
    modes = closed_loop_modes(robot, tuning, q0, v0)
    c = 2 * tuning.zeta * np.array(tuning.inertia) * np.array(tuning.omega)
    ratio = np.diag(modes.K_SD) / c
    assert np.all((ratio >= 0.8) & (ratio <= 1.5)), ratio
    assert modes.damping.min() >= 0.7
    assert modes.frequency.max() * 1e-3 <= 0.5
    assert max(tuning.omega) <= BANDWIDTH_PERIOD_PRODUCT / 1e-3 + 1e-9


def test_rule_is_reasonable_for_the_leg():
    """For the leg the rule is softer than Table 2 but in its league.

    ω between 20 rad/s and Table 2's, K_d within a factor 2 of Table 2's, φ within a factor
    4 of Table 2's 2 rad/s for the rotary joints, α = 0.7.
    """
    robot = leg()
    tuning = default_tuning(robot, X_INITIAL[:3])
    table2_omega = np.array([440.0, 174.0, 581.0])  # rad/s, from model-notes
    omega = np.array(tuning.omega)
    assert np.all(omega >= 20.0) and np.all(omega <= table2_omega)
    ratio = np.array(tuning.k_d) / np.array(TABLE2.k_d)
    assert np.all((ratio >= 0.5) & (ratio <= 2.0)), ratio
    assert all(0.25 <= p / 2.0 <= 4.0 for p in tuning.phi[1:])
    assert tuning.alpha == TABLE2.alpha


def test_stiffness_scales_with_effort_and_bandwidth_with_period():
    """Halving the controller period doubles the cap ω_max, so capped joints get stiffer."""
    robot, q0, _ = _setup("arm6")
    slow = default_tuning(robot, q0, control_period=2e-3)
    fast = default_tuning(robot, q0, control_period=1e-3)
    assert max(slow.omega) == pytest.approx(100.0)
    assert max(fast.omega) == pytest.approx(200.0)


def _toml(tmp_path, text):
    path = tmp_path / "tuning.toml"
    path.write_text(text)
    return path


def test_overrides_replace_values_and_feed_the_rule(tmp_path):
    """Q and k_d replace the rule's values; omega is an input of the rule; scalars broadcast."""
    robot, q0, _ = _setup("double_pendulum")
    path = _toml(tmp_path, "Q = [1, 2, 3, 4]\nk_d = 0.5\nomega = [30.0, 40.0]\nalpha = 0.5\n")
    tuning = resolve_tuning(robot, q0, path=path)
    assert tuning.Q == (1.0, 2.0, 3.0, 4.0)
    assert tuning.k_d == (0.5, 0.5)
    assert tuning.omega == (30.0, 40.0) and tuning.alpha == 0.5
    assert tuning.gamma == (7.5, 10.0)  # ω / 4 from the overridden ω


@pytest.mark.parametrize(
    ("text", "needles"),
    [
        ("Kp = 3\n", ["unknown tuning key", "Kp", *VALID_KEYS]),
        ("Q = [1, 2]\n", ["Q has 2 entries, expected 4"]),
        ("gamma = [1, 2, 3]\n", ["gamma has 3 entries, expected 2"]),
        ("phi = 'wide'\n", ["phi must be"]),
        ("Q = [1, 2,\n", ["not valid TOML"]),
        ("alpha = 1.5\n", ["alpha must be in (0, 1)"]),
        ("k_d = [-1, 1]\n", ["k_d must be finite and > 0"]),
    ],
)
def test_bad_tuning_file_gives_a_clear_error(tmp_path, text, needles):
    """Unknown keys (valid ones listed), wrong lengths, types, syntax and ranges are refused."""
    robot, q0, _ = _setup("double_pendulum")
    with pytest.raises(ParameterError) as exc:
        resolve_tuning(robot, q0, path=_toml(tmp_path, text))
    for needle in needles:
        assert needle in str(exc.value), str(exc.value)


def test_missing_tuning_file(tmp_path):
    """A missing tuning file is a ParameterError naming it."""
    with pytest.raises(ParameterError, match=r"absent\.toml"):
        load_overrides(tmp_path / "absent.toml", 2)


# ------------------------------------------------- effort limits, refusals, stiff joints
@pytest.mark.parametrize(
    ("text", "expected"),
    [
        ("effort_limit = 5.0", [5.0, 5.0]),
        ("effort_limit = [2, 3]", [2.0, 3.0]),
        ("[effort_limit]\njoint2 = 4.0", [0.0, 4.0]),
    ],
)
def test_effort_limit_key_replaces_the_urdf_limits(tmp_path, text, expected):
    """effort_limit: one value, n values, or a table by joint name (others keep the URDF's)."""
    robot = RobotModel.from_urdf(PUBLIC_URDF / "double_pendulum_continuous.urdf")
    np.testing.assert_array_equal(robot.effort_limit, [0.0, 0.0])  # as the URDF says
    limits = effort_limit_override(_toml(tmp_path, text), robot)
    np.testing.assert_array_equal(limits, expected)
    tuning = resolve_tuning(robot, np.zeros(2), path=_toml(tmp_path, "effort_limit = 5.0"))
    assert tuning.n == 2  # the rule ignores the key (it is the robot's)


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("[effort_limit]\nelbow = 4.0", r"unknown joint\(s\) \['elbow'\].*joint1"),
        ("effort_limit = [1, 2, 3]", "3 entries, expected 2"),
        ("effort_limit = -1", "must be > 0"),
        ("[effort_limit]\njoint1 = 'x'", "must be a number"),
    ],
)
def test_bad_effort_limit_is_one_clear_error(tmp_path, text, message):
    """Unknown joints (the valid ones listed), wrong lengths, non-positive or text values."""
    robot = RobotModel.from_urdf(PUBLIC_URDF / "double_pendulum_continuous.urdf")
    with pytest.raises(ParameterError, match=message):
        effort_limit_override(_toml(tmp_path, text), robot)


def test_rule_refuses_a_massless_joint_and_a_robot_without_joints():
    """default_tuning raises a framework error (no LinAlgError, no zero-size array)."""
    robot = leg()
    model = robot.model.copy()
    model.inertias[3] = pin.Inertia.Zero()
    with pytest.raises(MasslessJointError, match="'knee'"):
        default_tuning(RobotModel(model), np.array([0.02, 1.3, 0.3]))
    with pytest.raises(ParameterError, match="no moving joint"):
        default_tuning(RobotModel(pin.Model()), np.zeros(0))


def test_damping_dominated_joints_get_the_loop_inertia():
    """Hand fingers: inertia = T (b + f), 12–1000 × 1/(M⁻¹)_ii; the leg keeps 1/(M⁻¹)_ii."""
    hand = RobotModel.from_urdf(PUBLIC_URDF / "allegro_right_hand.urdf")
    q0 = hand.check_pose()
    tuning = default_tuning(hand, q0, control_period=1e-3)
    model_inertia = 1.0 / np.diag(np.linalg.inv(hand.mass_matrix(q0)))
    rate = hand.friction + hand.damping  # ∂R/∂q̇ at rest [N m s]
    np.testing.assert_allclose(tuning.inertia, 1e-3 * rate, rtol=1e-12)
    assert np.all(1e-3 * rate > 10 * model_inertia)  # 12–1000 times
    robot = leg()
    tuning = default_tuning(robot, X_INITIAL[:3], control_period=1e-3)
    np.testing.assert_allclose(
        tuning.inertia, 1.0 / np.diag(np.linalg.inv(robot.mass_matrix(X_INITIAL[:3]))), rtol=1e-12
    )
