"""The EKF's linearised carry: the law's estimate without a model evaluation on the deadline.

On the common tick (the sample of the prior's tick, every position valid and within the
gate, one command pending) the EKF hands the law f(z⁻, u) + G ν: the tick after the prior
under the pending command and its Jacobian times the gain, both prepared before the sample
(:meth:`estimators.kalman.ModelFilter.prepare_carry`), instead of f(z⁺, u), the tick after
the posterior. The filter itself (z, P, its predictions) is unchanged, bit for bit.

The bound on |x̃ − f(z⁺, u)|: G is the Euler step's Jacobian at the prior times the gain,
so the error is second order in the correction, ≈ ½ |∂²f/∂z²| |K ν|². On the leg's
trials it is at most ≈ 2e-6 rad/s on the velocities (2e-9 on the positions: q₁ = q + T v₁),
touch-down included; the bound below leaves ×4. A linearisation on the filter's F alone
would be ≈ 4e-4 rad/s off (first order: F leaves out ∂J/∂q · f, the contact Jacobian's
turn under the stance load, which G adds).
"""

from __future__ import annotations

import numpy as np
import pytest

from estimators import RigidBodyEkf
from rbc.device import OSL
from tests.utils import SENSOR_CASES, gait_ticks

#: Largest |x̃ − f(z⁺, u)| on the velocities [m/s or rad/s] (module docstring).
V_BOUND = 1e-5

#: The same on the positions [m or rad]: one tick's T times the velocities'.
Q_BOUND = OSL.period * V_BOUND


def _trial(gait: str):
    """One closed-loop stride of the leg with the EKF in the loop: (t, q, v, u) per tick."""
    from robots.prosthesis.device_table import osl_trial

    run = osl_trial(gait)[0]
    return run.t, run.q, run.v, run.u


@pytest.fixture(scope="module", params=["designed", "human"])
def trial(request):
    return request.param, _trial(request.param)


def test_linear_carry_is_the_exact_carry_to_second_order(trial, leg_model, belt_contact):
    """|x̃ − f(z⁺, u)| within the bound on every common tick of a stride, touch-down included.

    The recorded stride is replayed through the EKF as the real-time loop runs it
    (``prepare`` with the command just written, after each step); the exact carry is the
    filter's own :meth:`~estimators.kalman.ModelFilter.lookahead` at the posterior.
    """
    gait, (t, q, v, u) = trial
    sensor = OSL.device(leg_model)
    ekf = RigidBodyEkf(leg_model, OSL, belt_contact)
    ekf.reset(0.0, q[0], v[0])
    errors, moves, ticks = [], [], []
    for k in range(t.size):
        base = ekf.base
        m = sensor.sample(t[k], np.concatenate([q[k], v[k]]))
        e = ekf.step(m, u[k - 1] if k else np.zeros(3))
        if ekf.carry_out is not None:  # the linearised carry
            exact = ekf.lookahead(ekf.pending[0])
            errors.append(np.concatenate([e.q - exact.q, e.v - exact.v]))
            moves.append(np.concatenate([exact.q, exact.v]) - base.f)  # the correction's
            ticks.append(k)
        ekf.prepare(u[k])
    errors, moves = np.abs(errors), np.abs(moves)
    assert len(ticks) >= 0.99 * t.size, gait  # the common case
    contact = np.array([belt_contact.force(x).normal > 0.0 for x in q])
    touch_down = np.nonzero(~contact[:-1] & contact[1:])[0] + 1
    assert touch_down.size and set(touch_down) <= set(ticks), (gait, touch_down)
    worst_q, worst_v = errors[:, :3].max(), errors[:, 3:].max()
    assert worst_q <= Q_BOUND and worst_v <= V_BOUND, (gait, worst_q, worst_v)
    assert moves[:, 3:].max() > 1e3 * worst_v  # the correction itself is carried, not lost


