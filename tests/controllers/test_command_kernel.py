"""The deferred command in one compiled call is the law's separate steps, bit for bit.

With the gain deferred (``defer_gain``) an SDRE-family law's command is
:func:`controllers.command_kernel.command_into`: feedback, sliding mode, learned
feedforward, u_add = G + R + T_e and the saturation in one call. Every part must be the
numbers of the law's step-by-step path (:meth:`RiccatiController.parts` and
:func:`rbc.control.assemble`) — the one the law takes when the compiled call does not
apply — for every combination of its optional parts.
"""

from __future__ import annotations

import numpy as np
import pinocchio as pin
import pytest

from controllers.ilc import IterativeLearning
from controllers.pd_sdre import PdSdre
from controllers.sdre import Sdre
from controllers.sliding_mode import SlidingMode
from rbc.contact import MeasuredContact
from rbc.control import ControlOutput
from rbc.dynamics import friction_force, friction_force_into
from rbc.trajectory import ReferenceSample
from robots.prosthesis.gains import TABLE2
from tests.utils import belt, leg, random_leg_states

TICK = 1e-3  # [s]


class Sinusoid:
    """A learned feedforward that is not the ILC's grid (a LearningLaw of its own)."""

    def feedforward(self, t, q, v, ref):
        """A sinusoid in t, shape (3,) [N or N m]."""
        return np.array([3.0, -2.0, 1.0]) * np.sin(40.0 * t)

    def observe(self, t, q, v, ref, out):
        """Nothing to record."""

    def end_trial(self):
        """Nothing to learn."""

    def reset(self):
        """Nothing to forget."""


def learning(kind: str, rng: np.random.Generator):
    """The learned feedforward of a case: none, the ILC on a uniform or uneven grid, other."""
    if kind == "none":
        return None
    if kind == "other":
        return Sinusoid()
    times = np.linspace(0.0, 0.03, 31)
    if kind == "ilc, uneven grid":
        times = np.cumsum(rng.uniform(0.5e-3, 1.5e-3, 31)) - 1e-3
    ilc = IterativeLearning(times, rng.normal(0.0, 40.0, (times.size, 3)))
    ilc.H = rng.normal(0.0, 40.0, ilc.H.shape)  # not zeros: the interpolation is seen
    return ilc


def law_of(law_class, *, smc: bool, kind: str, contact: str, limit: str, rng):
    """An SDRE-family law with the gain deferred and the case's optional parts."""
    robot = leg()
    spring = belt(robot)
    contacts = {
        "none": None,
        "spring": spring,
        "load cell": MeasuredContact(robot, "foot", model=spring),
    }
    limits = {"urdf": None, "zero": np.zeros(3), "tight": np.array([40.0, 5.0, 3.0])}
    return law_class(
        robot,
        np.asarray(TABLE2.Q),
        np.asarray(TABLE2.R),
        contact=contacts[contact],
        sliding_mode=SlidingMode(3, [20.0, 15.0, 10.0], [300.0, 40.0, 20.0], [0.05, 0.2, 0.3])
        if smc
        else None,
        learning=learning(kind, rng),
        effort_limit=limits[limit],
        defer_gain=True,
    )


def step_by_step(law, t, q, v, ref) -> ControlOutput:
    """The law's command by its separate steps (the compiled call switched off)."""
    law._one_call = False
    try:
        return law.command(t, q, v, ref)
    finally:
        law._one_call = True


def assert_same_bits(actual: ControlOutput, expected: ControlOutput) -> None:
    for name, a, b in zip(ControlOutput._fields, actual, expected, strict=True):
        assert a.shape == b.shape and a.tobytes() == b.tobytes(), name


CASES = [
    (PdSdre, True, "ilc", "spring", "urdf"),
    (PdSdre, False, "ilc", "spring", "urdf"),
    (PdSdre, True, "none", "spring", "tight"),
    (PdSdre, True, "ilc, uneven grid", "none", "urdf"),
    (PdSdre, True, "other", "load cell", "urdf"),
    (PdSdre, False, "none", "none", "zero"),
    (Sdre, True, "ilc", "spring", "tight"),
]


@pytest.mark.parametrize(("law_class", "smc", "kind", "contact", "limit"), CASES)
def test_the_compiled_command_is_the_step_by_step_command(law_class, smc, kind, contact, limit):
    """Each part of the deferred command, compiled, is the step-by-step part's bits.

    Over a run of random states in and out of the belt, the gain updated after every
    command (a new plan each tick), times before, on and after the learned grid.
    """
    rng = np.random.default_rng(5)
    law = law_of(law_class, smc=smc, kind=kind, contact=contact, limit=limit, rng=rng)
    assert law._one_call
    q, v = random_leg_states(rng, 50)
    for k in range(q.shape[0]):
        t = (k - 5) * TICK  # from before the grid's start to after its end
        ref = ReferenceSample(q[k] + rng.normal(0, 0.02, 3), v[k] + rng.normal(0, 0.3, 3), 0 * q[k])
        if contact == "load cell" and k:
            law.compensation.contact.hold(rng.normal(0.0, [50.0, 1.0, 300.0]) * (k % 4 != 0))
        out = law.command(t, q[k], v[k], ref)
        if k:  # the first command solves its own gain (nothing held yet): not the kernel
            assert_same_bits(out, step_by_step(law, t, q[k], v[k], ref))
            far = 1e25 * (-1) ** k  # a time far off the grid: its first or last row
            assert_same_bits(
                law.command(far, q[k], v[k], ref), step_by_step(law, far, q[k], v[k], ref)
            )
        law.update(t, q[k], v[k], ref, out)


def test_the_compiled_friction_is_numpys():
    """friction_force_into from numpy's tanh is friction_force, bit for bit."""
    rng = np.random.default_rng(2)
    robot = leg()
    out = np.empty(3)
    for scale in (1e-6, 1e-2, 1.0, 30.0):
        for v in rng.normal(0.0, scale, (500, 3)):
            friction_force_into(out, np.tanh(v), v, robot.friction, robot.damping)
            assert out.tobytes() == friction_force(v, robot.friction, robot.damping).tobytes()


def test_the_model_terms_are_the_formulas_numbers():
    """The terms a law solves its gain with: CRBA's M mirrored, C, G and R, bit for bit."""
    rng = np.random.default_rng(4)
    robot = leg()
    model, data = robot.model, robot.data
    lower = np.tril_indices(robot.n, -1)
    q, v = random_leg_states(rng, 200)
    for qk, vk in zip(q, v, strict=True):
        terms = robot.terms(qk, vk)
        M = np.array(pin.crba(model, data, qk))
        M[lower] = M.T[lower]
        C = pin.computeCoriolisMatrix(model, data, qk, vk)
        g = pin.computeGeneralizedGravity(model, data, qk)
        R = friction_force(vk, robot.friction, robot.damping)
        for name, a, b in zip(("M", "C", "g", "friction"), terms, (M, C, g, R), strict=True):
            assert a.tobytes() == np.ascontiguousarray(b).tobytes(), name
