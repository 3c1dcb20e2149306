"""MuJoCo as an independent plant from the same URDF (rbc.mujoco_plant), cross-checked.

(a) Without contact, the same held torques from the same x₀: MuJoCo's RK4 at 1e-4 s and the
Pinocchio plant's scipy integration (rtol 1e-10) agree over 1 s on the leg and on every
fixture robot MuJoCo compiles; M, the bias forces and the joint map agree per robot; the
URDF's damping, friction, armature and effort limits reach MuJoCo's model. (b) The belt as
the spring's force (mode ``"force"``) reproduces the Pinocchio plant's nominal leg run.
(c) On MuJoCo's own contact (mode ``"mujoco"``) the Table 2 PD-SDRE completes and tracks.
"""

from __future__ import annotations

import pickle

import mujoco
import numpy as np
import pytest

from rbc.device import OSL, ActuatorHold
from rbc.exceptions import ChoiceError, NonFiniteError, ParameterError
from rbc.hold import HeldEffort, HoldIntegrator, choose_integrator
from rbc.model import RobotModel
from rbc.mujoco_native import Stepping
from rbc.mujoco_plant import (
    CONTACT_MODES,
    FOOT_RADIUS,
    INTEGRATORS,
    SPRING_IMPEDANCE,
    STIFF_SOLIMP,
    MujocoOptions,
    MujocoPlant,
    build_model,
)
from rbc.plant import RigidBodyPlant
from rbc.simulation import simulate
from robots.prosthesis.experiment import belt, leg_controller
from robots.prosthesis.parameters import NOMINAL, X_INITIAL
from robots.prosthesis.playback import BELT_SPEED
from robots.prosthesis.reference import default_reference
from tests.utils import LEG_URDF, PUBLIC_URDF, assert_close, leg

#: The fixture robots MuJoCo compiles as they are (allegro_right_hand, finger_edu and
#: romeo_left_arm fail MuJoCo's inertia checks: test_inertias_mujoco_refuses_...;
#: quadrotor_base has no joint, solo12 a floating base).
#: Mimic joints: baxter, panda, pr2_right_arm; continuous joints: kinova, the continuous
#: double pendulum, the UR arms, so101, talos, twodofs, xarm7 and pr2.
FIXTURES = (
    "baxter",
    "double_pendulum_continuous",
    "kinova_j2s6s200",
    "panda",
    "pr2_right_arm",
    "so101",
    "talos_left_arm",
    "twodofs",
    "ur10",
    "ur3",
    "ur5",
    "xarm7",
)

#: Robots whose mimic joints MuJoCo couples by (soft) equality constraints.
MIMIC = {"baxter", "panda", "pr2_right_arm"}

#: Largest |q_MuJoCo − q_Pinocchio| over the 1 s open-loop run [rad or m]. Without mimic
#: joints the engines integrate the same equations (the same smooth friction law), so
#: only the integrators differ: RK4 at 1e-4 s (local error ~h⁵) against RK45 at rtol
#: 1e-10; measured ≤ 1.5e-10 (kinova, which tumbles through 4.8 rad and amplifies it),
#: ≤ 4e-13 elsewhere. MuJoCo's mimic coupling is a stabilised equality constraint
#: (d = 0.9999, time constant 2 steps), which lets 1 − d of the coupling's acceleration
#: through: measured 1.5e-8 (baxter), 2.8e-8 (pr2), 1.7e-6 (panda, through 10.7 rad at up
#: to 16 rad/s). implicitfast at the same step is first order: 8e-6 to 13 rad apart.
TRAJECTORY_TOL = {"default": 1e-9, "mimic": 1e-5}


def robots():
    """(name, URDF path) of the leg and the fixtures."""
    return [("prosthesis", LEG_URDF)] + [(name, PUBLIC_URDF / f"{name}.urdf") for name in FIXTURES]


@pytest.fixture(scope="module", params=robots(), ids=lambda r: r[0])
def pair(request):
    """A robot (armature 0.01 on every joint), its MuJoCo plant and its Pinocchio plant."""
    name, path = request.param
    robot = RobotModel.from_urdf(path, armature=0.01)
    return name, robot, MujocoPlant(robot), RigidBodyPlant(robot)


