"""The shipped leg URDF is the generator's output and gives back Table 1."""

from __future__ import annotations

import numpy as np
import pytest

from robots.prosthesis.parameters import EFFORT_LIMITS, NOMINAL
from robots.prosthesis.urdf_gen import urdf_text
from tests.utils import LEG_URDF, leg


def test_committed_urdf_equals_generator_output():
    """urdf/prosthesis.urdf is exactly what robots.prosthesis.urdf_gen writes."""
    assert LEG_URDF.read_text(encoding="utf-8") == urdf_text(), (
        "regenerate with: python -m robots.prosthesis.urdf_gen"
    )


def test_round_trip_gives_back_table_1():
    """Generator → URDF → Pinocchio recovers masses, lengths, CoMs, inertias, f, b, limits."""
    robot = leg()
    model = robot.model
    hip, thigh, knee = (model.getJointId(n) for n in ("hip_vertical", "thigh", "knee"))
    p = NOMINAL
    assert model.inertias[hip].mass == pytest.approx(p.m1)
    assert model.inertias[thigh].mass == pytest.approx(p.m2)
    assert model.inertias[knee].mass == pytest.approx(p.m3)
    assert model.inertias[thigh].lever[0] == pytest.approx(p.l2 + p.c2)
    assert model.inertias[knee].lever[0] == pytest.approx(p.c3)
    assert model.inertias[thigh].inertia[1, 1] == pytest.approx(p.I2z)
    assert model.inertias[knee].inertia[1, 1] == pytest.approx(p.I3z)
    assert model.jointPlacements[knee].translation[0] == pytest.approx(p.l2)
    foot = model.frames[model.getFrameId("foot")]
    assert foot.parentJoint == knee
    assert foot.placement.translation[0] == pytest.approx(p.l3)
    np.testing.assert_allclose(robot.friction, [p.f, 0.0, 0.0])
    np.testing.assert_allclose(robot.damping, [0.0, p.b, 0.0])
    np.testing.assert_allclose(robot.effort_limit, EFFORT_LIMITS)
    np.testing.assert_allclose(model.gravity.linear, [0.0, 0.0, -p.g])


def test_inertias_are_physical():
    """Every link inertia is positive definite and satisfies the triangle inequalities."""
    for inertia in leg().model.inertias[1:]:
        eig = np.linalg.eigvalsh(inertia.inertia)
        assert np.all(eig > 0)
        assert eig[0] + eig[1] >= eig[2] - 1e-12


def test_slide_axis_points_down_and_vertical_thigh_is_half_pi():
    """q1 > 0 lowers the hip; q2 = π/2 puts the knee straight below the hip."""
    robot = leg()
    down = robot.frame_placement(np.array([0.1, np.pi / 2, 0.0]), "foot").translation
    np.testing.assert_allclose(down, [0.0, 0.0, -(0.1 + NOMINAL.l2 + NOMINAL.l3)], atol=1e-12)
