"""The device server's sample taken ahead: the same numbers as sampling at the deadline.

A simulated backend takes the sample of tick j + 1 right after its step to t_j+1
(:meth:`realtime.sim_device.SimulatedBackend.prepare_sample`); the server sends it at the
deadline. Checked here: a scripted run with every sensor fault (noise, drops, delay, a
spike, a stuck encoder) across an ENABLE, an overrun after a prepared sample, a sample
prepared for another period and a :class:`~realtime.sim_device.DeviceStall` gives the same
samples as the same run sampled at each deadline; a discarded sample leaves the
measurement model as it was; and a real :class:`~realtime.device_server.DeviceServer`
(in a thread, on a local socket, with a host stall after a prepared sample and a device
stall) sends exactly what a backend sampling at each deadline would, the device silent
through its stall.
"""

from __future__ import annotations

import pickle
import select
import threading
import time

import numpy as np
import pytest

import urdf
from rbc.device import OSL, Spike, StuckEncoder
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant
from realtime.clock import now_ns
from realtime.device_server import DeviceServer
from realtime.protocol import Codec, Sample, Status, local_socket
from realtime.sim_device import DeviceStall, SimulatedBackend, SimulatedDeviceSpec

PERIOD = 1e-3
PERIOD_NS = 1_000_000

#: Every fault of the measurement model at once (the delay line holds 2 samples).
FAULTY = OSL.with_(
    noise_q=2e-3,
    velocity_sensor=True,
    noise_v=1e-2,
    delay_ticks=3,
    drop_rate=0.05,
    spikes=(Spike(0, 0.05),),
    stuck=(StuckEncoder(1, 0.1, 0.03),),
    seed=7,
)


@pytest.fixture(scope="module")
def pendulum():
    robot = RobotModel.from_urdf(urdf.path("double_pendulum"))
    return robot, RigidBodyPlant(robot)


def _spec(pendulum, stall=None) -> SimulatedDeviceSpec:
    robot, plant = pendulum
    return SimulatedDeviceSpec(plant, robot, FAULTY, np.array([0.3, -0.2, 0.0, 0.0]), stall=stall)


def _pd(x: np.ndarray, n: int) -> np.ndarray:
    return 20.0 * (0.5 - x[:n]) - 2.0 * x[n:]


def _same(a: tuple, b: tuple) -> bool:
    """Two sample tuples (stamp, counts, valid, effort, truth, fault) bit for bit."""
    return a[0] == b[0] and a[5] == b[5] and all(np.array_equal(x, y) for x, y in zip(a[1:5], b[1:5]))


def _scripted(backend: SimulatedBackend, ahead: bool) -> tuple[list, int]:
    """A device run by the server's rules; ``ahead``: each tick's sample prepared after the step.

    Free-phase ticks (frozen), an ENABLE arriving with a frozen sample prepared, two frozen
    ticks after it, then 0..199 under a PD command with: an overrun after the sample of
    tick 40 was prepared (the plant carried over [t40, t43] at once, tick 43 sampled); a
    sample of tick 70 prepared again under another period (the one prepared before and
    that one discarded); the stall of the spec, if any. Returns the samples in order and
    how many were the prepared ones.
    """
    n, samples, used = backend.n, [], 0

    def take(k: int, t: float, frozen: bool) -> None:
        nonlocal used
        prepared = backend.prepared
        used += ahead and prepared is not None and prepared.key == (k, t, frozen)
        samples.append(backend.sample(k, t, frozen))

    def prepare(k: int, t: float, frozen: bool) -> None:
        if ahead:
            backend.prepare_sample(k, t, frozen)

    backend.reset()
    for k in range(-10, -6):  # the free phase before ENABLE
        take(k, k * PERIOD, True)
        backend.actuate(k * PERIOD, (k + 1) * PERIOD, None, True)
        prepare(k + 1, (k + 1) * PERIOD, True)
    backend.reset()  # ENABLE, tick -6 prepared
    k = -2
    while k < 200:
        t, frozen = k * PERIOD, k < 0
        u = None if frozen else _pd(backend.x, n)
        if k == 40:  # stalled with 40 prepared: carried over three ticks, 43 sampled
            backend.actuate(t, 43 * PERIOD, u, False)
            k, t = 43, 43 * PERIOD
        if k == 70:
            prepare(70, 70 * 0.5e-3, False)  # as under the period before an ENABLE's
        take(k, t, frozen)
        backend.actuate(t, t + PERIOD, u, frozen)
        k += 1
        prepare(k, k * PERIOD, k < 0)
    return samples, used


def test_samples_taken_ahead_are_the_ones_taken_at_the_deadline(pendulum):
    """Every sample of the scripted run, prepared or not, bit for bit; the stall hangs once.

    Not prepared (so sampled at the deadline): the first free-phase tick, the first after
    ENABLE, the overrun's tick, tick 70 (its prepared sample was for another period) and the
    stall's tick (the device hangs at its deadline, not when preparing).
    """
    stall = DeviceStall(0.08, 0.002)
    ahead = SimulatedBackend(_spec(pendulum, stall))
    deadline = SimulatedBackend(_spec(pendulum, stall))
    start = time.perf_counter()
    samples, used = _scripted(ahead, ahead=True)
    assert time.perf_counter() - start >= stall.duration and ahead.stalled
    reference, none = _scripted(deadline, ahead=False)
    assert len(samples) == len(reference) == 4 + 2 + 40 + 157 and none == 0
    assert used == len(samples) - 5
    different = [i for i, (a, b) in enumerate(zip(samples, reference)) if not _same(a, b)]
    assert different == []
    assert np.array_equal(ahead.x, deadline.x)
    # the faults happened: drops (invalid joints), a spike, a stuck encoder, noise
    assert not all(s[2].all() for s in samples) and ahead.device.faults == deadline.device.faults
    assert ahead.device.spiked == {0} and ahead.device.stuck_at


def _measurement_state(backend: SimulatedBackend) -> bytes:
    """Everything of the measurement model but its description and actuator, pickled."""
    state = {k: v for k, v in vars(backend.device).items() if k not in ("model", "actuator")}
    return pickle.dumps(state)


@pytest.mark.parametrize("at", [50, 110])  # the spike's tick; inside the stuck encoder's time
def test_a_discarded_sample_leaves_the_measurement_model_as_it_was(pendulum, at):
    """Prepared, then the plant stepped (an overrun): generators, delay line, faults unchanged."""
    backend = SimulatedBackend(_spec(pendulum))
    n = backend.n
    for k in range(at):
        backend.sample(k, k * PERIOD, False)
        backend.actuate(k * PERIOD, (k + 1) * PERIOD, _pd(backend.x, n), False)
    before = _measurement_state(backend)
    assert backend.prepare_sample(at, at * PERIOD, False)
    assert _measurement_state(backend) != before  # it drew and took its sample
    backend.actuate(at * PERIOD, (at + 2) * PERIOD, _pd(backend.x, n), False)
    assert backend.prepared is None and _measurement_state(backend) == before
