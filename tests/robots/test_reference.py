"""Tests of robots.prosthesis.reference: the default walking reference and its CSV."""

from __future__ import annotations

import numpy as np
import pytest

import urdf
from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError
from rbc.feasibility import feasibility_report
from rbc.model import RobotModel
from rbc.trajectory import FourierTrajectory, load_csv
from robots.prosthesis import reference
from robots.prosthesis.parameters import EFFORT_LIMITS, NOMINAL, X_INITIAL

PERIOD = 1.2  # stride period [s]


@pytest.fixture(scope="module")
def robot():
    return RobotModel.from_urdf(urdf.path("prosthesis"))


@pytest.fixture(scope="module")
def report(robot):
    belt = PlaneContact(robot, "foot", -NOMINAL.S_z, NOMINAL.k_b, NOMINAL.beta)
    return feasibility_report(robot, reference.default_reference(), belt, dt=1e-3)


def thigh_from_vertical_deg(q2):
    return np.degrees(np.pi / 2 - q2)


def test_default_reference_has_strides_of_1_2_s():
    """The default reference is ≥ 3 strides of a 1.2 s periodic Fourier series."""
    ref = reference.default_reference()
    assert isinstance(ref, FourierTrajectory)
    assert ref.joint_names == ["hip_vertical", "thigh", "knee"]
    assert ref.period == pytest.approx(PERIOD)
    assert ref.duration / ref.period >= 3 and ref.periodic
    assert reference.default_reference(strides=5).duration == pytest.approx(5 * PERIOD)
    t = np.random.default_rng(8).uniform(0, PERIOD, 50)
    for a, b in zip(ref.evaluate(t), ref.evaluate(t + 2 * PERIOD), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-9)


def test_initial_position_is_near_x_initial():
    """q(0) is within 1 cm (hip) and 0.01 rad (thigh, knee) of x_initial's position."""
    q0 = reference.default_reference()(0.0)[0]
    assert abs(q0[0] - X_INITIAL[0]) <= 0.01
    np.testing.assert_allclose(q0[1:], X_INITIAL[1:3], atol=0.01)


def test_angles_have_gait_ranges():
    """Thigh ≈ −9° … +25° from vertical, knee ≈ 4° … 65°, hip slide range under 8 cm."""
    _, r = reference.default_reference(strides=1).sample(1e-3)
    thigh = thigh_from_vertical_deg(r[:, 1])
    knee = np.degrees(r[:, 2])
    assert -11 <= thigh.min() <= -7 and 23 <= thigh.max() <= 28
    assert 3 <= knee.min() <= 6 and 60 <= knee.max() <= 67
    assert np.ptp(r[:, 0]) < 0.08
    assert abs(thigh[0] - 25) < 1.5 and knee[0] < 7  # heel strike: thigh forward, knee straight


def test_ground_reaction_force_is_body_weight_scale(report):
    """Peak vertical GRF is 500–900 N, with two stance humps above 650 N around a lower valley."""
    assert 500 <= report.peak_normal_force <= 900
    n = round(PERIOD / 1e-3)
    force = report.normal_force[n : 2 * n]  # the second stride
    early, late = force[: n // 4].max(), force[n // 4 : n // 2 + n // 10].max()
    valley = force[int(0.25 * n) : int(0.4 * n)].min()
    assert early > 650 and late > 650 and valley < min(early, late) - 100


def test_stance_and_swing(report):
    """Stance covers ≈ 60 % of the stride with one touchdown per stride; swing clears the belt."""
    assert report.stance_fraction == pytest.approx(0.6, abs=0.03)
    assert report.touchdowns == 4
    assert report.min_swing_clearance > 0.005
    assert report.peak_swing_clearance > 0.05


def test_required_efforts_within_limits(report):
    """The reference's inverse dynamics with the belt stays within the limits, hip under 80 %."""
    np.testing.assert_allclose(report.effort_limit, EFFORT_LIMITS)
    assert report.within_limits and report.within_position_limits
    assert report.margin[0] < 0.8


def test_shipped_csv_is_one_stride_of_the_default():
    """The shipped CSV is one stride at 100 Hz; loaded periodic it matches within 0.5 mm, mrad."""
    ref = reference.default_reference(strides=1)
    loaded = load_csv(reference.CSV_PATH, ref.joint_names, periodic=True)
    assert loaded.duration == pytest.approx(PERIOD)
    t = np.linspace(0.0, PERIOD, 577)
    np.testing.assert_allclose(loaded.evaluate(t)[0], ref.evaluate(t)[0], atol=5e-4)
    raw = np.loadtxt(reference.CSV_PATH, delimiter=",", skiprows=1)
    np.testing.assert_allclose(raw[:, 1:], ref.evaluate(raw[:, 0])[0], atol=1e-9)
    assert raw.shape == (121, 4)


def test_main_writes_the_csv(tmp_path):
    """main(path) writes a CSV identical to the shipped one."""
    path = tmp_path / "reference.csv"
    reference.main([str(path)])
    assert path.read_text() == reference.CSV_PATH.read_text()


@pytest.mark.parametrize("strides", [0, -1, 2.5])
def test_bad_stride_count_raises(strides):
    """A non-positive or fractional stride count raises ParameterError."""
    with pytest.raises(ParameterError, match="strides"):
        reference.default_reference(strides=strides)


def test_stride_times_are_a_fixed_sequence_within_the_variation():
    """T_k = T (1 + a sin(2π k g)): stride 0 nominal, all within ±a, the same every call."""
    times = reference.stride_times(30, PERIOD, 0.03)
    assert times[0] == PERIOD
    assert np.all(np.abs(times / PERIOD - 1.0) <= 0.03)
    assert np.abs(times / PERIOD - 1.0).max() > 0.029  # the whole ±3 % is used
    assert np.abs(np.diff(times)).max() > 0.05 * PERIOD  # stride to stride, up to 2a
    np.testing.assert_array_equal(times, reference.stride_times(30, PERIOD, 0.03))


def test_stride_timed_gait_walks_the_cycle_at_each_strides_pace():
    """Each stride of the timed gait is the cycle from heel strike, at its own pace mid-stride.

    Between the pace blends (0.1 s after and before a strike) the pace is the stride's own.
    """
    gait = reference.default_reference(6)
    timed = reference.stride_timed(gait, 0.03)
    assert timed.durations.size == 6 and reference.stride_timed(gait, 0.0) is gait
    for start, length in zip(timed.stride_starts[:-1], timed.durations, strict=True):
        np.testing.assert_allclose(timed(start)[0], gait(0.0)[0], atol=1e-12)
        for phase in (0.3, 0.75):
            r, rd, _ = timed(start + phase * length)
            r0, rd0, _ = gait(phase * PERIOD)
            np.testing.assert_allclose(r, r0, atol=1e-12)
            np.testing.assert_allclose(rd, rd0 * PERIOD / length, atol=1e-12)


@pytest.mark.parametrize("variation", [-0.01, 0.5, float("nan")])
def test_bad_stride_variation_raises(variation):
    with pytest.raises(ParameterError, match="stride variation"):
        reference.stride_times(4, PERIOD, variation)
