"""The simulated device's step: the fixed-step RK4 of the one hold integrator.

Its error over a tick against a tight RK45, on the leg with its belt and actuator lag under
a tracking command; its order; no allocation of its own in the steady state; and that the
device uses it by default.
"""

from __future__ import annotations

import copy
import gc
import tracemalloc

import numpy as np
import pytest

from rbc.device import OSL
from rbc.exceptions import ChoiceError
from rbc.hold import FIXED_STEP, HoldIntegrator
from rbc.simulation import RigidBodyPlant
from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
from robots.prosthesis.experiment import belt, leg_model
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import blended_reference

T = 1e-3


@pytest.fixture(scope="module")
def leg():
    robot = leg_model()
    return robot, RigidBodyPlant(robot, belt(robot))


def _ticks(plant, robot, methods, ticks):
    """Errors per tick of each integrator against RK45 at rtol 1e-12, from the same state."""
    n = plant.n
    tight = HoldIntegrator(plant, "RK45", max_step=1e-4, rtol=1e-12, atol=1e-14)
    actuator = OSL.device(robot).actuator
    reference = blended_reference(strides=1)
    x = np.array(X_INITIAL, dtype=float)
    errors = {name: [] for name in methods}
    for k in range(ticks):
        t0 = k * T
        r, rd, _ = (a[0] for a in reference.evaluate(np.array([t0])))
        u = 200.0 * (r - x[:n]) + 10.0 * (rd - x[n:])
        copies = {name: copy.deepcopy(actuator) for name in methods}
        exact = tight.advance(t0, t0 + T, x, u, actuator)
        for name, integrator in methods.items():
            errors[name].append(np.abs(integrator.advance(t0, t0 + T, x, u, copies[name]) - exact))
        x = exact
    return {name: np.array(e) for name, e in errors.items()}


def test_rk4_over_a_tick_is_within_its_stated_error_of_a_tight_rk45(leg):
    """300 ticks of the leg walking into its belt: |Δq| ≤ 3e-8 rad, |Δq̇| ≤ 3e-5 rad/s.

    The stated error of :mod:`rbc.hold`'s RK4 (one step per tick) — within 3 times the
    worst of the default RK45 at rtol 1e-7 over the same ticks, 1e-4 of an OSL encoder step.
    """
    robot, plant = leg
    n = plant.n
    methods = {
        "RK4": HoldIntegrator(plant, FIXED_STEP, max_step=T, rtol=1e-7, atol=1e-9),
        "RK45": HoldIntegrator(plant, "RK45", max_step=T, rtol=1e-7, atol=1e-9),
    }
    errors = _ticks(plant, robot, methods, 300)
    rk4, rk45 = errors["RK4"], errors["RK45"]
    assert rk4[:, :n].max() <= 3e-8 and rk4[:, n:].max() <= 3e-5
    assert rk4[:, :n].max() <= 3.0 * max(rk45[:, :n].max(), 1e-9)
    assert rk4[:, :n].max() <= 1e-4 * 2 * np.pi / 2**14


def test_rk4_is_fourth_order_on_a_smooth_tick(leg):
    """Halving the step divides the error of a contact-free tick by about 2⁴ = 16."""
    robot, plant = leg
    free = RigidBodyPlant(robot)  # no belt: smooth
    tight = HoldIntegrator(free, "RK45", max_step=1e-4, rtol=1e-13, atol=1e-15)
    x = np.array(X_INITIAL, dtype=float)
    x[plant.n :] = [0.2, 1.0, -2.0]
    u = np.array([5.0, 20.0, -10.0])
    exact = tight.advance(0.0, 4 * T, x, u)
    errors = [
        np.abs(
            HoldIntegrator(free, "RK4", max_step=h, rtol=0, atol=0).advance(0.0, 4 * T, x, u)
            - exact
        ).max()
        for h in (4 * T, 2 * T)
    ]
    assert 10.0 <= errors[0] / errors[1] <= 24.0


def test_rk4_allocates_nothing_of_its_own_in_the_steady_state(leg):
    """Its buffers are made once; over 200 ticks no memory stays and no object survives."""
    _, plant = leg
    integrator = HoldIntegrator(plant, FIXED_STEP, max_step=T, rtol=1e-7, atol=1e-9)
    buffers = integrator.buffers
    x, u = np.array(X_INITIAL, dtype=float), np.array([1.0, 5.0, -2.0])
    for k in range(20):  # warm: caches of numpy and Pinocchio
        x = integrator.advance(k * T, (k + 1) * T, x, u)
    gc.collect()
    gc.disable()
    try:
        objects = len(gc.get_objects())
        for k in range(20, 220):
            x = integrator.advance(k * T, (k + 1) * T, x, u)
        assert len(gc.get_objects()) <= objects + 2  # nothing per tick survives
    finally:
        gc.enable()
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    for k in range(220, 420):
        x = integrator.advance(k * T, (k + 1) * T, x, u)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename") if s.size_diff > 0)
    assert integrator.buffers is buffers and np.all(np.isfinite(x))
    assert grown < 4096  # tracemalloc's own bookkeeping; a per-tick leak would be ≥ 200 rows


