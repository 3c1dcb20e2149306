"""Faults in the loop: sensors, pushes, wrong models, Riccati failures (short runs)."""

from __future__ import annotations

import numpy as np
import pytest

from app.trials import CONTROL_PERIOD, run_trials
from controllers.riccati import NewtonRun
from rbc.exceptions import RiccatiError
from rbc.faults import Push, SensorModel, push_disturbance
from rbc.simulation import RigidBodyPlant
from robots.prosthesis.experiment import belt, leg_controller, nominal_experiment
from robots.prosthesis.fault_campaign import scaled_mass_urdf
from robots.prosthesis.parameters import X_INITIAL
from tests.utils import leg

DURATION = 1.2


@pytest.fixture(scope="module")
def nominal(gait_reference):
    return nominal_experiment(gait_reference, DURATION, 2, progress=False).final.metrics


def test_sensor_noise_is_seeded_and_quantisation_rounds():
    """The same seed gives the same noise; quantised positions are multiples of the step."""
    x = np.array([0.0123, 1.234567, 0.5, 0.1, 0.2, 0.3])
    a = SensorModel(noise_q=1e-3, noise_v=1e-2, seed=4).sensor(3)
    b = SensorModel(noise_q=1e-3, noise_v=1e-2, seed=4).sensor(3)
    np.testing.assert_array_equal(a.measure(x), b.measure(x))
    q = SensorModel(quantization=1e-3).sensor(3).measure(x)[:3]
    np.testing.assert_allclose(q / 1e-3, np.round(q / 1e-3), atol=1e-9)
    assert np.max(np.abs(q - x[:3])) <= 0.5e-3 + 1e-12


def test_delay_returns_the_measurement_of_k_ticks_ago():
    """With delay_ticks = 2, tick k sees the state of tick k − 2 (the first one early on)."""
    sensor = SensorModel(delay_ticks=2).sensor(1)
    seen = [sensor.measure(np.array([float(k), 0.0]))[0] for k in range(6)]
    assert seen == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]


def test_push_is_j_transpose_f_inside_its_window_only(leg_model):
    """τ_d = Jᵀf during [time, time + duration) and zero outside."""
    robot = leg_model
    push = Push("foot", 0.5, 0.1, (30.0, 0.0, -10.0))
    tau = push_disturbance(robot, [push])
    q = X_INITIAL[:3]
    J = robot.frame_jacobian(q, "foot")[:3]
    np.testing.assert_allclose(tau(0.55, q), J.T @ np.array(push.force), rtol=1e-12)
    np.testing.assert_array_equal(tau(0.45, q), 0.0)
    np.testing.assert_array_equal(tau(0.6, q), 0.0)


@pytest.mark.parametrize(
    ("label", "kwargs", "bound"),
    [
        ("position noise 1e-5", {"sensor": SensorModel(noise_q=1e-5, seed=1)}, 3.0),
        ("velocity noise 1e-3", {"sensor": SensorModel(noise_v=1e-3, seed=1)}, 1.5),
        ("quantisation 1e-5", {"sensor": SensorModel(quantization=1e-5)}, 1.5),
        ("push 100 N", {"pushes": (Push("foot", 0.9, 0.05, (100.0, 0.0, 0.0)),)}, 10.0),
    ],
)
def test_nominal_run_completes_under_moderate_faults(gait_reference, nominal, label, kwargs, bound):
    """Each moderate fault completes; thigh and knee RMSE stay within the stated factor.

    Factors measured on this 1.2 s, 2-iteration run (fault campaign for 2.4 s, 3 iterations
    in the README): noise and quantisation ≲ 1.4x, a push ≲ 6x. (A delay:
    :func:`test_sensor_delay_makes_the_leg_lag_by_the_delay`.)
    """
    m = nominal_experiment(gait_reference, DURATION, 2, progress=False, **kwargs).final.metrics
    ratio = np.array(m.rmse[1:]) / np.array(nominal.rmse[1:])
    assert np.all(ratio < bound), (label, ratio)
    assert m.rmse[1] < 0.01 and m.rmse[2] < 0.01, label


