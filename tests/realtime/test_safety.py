"""The safety supervisor, rule by rule, on made-up readings (no processes).

And its divergence rule on the filtered difference in the loop (virtual clock): silent
with the gains the estimator's delay allows, tripping on the divergence without them.
"""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import urdf
from rbc.control import ControlOutput, Estimate
from rbc.device import OSL
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from realtime import safety
from realtime.interface import DeviceReading
from realtime.protocol import Status
from realtime.safety import Rule, SafetyConfig, SafetySupervisor, State

ROBOT = RobotModel.from_urdf(urdf.path("prosthesis"))
Q = np.array([0.02, 1.13, 0.09])


def reading(seq, q=Q, status=Status.ENABLED, fresh=True):
    return DeviceReading(
        seq,
        seq * 1e-3,
        np.asarray(q, float),
        np.ones(3, bool),
        status,
        fresh,
        0,
        np.zeros(3),
        np.full(6, np.nan),
        seq,
    )


def output(u):
    u = np.asarray(u, float)
    zero = np.zeros(3)
    return ControlOutput(u, u, u, zero, zero, zero)


def supervisor(**config):
    return SafetySupervisor(ROBOT, OSL, SafetyConfig(**config))


def test_position_limit_trips_damps_then_disables():
    """A measured position past the URDF limit trips it; damping for damp_time, then None."""
    s = supervisor(damp_time=0.01)
    s.check_reading(0, 0.0, reading(0), 0)
    assert s.running
    s.check_reading(1, 1e-3, reading(1, [0.31, 1.13, 0.09]), 1_000_000)
    assert s.state is State.DAMP and s.first_trip.rule == "position_limit"
    assert "hip_vertical = 0.31" in s.first_trip.detail
    commands = [s.safe_command(k, np.zeros(3)) for k in range(2, 20)]
    assert all(c is not None for c in commands[:9]) and commands[-1] is None
    assert s.state is State.DISABLED


def test_damping_opposes_the_velocity_and_respects_the_limits():
    """In damp the command is −D q̇ with D = effort / velocity limit, clipped to the effort."""
    s = supervisor()
    s.check_reading(0, 0.0, reading(0), 0)
    v = np.array([0.5, -20.0, 1.0])
    s.trip(0, 0.0, Rule.WATCHDOG, "test", Estimate(Q, v))
    u = s.safe_command(1, np.zeros(3))
    expected = np.clip(
        -(ROBOT.effort_limit / np.array([3.0, 15.0, 15.0])) * v,
        -ROBOT.effort_limit,
        ROBOT.effort_limit,
    )
    np.testing.assert_allclose(u, expected)
    assert u[1] == ROBOT.effort_limit[1]


def test_nan_anywhere_trips_non_finite():
    """NaN in the estimate or any part of the command trips non_finite naming the signal."""
    s = supervisor()
    s.check_reading(0, 0.0, reading(0), 0)
    s.check_estimate(0, 0.0, Estimate(Q, np.array([0.0, np.nan, 0.0])), reading(0))
    assert s.first_trip.rule == "non_finite" and "estimate v" in s.first_trip.detail
    s = supervisor()
    out = output([1.0, 2.0, 3.0])._replace(robust=np.array([0.0, np.inf, 0.0]))
    assert s.filter_command(0, 0.0, out) is None
    assert s.first_trip.rule == "non_finite" and "command robust" in s.first_trip.detail


def test_watchdog_and_device_status():
    """No fresh sample for the watchdog time trips it; a self-disabled device trips too."""
    s = supervisor(watchdog=0.005)
    s.check_reading(0, 0.0, reading(0), 0)
    s.check_reading(1, 1e-3, reading(0, fresh=False), 4_000_000)
    assert s.running
    s.check_reading(2, 2e-3, reading(0, fresh=False), 6_000_000)
    assert s.first_trip.rule == "watchdog"
    s = supervisor()
    s.check_reading(0, 0.0, reading(0, status=Status.COMMAND_TIMEOUT), 0)
    assert s.first_trip.rule == "device_fault" and "timeout" in s.first_trip.detail


def test_velocity_divergence_and_saturation():
    """Velocity, divergence and lasting saturation each trip their own rule.

    Velocity above the URDF limit, an estimate far from the measurement, and lasting
    saturation each trip their rule; the command is clipped to the effort limits.
    """
    s = supervisor()
    s.check_estimate(0, 0.0, Estimate(Q, np.array([3.5, 0.0, 0.0])), reading(0))
    assert s.first_trip.rule == "velocity_limit"
    s = supervisor()
    s.check_estimate(0, 0.0, Estimate(Q + np.array([0.0, 0.0, 0.2]), np.zeros(3)), reading(0))
    assert s.first_trip.rule == "estimator_divergence" and "knee" in s.first_trip.detail
    s = supervisor(divergence_ticks=3)
    for k in range(3):
        s.check_estimate(k, 0.0, Estimate(Q, np.zeros(3), flagged=1), reading(k))
    assert s.first_trip.rule == "estimator_divergence"
    s = supervisor(saturation_time=0.003)
    u = s.filter_command(0, 0.0, output([5000.0, 0.0, 0.0]))
    np.testing.assert_array_equal(u, [1200.0, 0.0, 0.0])
    assert s.filter_command(1, 0.0, output([5000.0, 0.0, 0.0])) is not None
    assert s.filter_command(2, 0.0, output([5000.0, 0.0, 0.0])) is None
    assert s.first_trip.rule == "torque_limit"