def full_mass_matrix(plant: MujocoPlant) -> np.ndarray:
    """MuJoCo's joint-space mass matrix at the data's state, shape (nv_mj, nv_mj)."""
    M = np.zeros((plant.model.nv, plant.model.nv))
    mujoco.mj_fullM(plant.model, plant.data, M)
    return M


def test_mass_matrix_bias_and_joint_map_agree(pair):
    """Gᵀ M_mj G = M (CRBA) and Gᵀ qfrc_bias = C q̇ + G (RNEA) to 1e-12 at random states."""
    name, robot, plant, _ = pair
    rng = np.random.default_rng(3)
    G = plant.map.coupling
    assert plant.map.names == tuple(robot.joint_names)
    for _ in range(3):
        q = np.clip(rng.uniform(-1.5, 1.5, robot.n), robot.lower, robot.upper)
        v = rng.normal(0.0, 1.0, robot.n)
        plant.set_state(np.concatenate([q, v]))
        np.testing.assert_array_equal(plant.state(), np.concatenate([q, v]))
        mujoco.mj_forward(plant.model, plant.data)
        assert_close(G.T @ full_mass_matrix(plant) @ G, robot.mass_matrix(q), 1e-12, name)
        bias = G.T @ plant.data.qfrc_bias
        assert_close(bias, robot.nonlinear_effects(q, v), 1e-12, name)
        for mimic in robot.mimics:  # a mimic joint's angle: k q_driver + c
            j = plant.model.joint(mimic.name).id
            expected = mimic.multiplier * q[robot.joint_index(mimic.driver)] + mimic.offset
            assert plant.data.qpos[plant.model.jnt_qposadr[j]] == pytest.approx(expected)
    assert (name in MIMIC) == bool(robot.mimics)
    assert plant.model.neq == len(robot.mimics)  # MuJoCo's parser couples every mimic joint
    model = plant.model
    for mimic in robot.mimics:  # MuJoCo's coupling: q_obj1 = data[0] + data[1] q_obj2
        e = next(i for i in range(model.neq) if model.eq_obj1id[i] == model.joint(mimic.name).id)
        assert model.eq_obj2id[e] == model.joint(mimic.driver).id
        np.testing.assert_array_equal(model.eq_data[e, :2], [mimic.offset, mimic.multiplier])


def test_open_loop_trajectories_agree_over_one_second(pair):
    """The same held τ from the same x₀: the two engines agree to TRAJECTORY_TOL over 1 s."""
    name, robot, plant, reference = pair
    q0 = np.clip(robot.check_pose() + 0.1, robot.lower, robot.upper)
    x0 = np.concatenate([q0, np.zeros(robot.n)])
    tau = 0.2 * robot.gravity(q0) + 0.05  # the arms fall and tumble
    choice = choose_integrator(reference, x0, 1e-3)
    hold = HoldIntegrator(reference, choice.method, max_step=1e-3, rtol=1e-10, atol=1e-12)
    xa, xb, worst, moved = x0, x0, 0.0, 0.0
    for k in range(1000):
        xa = hold.advance(k * 1e-3, (k + 1) * 1e-3, xa, tau)
        xb = plant.hold_interval(k * 1e-3, (k + 1) * 1e-3, xb, lambda t, x: tau)
        worst = max(worst, float(np.max(np.abs(xa[: robot.n] - xb[: robot.n]))))
        moved = max(moved, float(np.max(np.abs(xa[: robot.n] - q0))))
    tol = TRAJECTORY_TOL["mimic" if name in MIMIC else "default"]
    assert moved > 0.1, f"{name} hardly moved ({moved:.3g})"
    assert worst <= tol, f"{name}: |Δq| {worst:.3e} > {tol:.0e}"


