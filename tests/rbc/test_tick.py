"""One control tick and one hold integrator, from simulation to the device.

(a) The real-time loop runs what ``simulate`` validated: the leg with the EKF on the
OSL-class device, offline and through :func:`realtime.loop.run_loop` on a virtual clock
against the simulated device's backend in process — the same estimates and commands tick
by tick. (b) ``simulate`` (sampled and continuous), ``simulate_batch`` and the loop reach
the law and the estimator only through :class:`rbc.tick.ControlTick`. (c) The simulated
device integrates a tick as ``simulate`` does, with the same method on a stiff plant.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from app.device_tuning import device_tuning
from app.registry import build_controller
from estimators import make_estimator
from rbc import tick as tick_module
from rbc.batch import BatchTerms, simulate_batch
from rbc.control import ControlOutput, Estimate, assemble
from rbc.device import OSL
from rbc.hold import HoldIntegrator
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant, simulate
from realtime.inprocess import VirtualClock, VirtualDevice
from realtime.loop import LoopConfig, run_loop
from realtime.safety import SafetyConfig, SafetySupervisor
from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
from robots.prosthesis.experiment import belt, leg_model, leg_setup, pd_sdre_name
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import blended_reference
from tests.utils import STIFF_URDF, HeldEffort

#: The leg's comparison: 300 ticks at the OSL's 1 kHz.
PERIOD, TICKS = OSL.period, 300


def recorded(law):
    """``law``, its ``command`` and ``update`` calls recorded in ``law.calls`` (copies too)."""

    class Recorded(type(law)):
        def command(self, t, q, v, ref):
            out = super().command(t, q, v, ref)
            self.calls.append(("command", t, np.array(q), np.array(v), out.u.copy()))
            return out

        def update(self, t, q, v, ref, out) -> None:
            self.calls.append(("update", t, np.array(q), np.array(v), out.u.copy()))
            super().update(t, q, v, ref, out)

    law.__class__ = Recorded
    law.calls = []
    return law


def _updates(law) -> list:
    return [c for c in law.calls if c[0] == "update"]


@pytest.fixture(scope="module", params=[("ekf", True), ("ekf", False)], ids=str)
def leg_runs(request):
    """The leg offline and through the real-time loop, from the same builders.

    Parameters: (estimator, gain deferred to the update — the real-time default — or
    solved in the command, the offline law's timing).
    """
    name, defer = request.param
    robot = leg_model()
    reference = blended_reference(strides=1)
    duration = TICKS * PERIOD
    tuning = device_tuning(robot, reference(0.0)[0], OSL)  # Table 2's race the knee's limit
    setup = dataclasses.replace(
        leg_setup(robot, reference, duration, tuning=tuning), ilc_dt=PERIOD, defer_gain=defer
    )

    def law():
        return recorded(build_controller(pd_sdre_name(True), setup))

    def plant():
        plant_robot = leg_model()
        return plant_robot, RigidBodyPlant(plant_robot, belt(plant_robot))

    offline = law()
    offline.reset()
    offline.start_trial(0)
    plant_robot, leg_plant = plant()
    result = simulate(
        leg_plant,
        offline,
        reference,
        X_INITIAL,
        duration,
        control_period=PERIOD,
        device=OSL.device(plant_robot),
        estimator=make_estimator(name, robot, OSL, belt(robot)),
    )
    online = law()
    plant_robot, leg_plant = plant()
    clock = VirtualClock()
    spec = SimulatedDeviceSpec(leg_plant, plant_robot, OSL, X_INITIAL, method="auto")  # simulate's
    device = VirtualDevice(SimulatedBackend(spec), PERIOD, clock)
    loop = run_loop(
        device,
        online,
        reference,
        SafetySupervisor(robot, OSL, SafetyConfig(watchdog=0.1)),
        LoopConfig(period=PERIOD, duration=duration, freeze_gc=False, cpu_latency=False),
        estimator=make_estimator(name, robot, OSL, belt(robot)),
        initial_state=X_INITIAL,
        clock=clock,
    )
    return result, offline, loop, online


def test_the_real_time_tick_is_the_offline_tick_on_the_leg(leg_runs):
    """EKF on the OSL device, 300 ticks: estimates and commands equal offline to 1e-12.

    The loop ran on time (no late, missed or skipped tick) to its end; every one of its
    ticks' law updates saw the estimate and sent the command of the same tick offline, and
    the device's true state is the offline plant's.
    """
    result, offline, loop, online = leg_runs
    assert [t.rule for t in loop.trips] == ["end"]
    record = loop.record
    assert not record.late.any() and not record.missed.any() and record.skipped == 0
    off, on = _updates(offline), _updates(online)
    assert len(on) == TICKS and len(off) == TICKS + 1
    for k, (a, b) in enumerate(zip(off, on, strict=False)):
        assert a[1] == pytest.approx(k * PERIOD, abs=1e-15) and b[1] == pytest.approx(a[1])
        for i, what in ((2, "q̂"), (3, "q̂̇"), (4, "u")):
            scale = max(1.0, float(np.max(np.abs(a[i]))))
            assert np.max(np.abs(a[i] - b[i])) <= 1e-12 * scale, f"tick {k}: {what}"
    commands = np.array([c[4] for c in off])
    assert np.ptp(commands, axis=0).min() > 1.0  # the law did act: no trivially equal zeros
    # the plant: device tick j's true state is read by loop tick j + 1
    fresh = record.fresh & (record.meas_seq >= 0) & (record.meas_seq <= TICKS)
    truth = record.truth_q[fresh]
    np.testing.assert_allclose(truth, result.q[record.meas_seq[fresh]], rtol=0, atol=1e-12)


# ------------------------------------------------------------------ (b) the one tick
class LinearPd:
    """PD on (n,) or (B, n) states; records its calls (kind, t)."""

    def __init__(self, n: int, calls: list) -> None:
        self.effort_limit = np.full(n, np.inf)
        self.recoveries = 0
        self.calls = calls

    def reset(self) -> None:
        """No state."""

    def start_trial(self, trial: int) -> None:
        """Nothing per trial."""

    def end_trial(self, trial: int) -> None:
        """Nothing per trial."""

    def command(self, t, q, v, ref) -> ControlOutput:
        """The PD command −4 (q − r) − 2 (q̇ − ṙ), recorded."""
        self.calls.append(("command", float(t)))
        zero = np.zeros_like(q)
        return assemble(
            -4.0 * (q - ref.r) - 2.0 * (v - ref.rd), zero, zero, zero, self.effort_limit
        )

    def update(self, t, q, v, ref, out) -> None:
        """Record."""
        self.calls.append(("update", float(t)))


class UnitMass:
    """q̈ = τ, one joint, serial (a :class:`rbc.simulation.Plant`) and batched."""

    n = 1

    def acceleration(self, q, v, tau):
        """q̈ = τ."""
        return np.asarray(tau, dtype=float).copy()

    def contact_force(self, q):
        """No contact."""
        return None

    def terms(self, q, v) -> BatchTerms:
        """M = 1, nothing else."""
        B = q.shape[0]
        zero = np.zeros((B, 1))
        return BatchTerms(np.ones((B, 1, 1)), np.zeros((B, 1, 1)), zero, zero)

    def external(self, q):
        """No contact."""
        return np.zeros_like(q)

    def contact(self, q):
        """No contact."""
        return np.zeros((q.shape[0], 3)), np.zeros((q.shape[0], 3))


class Step:
    """r(t) = 1 [rad] for t ≥ 0 (evaluate too)."""

    def __call__(self, t):
        """(r, ṙ, r̈) at t."""
        return np.ones(1), np.zeros(1), np.zeros(1)

    def evaluate(self, t):
        """(r, ṙ, r̈) on an array of times, each (N, 1)."""
        t = np.atleast_1d(t)
        return np.ones((t.size, 1)), np.zeros((t.size, 1)), np.zeros((t.size, 1))


class CountingEstimator:
    """The measured positions and a zero velocity; records its steps."""

    def __init__(self, calls: list) -> None:
        self.calls = calls

    def reset(self, t0, q0, v0) -> None:
        """Recorded."""
        self.calls.append(("reset", float(t0)))

    def step(self, measurement, u_applied):
        """Recorded; the measured positions, zero velocities."""
        self.calls.append(("step", float(measurement.t)))
        return Estimate(measurement.q, np.zeros_like(measurement.q), 0)


@pytest.fixture
def through_tick(monkeypatch):
    """The calls :class:`rbc.tick.ControlTick` forwarded, in order: (id of the law, kind, t)."""
    seen: list = []
    cls = tick_module.ControlTick
    command, update, estimate = cls.command, cls.update, cls.estimate

    def rec_command(self, t, q, v, ref, tick=None):
        seen.append((id(self.law), "command", float(t)))
        return command(self, t, q, v, ref, tick)

    def rec_update(self, t, q, v, ref, out):
        seen.append((id(self.law), "update", float(t)))
        return update(self, t, q, v, ref, out)

    def rec_estimate(self, measurement, u_applied, truth=None):
        if self.estimator is not None:
            seen.append((id(self.law), "step", float(measurement.t)))
        return estimate(self, measurement, u_applied, truth)

    monkeypatch.setattr(cls, "command", rec_command)
    monkeypatch.setattr(cls, "update", rec_update)
    monkeypatch.setattr(cls, "estimate", rec_estimate)
    return seen


def _sampled_sequence(ticks: int, period: float, with_steps: bool) -> list:
    seq = []
    for k in range(ticks + 1):
        t = k * period
        seq += [("step", t)] if with_steps else []
        seq += [("command", t), ("update", t)]
    return seq


@pytest.mark.parametrize("mode", ["sampled", "estimated", "continuous", "batch"])
def test_every_runner_reaches_the_law_only_through_the_one_tick(mode, through_tick):
    """The law's (and estimator's) calls are exactly those ControlTick forwarded.

    Sampled, estimated and batched runs make one estimate → command → update per tick on
    the tick grid; the law inside the integrator updates once per accepted step, each
    update after a command at the same instant.
    """
    calls: list = []
    law, plant, duration = LinearPd(1, calls), UnitMass(), 0.01
    x0 = np.array([0.0, 0.0])
    if mode == "batch":
        simulate_batch(plant, law, Step(), np.tile(x0, (3, 1)), duration)
    elif mode == "continuous":
        simulate(plant, law, Step(), x0, duration, control_period=None)
    else:
        estimator = CountingEstimator(calls) if mode == "estimated" else None
        simulate(plant, law, Step(), x0, duration, estimator=estimator)
    law_calls = [c for c in calls if c[0] != "reset"]
    assert law_calls == [(kind, t) for _, kind, t in through_tick] and len(law_calls) > 10
    if mode == "continuous":
        kinds = [k for k, _ in law_calls]
        for i, (kind, t) in enumerate(law_calls):
            if kind == "update":
                assert law_calls[i - 1] == ("command", t)
        assert kinds.count("update") >= 2
    else:
        expected = _sampled_sequence(10, 1e-3, mode == "estimated")
        assert [(k, pytest.approx(t, abs=1e-15)) for k, t in law_calls] == expected


def test_the_loop_reaches_the_law_only_through_the_one_tick(through_tick, stiff):
    """The real-time loop's warm-up, tick 0 and timed ticks all go through ControlTick."""
    calls: list = []
    law, plant = LinearPd(1, calls), UnitMass()
    robot = stiff  # a one-joint robot for the supervisor's limits
    clock = VirtualClock()
    x0 = np.array([0.0, 0.0])
    spec = SimulatedDeviceSpec(plant, robot, OSL.with_(actuator_bandwidth=None), x0)
    run_loop(
        VirtualDevice(SimulatedBackend(spec), PERIOD, clock),
        law,
        Step(),
        SafetySupervisor(robot, OSL, SafetyConfig(watchdog=0.1)),
        LoopConfig(period=PERIOD, duration=0.02, freeze_gc=False, cpu_latency=False),
        clock=clock,
    )
    # the warm-up runs the tick on copies of the law (their own lists); the original's
    # calls — the warm-up's priming command, tick 0 and the timed ticks — are all forwarded
    mine = [(kind, t) for who, kind, t in through_tick if who == id(law)]
    assert calls == mine and len(through_tick) > len(mine) + 20
    updates = [t for kind, t in calls if kind == "update"]
    assert updates == pytest.approx([k * PERIOD for k in range(20)], abs=1e-15)


