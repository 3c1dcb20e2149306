"""Pinocchio model of the leg against the paper's analytic equation (2)."""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from rbc.dynamics import friction_force, friction_slope_into
from rbc.exceptions import (
    FloatingBaseError,
    FrameNotFoundError,
    LockedJointError,
    MasslessJointError,
    NoMovingJointError,
    StateShapeError,
    UnsupportedJointError,
    URDFNotFoundError,
    URDFParseError,
)
from rbc.model import RobotModel, check_urdf, mimic_joints, prepare_urdf
from robots.prosthesis import analytic
from robots.prosthesis.parameters import NOMINAL, p_vector
from tests.oracles import friction_slope_reference
from tests.utils import LEG_URDF, PUBLIC_URDF, assert_close, belt, leg, random_leg_states

N_STATES = 1000
RTOL = 1e-9


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return leg()


@pytest.fixture(scope="module")
def states() -> tuple[np.ndarray, np.ndarray]:
    return random_leg_states(np.random.default_rng(20260), N_STATES)


def test_mass_coriolis_gravity_match_equation_2(robot, states):
    """M, C and G from CRBA, computeCoriolisMatrix and RNEA equal eq. (2) (P4 corrected)."""
    P = p_vector()
    for q, v in zip(*states, strict=True):
        assert_close(robot.mass_matrix(q), analytic.mass_matrix(q, P), RTOL, "M")
        assert_close(robot.coriolis_matrix(q, v), analytic.coriolis_matrix(q, v, P), RTOL, "C")
        assert_close(robot.gravity(q), analytic.gravity(q, P), RTOL, "G")


def test_friction_and_damping_match_R_P(robot, states):
    """The URDF's <dynamics friction damping> applied as f tanh(q̇) + b q̇ equals R_P."""
    P = p_vector()
    for v in states[1]:
        assert_close(robot.joint_friction(v), analytic.damping(v, P), RTOL, "R_P")


def test_belt_contact_matches_T_e_and_L_z(robot, states):
    """The plane contact at the foot gives L_z and Jᵀf = −T_e; about half the states touch."""
    contact = belt(robot)
    touching = 0
    for q in states[0]:
        force = contact.force(q)
        assert_close(-force.position[2], analytic.foot_depth(q), RTOL, "L_z")
        assert_close(force.generalized, -analytic.external_torque(q), RTOL, "T_e")
        F_Z, _ = analytic.ground_forces(q)
        assert_close(force.normal, F_Z, RTOL, "F_Z")
        touching += force.normal > 0
    assert 0.2 * N_STATES < touching < 0.8 * N_STATES


def test_forward_dynamics_matches_equation_4(robot, states):
    """ABA with friction and contact equals M⁻¹(u − T_e − C q̇ − G − R) of eq. (4)."""
    plant = analytic.AnalyticLeg.nominal()
    contact = belt(robot)
    rng = np.random.default_rng(7)
    for q, v in zip(*states, strict=True):
        u = rng.uniform(-1.0, 1.0, 3) * robot.effort_limit
        qdd = robot.forward_dynamics(q, v, u, contact.force(q).generalized)
        assert_close(qdd, plant.forward_dynamics(q, v, u), 1e-8, "q̈")


def test_printed_P4_is_a_misprint_of_m3_c3_squared_minus_c2_squared(robot):
    """The rigid-body P4 exceeds the printed P4 by m3(c3² − c2²), and only M22 changes."""
    p = NOMINAL
    printed, corrected = p_vector(printed=True), p_vector()
    difference = corrected - printed
    assert difference[3] == pytest.approx(p.m3 * (p.c3**2 - p.c2**2), rel=1e-12)
    assert difference[3] == pytest.approx(0.2159, abs=5e-5)  # printed is 0.2159 kg m² smaller
    np.testing.assert_array_equal(np.delete(difference, 3), 0.0)
    q = np.array([0.02, 1.3, 0.4])
    dM = analytic.mass_matrix(q, corrected) - analytic.mass_matrix(q, printed)
    mask = np.zeros((3, 3), dtype=bool)
    mask[1, 1] = True
    np.testing.assert_array_equal(dM[~mask], 0.0)
    assert dM[1, 1] == pytest.approx(difference[3], rel=1e-12)
    # the URDF (positive inertias) reproduces the corrected value, not the printed one
    assert robot.mass_matrix(q)[1, 1] == pytest.approx(
        analytic.mass_matrix(q, corrected)[1, 1], rel=1e-12
    )
    assert abs(robot.mass_matrix(q)[1, 1] - analytic.mass_matrix(q, printed)[1, 1]) > 0.2


