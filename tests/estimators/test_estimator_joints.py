"""Every estimator on robots with mimic and continuous joints, and the dynamics they use.

The estimators reach the dynamics only through :class:`rbc.model.RobotModel`, whose
coordinates are the driving joints (mimic joints follow them) and whose continuous joints
carry an unwrapped angle. On the public Franka Panda (a mimic finger) and Kinova Jaco 2
(three continuous joints, run through ±π), a short closed-loop run through the OSL-class
device: each estimator's estimate converges to the true state. The forward-dynamics derivatives the
model-based filters linearise with equal finite differences of the forward dynamics, also
for a mimic joint with a multiplier ≠ 1 and friction.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
import pytest

from estimators import NAMES, make_estimator
from rbc.device import OSL
from rbc.model import RobotModel
from tests.utils import LEG_URDF, PUBLIC_URDF

T = 1e-3
TICKS = 400
SUBSTEPS = 10
SETTLE = 150  # ticks left out of the error statistics (the estimators' start-up)
#: Rotor inertia on every joint [kg m² or kg] (geared joints have it; the filters' process
#: noise scales with the effort limit, so a 15 g finger or a bare 0.01 kg m² wrist without
#: it gets a model worth nothing: their velocity error is then the encoder's, ≈ 30 %).
ARMATURE = 0.1
#: Reference: q = centre + amplitude · (1 − cos 2π f t) per joint [rad or m], f [Hz]: from
#: rest, where the estimators start (their documented initial velocity σ is 0.1 rad/s).
FREQUENCY = 1.0

#: A two-link arm whose third joint mimics the second with k = −0.5, c = 0.1, with
#: friction and damping on every joint (Pinocchio's order puts the mimic after its driver).
MIMIC_ARM = """<robot name="mimic_arm">
  <link name="base"/>
  <link name="l1"><inertial><mass value="1.0"/><origin xyz="0 0 -0.2"/>
    <inertia ixx="0.02" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.01"/></inertial></link>
  <link name="l2"><inertial><mass value="0.7"/><origin xyz="0 0 -0.15"/>
    <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.005"/></inertial></link>
  <link name="l3"><inertial><mass value="0.4"/><origin xyz="0.05 0 -0.1"/>
    <inertia ixx="0.004" ixy="0" ixz="0" iyy="0.004" iyz="0" izz="0.002"/></inertial></link>
  <joint name="a" type="revolute"><parent link="base"/><child link="l1"/>
    <axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="50" velocity="5"/>
    <dynamics friction="0.4" damping="0.1"/></joint>
  <joint name="b" type="revolute"><parent link="l1"/><child link="l2"/>
    <origin xyz="0 0 -0.4"/><axis xyz="0 1 0"/>
    <limit lower="-3" upper="3" effort="30" velocity="5"/>
    <dynamics friction="0.3" damping="0.05"/></joint>
  <joint name="c" type="revolute"><parent link="l2"/><child link="l3"/>
    <origin xyz="0 0 -0.3"/><axis xyz="1 0 0"/>
    <limit lower="-3" upper="3" effort="30" velocity="5"/>
    <mimic joint="b" multiplier="-0.5" offset="0.1"/>
    <dynamics friction="0.2" damping="0.08"/></joint>
