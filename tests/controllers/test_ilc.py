"""Iterative learning: the training rule (27) and D_d of (24)."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.ilc import IterativeLearning, desired_dynamics
from rbc.exceptions import ParameterError
from tests.utils import leg


def test_training_rule_converges_geometrically_to_desired_dynamics():
    """H^i − D_d = (1 − α)^i (H^0 − D_d) for the rule as printed."""
    rng = np.random.default_rng(0)
    times = np.linspace(0.0, 1.0, 11)
    D = rng.normal(size=(11, 3))
    ilc = IterativeLearning(times, D, alpha=0.7)
    for i in range(1, 8):
        ilc.end_trial()
        np.testing.assert_allclose(ilc.H - D, (0.3**i) * (0.0 - D), atol=1e-14)
    assert ilc.iteration == 7


def test_feedforward_interpolates_linearly_and_holds_at_the_ends():
    """H(t) is linear between grid points and constant outside the grid."""
    times = np.array([0.0, 0.5, 1.0])
    ilc = IterativeLearning(times, np.array([[0.0], [1.0], [3.0]]), alpha=0.5)
    ilc.H = ilc.desired.copy()
    assert ilc.feedforward(0.25)[0] == pytest.approx(0.5)
    assert ilc.feedforward(0.75)[0] == pytest.approx(2.0)
    assert ilc.feedforward(-1.0)[0] == 0.0
    assert ilc.feedforward(9.0)[0] == 3.0


def test_desired_dynamics_is_m_rdd_plus_c_rd():
    """D_d from RNEA without gravity equals M(r) r̈ + C(r, ṙ) ṙ."""
    robot = leg()
    rng = np.random.default_rng(1)
    r = np.column_stack([rng.uniform(0, 0.05, 5), rng.uniform(1.1, 1.8, 5), rng.uniform(0, 1, 5)])
    rd, rdd = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    D = desired_dynamics(robot, r, rd, rdd)
    for k in range(5):
        expected = robot.mass_matrix(r[k]) @ rdd[k] + robot.coriolis_matrix(r[k], rd[k]) @ rd[k]
        np.testing.assert_allclose(D[k], expected, rtol=1e-12, atol=1e-12)


def test_learning_rate_outside_unit_interval_is_refused():
    """α must lie in (0, 1)."""
    with pytest.raises(ParameterError, match="alpha"):
        IterativeLearning(np.array([0.0, 1.0]), np.zeros((2, 3)), alpha=1.0)
