"""Tests of rbc.trajectory: splines, Fourier series and reference CSV files."""

from __future__ import annotations

import numpy as np
import pytest

from rbc.exceptions import TrajectoryError
from rbc.trajectory import FourierTrajectory, SplineTrajectory, load_csv, write_csv

NAMES = ["hip_vertical", "thigh", "knee"]


def assert_close(actual, expected, atol, what=""):
    """Assert that two arrays agree elementwise within ``atol``."""
    actual, expected = np.asarray(actual), np.asarray(expected)
    err = np.max(np.abs(actual - expected))
    assert err <= atol, f"{what}: max error {err:.3g} > {atol:.3g}"


def analytic(t):
    """A known smooth function of time and its two derivatives, each shape (N, 2)."""
    w = 2.0
    r = np.column_stack([np.sin(w * t), 0.3 * np.cos(w * t) + 0.1])
    rd = np.column_stack([w * np.cos(w * t), -0.3 * w * np.sin(w * t)])
    rdd = np.column_stack([-(w**2) * np.sin(w * t), -0.3 * w**2 * np.cos(w * t)])
    return r, rd, rdd


def random_fourier(rng, harmonics=5, period=1.3, duration=None):
    coefficients = (
        rng.normal(size=(3, 2 * harmonics + 1)) / np.r_[1, np.arange(1, 2 * harmonics + 1)]
    )
    return FourierTrajectory(period, coefficients, NAMES, duration)


def test_spline_reproduces_analytic_function():
    """A spline through 10 ms samples of sin/cos matches value, ṙ and r̈ to 1e-7, 1e-5, 1e-2."""
    t = np.arange(0.0, 3.0 + 1e-12, 0.01)
    traj = SplineTrajectory.from_samples(t, analytic(t)[0], NAMES[:2])
    rng = np.random.default_rng(0)
    s = rng.uniform(0.2, 2.8, size=200)  # away from the not-a-knot ends
    r, rd, rdd = traj.evaluate(s)
    r0, rd0, rdd0 = analytic(s)
    assert r.shape == rd.shape == rdd.shape == (200, 2)
    assert_close(r, r0, 1e-7, "r")
    assert_close(rd, rd0, 1e-5, "rd")
    assert_close(rdd, rdd0, 1e-2, "rdd")


def test_spline_holds_endpoints_outside():
    """A non-periodic spline returns its first/last sample with zero ṙ, r̈ outside [0, T]."""
    t = np.linspace(0.0, 2.0, 21)
    q = analytic(t)[0]
    traj = SplineTrajectory.from_samples(t, q, NAMES[:2])
    r, rd, rdd = traj.evaluate(np.array([-1.0, 2.5, 10.0]))
    assert_close(r[0], q[0], 1e-12, "before start")
    assert_close(r[1:], np.vstack([q[-1], q[-1]]), 1e-12, "after end")
    assert np.all(rd == 0.0) and np.all(rdd == 0.0)
    assert traj.duration == pytest.approx(2.0)


def test_spline_times_are_relative_to_first_sample():
    """Samples starting at t0 ≠ 0 give the same spline as the same samples shifted to 0."""
    t = np.linspace(0.0, 2.0, 21)
    q = analytic(t)[0]
    shifted = SplineTrajectory.from_samples(t + 5.0, q, NAMES[:2])
    plain = SplineTrajectory.from_samples(t, q, NAMES[:2])
    s = np.linspace(0.0, 2.0, 37)
    for a, b in zip(shifted.evaluate(s), plain.evaluate(s), strict=True):
        assert_close(a, b, 1e-12)


def test_periodic_spline_is_c2_across_the_period():
    """A periodic spline repeats with period t[-1] − t[0] and r, ṙ, r̈ are continuous there."""
    period = np.pi  # sin(2t) has period π
    t = np.linspace(0.0, period, 60)
    traj = SplineTrajectory.from_samples(
        t, analytic(t)[0], NAMES[:2], periodic=True, duration=3 * period
    )
    assert traj.periodic and traj.period == pytest.approx(period)
    eps = 1e-9
    before = traj.evaluate(np.array([period - eps, 2 * period - eps]))
    after = traj.evaluate(np.array([period + eps, 2 * period + eps]))
    for k, (a, b) in enumerate(zip(before, after, strict=True)):
        assert_close(a, b, 1e-6, f"derivative {k}")
    s = np.random.default_rng(1).uniform(0, period, 50)
    for a, b in zip(traj.evaluate(s), traj.evaluate(s + 2 * period), strict=True):
        assert_close(a, b, 1e-10, "repeat")