def test_mdot_minus_2c_is_skew_symmetric(robot, states):
    """Ṁ − 2C is skew-symmetric, with Ṁ from central finite differences along q̇."""
    eps = 1e-6
    for q, v in list(zip(*states, strict=True))[:200]:
        Mdot = (robot.mass_matrix(q + eps * v) - robot.mass_matrix(q - eps * v)) / (2 * eps)
        N = Mdot - 2 * robot.coriolis_matrix(q, v)
        assert np.max(np.abs(N + N.T)) <= 1e-6 * max(1.0, np.max(np.abs(Mdot)))


def test_coriolis_times_velocity_plus_gravity_is_nonlinear_effects(robot, states):
    """C(q, q̇) q̇ + G(q) equals Pinocchio's nonLinearEffects."""
    for q, v in zip(*states, strict=True):
        expected = robot.nonlinear_effects(q, v)
        assert_close(robot.coriolis_matrix(q, v) @ v + robot.gravity(q), expected, 1e-12, "nle")


def test_rnea_without_gravity_is_desired_dynamics(robot, states):
    """rnea(q, q̇, q̈, gravity=False) equals M q̈ + C q̇ (eq. (24) evaluated on the state)."""
    rng = np.random.default_rng(3)
    for q, v in list(zip(*states, strict=True))[:100]:
        a = rng.normal(size=3)
        expected = robot.mass_matrix(q) @ a + robot.coriolis_matrix(q, v) @ v
        assert_close(robot.rnea(q, v, a, gravity=False), expected, 1e-12, "D_d")


def test_sdc_pair_reproduces_the_unforced_dynamics(robot, states):
    """A(x) x + B(x) u equals the dynamics without gravity and friction (eq. (7))."""
    q, v = states[0][0], states[1][0]
    A, B = robot.sdc_pair(q, v)
    u = np.array([10.0, -3.0, 1.0])
    xdot = A @ np.concatenate([q, v]) + B @ u
    qdd = np.linalg.solve(robot.mass_matrix(q), u - robot.coriolis_matrix(q, v) @ v)
    assert_close(xdot, np.concatenate([v, qdd]), 1e-12, "ẋ")


def test_effort_limits_come_from_the_urdf(robot):
    """<limit effort> gives the saturation limits of section 4 (1200 N, 900 N m, 400 N m)."""
    np.testing.assert_array_equal(robot.effort_limit, [1200.0, 900.0, 400.0])
    assert robot.joint_names == ["hip_vertical", "thigh", "knee"]


def test_wrong_state_length_is_refused(robot):
    """A state of the wrong length raises StateShapeError naming the expected length."""
    with pytest.raises(StateShapeError, match="expected 3"):
        robot.mass_matrix(np.zeros(4))
    with pytest.raises(StateShapeError, match="v has shape"):
        robot.coriolis_matrix(np.zeros(3), np.zeros(2))


def test_unknown_frame_lists_the_frames(robot):
    """An unknown frame name raises FrameNotFoundError listing the valid frames."""
    with pytest.raises(FrameNotFoundError, match="'foot'"):
        robot.frame_placement(np.zeros(3), "toe")


def test_missing_urdf_file(tmp_path):
    """A path that is not a file raises URDFNotFoundError naming the path."""
    with pytest.raises(URDFNotFoundError, match=r"nowhere\.urdf"):
        RobotModel.from_urdf(tmp_path / "nowhere.urdf")


def test_malformed_urdf_file(tmp_path):
    """Truncated XML or a non-robot root raises URDFParseError naming the file."""
    bad = tmp_path / "bad.urdf"
    bad.write_text(LEG_URDF.read_text()[:500])
    with pytest.raises(URDFParseError, match=r"bad\.urdf"):
        RobotModel.from_urdf(bad)
    bad.write_text("<model name='x'/>")
    with pytest.raises(URDFParseError, match="expected <robot>"):
        RobotModel.from_urdf(bad)