</robot>
"""


class Case(NamedTuple):
    """A robot and a reference it can follow: centre (n,) and amplitude (n,)."""

    robot: RobotModel
    centre: np.ndarray
    amplitude: np.ndarray


def _panda() -> Case:
    robot = RobotModel.from_urdf(PUBLIC_URDF / "panda.urdf", armature=ARMATURE)
    assert robot.mimics and robot.n == 8  # the second finger follows the first
    centre = np.array([-0.3, -0.5, -0.3, -2.0, -0.3, 1.4, 0.4, 0.01])
    return Case(robot, centre, np.array([0.3, 0.2, 0.3, 0.2, 0.3, 0.2, 0.3, 0.01]))


def _kinova() -> Case:
    robot = RobotModel.from_urdf(PUBLIC_URDF / "kinova_j2s6s200.urdf", armature=ARMATURE)
    assert robot.joint_types.count("continuous") == 3
    # joints 1, 4, 6 (continuous) run through ±π; speeds below the URDF's 0.63 rad/s
    centre = np.array([math.pi - 0.08, 2.5, 3.0, math.pi - 0.08, 3.0, math.pi - 0.08])
    return Case(robot, centre, np.full(6, 0.08))


@pytest.fixture(scope="module", params=["panda (mimic)", "kinova (continuous)"])
def case(request) -> Case:
    return _panda() if request.param.startswith("panda") else _kinova()


def _reference(case: Case, t: float):
    w = 2.0 * math.pi * FREQUENCY
    c, a = case.centre, case.amplitude
    return c + a * (1.0 - math.cos(w * t)), a * w * math.sin(w * t), a * w * w * math.cos(w * t)


class Run(NamedTuple):
    """True states X (N, 2n) and commands U (N, n), one row per tick."""

    X: np.ndarray
    U: np.ndarray


def _simulate(case: Case) -> Run:
    """Computed torque on the true state (ω_n = 20 rad/s), the OSL actuators, RK4 at T / 10."""
    robot = case.robot
    actuator = OSL.actuator(robot)
    r, rd, _ = _reference(case, 0.0)
    q, v = r.copy(), rd.copy()
    h = T / SUBSTEPS
    X, U = [], []
    for k in range(TICKS):
        r, rd, rdd = _reference(case, k * T)
        u = robot.rnea(q, v, rdd - 400.0 * (q - r) - 40.0 * (v - rd)) + robot.joint_friction(v)
        X.append(np.concatenate([q, v]))
        U.append(u)
        hold = actuator.hold(u)
        for i in range(SUBSTEPS):

            def f(s, q_, v_, hold=hold, i=i):
                return v_, robot.forward_dynamics(q_, v_, hold.torque(i * h + s))

            k1 = f(0.0, q, v)
            k2 = f(0.5 * h, q + 0.5 * h * k1[0], v + 0.5 * h * k1[1])
            k3 = f(0.5 * h, q + 0.5 * h * k2[0], v + 0.5 * h * k2[1])
            k4 = f(h, q + h * k3[0], v + h * k3[1])
            q = q + h / 6.0 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
            v = v + h / 6.0 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        actuator.advance(hold, T)
    assert np.all(np.isfinite(X))
    return Run(np.array(X), np.array(U))


@pytest.fixture(scope="module")
def run(case) -> Run:
    return _simulate(case)


def _estimate(name: str, case: Case, run: Run) -> tuple[np.ndarray, np.ndarray]:
    """Every tick's estimate (q̂, q̂̇), each (N, n), started at rest at the first reading."""
    robot, n = case.robot, case.robot.n
    device = OSL.with_(velocity_sensor=True) if name == "measured" else OSL
    estimator = make_estimator(name, robot, device)
    sensor = device.device(robot)
    q, v = [], []
    for k, x in enumerate(run.X):
        m = sensor.sample(k * T, x)
        if k == 0:
            estimator.reset(0.0, m.q, np.zeros(n))
        e = estimator.step(m, run.U[k - 1] if k else run.U[0])
        q.append(e.q)
        v.append(e.v)
    return np.array(q), np.array(v)


@pytest.mark.parametrize("name", [name for name in NAMES if name != "ideal"])
def test_every_estimator_converges_to_the_true_state(name, case, run):
    """After the start-up, q̂ closer than the delayed reading and q̂̇ within 10 % of the motion.

    The device delays the samples by a tick (1 ms) and quantises them (14 bits, 5 µm): a
    reading is at most max|q̇|·T + one step from the truth; the EKF and the SDRE filter,
    which predict across the delay, must be within half of that. The difference
    estimator's velocity lags by its filter's 9 ms in all (≈ 6 % of the velocity amplitude
    at 1 Hz).
    """
    assert make_estimator("ideal", case.robot, OSL) is None  # the true state itself
    n = case.robot.n
    q_hat, v_hat = _estimate(name, case, run)
    assert np.all(np.isfinite(q_hat)) and np.all(np.isfinite(v_hat))
    q_err = np.abs(q_hat[SETTLE:] - run.X[SETTLE:, :n]).max(axis=0)
    v_rms = np.sqrt(np.mean((v_hat[SETTLE:] - run.X[SETTLE:, n:]) ** 2, axis=0))
    v_amp = case.amplitude * 2.0 * math.pi * FREQUENCY
    # a reading is d ticks old and within an encoder step: q̂ = the reading is this close
    delayed = OSL.delay_ticks * T * np.abs(run.X[:, n:]).max(axis=0) + OSL.steps(case.robot)
    assert np.all(q_err < delayed), f"{name}: position errors {q_err / delayed} of the delay's"
    if name in ("ekf", "sdre"):  # they predict across the delay
        assert np.all(q_err < 0.5 * delayed), f"{name}: {q_err / delayed} of the delay's"
    assert np.all(v_rms < 0.1 * v_amp), f"{name}: velocity RMS errors {v_rms / v_amp} of amp."