#: The measurement delay of the delay test [s]: one tick at 2 kHz.
DELAY = CONTROL_PERIOD / 2


def test_sensor_delay_makes_the_leg_lag_by_the_delay(gait_reference):
    """A measurement δ = 0.5 ms old makes the leg follow the reference δ late: e ≈ ṙ δ.

    The law drives the delayed position q(t − δ) onto r(t), so q(t) ≈ r(t + δ): each
    joint's error is its reference velocity times δ (relative residual ‖e − ṙδ‖/‖ṙδ‖
    < 0.25; measured 0.05, 0.17, 0.03) and its RMSE is RMS(ṙ)·δ within 10 % (measured
    1.001, 0.977, 1.007) — a bound set by the fault's size, 1e-4 … 1.4e-3, 6-50x the
    nominal error. (A 1 ms delay saturates: the paper's gains leave little phase margin.)
    """
    run = nominal_experiment(
        gait_reference,
        DURATION,
        2,
        progress=False,
        sensor=SensorModel(delay_ticks=1),
        control_period=DELAY,
    )
    result = run.final.result
    _, rd, _ = gait_reference.evaluate(result.t)
    lag = rd * DELAY  # (N, 3) [m, rad]
    residual = np.linalg.norm(result.error - lag, axis=0) / np.linalg.norm(lag, axis=0)
    assert np.all(residual < 0.25), residual
    predicted = np.sqrt(np.mean(lag**2, axis=0))
    np.testing.assert_allclose(run.final.metrics.rmse, predicted, rtol=0.1)


def test_wrong_controller_model_is_tolerated(gait_reference, nominal, tmp_path):
    """Controller masses 20 % high: the run completes, thigh/knee RMSE within 3x nominal."""
    path = scaled_mass_urdf(1.2, str(tmp_path))
    m = nominal_experiment(
        gait_reference, DURATION, 2, progress=False, controller_urdf=path
    ).final.metrics
    assert np.all(np.array(m.rmse[1:]) < 3.0 * np.array(nominal.rmse[1:]))


class _FlakyCare:
    """A CARE solver that fails completely (warm and cold) on every tenth tick of a gain."""

    def __init__(self, gain) -> None:
        self.gain = gain
        self.care = gain.care

    def _failing(self) -> bool:
        return self.gain.solves > 1 and self.gain.solves % 10 == 0

    def newton(self, A, B, X0):
        return None if self._failing() else self.care.newton(A, B, X0)

    def newton_run(self, A, B, X0, factors=None):
        if self._failing():
            return NewtonRun(None, factors)
        return self.care.newton_run(A, B, X0, factors)

    def solve(self, A, B):
        if self._failing():
            raise RiccatiError("injected failure")
        return self.care.solve(A, B)


def test_riccati_failure_every_tenth_tick_is_survived(gait_reference):
    """A CARE that fails on every tenth tick is recovered (last gain held) and counted."""
    robot = leg()
    rmse = {}
    for flaky in (False, True):
        controller = leg_controller(robot, gait_reference, DURATION, learning=False)
        if flaky:
            controller.gain.care = _FlakyCare(controller.gain)
        plant = RigidBodyPlant(leg(), belt(leg()))
        run = run_trials(
            plant,
            controller,
            gait_reference,
            X_INITIAL,
            DURATION,
            1,
            progress=False,
            control_period=CONTROL_PERIOD,
        )
        rmse[flaky] = np.array(run.final.metrics.rmse)
        recoveries = run.final.metrics.recoveries
    ticks = round(DURATION / CONTROL_PERIOD) + 1
    assert recoveries == pytest.approx(ticks / 10, abs=2)
    np.testing.assert_allclose(rmse[True], rmse[False], rtol=0.02)