@pytest.mark.parametrize("joint_type", ["spherical", "bogus"])
def test_unsupported_joint_types_are_refused(tmp_path, joint_type):
    """spherical/unknown joint types raise UnsupportedJointError listing the valid types."""
    text = LEG_URDF.read_text().replace('type="revolute"', f'type="{joint_type}"', 1)
    path = tmp_path / f"{joint_type}.urdf"
    path.write_text(text)
    choices = r"'thigh'.*\['revolute', 'continuous', 'prismatic', 'fixed'\]"
    with pytest.raises(UnsupportedJointError, match=choices):
        RobotModel.from_urdf(path)


def test_friction_slope_kernel_equals_oracle():
    """The compiled dR/dq̇ = f / cosh²(q̇) + b equals numpy's, and is R's derivative."""
    rng = np.random.default_rng(3)
    v = rng.normal(size=50) * 3.0
    f, b = rng.uniform(0.0, 5.0, 50), rng.uniform(0.0, 2.0, 50)
    out = np.empty(50)
    friction_slope_into(out, v, f, b)
    np.testing.assert_allclose(out, friction_slope_reference(v, f, b), rtol=1e-14)
    h = 1e-6
    numeric = (friction_force(v + h, f, b) - friction_force(v - h, f, b)) / (2 * h)
    np.testing.assert_allclose(out, numeric, rtol=1e-7)


def test_unchecked_methods_equal_checked(robot):
    """The per-tick ``*_unchecked`` entry points give the checked methods' numbers exactly."""
    rng = np.random.default_rng(4)
    q, v, tau, ext = (rng.normal(size=robot.n) for _ in range(4))
    np.testing.assert_array_equal(
        robot.forward_dynamics_unchecked(q, v, tau, ext), robot.forward_dynamics(q, v, tau, ext)
    )
    fast = [np.array(x) for x in robot.forward_derivatives_unchecked(q, v, tau, ext)]
    for got, want in zip(fast, robot.forward_derivatives(q, v, tau, ext), strict=True):
        np.testing.assert_array_equal(got, want)
    frame = robot.frame_names[-1]
    np.testing.assert_array_equal(
        robot.frame_jacobian_unchecked(q, robot.frame_id(frame)), robot.frame_jacobian(q, frame)
    )
    with pytest.raises(StateShapeError):
        robot.forward_derivatives(q[:-1], v, tau)


def test_pinocchio_does_not_apply_urdf_friction_itself(robot):
    """Pinocchio reads friction/damping but ABA ignores them: the model must add them."""
    q, v, tau = np.array([0.0, 1.2, 0.3]), np.array([0.5, 2.0, 0.0]), np.zeros(3)
    raw = pin.aba(robot.model, robot.data, q, v, tau)
    assert not np.allclose(raw, robot.forward_dynamics(q, v, tau))


def test_bad_encoding_name_and_urdfdom_complaints_are_parse_errors(tmp_path):
    """An unknown XML encoding, or a joint urdfdom rejects, is a one-line URDFParseError."""
    bad = tmp_path / "enc.urdf"
    bad.write_text(LEG_URDF.read_text().replace("UTF-8", "TF-8", 1))
    with pytest.raises(URDFParseError, match="enc"):
        RobotModel.from_urdf(bad)
    text = LEG_URDF.read_text()
    start = text.index('<limit effort="400.0"')
    bad.write_text(text[:start] + text[text.index("/>", start) + 2 :])
    with pytest.raises(URDFParseError, match=r"urdfdom: Joint \[knee\].*limits"):
        RobotModel.from_urdf(bad)


# ------------------------------------------------------- public descriptions (loader)
def _public(name: str, **kwargs) -> RobotModel:
    return RobotModel.from_urdf(PUBLIC_URDF / f"{name}.urdf", **kwargs)