def _mimic_arm(tmp_path_factory) -> RobotModel:
    path = tmp_path_factory.mktemp("urdf") / "mimic_arm.urdf"
    path.write_text(MIMIC_ARM)
    robot = RobotModel.from_urdf(path)
    assert robot.n == 2 and robot.mimics[0].multiplier == -0.5
    return robot


@pytest.mark.parametrize("which", ["leg", "panda", "kinova", "mimic arm"])
def test_forward_derivatives_equal_finite_differences(which, tmp_path_factory):
    """∂q̈/∂q, ∂q̈/∂q̇ (friction included) and M⁻¹ of forward_derivatives: central differences.

    Also with an external force held fixed, and for the mimic arm (k = −0.5 with friction
    on the mimic joint) whose coupled friction has a non-diagonal slope.
    """
    robot = {
        "leg": lambda: RobotModel.from_urdf(LEG_URDF),
        "panda": lambda: _panda().robot,
        "kinova": lambda: _kinova().robot,
        "mimic arm": lambda: _mimic_arm(tmp_path_factory),
    }[which]()
    n = robot.n
    rng = np.random.default_rng(7)
    for _ in range(3):
        q = np.clip(rng.uniform(-1.0, 1.0, n), robot.lower + 0.05, robot.upper - 0.05)
        if which == "panda":
            q[-1] = 0.02
        v, tau, ext = rng.normal(size=n), rng.normal(size=n) * 5.0, rng.normal(size=n)
        d = robot.forward_derivatives(q, v, tau, ext)
        M_inv = np.triu(d.M_inv) + np.triu(d.M_inv, 1).T
        slope = d.friction_slope  # (n, n), or its diagonal as one row (1, n)
        slope = np.diag(slope[0]) if slope.shape[0] != n else slope.copy()
        ddq_dv = d.ddq_dv_rigid - M_inv @ slope
        np.testing.assert_allclose(d.ddq, robot.forward_dynamics(q, v, tau, ext), rtol=1e-9)
        eps = 1e-6
        num_q, num_v, num_tau = (np.empty((n, n)) for _ in range(3))
        for j in range(n):
            e = np.zeros(n)
            e[j] = eps
            num_q[:, j] = robot.forward_dynamics(q + e, v, tau, ext)
            num_q[:, j] -= robot.forward_dynamics(q - e, v, tau, ext)
            num_v[:, j] = robot.forward_dynamics(q, v + e, tau, ext)
            num_v[:, j] -= robot.forward_dynamics(q, v - e, tau, ext)
            num_tau[:, j] = robot.forward_dynamics(q, v, tau + e, ext)
            num_tau[:, j] -= robot.forward_dynamics(q, v, tau - e, ext)
        for got, num, what in (
            (np.array(d.ddq_dq), num_q, "ddq/dq"),
            (ddq_dv, num_v, "ddq/dv"),
            (M_inv, num_tau, "ddq/dtau"),
        ):
            num /= 2.0 * eps
            scale = np.abs(num).max()
            np.testing.assert_allclose(got, num, atol=1e-5 * scale, err_msg=f"{which} {what}")
        alone = robot.forward_derivatives(q, v, tau)  # acceleration_jacobian: no τ_ext
        dq, dv = robot.acceleration_jacobian(q, v, tau)
        np.testing.assert_array_equal(dq, alone.ddq_dq)
        np.testing.assert_allclose(dv, alone.ddq_dv_rigid - M_inv @ slope)