def test_a_measurement_from_after_the_tick_is_not_compared_with_its_estimate():
    """The residual rule compares the estimate with a sample no later than its tick.

    A sample read late (device tick 122 in hand at loop tick 113, the knee moving at
    13 rad/s) is 0.17 rad from the tick's estimate because it is of a later time; the
    estimator folds it in at its own tick. The same gap on a sample of tick 112 trips.
    """
    far = Q + np.array([0.0, 0.0, 0.17])
    s = supervisor()
    s.check_estimate(113, 0.113, Estimate(Q, np.zeros(3)), reading(122, far))
    assert s.running
    s.check_estimate(114, 0.114, Estimate(Q, np.zeros(3)), reading(113, far))
    assert s.first_trip.rule == "estimator_divergence" and "knee" in s.first_trip.detail


def test_device_lost_disables_at_once():
    """A lost device skips the damping: there is no one to damp."""
    s = supervisor()
    s.trip(0, 0.0, Rule.DEVICE_LOST, "gone")
    assert s.state is State.DISABLED and s.safe_command(1, np.zeros(3)) is None


def test_bad_config_is_refused():
    """Non-positive times and margins are refused with the field's name."""
    with pytest.raises(ParameterError, match="watchdog"):
        SafetyConfig(watchdog=0.0)


# ------------------------------------------------------- the compiled tests of the rules
_SPECIAL = st.sampled_from([np.nan, np.inf, -np.inf, 0.0, 1.0, -1.0, 2.5])


def _vector(seed: int, n: int, special: float, where: int) -> np.ndarray:
    x = np.random.default_rng(seed).normal(size=n) * 2.0
    if where < n:
        x[where] = special
    return x


@settings(max_examples=60, deadline=None)
@given(st.integers(0, 2**32 - 1), st.integers(1, 6), _SPECIAL, st.integers(0, 8))
def test_compiled_rule_tests_decide_as_numpy(seed, n, special, where):
    """The three kernels flag exactly what the numpy formulas of the rules flag."""
    rng = np.random.default_rng(seed + 1)
    q = _vector(seed, n, special, where)
    lower, upper = -rng.random(n) * 3.0, rng.random(n) * 3.0
    want = 1 if not np.isfinite(q).all() else 2 * bool(((q < lower) | (q > upper)).any())
    assert safety.reading_flags(q, lower, upper) == want

    q_hat, v = rng.normal(size=n), _vector(seed + 2, n, special, where)
    v_limit = np.where(rng.random(n) < 0.2, np.inf, rng.random(n) * 2.0)
    residual = rng.random(n) * 2.0
    if not (np.isfinite(q_hat).all() and np.isfinite(v).all()):
        want = 1
    else:
        want = 2 * bool((np.abs(v) > v_limit).any()) | 4 * bool(
            (np.abs(q_hat - q) > residual).any()
        )
    assert safety.estimate_flags(q_hat, v, v_limit, q, residual) == want

    parts = [rng.normal(size=n) * 100.0 for _ in range(6)]
    parts[where % 6] = _vector(seed + 3, n, special, where)
    limit = rng.random(n) * 100.0
    at_limit = limit * (1.0 - 1e-12)
    counts = rng.integers(0, 5, size=n)
    before = counts.copy()
    out = np.full(n, -7.0)
    flags = safety.command_flags(*parts, limit, at_limit, counts, 4, out)
    if not np.isfinite(np.concatenate(parts)).all():
        assert flags == 1
        np.testing.assert_array_equal(counts, before)  # nothing advanced
        return
    u = np.minimum(np.maximum(parts[0], -limit), limit)
    np.testing.assert_array_equal(out, u)
    np.testing.assert_array_equal(counts, np.where(np.abs(u) >= at_limit, before + 1, 0))
    assert flags == 2 * bool((counts >= 4).any())


def test_vectors_of_the_wrong_length_are_refused_not_read_past():
    """A reading, estimate or command part that is not (n,) raises ValueError naming it."""
    s = supervisor()
    s.check_reading(0, 0.0, reading(0), 0)
    with pytest.raises(ValueError, match=r"measurement q has shape \(2,\)"):
        s.check_reading(1, 1e-3, reading(1, Q[:2]), 1_000_000)
    with pytest.raises(ValueError, match=r"estimate v has shape \(4,\)"):
        s.check_estimate(1, 1e-3, Estimate(Q, np.zeros(4)), reading(1))
    short = output([10.0, 10.0])
    with pytest.raises(ValueError, match=r"command u has shape \(2,\)"):
        s.filter_command(1, 1e-3, short)
    long = ControlOutput(*(np.zeros(4) for _ in ControlOutput._fields))
    with pytest.raises(ValueError, match=r"command u has shape \(4,\)"):
        s.filter_command(1, 1e-3, long)
    assert s.state is State.RUN and s.saturated.shape == (3,)