def test_periodic_spline_rejects_open_samples():
    """Open periodic samples raise TrajectoryError naming the last row and the column."""
    t = np.linspace(0.0, 1.0, 10)
    q = np.column_stack([t, np.zeros_like(t)])
    with pytest.raises(TrajectoryError, match=r"row 10, column 'hip_vertical'"):
        SplineTrajectory.from_samples(t, q, NAMES[:2], periodic=True)


@pytest.mark.parametrize(
    ("t", "q", "match"),
    [
        (np.linspace(0, 1, 3), np.zeros((3, 2)), "at least 4"),
        (np.array([0.0, 0.1, 0.1, 0.3]), np.zeros((4, 2)), "strictly increasing; row 3"),
        (np.linspace(0, 1, 5), np.zeros((4, 2)), "shape"),
        (
            np.linspace(0, 1, 5),
            np.array([[0, 0]] * 3 + [[np.nan, 0]] * 2),
            "row 4, column 'hip_vertical'",
        ),
    ],
)
def test_spline_rejects_bad_samples(t, q, match):
    """Too few, non-increasing, mis-shaped or non-finite samples raise TrajectoryError."""
    with pytest.raises(TrajectoryError, match=match):
        SplineTrajectory.from_samples(t, q, NAMES[:2])


def test_fourier_derivatives_match_finite_differences():
    """ṙ and r̈ of a Fourier series match central differences of r and ṙ to 1e-6 (relative)."""
    rng = np.random.default_rng(2)
    traj = random_fourier(rng)
    t = rng.uniform(-2.0, 5.0, size=100)
    h = 1e-5
    r_p, rd_p, _ = traj.evaluate(t + h)
    r_m, rd_m, _ = traj.evaluate(t - h)
    _, rd, rdd = traj.evaluate(t)
    assert_close(rd, (r_p - r_m) / (2 * h), 1e-6 * np.abs(rd).max(), "rd")
    assert_close(rdd, (rd_p - rd_m) / (2 * h), 1e-6 * np.abs(rdd).max(), "rdd")


def test_fourier_fit_recovers_coefficients():
    """Fitting uniform samples of a K-harmonic series returns its coefficients to 1e-12."""
    rng = np.random.default_rng(3)
    traj = random_fourier(rng, harmonics=4, period=1.2)
    t = np.arange(64) * 1.2 / 64
    fitted = FourierTrajectory.fit(traj.evaluate(t)[0], 1.2, 4, NAMES)
    assert_close(fitted.coefficients, traj.coefficients, 1e-12)


def test_call_matches_evaluate_and_sample_includes_end():
    """__call__(t) is one row of evaluate; sample(dt) covers [0, duration] with both ends."""
    traj = random_fourier(np.random.default_rng(4), period=1.0, duration=2.0)
    r, rd, rdd = traj(0.37)
    R, RD, RDD = traj.evaluate(np.array([0.37]))
    assert r.shape == (3,)
    assert_close(np.vstack([r, rd, rdd]), np.vstack([R[0], RD[0], RDD[0]]), 1e-15)
    t, q = traj.sample(0.01)
    assert t.shape == (201,) and q.shape == (201, 3) and t[-1] == pytest.approx(2.0)


def test_fourier_rejects_bad_arguments():
    """A non-positive period or an even number of coefficients raises TrajectoryError."""
    with pytest.raises(TrajectoryError, match="period"):
        FourierTrajectory(0.0, np.zeros((3, 3)), NAMES)
    with pytest.raises(TrajectoryError, match=r"\(n, 2K \+ 1\)"):
        FourierTrajectory(1.0, np.zeros((3, 4)), NAMES)
    with pytest.raises(TrajectoryError, match="joint names"):
        FourierTrajectory(1.0, np.zeros((3, 3)), NAMES[:2])


# ------------------------------------------------------------------------------- CSV
@pytest.mark.parametrize("periodic", [False, True])
def test_csv_round_trip(tmp_path, periodic):
    """load_csv(write_csv(x)) reproduces x at the samples to 1e-9 and between them to 1e-4."""
    traj = random_fourier(np.random.default_rng(5), harmonics=3, period=1.2)
    path = tmp_path / "ref.csv"
    write_csv(path, traj, 0.005)
    loaded = load_csv(path, NAMES, periodic=periodic)
    assert loaded.joint_names == NAMES and loaded.duration == pytest.approx(1.2)
    t, q = traj.sample(0.005)
    assert_close(loaded.evaluate(t)[0], q, 1e-9, "at samples")
    s = np.random.default_rng(6).uniform(0.05, 1.15, 100)
    assert_close(loaded.evaluate(s)[0], traj.evaluate(s)[0], 1e-4, "between samples")