def _full_reduction(robot: RobotModel):
    """The independent-joint model and its coupling G, offset c (q_full = G q + c)."""
    root = check_urdf(robot.path)
    xml, _ = prepare_urdf(root)
    full = pin.buildModelFromXML(xml)
    index = {name: k for k, name in enumerate(robot.joint_names)}
    mimic = {m.name: m for m in mimic_joints(root)}
    G, c = np.zeros((full.nv, robot.n)), np.zeros(full.nq)
    for j in range(1, full.njoints):
        name, i = full.names[j], full.joints[j].idx_v
        if name in index:
            G[i, index[name]] = 1.0
        else:
            G[i, index[mimic[name].driver]] = mimic[name].multiplier
            c[i] = mimic[name].offset
    return full, G, c


@pytest.mark.parametrize(
    ("name", "n", "mimics"),
    [("panda", 8, 1), ("pr2_right_arm", 8, 5), ("baxter", 17, 2), ("romeo_left_arm", 8, 11)],
)
def test_mimic_joints_are_coupled_to_their_drivers(name, n, mimics):
    """With mimic joints, M, C, G, R and the frames equal Gᵀ(·)G of the independent model."""
    robot = _public(name, armature=1e-4 if name == "romeo_left_arm" else None)
    assert (robot.n, len(robot.mimics)) == (n, mimics)
    assert not set(robot.joint_names) & {m.name for m in robot.mimics}
    full, G, c = _full_reduction(robot)
    full.armature = np.zeros(full.nv)
    data = full.createData()
    rng = np.random.default_rng(7)
    for _ in range(5):
        q = np.clip(rng.uniform(-1.0, 1.0, robot.n), robot.lower, robot.upper)
        v = rng.uniform(-1.0, 1.0, robot.n)
        qf, vf = G @ q + c, G @ v
        M_full = pin.crba(full, data, qf)
        M_full = np.triu(M_full) + np.triu(M_full, 1).T
        assert_close(robot.mass_matrix(q) - np.diag(robot.armature), G.T @ M_full @ G, 1e-12, "M")
        C_full = pin.computeCoriolisMatrix(full, data, qf, vf)
        assert_close(robot.coriolis_matrix(q, v), G.T @ C_full @ G, 1e-12, "C")
        assert_close(robot.gravity(q), G.T @ pin.computeGeneralizedGravity(full, data, qf), 1e-12)
        friction = np.array(full.friction) * np.tanh(vf) + np.array(full.damping) * vf
        assert_close(robot.joint_friction(v), G.T @ friction, 1e-12, "R")
        tau = rng.uniform(-1.0, 1.0, robot.n)
        t = robot.terms(q, v)
        qdd = robot.forward_dynamics(q, v, tau)
        assert_close(t.M @ qdd + t.C @ v + t.g + t.friction, tau, 1e-9, "forward dynamics")
        pin.framesForwardKinematics(full, data, qf)
        tip = full.frames[-1].name
        assert_close(robot.frame_placement(q, tip).translation, data.oMf[-1].translation, 1e-12)


@pytest.mark.parametrize(("name", "continuous"), [("kinova_j2s6s200", 3), ("pr2_right_arm", 2)])
def test_continuous_joints_are_unbounded_revolute_coordinates(name, continuous):
    """A continuous joint is one unwrapped angle: limits ±inf, q = θ and θ + 2π are one pose."""
    robot = _public(name)
    kinds = np.array(robot.joint_types)
    assert robot.model.nq == robot.model.nv == robot.n
    assert np.sum(kinds == "continuous") == continuous
    unbounded = kinds == "continuous"
    assert np.all(np.isinf(robot.lower[unbounded])) and np.all(np.isinf(robot.upper[unbounded]))
    assert np.all(np.isfinite(robot.lower[~unbounded]))
    q = robot.check_pose()
    turned = q + 2 * np.pi * unbounded
    tip = robot.frame_names[-1]
    assert_close(
        robot.frame_placement(turned, tip).homogeneous,
        robot.frame_placement(q, tip).homogeneous,
        1e-12,
        "pose after a turn",
    )
    assert_close(robot.mass_matrix(turned), robot.mass_matrix(q), 1e-12, "M after a turn")


def test_joints_inside_gazebo_and_transmission_blocks_are_not_joints():
    """Talos' arm: <joint> elements of <gazebo><plugin>/<transmission> are ignored (7 joints)."""
    robot = _public("talos_left_arm")
    assert robot.n == 7 and "gripper_left_joint" in robot.joint_names
    assert not robot.mimics  # its <mimic> tags sit on fixed joints