def test_urdf_damping_friction_armature_and_limits_reach_mujoco():
    """Damping, friction (smooth or MuJoCo's frictionloss), armature, effort limits, options."""
    robot = RobotModel.from_urdf(LEG_URDF, armature=np.array([0.5, 0.02, 0.01]))
    robot.set_effort_limit([1000.0, 800.0, 300.0])
    plant = MujocoPlant(robot)
    model, dof = plant.model, plant.map.dof
    np.testing.assert_array_equal(model.dof_damping[dof], robot.damping)  # 9.75 on the thigh
    np.testing.assert_array_equal(plant.friction[dof], robot.friction)  # 83.33 on the hip
    assert not model.dof_frictionloss.any()  # the smooth law is the plant's, not MuJoCo's
    np.testing.assert_array_equal(model.dof_armature[dof], robot.armature)
    np.testing.assert_array_equal(model.jnt_actfrcrange[:, 1], [1000.0, 800.0, 300.0])
    q, v = X_INITIAL[:3], np.zeros(3)  # an effort beyond the limit is clamped to it
    at_limit = plant.acceleration(q, v, np.array([1000.0, 800.0, 300.0]))
    np.testing.assert_array_equal(plant.acceleration(q, v, np.array([2e3, 1e3, 1e3])), at_limit)
    assert not model.jnt_limited.any()  # no end stops, as the Pinocchio plant
    assert model.opt.integrator == mujoco.mjtIntegrator.mjINT_RK4
    assert model.opt.timestep == 1e-4
    dry = MujocoPlant(robot, options=MujocoOptions("implicitfast", 2e-4, "dry", True))
    np.testing.assert_array_equal(dry.model.dof_frictionloss[dof], robot.friction)
    assert not dry.friction.any() and dry.model.jnt_limited.all()
    np.testing.assert_array_equal(
        dry.model.jnt_range[dof], np.column_stack([robot.lower, robot.upper])
    )
    assert dry.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST
    # on a mimic robot each MuJoCo joint keeps its own damping (the mimic's on its velocity)
    panda = RobotModel.from_urdf(PUBLIC_URDF / "panda.urdf")
    coupled = MujocoPlant(panda)
    G = coupled.map.coupling
    np.testing.assert_allclose((G.T**2) @ coupled.model.dof_damping, panda.damping, rtol=1e-15)
    eq = coupled.model.eq_solref
    np.testing.assert_array_equal(eq, [[2e-4, 1.0]] * len(panda.mimics))
    np.testing.assert_array_equal(coupled.model.eq_solimp[0], STIFF_SOLIMP)


def test_the_smooth_friction_and_the_spring_enter_mujocos_acceleration():
    """mj_forward's q̈ with the belt as a force equals Pinocchio's forward dynamics (1e-12)."""
    robot = leg()
    contact = belt(robot)
    plant = MujocoPlant(robot, contact)
    reference = RigidBodyPlant(robot, contact)
    rng = np.random.default_rng(5)
    for _ in range(4):
        q = X_INITIAL[:3] + rng.normal(0.0, [0.01, 0.1, 0.1])
        v, tau = rng.normal(0.0, 1.0, 3), rng.normal(0.0, 50.0, 3)
        assert_close(plant.acceleration(q, v, tau), reference.acceleration(q, v, tau), 1e-12)
    assert (
        reference.contact_force(X_INITIAL[:3] + np.array([0.01, 0.0, 0.0])).normal > 0.0
    )  # in contact


def test_the_actuator_lag_is_felt_at_mujocos_stages():
    """Through HoldIntegrator with the OSL's first-order lag: the engines agree (1e-11).

    τ(t) within a tick reaches MuJoCo at each RK4 stage's time (measured 2e-13). Off the
    belt: the spring's kink at touch-down costs RK4's fixed steps their order (1e-6 apart
    on this random-command run, which lifts the foot off and on).
    """
    robot = leg()
    actuators = [OSL.with_(actuator_bandwidth=50.0).actuator(robot) for _ in range(2)]
    holds = [
        HoldIntegrator(RigidBodyPlant(robot), max_step=1e-3, rtol=1e-10, atol=1e-12),
        HoldIntegrator(MujocoPlant(robot), max_step=1e-3, rtol=1e-10, atol=1e-12),
    ]
    states = [X_INITIAL.copy(), X_INITIAL.copy()]
    rng = np.random.default_rng(7)
    for k in range(100):
        u = rng.normal(0.0, [300.0, 60.0, 20.0])
        for i in range(2):
            states[i] = holds[i].advance(k * 1e-3, (k + 1) * 1e-3, states[i], u, actuators[i])
    assert holds[1].own is not None  # MuJoCo stepped itself
    np.testing.assert_allclose(states[1], states[0], atol=1e-11, rtol=0)
    np.testing.assert_allclose(actuators[1].tau, actuators[0].tau, rtol=1e-12)
    assert np.max(np.abs(states[0][3:] - X_INITIAL[3:])) > 1.0  # the commands moved it