@pytest.mark.parametrize("device", list(SENSOR_CASES.values()), ids=list(SENSOR_CASES))
def test_linear_carry_changes_no_number_of_the_filter(leg_model, belt_contact, device):
    """The state z and P as with the exact carry, bit for bit; the estimates within the bound.

    Against an EKF whose carry is always the exact one: with drops, spikes, a stuck
    encoder, ticks without a new sample and a longer delay (those ticks carry exactly:
    the estimates are then the same numbers too).
    """
    ticks, U = gait_ticks(leg_model, device, 11, 300)
    linear = RigidBodyEkf(leg_model, device, belt_contact)
    exact = RigidBodyEkf(leg_model, device, belt_contact)
    exact.linear_carry = False
    for f in (linear, exact):
        f.reset(0.0, ticks[0][0].q, np.zeros(3))
    used = 0
    for k, (m, u) in enumerate(ticks):
        a, b = linear.step(m, u), exact.step(m, u)
        if linear.carry_out is None:
            np.testing.assert_array_equal(a.v, b.v)
            np.testing.assert_array_equal(a.q, b.q)
        else:
            used += 1
            assert np.abs(a.v - b.v).max() <= V_BOUND and np.abs(a.q - b.q).max() <= Q_BOUND
        assert a.flagged == b.flagged
        for f in (linear, exact):
            f.prepare(U[k])
        np.testing.assert_array_equal(linear.z, exact.z)
        np.testing.assert_array_equal(linear.P, exact.P)
    if device.delay_ticks == 1:  # exercised (drops, rejections and stale ticks carry exactly)
        assert used >= 0.1 * len(ticks)
    else:
        assert used == 0  # several commands pending: the exact carry


@pytest.mark.parametrize("how", ["none", "written", "other"])
def test_offline_step_gives_what_prepare_would(leg_model, belt_contact, how):
    """Stepped without ``prepare`` (off line), the estimates are those of the real-time loop.

    The loop calls ``prepare`` with the command it wrote (``written``), or without one
    (``none``), or the device applied another than the one written (``other``): the next
    step computes lazily whatever was not prepared for it, so the numbers agree bit for bit.
    """
    device = OSL.with_(drop_rate=0.05, seed=5)
    ticks, U = gait_ticks(leg_model, device, 3, 300)
    offline = RigidBodyEkf(leg_model, device, belt_contact)
    loop = RigidBodyEkf(leg_model, device, belt_contact)
    for f in (offline, loop):
        f.reset(0.0, ticks[0][0].q, np.zeros(3))
    for k, (m, u) in enumerate(ticks):
        a, b = offline.step(m, u), loop.step(m, u)
        np.testing.assert_array_equal(a.q, b.q)
        np.testing.assert_array_equal(a.v, b.v)
        if how == "written":
            loop.prepare(U[k])
            loop.prepare(U[k])  # idempotent
        elif how == "other":
            loop.prepare(U[k] + 1.0)
        else:
            loop.prepare()
    offline.prepare()  # the loop's last one, by hand
    np.testing.assert_array_equal(offline.z, loop.z)
    np.testing.assert_array_equal(offline.P, loop.P)


def test_no_model_evaluation_on_the_common_step(leg_model, belt_contact):
    """After ``prepare`` with the written command, the common step evaluates no dynamics.

    Every model evaluation of the filter goes through the contact
    (:meth:`estimators.model.PredictionModel.external`); on the common ticks the step makes
    none (the posterior's lookahead for the next prediction waits for ``prepare``).
    """
    ticks, U = gait_ticks(leg_model, OSL, 2, 300)
    ekf = RigidBodyEkf(leg_model, OSL, belt_contact)
    ekf.reset(0.0, ticks[0][0].q, np.zeros(3))
    calls = []
    external = ekf.dynamics.external
    ekf.dynamics.external = lambda q: calls.append(1) or external(q)
    free = linear = 0
    for k, (m, u) in enumerate(ticks):
        before = len(calls)
        ekf.step(m, u)
        if ekf.carry_out is not None:
            linear += 1
            free += len(calls) == before
        ekf.prepare(U[k])
    assert linear >= 0.3 * len(ticks)
    assert free == linear
    assert len(calls) >= 2 * linear  # prepare: the prediction and f(z⁻, u)