# ------------------------------------------------------- (c) the one hold integrator
@pytest.fixture(scope="module")
def stiff(tmp_path_factory) -> RobotModel:
    """The stiff rotor of ``tests/utils.py`` (relaxation in 0.1 µs)."""
    (path := tmp_path_factory.mktemp("stiff") / "stiff.urdf").write_text(STIFF_URDF)
    return RobotModel.from_urdf(path)


def test_the_simulated_device_integrates_a_tick_as_simulate(stiff):
    """Stiff rotor through a lagging actuator: Radau in both, the same state after a tick."""
    robot = stiff
    model = OSL.with_(encoder_bits=None, delay_ticks=1, actuator_bandwidth=200.0)
    x0 = np.array([0.1, 0.0])
    plant = RigidBodyPlant(robot)
    backend = SimulatedBackend(SimulatedDeviceSpec(plant, robot, model, x0))
    result = simulate(
        plant, HeldEffort(0.5), Step(), x0, 2 * PERIOD, control_period=PERIOD,
        device=model.device(robot),
    )  # fmt: skip
    assert backend.integrator.method == result.integrator == "Radau"
    backend.reset()
    for j in range(2):
        backend.actuate(j * PERIOD, (j + 1) * PERIOD, np.array([0.5]), False)
        np.testing.assert_array_equal(backend.x, [result.q[j + 1, 0], result.v[j + 1, 0]])
    # and the rigid leg keeps RK45 on both sides with simulate's choice; the device's own
    # default is the fixed-step RK4 of the same one hold integrator (Radau stays for the rotor)
    leg = leg_model()
    auto = SimulatedDeviceSpec(RigidBodyPlant(leg), leg, OSL, X_INITIAL, method="auto")
    assert SimulatedBackend(auto).integrator.method == "RK45"
    fixed = SimulatedBackend(dataclasses.replace(auto, method="fixed"))
    assert fixed.integrator.method == fixed.hold.method == "RK4"