def test_an_interval_of_no_whole_steps_ends_on_time():
    """1.25 ms intervals: 12 steps of 1e-4 s and one of 5e-5 s, still 1e-11 from Pinocchio."""
    robot = leg()
    hold = HoldIntegrator(RigidBodyPlant(robot), max_step=1e-3, rtol=1e-10, atol=1e-12)
    plant = MujocoPlant(robot)
    xa, xb, tau = X_INITIAL, X_INITIAL, np.array([300.0, 20.0, -5.0])
    for k in range(80):
        t0, t1 = k * 1.25e-3, (k + 1) * 1.25e-3
        xa = hold.advance(t0, t1, xa, tau)
        xb = plant.hold_interval(t0, t1, xb, lambda t, x: tau)
        assert plant.data.time == pytest.approx(t1, abs=1e-15)
    np.testing.assert_allclose(xb, xa, atol=1e-11, rtol=0)
    assert plant.model.opt.timestep == 1e-4  # restored after the short step


DURATION = 0.6


@pytest.fixture(scope="module")
def nominal_run():
    """The Pinocchio plant's nominal leg run: Table 2's PD-SDRE + SMC on the belt, 0.6 s."""
    return leg_run(RigidBodyPlant(leg(), belt(leg())))


def leg_run(plant):
    """Table 2's PD-SDRE + SMC (no ILC) on ``plant`` from x_initial for DURATION seconds."""
    robot = leg()
    reference = default_reference()
    controller = leg_controller(robot, reference, DURATION, learning=False)
    return simulate(plant, controller, reference, X_INITIAL, DURATION)


def rmse(result) -> np.ndarray:
    """Tracking RMSE per joint, shape (3,) [m, rad, rad]."""
    return np.sqrt(np.mean((result.q - result.r) ** 2, axis=0))


def test_the_belt_as_a_force_reproduces_the_pinocchio_leg_run(nominal_run):
    """Mode "force": states within 1e-7 of the Pinocchio run, commands within 0.1 N (m).

    Both integrate the same equations; the Pinocchio run's RK45 at rtol 1e-7 (simulate's
    default) sets the floor (measured 3.2e-9 rad, 0.033 N on the hip's 1200 N).
    """
    robot = leg()
    result = leg_run(MujocoPlant(robot, belt(robot), mode="force"))
    np.testing.assert_allclose(result.q, nominal_run.q, atol=1e-7, rtol=0)
    np.testing.assert_allclose(result.u, nominal_run.u, atol=0.1, rtol=0)
    np.testing.assert_allclose(result.contact_force, nominal_run.contact_force, atol=1e-2)
    assert nominal_run.contact_force[:, 2].max() > 500.0  # the run stands on the belt


def test_the_controller_tracks_on_mujocos_own_contact(nominal_run):
    """Mode "mujoco": the run completes; RMSE ≤ (30 mm, 8 mrad, 15 mrad).

    MuJoCo's soft contact at the least impedance is the belt's spring in the normal
    direction, but its friction is Coulomb's on the slip (the belt at 1.1 m/s) and its
    critically damped normal adds b_b ṙ at touch-down: measured RMSE 1.5 mm, 2.2 mrad,
    0.93 mrad against 3.3 mm, 2.1 mrad, 0.22 mrad on the Pinocchio plant (peak GRF 982 N
    against 879 N).
    """
    robot = leg()
    contact = belt(robot)
    plant = MujocoPlant(robot, contact, mode="mujoco", belt_speed=BELT_SPEED)
    result = leg_run(plant)
    assert result.t[-1] == pytest.approx(DURATION)
    assert np.all(rmse(result) <= [0.03, 0.008, 0.015]), rmse(result)
    assert rmse(nominal_run)[2] < rmse(result)[2]  # the knee feels the other contact law
    force = result.contact_force
    stance = force[:, 2] > 0.0
    assert stance.mean() > 0.5  # mostly standing on the belt
    tangential = np.hypot(force[:, 0], force[:, 1])
    assert np.all(tangential <= NOMINAL.beta * force[:, 2] * (1 + 1e-6) + 1e-9)  # the cone
    top = plant.model.geom("rbc_belt")
    assert plant.model.geom_size[top.id][0] > 1.0 and FOOT_RADIUS > 0.0