@pytest.mark.parametrize(
    ("name", "error", "needles"),
    [
        ("solo12", FloatingBaseError, ["floating-base", "4 legs", "base_link", "--base fixed"]),
        ("quadrotor_base", NoMovingJointError, ["no moving joint", "continuous"]),
        ("romeo_left_arm", MasslessJointError, ["'LHand'", "LFinger", "--armature"]),
    ],
)
def test_public_robots_are_refused_with_the_reason(name, error, needles):
    """Floating base, no moving joint, massless hand: one line naming what and how to fix."""
    with pytest.raises(error) as info:
        _public(name, base="auto")
    message = str(info.value)
    assert "\n" not in message
    for needle in needles:
        assert needle in message


def test_fixed_base_option_and_armature_load_the_refused_robots():
    """base='fixed' welds Solo 12 (12 joints); armature makes Romeo's massless hand loadable."""
    assert _public("solo12", base="fixed").n == 12
    romeo = _public("romeo_left_arm", armature=1e-4)
    M = romeo.mass_matrix(romeo.check_pose())
    assert M[-1, -1] == pytest.approx(1e-4, rel=1e-9)  # LHand: only the armature
    assert np.linalg.eigvalsh(M).min() > 0


@pytest.mark.parametrize("lower_upper", ['lower="0" upper="0"', 'lower="0.5" upper="0.5"', ""])
def test_equal_limits_are_refused_naming_the_joint(tmp_path, lower_upper):
    """Equal limits (also the default 0 = 0 of a <limit> without them): one clear line."""
    text = LEG_URDF.read_text()
    start = text.index('<limit effort="400.0"')
    end = text.index("/>", start)
    path = tmp_path / "locked.urdf"
    path.write_text(text[:start] + f'<limit effort="400.0" velocity="1" {lower_upper}' + text[end:])
    with pytest.raises(LockedJointError, match=r"'knee'.*cannot move.*continuous"):
        RobotModel.from_urdf(path)


def test_floating_joint_is_refused_or_welded(tmp_path):
    """An explicit floating joint: FloatingBaseError, or welded with base='fixed'."""
    text = LEG_URDF.read_text().replace('type="prismatic"', 'type="floating"', 1)
    path = tmp_path / "floating.urdf"
    path.write_text(text)
    with pytest.raises(FloatingBaseError, match="'hip_vertical' is of type 'floating'"):
        RobotModel.from_urdf(path, base="auto")
    assert RobotModel.from_urdf(path, base="fixed").joint_names == ["thigh", "knee"]


def test_mass_matrix_check_names_a_massless_joint():
    """A Pinocchio model with a massless moving body fails check_mass_matrix naming it."""
    robot = leg()
    model = robot.model.copy()
    model.inertias[3] = pin.Inertia.Zero()  # the shank, moved by the knee
    with pytest.raises(MasslessJointError, match="'knee'"):
        RobotModel(model).check_mass_matrix(np.array([0.02, 1.3, 0.3]))


def _central_difference(f, x: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """Jacobian of f at x by central differences, shape (len f(x), len x)."""
    eye = np.eye(x.size)
    return np.column_stack([(f(x + h * e) - f(x - h * e)) / (2 * h) for e in eye])


@pytest.mark.parametrize("name", ["allegro_right_hand", "ur10"])
def test_acceleration_jacobian_matches_finite_differences(name):
    """∂q̈/∂q and ∂q̈/∂q̇ (friction included) equal central differences of forward dynamics."""
    robot = _public(name)
    rng = np.random.default_rng(3)
    q = np.clip(rng.uniform(-0.3, 0.3, robot.n), robot.lower, robot.upper)
    v, tau = rng.uniform(-1.0, 1.0, (2, robot.n))
    da_dq, da_dv = robot.acceleration_jacobian(q, v, tau)
    fd_q = _central_difference(lambda x: robot.forward_dynamics(x, v, tau), q)
    fd_v = _central_difference(lambda x: robot.forward_dynamics(q, x, tau), v)
    assert_close(da_dq, fd_q, 1e-5, "dq̈/dq")
    assert_close(da_dv, fd_v, 1e-5, "dq̈/dq̇")
