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

import itertools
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
from realtime.protocol import Codec, Mode, Sample, Status, local_socket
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
    arrays = zip(a[1:5], b[1:5], strict=True)
    return a[0] == b[0] and a[5] == b[5] and all(np.array_equal(x, y) for x, y in arrays)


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
    different = [
        i for i, (a, b) in enumerate(zip(samples, reference, strict=True)) if not _same(a, b)
    ]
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


class Recording:
    """A backend that records every call to the one it wraps (and stalls once, on purpose).

    After the first sample it prepares at or after tick ``host_stall_at``, the process
    stops for 2.5 periods (a host stall between preparing and the deadline): the server
    then finds itself behind and carries the plant over (an overrun).
    """

    def __init__(self, inner: SimulatedBackend, host_stall_at: int) -> None:
        self.inner, self.n, self.lsb = inner, inner.n, inner.lsb
        self.calls: list[tuple] = []
        self.host_stall_at = host_stall_at
        self.host_stalled: int | None = None

    def reset(self) -> None:
        """ENABLE."""
        self.calls.append(("reset",))
        self.inner.reset()

    def prepare_sample(self, tick: int, t: float, frozen: bool) -> bool:
        """Prepare (the host stalls after the first at or after ``host_stall_at``)."""
        ok = self.inner.prepare_sample(tick, t, frozen)
        self.calls.append(("prepare", tick, t, frozen, ok))
        if ok and self.host_stalled is None and tick >= self.host_stall_at:
            self.host_stalled = tick
            time.sleep(2.5 * PERIOD)
        return ok

    def sample(self, tick: int, t: float, frozen: bool):
        """Sample."""
        result = self.inner.sample(tick, t, frozen)
        self.calls.append(("sample", tick, t, frozen, result))
        return result

    def actuate(self, t0: float, t1: float, u, frozen: bool) -> None:
        """Step."""
        self.calls.append(("actuate", t0, t1, None if u is None else np.array(u), frozen))
        self.inner.actuate(t0, t1, u, frozen)

    def close(self) -> None:
        """Close."""
        self.inner.close()


def _serve_in_a_thread(backend: Recording, ticks: int) -> tuple[list[Sample], int]:
    """A :class:`DeviceServer` on ``backend`` in a thread, driven by a PD loop.

    Returns:
        The samples it sent, and the time of its tick 0 [ns].

    The loop enables it 20 ms after its greeting and answers each enabled sample j with
    the command of tick j + 1; it closes it once the sample of ``ticks`` came.
    """
    codec = Codec(backend.n)
    loop = local_socket()
    server = DeviceServer(backend, loop.getsockname()[1], PERIOD_NS, spin_ns=0, watch_stdin=False)
    address = server.sock.getsockname()
    thread = threading.Thread(target=server.serve, daemon=True)
    thread.start()
    samples: list[Sample] = []
    try:
        give_up = time.monotonic() + 10.0
        start_ns = None
        while time.monotonic() < give_up:
            if not select.select([loop], [], [], 0.1)[0]:
                continue
            message = codec.decode(loop.recv(8192))
            if not isinstance(message, Sample):
                start_ns = now_ns() + 20_000_000
                loop.sendto(codec.enable(start_ns, PERIOD_NS), address)
                continue
            samples.append(message)
            if start_ns is not None and message.status & Status.ENABLED and message.seq >= 0:
                u = _pd(message.truth, backend.n)
                loop.sendto(codec.command(message.seq + 1, Mode.TORQUE, u), address)
                if message.seq >= ticks:
                    break
        loop.sendto(codec.close(), address)
        thread.join(5.0)
        while select.select([loop], [], [], 0.0)[0]:  # the CLOSING sample
            samples.append(codec.decode(loop.recv(8192)))
    finally:
        loop.close()
    assert not thread.is_alive() and samples[-1].status & Status.CLOSING
    return samples, start_ns


def test_the_server_sends_what_sampling_at_each_deadline_sends(pendulum):
    """A real server across an ENABLE, a host stall after a prepared sample and a device stall.

    Replaying its backend's calls but the preparing ones on a fresh backend (so every
    sample taken at its deadline) gives each sample it took, bit for bit, and those are
    what it sent (counts, stamp, effort, truth, valid) with its stamps in order; at least
    half were the prepared ones (all but the ones after an overrun, on a quiet host); the
    host stall's prepared sample was not sent (an overrun carried the plant past it); the
    device stall's tick was never prepared and the device sent nothing for the stall's
    length from that tick's deadline.
    """
    stall = DeviceStall(0.15, 0.005)
    backend = Recording(SimulatedBackend(_spec(pendulum, stall)), host_stall_at=250)
    sent, start_ns = _serve_in_a_thread(backend, ticks=350)
    replay = SimulatedBackend(_spec(pendulum, stall))
    taken = []
    for call in backend.calls:
        if call[0] == "reset":
            replay.reset()
        elif call[0] == "actuate":
            replay.actuate(*call[1:])
        elif call[0] == "sample":
            assert _same(replay.sample(*call[1:4]), call[4]), f"sample of tick {call[1]}"
            taken.append(call)
    assert len(sent) == len(taken) + 1  # + the CLOSING repeat
    # the ENABLE re-phased the ticks, wherever it came: never a carry over the free phase
    assert all(c[2] - c[1] < 1.0 for c in backend.calls if c[0] == "actuate")
    assert sum(c[1] >= 0 for c in taken) >= 100  # (fewer than 351: a loaded host's overruns)
    for message, (_, tick, _, _, (stamp, counts, valid, tau, truth, _)) in zip(
        sent, taken, strict=False
    ):
        assert message.seq == tick and message.t_ns == round(stamp * 1e9)
        assert np.array_equal(message.counts, counts) and np.array_equal(message.valid, valid)
        assert np.array_equal(message.tau, tau) and np.array_equal(message.truth, truth)
        assert message.stepped_ns <= message.sent_ns
    # most samples were the prepared ones: a sample right after an accepted prepare of its key
    calls = backend.calls
    ahead = sum(
        1
        for a, b in itertools.pairwise(calls)
        if a[0] == "prepare" and a[4] and b[0] == "sample" and a[1:4] == b[1:4]
    )
    assert ahead >= len(taken) // 2
    # the host stall: its prepared tick never sampled, an overrun sample after it
    skipped = backend.host_stalled
    assert skipped is not None and all(c[1] != skipped for c in taken)
    overrun = next(m for m in sent if m.seq > skipped)
    assert overrun.status & Status.OVERRUN
    # the device stall: never prepared, sampled at its deadline after the hang
    stall_tick = next(c[1] for c in taken if c[1] * PERIOD >= stall.time and not c[3])
    prepared = [c for c in calls if c[0] == "prepare" and c[1] == stall_tick and not c[3]]
    assert not any(c[4] for c in prepared)
    hung_from = start_ns + stall_tick * PERIOD_NS  # the deadline of the stall's tick
    assert not [m for m in sent if hung_from <= m.sent_ns < hung_from + 5_000_000]
    stall_sample = next(m for m in sent if m.seq == stall_tick)
    assert stall_sample.stepped_ns < hung_from and stall_sample.sent_ns >= hung_from + 5_000_000
