"""PD-SDRE gains (14)–(19) on the leg with Table 2's tuning."""

from __future__ import annotations

import numpy as np
import pytest

from controllers.base import ReferenceSample
from controllers.pd_sdre import PdSdre, pd_gains
from controllers.riccati import care_residual
from controllers.sdre import RiccatiGain, Sdre
from rbc.exceptions import ParameterError
from robots.prosthesis import analytic
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import NOMINAL, X_INITIAL
from tests.utils import belt, leg, random_leg_states


@pytest.fixture(scope="module")
def robot():
    return leg()


def _gain_at(robot, q, v):
    gain = RiccatiGain(3, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    terms = robot.terms(q, v)
    M_inv = np.linalg.inv(terms.M)
    return gain, M_inv, gain.solve(M_inv, terms.C)


def test_gains_at_x_initial_match_a_hand_computation(robot):
    """(17)–(18) by explicit products and norms give K_SP ≈ diag(1e7, 1e5, 1e5), K_SD as noted."""
    q, v = X_INITIAL[:3], X_INITIAL[3:]
    gain, M_inv, K = _gain_at(robot, q, v)
    K12, K22 = K[:3, 3:], K[3:, 3:]
    R_inv = np.linalg.inv(np.diag(TABLE2.R))
    hand_sp = K12 @ M_inv @ R_inv @ M_inv @ K12.T / np.linalg.norm(K12 @ M_inv, 2)
    hand_sd = K22.T @ M_inv @ R_inv @ M_inv @ K22 / np.linalg.norm(K22 @ M_inv, 2)
    K_SP, K_SD = pd_gains(K, M_inv, gain.R_inv)
    np.testing.assert_allclose(K_SP, hand_sp, rtol=1e-10, atol=1e-6 * np.abs(hand_sp).max())
    np.testing.assert_allclose(K_SD, hand_sd, rtol=1e-10, atol=1e-6 * np.abs(hand_sd).max())
    # the values measured in shared/notes/model-notes.md
    np.testing.assert_allclose(np.diag(K_SP), [1e7, 1e5, 1e5], rtol=1e-3)
    assert np.abs(K_SP - np.diag(np.diag(K_SP))).max() < 1e-3 * 1e5
    expected_sd = [[31551, 967, 60], [967, 302, 37], [60, 37, 176]]
    np.testing.assert_allclose(K_SD, expected_sd, rtol=0.01, atol=1.0)


def test_gains_are_symmetric_positive_definite(robot):
    """At random states K_SP and K_SD are symmetric with positive eigenvalues."""
    qs, vs = random_leg_states(np.random.default_rng(11), 40)
    for q, v in zip(qs, vs, strict=True):
        gain, M_inv, K = _gain_at(robot, q, v)
        for G in pd_gains(K, M_inv, gain.R_inv):
            np.testing.assert_array_equal(G, G.T)
            assert np.linalg.eigvalsh(G).min() > 0


def test_care_residual_is_small_along_a_run(robot):
    """Warm-started solves keep the relative CARE residual below 1e-8."""
    gain = RiccatiGain(3, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    for k in range(50):
        q = np.array([0.02, 1.2 + 0.01 * k, 0.2 + 0.02 * k])
        v = np.array([0.1, 1.0, 3.0 - 0.1 * k])
        terms = robot.terms(q, v)
        M_inv = np.linalg.inv(terms.M)
        X = gain.solve(M_inv, terms.C)
        A, B = gain.sdc_pair(M_inv, terms.C)
        assert care_residual(A, B, gain.Q, gain.R, X) < 1e-8
    assert gain.max_residual < 1e-8


@pytest.mark.parametrize("depth", [-0.01, 0.015])  # foot 1 cm above / 1.5 cm into the belt
def test_sdre_and_pd_sdre_vanish_on_the_reference(robot, depth):
    """With q = r and q̇ = ṙ the feedback is zero and the command is u_add = G + R + T_e."""
    q, v = X_INITIAL[:3].copy(), X_INITIAL[3:]
    q[0] += NOMINAL.S_z + depth - analytic.foot_depth(q)  # hip set so L_z = S_z + depth
    ref = ReferenceSample(q.copy(), v.copy(), np.zeros(3))
    for cls in (Sdre, PdSdre):
        ctrl = cls(robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R), contact=belt(robot))
        out = ctrl.command(0.0, q, v, ref)
        np.testing.assert_allclose(out.feedback, 0.0, atol=1e-9)
        terms = robot.terms(q, v)
        T_e = analytic.external_torque(q)
        assert (np.abs(T_e).max() > 100.0) == (depth > 0)  # 555 N of belt force in contact
        np.testing.assert_allclose(
            out.compensation, terms.g + terms.friction + T_e, rtol=1e-12, atol=1e-9
        )


def test_command_is_saturated_at_the_urdf_limits(robot):
    """A 5 cm hip error drives the hip command to exactly the 1200 N limit (eq. (28))."""
    q, v = X_INITIAL[:3], X_INITIAL[3:]
    ctrl = PdSdre(robot, np.asarray(TABLE2.Q), np.asarray(TABLE2.R))
    out = ctrl.command(0.0, q, v, ReferenceSample(q + np.array([0.05, 0, 0]), v, np.zeros(3)))
    assert abs(out.unsaturated[0]) > 1200.0
    assert abs(out.u[0]) == 1200.0
    assert np.all(np.abs(out.u) <= robot.effort_limit)


def test_weights_must_be_positive_definite(robot):
    """A non-positive Q or a wrong-size R is refused with the weight's name."""
    with pytest.raises(ParameterError, match="Q must be positive definite"):
        PdSdre(robot, np.array([1.0, 1, 1, 1, 1, -1]), 0.1)
    with pytest.raises(ParameterError, match="R diagonal must have 3 entries"):
        PdSdre(robot, np.ones(6), np.ones(2))
