"""Properties of the device model: encoders, delay, actuator lag, faults, presets."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from rbc.device import OSL, DeviceModel, Spike, StuckEncoder, joint_kinds, preset
from rbc.exceptions import ChoiceError, ParameterError
from rbc.faults import SensorModel
from rbc.model import RobotModel
from tests.utils import LEG_URDF


@pytest.fixture(scope="module")
def leg() -> RobotModel:
    return RobotModel.from_urdf(LEG_URDF)


def _states(rng: np.random.Generator, count: int) -> np.ndarray:
    q = rng.uniform([-0.05, 0.8, 0.0], [0.05, 2.0, 1.2], size=(count, 3))
    v = rng.uniform(-2.0, 2.0, size=(count, 3))
    return np.hstack([q, v])


def test_osl_preset_numbers(leg):
    """The OSL preset: 14-bit revolute steps, a 5 µm slide step, 1 kHz, one tick, 50 Hz lag."""
    assert joint_kinds(leg) == ["prismatic", "revolute", "revolute"]
    np.testing.assert_allclose(OSL.steps(leg), [5e-6, 2 * math.pi / 2**14, 2 * math.pi / 2**14])
    assert OSL.delay_ticks == 1 and OSL.period == 1e-3 and not OSL.velocity_sensor
    np.testing.assert_allclose(OSL.bandwidth(3), 2 * math.pi * 50.0)
    assert preset("osl") is OSL and preset("ideal").ideal and not OSL.ideal


def test_unknown_preset_lists_choices():
    """An unknown device name is refused with the valid names."""
    with pytest.raises(ChoiceError, match=r"ideal.*osl"):
        preset("hydraulic")


def test_quantisation_error_at_most_half_a_step(leg):
    """Every delivered position is within half an encoder step of the truth (no noise)."""
    device = OSL.with_(delay_ticks=0).device(leg)
    step = OSL.steps(leg)
    for k, x in enumerate(_states(np.random.default_rng(3), 500)):
        m = device.sample(k * 1e-3, x)
        assert np.all(np.abs(m.q - x[:3]) <= 0.5 * step * (1 + 1e-12))
        np.testing.assert_allclose(np.round(m.q / step) * step, m.q, rtol=0, atol=1e-15)
        assert m.v is None and m.valid.all()


def test_delay_shifts_by_exactly_k_ticks(leg):
    """With d ticks of delay the tick-k sample is the undelayed sample of tick k − d."""
    states = _states(np.random.default_rng(4), 60)
    base = OSL.with_(delay_ticks=0, noise_q=1e-4, velocity_sensor=True, noise_v=0.01, seed=9)
    undelayed = base.device(leg)
    first = [undelayed.sample(k * 1e-3, x) for k, x in enumerate(states)]
    for d in (1, 3):
        device = base.with_(delay_ticks=d).device(leg)
        got = [device.sample(k * 1e-3, x) for k, x in enumerate(states)]
        for k in range(d, len(states)):
            assert got[k].t == first[k - d].t
            np.testing.assert_array_equal(got[k].q, first[k - d].q)
            np.testing.assert_array_equal(got[k].v, first[k - d].v)
        for k in range(d):  # before the first delayed sample arrives: the oldest one
            np.testing.assert_array_equal(got[k].q, first[0].q)


def test_reproduces_the_sensor_model(leg):
    """Noise, quantisation and delay as in rbc.faults.SensorModel give identical numbers."""
    states = _states(np.random.default_rng(5), 80)
    sensor = SensorModel(
        noise_q=2e-4, noise_v=0.03, quantization=3.8e-4, delay_ticks=2, seed=11
    ).sensor(3)
    device = DeviceModel(
        resolution=3.8e-4, noise_q=2e-4, velocity_sensor=True, noise_v=0.03, delay_ticks=2, seed=11
    ).device(leg)
    for k, x in enumerate(states):
        expected = sensor.measure(x)
        m = device.sample(k * 1e-3, x)
        np.testing.assert_array_equal(m.q, expected[:3])
        np.testing.assert_array_equal(m.v, expected[3:])


def test_actuator_lag_is_exact_within_a_hold(leg):
    """τ(s) = u + (τ₀ − u) e^(−ωs) solves τ̇ = ω(u − τ); mean() is its integral; u is clipped."""
    act = OSL.actuator(leg)
    first = act.hold(np.array([100.0, 10.0, 5.0]))
    np.testing.assert_array_equal(first.tau0, first.u)  # the run starts holding u₀
    act.advance(first, 1e-3)
    hold = act.hold(np.array([5000.0, -50.0, 20.0]))  # hip beyond its 1200 N limit
    np.testing.assert_array_equal(hold.u, [1200.0, -50.0, 20.0])
    omega = OSL.bandwidth(3)
    sol = solve_ivp(
        lambda s, tau: omega * (hold.u - tau),
        (0, 1e-3),
        hold.tau0,
        rtol=1e-12,
        atol=1e-12,
        dense_output=True,
    )
    for s in (0.0, 2e-4, 1e-3):
        np.testing.assert_allclose(hold.torque(s), sol.sol(s), rtol=1e-9, atol=1e-8)
    grid = np.linspace(0, 1e-3, 2001)
    integral = np.trapezoid(np.array([hold.torque(s) for s in grid]), grid, axis=0) / 1e-3
    np.testing.assert_allclose(hold.mean(1e-3), integral, rtol=1e-7)
    np.testing.assert_allclose(act.advance(hold, 1e-3), hold.torque(1e-3))


def test_ideal_actuator_passes_the_command(leg):
    """Without a bandwidth the effort is the (clipped) command at every instant."""
    act = DeviceModel().actuator(leg)
    hold = act.hold(np.array([-2000.0, 3.0, 4.0]))
    np.testing.assert_array_equal(hold.torque(4e-4), [-1200.0, 3.0, 4.0])
    np.testing.assert_array_equal(hold.mean(1e-3), [-1200.0, 3.0, 4.0])


def test_dropped_samples_are_flagged_and_held(leg):
    """10 % drops: ≈ 10 % invalid (binomial 5σ), the last delivered value held, noise unchanged."""
    states = _states(np.random.default_rng(6), 2000)
    base = OSL.with_(delay_ticks=0, noise_q=1e-4, seed=2)
    clean = base.device(leg)
    device = base.with_(drop_rate=0.1).device(leg)
    invalid, last = 0, None
    for k, x in enumerate(states):
        ref = clean.sample(k * 1e-3, x)
        m = device.sample(k * 1e-3, x)
        invalid += int((~m.valid).sum())
        np.testing.assert_array_equal(m.q[m.valid], ref.q[m.valid])
        if last is not None:
            np.testing.assert_array_equal(m.q[~m.valid], last[~m.valid])
        last = m.q
    count = 3 * len(states)
    assert abs(invalid - 0.1 * count) <= 5 * math.sqrt(count * 0.1 * 0.9)
    assert device.faults == invalid


def test_spike_and_stuck_encoder(leg):
    """A spike adds exactly N steps to one sample; a stuck encoder repeats its reading."""
    step = OSL.steps(leg)
    model = OSL.with_(
        delay_ticks=0, spikes=(Spike(2, 0.010, 100.0),), stuck=(StuckEncoder(1, 0.020, 0.005),)
    )
    clean, device = OSL.with_(delay_ticks=0).device(leg), model.device(leg)
    t = np.arange(40) * 1e-3
    x = np.zeros((40, 6))
    x[:, :3] = [0.01, 1.2, 0.3]
    x[:, 1] += 2.0 * t  # thigh moving at 2 rad/s
    x[:, 2] += 1.0 * t
    for k in range(40):
        ref, m = clean.sample(t[k], x[k]), device.sample(t[k], x[k])
        expected = ref.q.copy()
        if k == 10:
            expected[2] += 100.0 * step[2]
        if 20 <= k < 25:
            expected[1] = clean.quantise(x[20, :3])[1]
        np.testing.assert_allclose(m.q, expected, rtol=0, atol=1e-12)
    assert device.faults == 1 + 5


def test_a_restored_sample_state_replays_the_same_samples(leg):
    """sample_state / restore_sample_state: the samples after a restore are those after the take.

    With noise (positions, velocities), drops, a spike, a stuck encoder, a 3-tick delay line
    and a noisy load cell: ten samples taken from the saved state, the state restored, the
    same ten come again, bit for bit, and the device's fault count with them.
    """
    model = OSL.with_(
        delay_ticks=3, noise_q=1e-4, noise_v=1e-3, velocity_sensor=True, drop_rate=0.2, seed=4,
        load_cell=True, force_noise=2.0, spikes=(Spike(2, 0.012, 50.0),),
        stuck=(StuckEncoder(1, 0.011, 0.004),),
    )  # fmt: skip
    device = model.device(leg)
    states = _states(np.random.default_rng(8), 30)
    force = np.array([1.0, -2.0, 300.0])
    for k in range(10):
        device.sample(k * 1e-3, states[k], force)
    saved = device.sample_state()

    def ten():
        out = [device.sample(k * 1e-3, states[k], force) for k in range(10, 20)]
        return [np.concatenate([m.q, m.v, m.valid, m.force, [m.t]]) for m in out], device.faults

    first, faults = ten()
    device.restore_sample_state(saved)
    again, faults_again = ten()
    np.testing.assert_array_equal(np.array(first), np.array(again))
    assert faults == faults_again > 0


def test_bad_device_parameters_are_refused(leg):
    """Out-of-range numbers raise ParameterError naming the field."""
    with pytest.raises(ParameterError, match="encoder bits"):
        DeviceModel(encoder_bits=0)
    with pytest.raises(ParameterError, match="delay"):
        DeviceModel(delay_ticks=-1)
    with pytest.raises(ParameterError, match="drop rate"):
        DeviceModel(drop_rate=1.0)
    with pytest.raises(ParameterError, match="joint 5"):
        DeviceModel(encoder_bits=14, spikes=(Spike(5, 0.1),)).device(leg)
    with pytest.raises(ParameterError, match="no encoder resolution"):
        DeviceModel(spikes=(Spike(1, 0.1),)).device(leg)
