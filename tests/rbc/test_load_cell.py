"""The foot load cell: the device reads the plant's true contact force, the law can use it.

The device's load cell (:class:`rbc.device.DeviceModel` ``load_cell``) reads what the plant
reports (:func:`rbc.plant.foot_force`): the belt spring and its friction on the Pinocchio
plant, MuJoCo's own contact on the MuJoCo plant, in world axes on the robot. A PD-SDRE law
with ``rbc.contact.MeasuredContact`` compensates that reading instead of the spring model
(``--contact-force measured``).
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pinocchio as pin
import pytest

from app.registry import build_controller
from rbc.contact import MeasuredContact
from rbc.control import ContactSensing, Measurement
from rbc.device import OSL, DeviceModel
from rbc.exceptions import ParameterError, StateShapeError
from rbc.mujoco_plant import FOOT_RADIUS, MujocoPlant
from rbc.plant import RigidBodyPlant, foot_force
from rbc.simulation import simulate
from rbc.tick import ControlTick
from rbc.trajectory import ReferenceSample
from robots.prosthesis.experiment import leg_setup, pd_sdre_name
from robots.prosthesis.parameters import NOMINAL, X_INITIAL
from robots.prosthesis.reference import default_reference
from tests.utils import belt, leg

#: A force on the foot in stance [N]: backward friction, the weight's order of magnitude.
FORCE = np.array([-100.0, 3.0, 500.0])


def test_the_osl_load_cell_numbers():
    """The OSL preset's load cell: one 12-bit count of its amplifier, ≈ 2 N, and 2 N noise."""
    assert OSL.load_cell and OSL.force_step == 2.0 and OSL.force_noise == 2.0
    assert not DeviceModel().load_cell  # a custom device has none unless asked


def test_the_reading_is_the_true_force_within_its_noise_and_resolution():
    """Mean within 4 standard errors of the true force; spread √(σ² + step²/12) to 10 %."""
    device = DeviceModel(load_cell=True, force_noise=2.0, force_step=2.0).device(leg())
    x = np.concatenate([X_INITIAL[:3], np.zeros(3)])
    readings = np.array([device.sample(k * 1e-3, x, FORCE).force for k in range(4000)])
    spread = np.sqrt(2.0**2 + 2.0**2 / 12.0)
    np.testing.assert_allclose(readings.mean(axis=0), FORCE, atol=4 * spread / np.sqrt(4000))
    np.testing.assert_allclose(readings.std(axis=0), spread, rtol=0.1)
    np.testing.assert_array_equal(np.round(readings / 2.0) * 2.0, readings)  # whole steps


def test_the_reading_shares_the_encoders_delay_and_leaves_their_noise():
    """Delay d: tick k delivers the force of tick k − d; the encoders' noise is unchanged."""
    model = DeviceModel(load_cell=True, delay_ticks=2, noise_q=1e-3, seed=3)
    robot = leg()
    with_cell, without = model.device(robot), model.with_(load_cell=False).device(robot)
    x = np.concatenate([X_INITIAL[:3], np.zeros(3)])
    for k in range(6):
        force = FORCE * (k + 1)
        a, b = with_cell.sample(k * 1e-3, x, force), without.sample(k * 1e-3, x, force)
        np.testing.assert_array_equal(a.q, b.q)
        assert b.force is None
        np.testing.assert_array_equal(a.force, FORCE * max(k - 1, 1))  # the oldest early on
        assert a.t == pytest.approx(max(k - 2, 0) * 1e-3)


def test_bad_load_cell_numbers_are_refused():
    """A negative noise or step is a one-line ParameterError naming the load cell."""
    for field in ("force_noise", "force_step"):
        with pytest.raises(ParameterError, match="load-cell"):
            DeviceModel(load_cell=True, **{field: -1.0})


def test_the_pinocchio_plant_reports_the_belt_spring_and_its_friction():
    """foot_force on the Pinocchio plant: F_Z = k_b d, F_X = −β F_Z on the foot; 0 in the air."""
    robot = leg()
    plant = RigidBodyPlant(robot, belt(robot))
    q = X_INITIAL[:3].copy()
    q[0] += belt(robot).force(q).position[2] + NOMINAL.S_z + 0.01  # the foot 1 cm in the belt
    contact = belt(robot).force(q)
    f = foot_force(plant, q)
    assert contact.penetration > 0.0
    np.testing.assert_allclose(f, [-NOMINAL.beta * contact.normal, 0.0, contact.normal])
    q[0] -= 0.2  # the hip up: the foot in the air
    np.testing.assert_array_equal(foot_force(plant, q), np.zeros(3))
    np.testing.assert_array_equal(foot_force(RigidBodyPlant(robot), q), np.zeros(3))