def test_a_plant_that_steps_itself_gets_the_interval_and_the_effort(stiff):
    """A plant with ``hold_interval`` is handed [t₀, t₁], x and τ(t, x) (lag included)."""

    class Euler(UnitMass):
        def __init__(self) -> None:
            self.seen = []

        def hold_interval(self, t0, t1, x, effort):
            self.seen.append((t0, t1, effort(t0, x).copy(), effort(t1, x).copy()))
            tau = effort(t0, x)
            return np.array([x[0] + (t1 - t0) * x[1], x[1] + (t1 - t0) * tau[0]])

    plant = Euler()
    integrator = HoldIntegrator(plant, max_step=1e-3, rtol=1e-7, atol=1e-9)
    actuator = OSL.with_(actuator_bandwidth=100.0).actuator(stiff)
    x = integrator.advance(0.0, 1e-3, np.array([0.0, 0.0]), np.array([0.5]), actuator)
    np.testing.assert_allclose(x, [0.0, 0.5e-3])
    x = integrator.advance(1e-3, 2e-3, x, np.array([-0.5]), actuator)
    (t0, t1, tau0, tau1) = plant.seen[1]
    assert (t0, t1) == (1e-3, 2e-3) and tau0[0] == pytest.approx(0.5)
    assert tau1[0] == pytest.approx(-0.5 + np.exp(-100.0 * 1e-3))  # the lag over the tick
    assert actuator.tau[0] == pytest.approx(tau1[0])