def test_bad_options_are_one_line_errors():
    """Unknown integrator, friction law or contact mode list the choices; no URDF path."""
    with pytest.raises(ChoiceError, match="'RK4'"):
        MujocoOptions(integrator="Verlet")
    with pytest.raises(ChoiceError, match="'smooth'"):
        MujocoOptions(friction="coulomb")
    with pytest.raises(ParameterError, match="timestep"):
        MujocoOptions(timestep=0.0)
    robot = leg()
    with pytest.raises(ChoiceError, match="'mujoco'"):
        build_model(robot, mode="rigid")
    assert set(CONTACT_MODES) == {"force", "mujoco"} and "RK4" in INTEGRATORS
    with pytest.raises(ParameterError, match="URDF"):
        MujocoPlant(RobotModel(robot.model))


def test_failures_inside_mujocos_callbacks_are_raised():
    """An effort that raises, a NaN command, a blown-up state: raised, callbacks restored.

    MuJoCo drops a callback's exception and resets an unstable state to its initial one; the
    plant raises instead of returning that state.
    """
    plant = MujocoPlant(leg())

    def broken(t, x):
        raise ValueError("effort failed")

    with pytest.raises(ValueError, match="effort failed"):
        plant.hold_interval(0.0, 1e-3, X_INITIAL, broken)
    with pytest.raises(NonFiniteError, match="command"):
        plant.hold_interval(0.0, 1e-3, X_INITIAL, lambda t, x: np.array([np.nan, 0.0, 0.0]))
    blown = X_INITIAL.copy()
    blown[4] = 1e12  # [rad/s], beyond MuJoCo's 1e10
    with pytest.raises(NonFiniteError, match="MuJoCo"):
        plant.hold_interval(0.0, 1e-3, blown, lambda t, x: np.zeros(3))
    assert mujoco.get_mjcb_control() is None and mujoco.get_mjcb_passive() is None
    x = plant.hold_interval(0.0, 1e-3, X_INITIAL, lambda t, x: np.zeros(3))
    assert np.all(np.isfinite(x)) and not np.array_equal(x, X_INITIAL)


def test_a_held_command_is_mujocos_own_and_agrees_with_the_callback():
    """The held command as MuJoCo's own = τ(t, x) called back at every stage (2e-12).

    Through the OSL-class lag as MuJoCo's filter actuators (one ``mj_step(nstep)``, friction
    and spring compiled), in both contact modes.
    """
    robot = leg()
    contact = belt(robot)
    x = X_INITIAL.copy()
    x[0] += 0.015  # [m] into the belt
    hold = ActuatorHold(
        np.array([600.0, 20.0, -5.0]), np.array([400.0, -10.0, 3.0]), np.full(3, 2 * np.pi * 8)
    )
    for mode in CONTACT_MODES:
        plant = MujocoPlant(robot, contact, mode=mode, belt_speed=BELT_SPEED)
        native = plant.hold_interval(0.0, 1e-3, x, HeldEffort(hold, 0.0))
        called = plant.hold_interval(0.0, 1e-3, x, lambda t, x: hold.torque(t))
        np.testing.assert_allclose(native, called, atol=1e-10, rtol=0)
        assert plant.contact_force(native[:3]).normal > 100.0  # in contact
        assert np.max(np.abs(native - x)) > 1e-3  # it moved


def standing(plant, seconds: float = 0.8) -> np.ndarray:
    """The leg held at x_initial's thigh and knee by a stiff PD, dropped on the belt."""
    q0 = X_INITIAL[:3]

    def pd(t, x):
        return np.concatenate([[0.0], -2000.0 * (x[1:3] - q0[1:]) - 100.0 * x[4:6]])

    x = np.concatenate([q0, np.zeros(3)])
    for k in range(round(seconds / 1e-3)):
        x = plant.hold_interval(k * 1e-3, (k + 1) * 1e-3, x, pd)
    return x