def test_csv_column_order_is_free(tmp_path):
    """Columns may come in any order; the trajectory's columns follow joint_names."""
    path = tmp_path / "ref.csv"
    rows = ["knee,t,thigh,hip_vertical"] + [f"{3 * i},{0.1 * i},{2 * i},{i}" for i in range(5)]
    path.write_text("\n".join(rows) + "\n")
    r = load_csv(path, NAMES).evaluate(np.array([0.2]))[0]
    assert_close(r, [[2.0, 4.0, 6.0]], 1e-12)


GOOD_HEADER = "t,hip_vertical,thigh,knee"


def good_rows(n=6):
    return [f"{0.1 * i:.1f},{0.01 * i},{1.0 + 0.01 * i},{0.1 + 0.01 * i}" for i in range(n)]


def with_row(index, text, n=6):
    rows = good_rows(n)
    rows[index] = text
    return [GOOD_HEADER, *rows]


BAD_CSV = {
    "empty file": ([], ["empty"]),
    "blank lines only": (["", "  "], ["empty"]),
    "too few rows": ([GOOD_HEADER, *good_rows(3)], ["3 data row", "at least 4"]),
    "missing joint": (
        ["t,hip_vertical,thigh", *good_rows()],
        ["missing column", "'knee'", "expected columns"],
    ),
    "missing time": (["time,hip_vertical,thigh,knee", *good_rows()], ["missing column", "'t'"]),
    "extra column": (
        [GOOD_HEADER + ",ankle", *[r + ",0" for r in good_rows()]],
        ["unexpected column", "'ankle'", "expected exactly"],
    ),
    "duplicate column": (
        ["t,hip_vertical,thigh,knee,knee", *[r + ",0" for r in good_rows()]],
        ["duplicate column", "'knee'"],
    ),
    "nan": (with_row(2, "0.2,0.02,nan,0.12"), ["row 3", "column 'thigh'", "non-finite"]),
    "inf": (with_row(4, "0.4,0.04,1.04,inf"), ["row 5", "column 'knee'", "non-finite"]),
    "non-numeric": (
        with_row(1, "0.1,abc,1.01,0.11"),
        ["row 2", "column 'hip_vertical'", "non-numeric", "'abc'"],
    ),
    "empty cell": (
        with_row(3, "0.3,,1.03,0.13"),
        ["row 4", "column 'hip_vertical'", "non-numeric"],
    ),
    "duplicate time": (with_row(3, "0.2,0.03,1.03,0.13"), ["row 4", "column 't'", "repeats"]),
    "decreasing time": (with_row(5, "0.1,0.05,1.05,0.15"), ["row 6", "column 't'", "is before"]),
    "ragged row": (with_row(2, "0.2,0.02,1.02"), ["row 3", "3 cells"]),
}


@pytest.mark.parametrize("case", sorted(BAD_CSV))
def test_bad_csv_raises_with_file_and_location(tmp_path, case):
    """Each malformed CSV raises a one-line TrajectoryError naming the file and the row/column."""
    lines, fragments = BAD_CSV[case]
    path = tmp_path / f"{case.replace(' ', '_')}.csv"
    path.write_text("\n".join(lines) + ("\n" if lines else ""))
    with pytest.raises(TrajectoryError) as info:
        load_csv(path, NAMES)
    message = str(info.value)
    assert "\n" not in message
    assert str(path) in message
    for fragment in fragments:
        assert fragment in message, f"{fragment!r} not in {message!r}"


def test_missing_file_raises(tmp_path):
    """A path that does not exist raises TrajectoryError naming it."""
    path = tmp_path / "nope.csv"
    with pytest.raises(TrajectoryError, match="not found") as info:
        load_csv(path, NAMES)
    assert str(path) in str(info.value)


def test_unreadable_file_raises(tmp_path):
    """A directory or a non-UTF-8 file raises TrajectoryError naming it."""
    with pytest.raises(TrajectoryError, match="cannot read"):
        load_csv(tmp_path, NAMES)
    path = tmp_path / "binary.csv"
    path.write_bytes(b"\xff\xfe\x00t,knee\n")
    with pytest.raises(TrajectoryError, match="cannot read") as info:
        load_csv(path, NAMES)
    assert str(path) in str(info.value)


def test_periodic_csv_must_close(tmp_path):
    """A periodic file whose last row differs from its first names that row and column."""
    path = tmp_path / "open.csv"
    path.write_text("\n".join([GOOD_HEADER, *good_rows()]) + "\n")
    expected = r"row 6 \(line 7\), column 'hip_vertical'.*got 0.05 vs 0.0 in row 1"
    with pytest.raises(TrajectoryError, match=expected) as info:
        load_csv(path, NAMES, periodic=True)
    assert str(path) in str(info.value)
