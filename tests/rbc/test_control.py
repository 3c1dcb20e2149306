"""The control contract (rbc.control): pure commands, state advanced once per tick."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.adaptive_impedance import AdaptiveImpedance
from controllers.computed_torque import ComputedTorque
from controllers.ilc import IterativeLearning
from controllers.integral_sdre import IntegralSdre
from controllers.lqr import FixedLqr
from controllers.pd_gravity import PdGravity
from controllers.pd_sdre import PdSdre
from controllers.sdre import Sdre
from controllers.sliding_mode import SlidingMode
from rbc.control import PARTS, ControlLaw, ControlOutput
from rbc.simulation import RigidBodyPlant, SimulationResult, simulate
from rbc.trajectory import ReferenceSample
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import blended_reference
from tests.utils import belt, leg

DURATION = 0.05
Q_TABLE2 = np.array([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_TABLE2 = np.full(3, 0.1)


def _laws(robot, reference):
    """One of every law of controllers/, with a state where it has one."""
    smc = SlidingMode(3, (51.0, 27.0, 9.0), (50.0, 75.0, 40.0), 2.0)
    ilc = IterativeLearning.from_reference(robot, reference, DURATION)
    ilc.H = ilc.desired.copy()  # a non-zero feedforward
    contact = belt(robot)
    return {
        "pd-sdre": PdSdre(
            robot, Q_TABLE2, R_TABLE2, contact=contact, sliding_mode=smc, learning=ilc
        ),
        "pd-sdre hold 3": PdSdre(robot, Q_TABLE2, R_TABLE2, contact=contact, gain_hold=3),
        "sdre": Sdre(robot, 0.01 * Q_TABLE2, R_TABLE2, contact=contact),
        "integral": IntegralSdre(
            robot, 1e3 * Q_TABLE2[:3] * 0.01, 0.01 * Q_TABLE2, R_TABLE2, contact=contact
        ),
        "adaptive": AdaptiveImpedance(
            robot, 100.0, (5e3, 300.0, 50.0), 10.0, 0.01, gamma=100.0, contact=contact
        ),
        "pd-gravity": PdGravity(robot, (1e6, 1e4, 1e3), (1e4, 100.0, 10.0), contact=contact),
        "computed-torque": ComputedTorque(robot, 1e4, 200.0, contact=contact),
        "lqr": FixedLqr(robot, 0.01 * Q_TABLE2, R_TABLE2, X_INITIAL[:3], contact=contact),
    }


class _Probing:
    """A law seen through a caller that also asks for commands at other states.

    ``before``: probe first, then the real command (the law's memo holds the real one);
    otherwise probe after it (the memo holds the probe, ``update`` must not use it).
    """

    def __init__(self, law, before: bool) -> None:
        self.law = law
        self.before = before
        self.effort_limit = law.effort_limit

    @property
    def recoveries(self) -> int:
        return self.law.recoveries

    def reset(self) -> None:
        self.law.reset()

    def start_trial(self, trial: int) -> None:
        self.law.start_trial(trial)

    def end_trial(self, trial: int) -> None:
        self.law.end_trial(trial)

    def _probe(self, t, q, v, ref) -> None:
        for dq in (0.01, -0.02):
            self.law.command(t + 1e-4, q + dq, v - 10 * dq, ref)

    def command(self, t, q, v, ref) -> ControlOutput:
        if self.before:
            self._probe(t, q, v, ref)
        out = self.law.command(t, q, v, ref)
        if not self.before:
            self._probe(t, q, v, ref)
        return out

    def update(self, t, q, v, ref, out) -> None:
        self.law.update(t, q, v, ref, out)


def _run(law, reference) -> SimulationResult:
    robot = leg()
    law.reset()
    plant = RigidBodyPlant(robot, belt(robot))
    return simulate(plant, law, reference, X_INITIAL, DURATION, control_period=1e-3)


@pytest.fixture(scope="module")
def reference():
    return blended_reference(strides=1)


@pytest.mark.parametrize("before", [True, False], ids=["probe-before", "probe-after"])
def test_extra_commands_change_nothing(reference, before):
    """Commands at other states between ticks leave every law's run bit for bit the same."""
    robot = leg()
    for name, law in _laws(robot, reference).items():
        assert isinstance(law, ControlLaw), name
        plain = _run(law, reference)
        probed = _run(_Probing(law, before), reference)
        np.testing.assert_array_equal(probed.q, plain.q, err_msg=name)
        np.testing.assert_array_equal(probed.u, plain.u, err_msg=name)
        for part in PARTS:
            np.testing.assert_array_equal(probed.parts[part], plain.parts[part], err_msg=name)


def test_command_is_pure_and_update_advances_once(reference):
    """Repeated commands are equal; the Riccati warm start advances only in update()."""
    robot = leg()
    law = _laws(robot, reference)["pd-sdre"]
    q, v = X_INITIAL[:3], X_INITIAL[3:]
    r, rd, rdd = reference(0.0)
    ref = ReferenceSample(r, rd, rdd)
    first = law.command(0.0, q, v, ref)
    again = law.command(0.0, q, v, ref)
    for a, b in zip(first, again, strict=True):
        np.testing.assert_array_equal(a, b)
    assert law.gain.solves == 0 and law.gain.X is None
    law.update(0.0, q, v, ref, first)
    assert law.gain.solves == 1 and law.gain.X is not None


def test_parts_are_the_recorded_names(reference):
    """PARTS lists ControlOutput's parts, and a run records exactly those."""
    assert ControlOutput._fields == ("u", "unsaturated", *PARTS)
    run = _run(_laws(leg(), reference)["pd-gravity"], reference)
    assert tuple(run.parts) == PARTS