def test_mujocos_own_contact_is_the_belts_spring_at_the_least_impedance():
    """A leg standing on the still belt: MuJoCo's normal force is k_b r (0.2 %).

    At impedance 0.9999 the constraint carries the same weight without sinking (< 0.5 mm).
    """
    robot = leg()
    contact = belt(robot)
    spring = MujocoPlant(robot, contact, mode="mujoco", damping_ratio=0.05)
    x = standing(spring)
    force = spring.contact_force(x[:3])
    assert force.normal == pytest.approx(contact.stiffness * force.penetration, rel=2e-3)
    assert force.penetration > 0.01  # [m]: the spring's sink under ≈ 500 N
    stiff = MujocoPlant(robot, contact, mode="mujoco", impedance=0.9999, damping_ratio=0.05)
    x = standing(stiff)
    assert stiff.contact_force(x[:3]).penetration < 5e-4
    assert stiff.contact_force(x[:3]).normal == pytest.approx(force.normal, rel=0.05)


def test_the_belts_solref_follows_its_formula():
    """The solref = −(k_b, b_b) (d / m_eff + (1 − d) D), b_b = 2 ζ √(k_b m_eff) (belt_solref)."""
    robot = leg()
    contact = belt(robot)
    for d in (SPRING_IMPEDANCE, 0.9999):
        plant = MujocoPlant(robot, contact, mode="mujoco", impedance=d, damping_ratio=0.5)
        x = X_INITIAL.copy()
        plant.hold_interval(0.0, 1e-3, x, lambda t, x: np.zeros(3))
        J = robot.frame_jacobian(x[:3], "foot")[2]
        m = 1.0 / (J @ np.linalg.solve(robot.mass_matrix(x[:3]), J))  # Pinocchio's m_eff
        scale = d / m + (1.0 - d) * plant.diag_approx
        solref = plant.model.geom_solref[plant.model.geom("rbc_foot").id]
        assert solref[0] == pytest.approx(-NOMINAL.k_b * scale, rel=1e-9)
        assert solref[1] == pytest.approx(-2 * 0.5 * np.sqrt(NOMINAL.k_b * m) * scale, rel=1e-9)
    with pytest.raises(ParameterError, match="impedance"):
        MujocoPlant(robot, contact, mode="mujoco", impedance=1.0)


def test_a_plant_pickles_to_another_process():
    """The simulated device gets its plant pickled: MuJoCo's model is rebuilt from the URDF."""
    robot = leg()
    plant = MujocoPlant(robot, belt(robot), mode="mujoco", belt_speed=BELT_SPEED)
    copy = pickle.loads(pickle.dumps(plant))
    u = np.array([500.0, 5.0, 1.0])
    effort = HeldEffort(ActuatorHold(u, u), 0.0)
    x = X_INITIAL.copy()
    np.testing.assert_array_equal(
        copy.hold_interval(0.0, 1e-3, x, effort), plant.hold_interval(0.0, 1e-3, x, effort)
    )


@pytest.mark.parametrize("name", ["allegro_right_hand", "finger_edu", "romeo_left_arm"])
def test_inertias_mujoco_refuses_are_one_line_errors_or_repaired(name):
    """Inertias MuJoCo refuses: one line naming the repair, or repaired on request.

    With ``repair_inertia`` (balanceinertia, boundmass, boundinertia) the plant compiles,
    maps every joint and steps.
    """
    robot = RobotModel.from_urdf(PUBLIC_URDF / f"{name}.urdf", armature=0.01)
    with pytest.raises(ParameterError, match="repair_inertia=True") as info:
        MujocoPlant(robot)
    assert "\n" not in str(info.value)
    plant = MujocoPlant(robot, options=MujocoOptions(repair_inertia=True))
    assert plant.map.names == tuple(robot.joint_names)
    x = plant.hold_interval(0.0, 1e-3, np.zeros(2 * robot.n), lambda t, x: np.zeros(robot.n))
    assert np.all(np.isfinite(x))


def test_stepping_leaves_mujocos_callbacks_and_timer_as_they_were():
    """The steps run with MuJoCo's profiling timer off; after them nothing is left changed."""
    robot = leg()
    plant = MujocoPlant(robot, belt(robot))
    timer = Stepping(None).timer
    before = timer.value
    effort = HeldEffort(ActuatorHold(np.ones(3), np.ones(3)), 0.0)
    x1 = plant.hold_interval(0.0, 1e-3, np.array(X_INITIAL, dtype=float), effort)
    assert np.all(np.isfinite(x1))
    assert timer.value == before
    assert mujoco.get_mjcb_passive() is None and mujoco.get_mjcb_control() is None
    with Stepping(None):
        assert timer.value is None
    assert timer.value == before