def test_mujocos_contact_force_through_pinocchios_dynamics_is_mujocos_motion():
    """MuJoCo's contact force through Pinocchio's dynamics gives MuJoCo's acceleration.

    The leg is dropped on the still belt (MuJoCo's own contact); f from foot_force, fed to
    Pinocchio's forward dynamics as Jᵀ f, reproduces MuJoCo's q̈. So f is the force on the
    robot, in world axes, at the contact frame (the Pinocchio plant's convention).
    M (a_Pinocchio − a_MuJoCo) is ≤ 1e-4 N on the hip slide; on the thigh and knee it is the
    moment MuJoCo's friction has about the frame, acting at the sphere's contact point up to
    :data:`FOOT_RADIUS` below it (a moment a three-axis reading leaves out):
    ≤ FOOT_RADIUS · |F_X| (measured 0.097 N m for F_X = −30 N). The OSL load cell reads f
    within 5 σ of its noise plus half a step.
    """
    robot = leg()
    plant = MujocoPlant(robot, belt(robot), mode="mujoco")
    q0 = X_INITIAL[:3]

    def pd(t, x):
        return np.concatenate([[0.0], -2000.0 * (x[1:3] - q0[1:]) - 100.0 * x[4:6]])

    x = np.concatenate([q0, np.zeros(3)])
    for k in range(800):
        x = plant.hold_interval(k * 1e-3, (k + 1) * 1e-3, x, pd)
    q, v, tau = x[:3], x[3:], pd(0.0, x)
    f = foot_force(plant, q)
    assert f[2] > 0.9 * abs(robot.gravity(q)[0])  # upward: it carries the leg's weight
    assert f[0] < 0.0  # friction against the foot sliding forward on the still belt
    J = pin.computeFrameJacobian(
        robot.model, robot.data, q, robot.frame_id("foot"), pin.ReferenceFrame.LOCAL_WORLD_ALIGNED
    )[:3]
    a_pinocchio = robot.forward_dynamics(q, v, tau, J.T @ f)
    a_mujoco = plant.acceleration(q, v, tau)
    residual = robot.mass_matrix(q) @ (a_pinocchio - a_mujoco)
    assert abs(residual[0]) < 1e-4, residual
    assert np.all(np.abs(residual[1:]) <= FOOT_RADIUS * abs(f[0])), residual
    reading = OSL.device(robot).sample(0.0, x, f).force
    assert np.all(np.abs(reading - f) <= 5 * OSL.force_noise + OSL.force_step / 2)


def test_a_measured_contact_needs_a_reading():
    """MeasuredContact: a one-line error without a load-cell sample; a 3-vector only."""
    contact = MeasuredContact(leg(), "foot")
    with pytest.raises(ParameterError, match="load-cell"):
        contact.generalized_force(X_INITIAL[:3])
    with pytest.raises(StateShapeError):
        contact.hold(np.zeros(2))


def test_a_measured_contact_with_a_model_keeps_the_models_linearisation():
    """A MeasuredContact with the belt model keeps what an estimator linearises.

    The model's force before a reading; then the reading mapped by J(q)ᵀ, with the model's
    penetration, Jacobian and stiffness.
    """
    robot = leg()
    model = belt(robot)
    q = X_INITIAL[:3].copy()
    q[0] += model.force(q).position[2] + NOMINAL.S_z + 0.01  # the foot 1 cm in the belt
    contact = MeasuredContact(robot, "foot", model=model)
    before, expected = contact.force(q), model.force(q)
    np.testing.assert_array_equal(before.generalized, expected.generalized)
    contact.hold(FORCE)
    after = contact.force(q)
    np.testing.assert_allclose(after.generalized, expected.jacobian.T @ FORCE, rtol=1e-12)
    np.testing.assert_array_equal(after.force_world, FORCE)
    assert after.penetration == expected.penetration and after.normal == FORCE[2]
    np.testing.assert_array_equal(after.jacobian, expected.jacobian)
    assert contact.stiffness == model.stiffness and contact.height == model.height
    with pytest.raises(ParameterError, match="frame"):
        MeasuredContact(robot, "shank", model=model)


def measured_law(robot, reference, duration):
    """Table 2's PD-SDRE + SMC compensating the load cell's force (MeasuredContact)."""
    setup = replace(leg_setup(robot, reference, duration), contact=MeasuredContact(robot, "foot"))
    return build_controller(pd_sdre_name(False), setup)


def test_a_perfect_load_cell_on_the_model_plant_is_the_model_run():
    """A perfect load cell on the model's own plant: the same closed loop as the model force.

    Pinocchio plant = model, a load cell without noise, step or delay, the true state: the
    measured force is the model's spring at the same q, so the two closed loops are the same
    to rounding (1e-12 rad; measured ≤ 1e-15).
    """
    robot, reference, duration = leg(), default_reference(), 0.4
    plant = RigidBodyPlant(leg(), belt(leg()))
    device = DeviceModel(load_cell=True)
    model_law = build_controller(pd_sdre_name(False), leg_setup(robot, reference, duration))
    law = measured_law(robot, reference, duration)
    assert isinstance(law, ContactSensing)
    runs = [
        simulate(plant, c, reference, X_INITIAL, duration, device=device.device(robot))
        for c in (model_law, law)
    ]
    assert law.compensation.contact.samples == round(duration / 1e-3) + 1  # one a tick
    assert runs[0].contact_force[:, 2].max() > 500.0  # it stands on the belt
    np.testing.assert_allclose(runs[1].q, runs[0].q, atol=1e-12, rtol=0)
    np.testing.assert_allclose(runs[1].u, runs[0].u, atol=1e-8, rtol=0)


def test_the_tick_hands_the_measurement_to_a_sensing_law_first():
    """ControlTick.estimate calls sense(measurement) before the command is taken."""
    robot, reference = leg(), default_reference()
    law = measured_law(robot, reference, 0.1)
    tick = ControlTick(law)
    m = Measurement(0.0, X_INITIAL[:3], X_INITIAL[3:], np.ones(3, bool), FORCE)
    out = tick.run(0.0, m, np.zeros(3), ReferenceSample(*reference(0.0))).output
    np.testing.assert_array_equal(law.compensation.contact.measured, FORCE)
    J = pin.computeFrameJacobian(
        robot.model, robot.data, X_INITIAL[:3], robot.frame_id("foot"),
        pin.ReferenceFrame.LOCAL_WORLD_ALIGNED,
    )[:3]  # fmt: skip
    terms = robot.gravity(X_INITIAL[:3]) + robot.joint_friction(X_INITIAL[3:])
    np.testing.assert_allclose(out.compensation, terms - J.T @ FORCE, rtol=1e-12, atol=1e-9)