# ------------------------------------------------ the difference estimator in the loop
def _virtual_leg_run(estimator: str, duration: float, estimator_delay: bool = True):
    """The real-time command's leg on the virtual clock (:mod:`realtime.inprocess`).

    The parts are those of ``python -m robots.prosthesis.realtime --estimator NAME``
    (:func:`app.realtime.parts`); ``estimator_delay=False`` designs the gains as if the
    estimator added no delay (what the real-time commands once did).
    """
    import dataclasses

    from app.device_tuning import estimator_gains
    from app.realtime import parts
    from app.registry import build_controller
    from realtime.inprocess import VirtualClock, VirtualDevice
    from realtime.loop import LoopConfig, run_loop
    from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
    from robots.prosthesis import realtime as command
    from robots.prosthesis.experiment import leg_setup, pd_sdre_name

    args = command.build_parser().parse_args(
        ["--estimator", estimator, "--duration", str(duration)]
    )
    run = parts(command.spec_from_args(args))
    law = run.law
    if not estimator_delay:
        gains = estimator_gains(run.robot, run.reference(0.0)[0], run.model, None)
        setup = leg_setup(run.robot, run.reference, duration, tuning=gains.tuning)
        setup = dataclasses.replace(setup, ilc_dt=run.model.period, defer_gain=True)
        law = build_controller(pd_sdre_name(True), setup)
    T = run.model.period
    clock = VirtualClock()
    device = VirtualDevice(
        SimulatedBackend(SimulatedDeviceSpec(run.plant, run.plant_robot, run.model, run.x0)),
        T,
        clock,
    )
    return run_loop(
        device,
        law,
        run.reference,
        SafetySupervisor(run.robot, run.model),
        LoopConfig(period=T, duration=duration, freeze_gc=False, cpu_latency=False),
        estimator=run.estimator,
        initial_state=run.x0,
        clock=clock,
    )


def test_difference_estimator_runs_to_the_end_with_the_gains_its_delay_allows():
    """The filtered difference in the loop: no trip with its gains; without, it diverges.

    Its velocity lags ≈ 9 ms on the OSL-class device; gains designed for that delay keep
    the loop's 45° margin and the run ends by its duration. The gains of a
    delay-free estimator (ω ≈ 60 rad/s) have no margin left with that lag: the knee
    oscillates past its velocity limit within a few tenths of a second and the supervisor
    trips (rightly: the robot is diverging) — the failure the real-time commands had before
    they designed the gains with the estimator's delay.
    """
    calm = _virtual_leg_run("difference", 2.0)
    assert [t.rule for t in calm.trips] == ["end"] and calm.trips[0].tick == 2000
    unstable = _virtual_leg_run("difference", 1.0, estimator_delay=False)
    first = unstable.trips[0]
    assert first.rule in (Rule.ESTIMATOR_DIVERGENCE, Rule.VELOCITY_LIMIT) and first.t < 0.5


def test_kernels_refuse_other_lengths_without_reading_or_writing():
    """Each compiled rule test returns −1 for a vector whose length is not the limits'."""
    n = 3
    good, short = np.zeros(n), np.zeros(n - 1)
    assert safety.reading_flags(short, good, good) == -1
    assert safety.reading_flags(good, good, short) == -1
    assert safety.estimate_flags(good, good, good, np.zeros(n + 1), good) == -1
    counts, out = np.array([1, 2, 3]), np.full(n, -7.0)
    for i in range(6):
        parts = [good] * 6
        parts[i] = short
        assert safety.command_flags(*parts, good, good, counts, 4, out) == -1
    assert safety.command_flags(*[good] * 6, good, good, counts, 4, np.zeros(n + 1)) == -1
    np.testing.assert_array_equal(counts, [1, 2, 3])  # nothing advanced
    np.testing.assert_array_equal(out, -7.0)  # nothing written


def test_vectors_of_other_types_are_checked_as_floats():
    """Integer or list vectors are converted as before: the same verdicts, no error."""
    s, f = supervisor(), supervisor()
    as_ints = reading(0)._replace(q=np.array([0, 1, 0]))
    s.check_reading(0, 0.0, as_ints, 0)
    f.check_reading(0, 0.0, reading(0, [0.0, 1.0, 0.0]), 0)
    s.check_estimate(0, 0.0, Estimate([0, 1, 0], [0, 0, 0]), as_ints)
    u = s.filter_command(0, 0.0, ControlOutput(*([1, 2, 3] for _ in ControlOutput._fields)))
    np.testing.assert_array_equal(u, f.filter_command(0, 0.0, output([1.0, 2.0, 3.0])))
    assert s.state is State.RUN and s.trips == []
    s.check_reading(1, 1e-3, reading(1)._replace(q=[0.0, 9.0, 0.0]), 1_000_000)  # a list
    assert s.first_trip.rule == "position_limit"