def test_rk4_splits_an_interval_into_equal_steps_and_refuses_unknown_methods(leg):
    _, plant = leg
    x, u = np.array(X_INITIAL, dtype=float), np.zeros(plant.n)
    coarse = HoldIntegrator(plant, FIXED_STEP, max_step=T, rtol=0, atol=0)
    fine = HoldIntegrator(plant, FIXED_STEP, max_step=T / 3, rtol=0, atol=0)
    # 2.5 ticks: three steps of 0.833 ms under max_step 1 ms; same as the fine one's 8 steps
    a, b = coarse.advance(0.0, 2.5 * T, x, u), fine.advance(0.0, 2.5 * T, x, u)
    assert np.abs(a - b).max() < 1e-6
    with pytest.raises(ChoiceError, match="RK4"):
        HoldIntegrator(plant, "Euler", max_step=T, rtol=0, atol=0)


def test_the_simulated_device_steps_by_rk4_unless_asked(leg):
    robot, plant = leg
    spec = SimulatedDeviceSpec(plant, robot, OSL, X_INITIAL)
    assert spec.method == "fixed" and SimulatedBackend(spec).hold.method == FIXED_STEP
    with pytest.raises(ChoiceError, match="fixed"):
        SimulatedDeviceSpec(plant, robot, OSL, X_INITIAL, method="Euler")


def _plain_rk4(plant, hold, t0, t1, x):
    """Classical RK4 in one step, written plainly: ẋ = (q̇, plant.acceleration), τ = hold.torque."""
    n, h = plant.n, t1 - t0

    def f(t, y):
        return np.concatenate([y[n:], plant.acceleration(y[:n], y[n:], hold.torque(t - t0))])

    k1 = f(t0, x)
    k2 = f(t0 + 0.5 * h, x + k1 * (0.5 * h))
    k3 = f(t0 + 0.5 * h, x + k2 * (0.5 * h))
    k4 = f(t0 + h, x + k3 * h)
    return x + ((((k2 + k3) * 2.0 + k1) + k4) * (h / 6.0))


def test_the_device_step_is_plain_rk4_bit_for_bit(leg):
    """300 ticks walking into the belt: the compiled stages give the textbook RK4's numbers."""
    robot, plant = leg
    n = plant.n
    integrator = HoldIntegrator(plant, FIXED_STEP, max_step=T, rtol=0, atol=0)
    actuator, mirror = OSL.device(robot).actuator, OSL.device(robot).actuator
    reference = blended_reference(strides=1)
    x = np.array(X_INITIAL, dtype=float)
    contact = 0
    for k in range(300):
        t0 = k * T
        r, rd, _ = (a[0] for a in reference.evaluate(np.array([t0])))
        u = 200.0 * (r - x[:n]) + 10.0 * (rd - x[n:])
        hold = mirror.hold(u)
        want = _plain_rk4(plant, hold, t0, t0 + T, x)
        mirror.advance(hold, (t0 + T) - t0)
        x = integrator.advance(t0, t0 + T, x, u, actuator)
        np.testing.assert_array_equal(x, want)
        np.testing.assert_array_equal(actuator.tau, mirror.tau)
        contact += plant.contact_force(x[:n]).normal > 0.0
    assert contact > 100  # the stance, where the belt's Jacobian enters every stage


def test_the_held_effort_profile_is_torque_row_by_row(leg):
    robot, _ = leg
    actuator = OSL.device(robot).actuator
    actuator.hold(np.array([10.0, -3.0, 2.0]))
    actuator.advance(actuator.hold(np.array([10.0, -3.0, 2.0])), T)
    hold = actuator.hold(np.array([5000.0, -50.0, 20.0]))
    s = np.array([0.0, 0.5 * T, T, 3e-4])
    rows = hold.profile(s)
    for row, si in zip(rows, s, strict=True):
        np.testing.assert_array_equal(row, hold.torque(si))
    ideal = OSL.with_(actuator_bandwidth=None).device(robot).actuator.hold(np.ones(3))
    np.testing.assert_array_equal(ideal.profile(s), np.ones((4, 3)))


def test_the_simulated_device_allocates_nothing_per_tick(leg):
    """SimulatedBackend.sample + actuate over 300 ticks (the belt, the lag): no memory grows."""
    robot, plant = leg
    backend = SimulatedBackend(SimulatedDeviceSpec(plant, robot, OSL, X_INITIAL))
    n = plant.n

    def ticks(first: int, count: int) -> None:
        for k in range(first, first + count):
            backend.sample(k, k * T, False)
            x = backend.x
            backend.actuate(k * T, (k + 1) * T, 50.0 * (0.2 - x[:n]) - 5.0 * x[n:], False)

    ticks(0, 50)  # warm: caches of numpy, Pinocchio and the delay line
    tracemalloc.start()
    before = tracemalloc.take_snapshot()
    ticks(50, 300)
    after = tracemalloc.take_snapshot()
    tracemalloc.stop()
    grown = sum(s.size_diff for s in after.compare_to(before, "filename") if s.size_diff > 0)
    assert np.all(np.isfinite(backend.x))
    assert grown < 4096  # tracemalloc's own bookkeeping; a per-tick leak would be ≥ 300 rows
