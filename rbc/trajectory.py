"""Joint-space reference trajectories r(t), ṙ(t), r̈(t) and their CSV files.

A :class:`Trajectory` maps time t [s] to a joint position r [m or rad], velocity ṙ and
acceleration r̈, each shape (n,), for the joints named in ``joint_names`` (URDF names,
in the trajectory's column order). :meth:`Trajectory.evaluate` is vectorised so that a
whole run can be precomputed; time 0 is the start of the reference.

Two implementations:

* :class:`SplineTrajectory`: a cubic spline through samples (``scipy.interpolate``),
  periodic or held at its end points.
* :class:`FourierTrajectory`: a truncated Fourier series per joint, with analytic
  derivatives.

CSV format (:func:`load_csv`, :func:`write_csv`): a header row, then one row per sample;
column ``t`` is the time [s] and there is one column per joint, named as in the URDF, in
SI units (m for prismatic joints, rad for revolute joints). Column order is free; no
other columns are allowed. Times must be strictly increasing; they are taken relative
to the first row (its time is the reference's t = 0).
"""

from __future__ import annotations

import abc
import csv
import math
import os
from collections.abc import Sequence
from typing import NamedTuple

import numpy as np
from scipy.interpolate import CubicSpline

from rbc.exceptions import TrajectoryError

#: Name of the time column of a reference CSV file.
TIME_COLUMN = "t"

#: Fewest samples accepted for a cubic spline.
MIN_SAMPLES = 4

#: Largest difference allowed between the last and first samples of a periodic
#: spline [m or rad].
PERIODIC_TOLERANCE = 1e-6


class ReferenceSample(NamedTuple):
    """The reference at one instant.

    Attributes:
        r: Desired positions, shape (n,) [m or rad].
        rd: Desired velocities, shape (n,).
        rdd: Desired accelerations, shape (n,).
    """

    r: np.ndarray
    rd: np.ndarray
    rdd: np.ndarray


class Trajectory(abc.ABC):
    """A joint-space reference: positions, velocities and accelerations of time.

    Subclasses implement :meth:`evaluate_times`; :meth:`evaluate`, :meth:`__call__` and
    :meth:`sample` are built on it.

    Attributes:
        joint_names: Names of the joints, in the order of the columns of r.
        duration: Length of the reference [s]; a run of it covers [0, duration].
        periodic: Whether r repeats (then ``period`` is its period [s]).
    """

    joint_names: list[str]
    duration: float
    periodic: bool

    @property
    def n(self) -> int:
        """Number of joints."""
        return len(self.joint_names)

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at many instants.

        Args:
            t: Times [s], shape (N,) (a scalar is taken as shape (1,)).

        Returns:
            r, ṙ, r̈, each shape (N, n) [m or rad, per s, per s²].
        """
        return self.evaluate_times(np.atleast_1d(np.asarray(t, dtype=float)))

    @abc.abstractmethod
    def evaluate_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`evaluate` for a float array of times (N,) [s]."""

    def __call__(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Reference at one instant ``t`` [s]: r, ṙ, r̈, each shape (n,)."""
        r, rd, rdd = self.evaluate(np.array([float(t)]))
        return r[0], rd[0], rdd[0]

    def sample_times(self, dt: float) -> np.ndarray:
        """Times 0, dt, 2 dt, … ≤ ``duration`` (the end included when it falls on the grid).

        Args:
            dt: Sampling step [s], > 0.

        Returns:
            Times [s], shape (N,).
        """
        if not (math.isfinite(dt) and dt > 0.0):
            raise TrajectoryError(f"sampling step dt must be a positive time [s], got {dt}")
        count = math.floor(self.duration / dt + 1e-9) + 1
        return np.arange(count) * dt

    def sample(self, dt: float) -> tuple[np.ndarray, np.ndarray]:
        """Positions on a uniform grid over [0, duration].

        Args:
            dt: Sampling step [s], > 0.

        Returns:
            t: Times [s], shape (N,).
            r: Positions, shape (N, n) [m or rad].
        """
        t = self.sample_times(dt)
        return t, self.evaluate(t)[0]


def periodic_mismatch(q: np.ndarray) -> int | None:
    """The first column of samples (N, n) that does not close up, or None.

    A column closes up when its last sample is within :data:`PERIODIC_TOLERANCE` of its
    first.
    """
    gap = np.abs(q[-1] - q[0])
    if np.any(gap > PERIODIC_TOLERANCE):
        return int(np.argmax(gap > PERIODIC_TOLERANCE))
    return None


def _check_names(joint_names: Sequence[str], n: int) -> list[str]:
    names = [str(name) for name in joint_names]
    if len(names) != n:
        raise TrajectoryError(f"{len(names)} joint names {names} for {n} joint columns")
    if len(set(names)) != len(names):
        raise TrajectoryError(f"duplicate joint names in {names}")
    if TIME_COLUMN in names:
        raise TrajectoryError(f"{TIME_COLUMN!r} is the time column and cannot name a joint")
    return names


class SplineTrajectory(Trajectory):
    """Cubic spline through samples of the joint positions.

    Outside the sampled interval a non-periodic spline holds its end points: for t < 0 it
    returns the first sample and for t > duration the last one, with zero velocity and
    acceleration. The velocity therefore jumps at the ends unless the samples start and
    end at rest. A periodic spline repeats with period ``duration`` and is C2 everywhere.
    """

    def __init__(
        self,
        spline: CubicSpline,
        joint_names: Sequence[str],
        periodic: bool,
        duration: float | None = None,
    ) -> None:
        """Wrap a fitted spline (use :meth:`from_samples` to build one from data).

        Args:
            spline: Vector-valued spline over [0, T], y shape (N, n).
            joint_names: Names of the n joints.
            periodic: Whether ``spline`` was fitted with periodic boundary conditions.
            duration: Run length [s]; defaults to T. Only a periodic spline may be run
                longer than T (it repeats).
        """
        self._spline = spline
        self._d1 = spline.derivative(1)
        self._d2 = spline.derivative(2)
        self.period = float(spline.x[-1] - spline.x[0])
        self.joint_names = _check_names(joint_names, spline.c.shape[-1])
        self.periodic = bool(periodic)
        self.duration = self.period if duration is None else float(duration)
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise TrajectoryError(f"duration must be a positive number of seconds, got {duration}")
        self._start = spline(spline.x[0])
        self._end = spline(spline.x[-1])

    @classmethod
    def from_samples(
        cls,
        t: np.ndarray,
        q: np.ndarray,
        joint_names: Sequence[str],
        periodic: bool = False,
        duration: float | None = None,
    ) -> SplineTrajectory:
        """Interpolate samples with a cubic spline.

        Args:
            t: Sample times [s], shape (N,), strictly increasing, N ≥ 4. They are taken
                relative to ``t[0]``.
            q: Joint positions, shape (N, n) [m or rad].
            joint_names: Names of the n joints.
            periodic: Periodic boundary conditions (C2 across the period, period
                t[-1] − t[0]); then ``q[-1]`` must equal ``q[0]`` within
                :data:`PERIODIC_TOLERANCE`. Otherwise not-a-knot ends, held outside.
            duration: Run length [s]; defaults to t[-1] − t[0].

        Raises:
            TrajectoryError: On wrong shapes, too few samples, non-finite values,
                non-increasing times, or an open periodic sample set.
        """
        t = np.asarray(t, dtype=float)
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[:, None]
        if t.ndim != 1 or q.ndim != 2 or q.shape[0] != t.shape[0]:
            raise TrajectoryError(
                f"samples must be t of shape (N,) and q of shape (N, n), "
                f"got {t.shape} and {q.shape}"
            )
        if t.shape[0] < MIN_SAMPLES:
            raise TrajectoryError(
                f"{t.shape[0]} samples, a cubic spline needs at least {MIN_SAMPLES}"
            )
        names = _check_names(joint_names, q.shape[1])
        bad = np.argwhere(~np.isfinite(np.column_stack([t, q])))
        if bad.size:
            row, col = bad[0]
            what = TIME_COLUMN if col == 0 else names[col - 1]
            raise TrajectoryError(f"non-finite sample at row {row + 1}, column {what!r}")
        steps = np.diff(t)
        if np.any(steps <= 0.0):
            row = int(np.argmax(steps <= 0.0)) + 2
            raise TrajectoryError(
                f"sample times must be strictly increasing; row {row} has t = {t[row - 1]} s "
                f"after {t[row - 2]} s"
            )
        if periodic:
            col = periodic_mismatch(q)
            if col is not None:
                raise TrajectoryError(
                    f"periodic samples must end where they start; row {t.shape[0]}, column "
                    f"{names[col]!r} is {float(q[-1, col])!r}, first row {float(q[0, col])!r} "
                    f"(tolerance {PERIODIC_TOLERANCE})"
                )
            q = q.copy()
            q[-1] = q[0]
        spline = CubicSpline(t - t[0], q, axis=0, bc_type="periodic" if periodic else "not-a-knot")
        return cls(spline, names, periodic, duration)

    def evaluate_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The spline and its derivatives at t (N,) (see the class docstring outside [0, T])."""
        if self.periodic:
            s = np.mod(t, self.period)
            return self._spline(s), self._d1(s), self._d2(s)
        s = np.clip(t, 0.0, self.period)
        r, rd, rdd = self._spline(s), self._d1(s), self._d2(s)
        outside = (t < 0.0) | (t > self.period)
        rd[outside] = 0.0
        rdd[outside] = 0.0
        return r, rd, rdd


class FourierTrajectory(Trajectory):
    """Truncated Fourier series per joint, periodic, with analytic derivatives.

    For joint j with K harmonics and ω = 2π / period,

        r_j(t) = a_j0 + Σ_k (a_jk cos kωt + b_jk sin kωt),   k = 1 … K,

    and ṙ, r̈ are the term-by-term derivatives. The series is defined for every t; a run
    covers [0, duration].
    """

    def __init__(
        self,
        period: float,
        coefficients: np.ndarray,
        joint_names: Sequence[str],
        duration: float | None = None,
    ) -> None:
        """Build the series from its coefficients.

        Args:
            period: Period of the series [s], > 0.
            coefficients: Shape (n, 2K + 1), each row [a_0, a_1 … a_K, b_1 … b_K] in the
                joint's unit (m or rad).
            joint_names: Names of the n joints.
            duration: Run length [s]; defaults to one period.

        Raises:
            TrajectoryError: On a non-positive period or duration, a wrong coefficient
                shape or non-finite coefficients.
        """
        if not (math.isfinite(period) and period > 0.0):
            raise TrajectoryError(f"period must be a positive number of seconds, got {period}")
        c = np.atleast_2d(np.asarray(coefficients, dtype=float))
        if c.ndim != 2 or c.shape[1] % 2 != 1:
            raise TrajectoryError(f"coefficients must have shape (n, 2K + 1), got {c.shape}")
        if not np.all(np.isfinite(c)):
            raise TrajectoryError("coefficients contain NaN or Inf")
        self.period = float(period)
        self.coefficients = c
        self.harmonics = (c.shape[1] - 1) // 2
        self.joint_names = _check_names(joint_names, c.shape[0])
        self.periodic = True
        self.duration = self.period if duration is None else float(duration)
        if not (math.isfinite(self.duration) and self.duration > 0.0):
            raise TrajectoryError(f"duration must be a positive number of seconds, got {duration}")

    @classmethod
    def fit(
        cls,
        q: np.ndarray,
        period: float,
        harmonics: int,
        joint_names: Sequence[str],
        duration: float | None = None,
    ) -> FourierTrajectory:
        """Least-squares series through uniform samples of one period.

        Args:
            q: Positions at t = i · period / N, i = 0 … N − 1 (the endpoint excluded),
                shape (N, n), N > 2 · harmonics.
            period: Period [s].
            harmonics: Number of harmonics K ≥ 0.
            joint_names: Names of the n joints.
            duration: Run length [s]; defaults to one period.
        """
        q = np.asarray(q, dtype=float)
        if q.ndim == 1:
            q = q[:, None]
        N = q.shape[0]
        if harmonics < 0 or N <= 2 * harmonics:
            raise TrajectoryError(f"{N} samples cannot determine {harmonics} harmonics")
        spectrum = np.fft.rfft(q, axis=0) / N  # (N // 2 + 1, n)
        K = harmonics
        a0 = spectrum[0].real
        a = 2.0 * spectrum[1 : K + 1].real  # (K, n)
        b = -2.0 * spectrum[1 : K + 1].imag
        if 2 * K == N:  # Nyquist term is not doubled
            a[-1] /= 2.0
            b[-1] = 0.0
        coefficients = np.column_stack([a0, a.T, b.T])
        return cls(period, coefficients, joint_names, duration)

    def evaluate_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The Fourier series and its derivatives at t (N,) [s]."""
        K = self.harmonics
        a0 = self.coefficients[:, 0]
        a = self.coefficients[:, 1 : K + 1]  # (n, K)
        b = self.coefficients[:, K + 1 :]
        kw = 2.0 * np.pi / self.period * np.arange(1, K + 1)  # (K,) [rad/s]
        phase = np.outer(t, kw)  # (N, K)
        cos, sin = np.cos(phase), np.sin(phase)
        r = a0 + cos @ a.T + sin @ b.T
        rd = (-sin * kw) @ a.T + (cos * kw) @ b.T
        rdd = (-cos * kw**2) @ a.T + (-sin * kw**2) @ b.T
        return r, rd, rdd


class BlendedTrajectory(Trajectory):
    """A trajectory that starts at a given state and joins ``base`` after ``blend_time``.

    With Δq = q0 − r_b(0), Δv = v0 − ṙ_b(0) and the quintic smooth step
    w(s) = 1 − 10s³ + 15s⁴ − 6s⁵, s = t / blend_time (w = 0 after the blend),

        r(t) = r_b(t) + w(t) (Δq + Δv t),

    so r(0) = q0, ṙ(0) = v0, and r, ṙ, r̈ join the base trajectory continuously at
    t = blend_time; derivatives are analytic.

    Args:
        base: The trajectory to join.
        q0: Start position, shape (n,) [m or rad].
        v0: Start velocity, shape (n,).
        blend_time: Length of the blend [s], > 0.
    """

    def __init__(self, base: Trajectory, q0: np.ndarray, v0: np.ndarray, blend_time: float):
        if not (math.isfinite(blend_time) and blend_time > 0.0):
            raise TrajectoryError(
                f"blend time must be a positive number of seconds, got {blend_time}"
            )
        q0 = np.asarray(q0, dtype=float)
        v0 = np.asarray(v0, dtype=float)
        if q0.shape != (base.n,) or v0.shape != (base.n,):
            raise TrajectoryError(
                f"blend start state must have {base.n} positions and velocities, "
                f"got {q0.shape} and {v0.shape}"
            )
        r0, rd0, _ = base(0.0)
        self.base = base
        self.blend_time = float(blend_time)
        self.delta_q = q0 - r0
        self.delta_v = v0 - rd0
        self.joint_names = list(base.joint_names)
        self.duration = base.duration
        self.periodic = False

    def evaluate_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The base reference plus the blend at t (N,) [s]."""
        r, rd, rdd = self.base.evaluate(t)
        T = self.blend_time
        s = np.clip(t / T, 0.0, 1.0)[:, None]
        w = 1.0 - 10.0 * s**3 + 15.0 * s**4 - 6.0 * s**5
        dw = (-30.0 * s**2 + 60.0 * s**3 - 30.0 * s**4) / T
        ddw = (-60.0 * s + 180.0 * s**2 - 120.0 * s**3) / T**2
        g = self.delta_q + np.outer(t, self.delta_v)  # (N, n)
        return (
            r + w * g,
            rd + dw * g + w * self.delta_v,
            rdd + ddw * g + 2.0 * dw * self.delta_v,
        )


#: Each side of a heel strike over which a stride-timed reference's pace blends [s].
PACE_BLEND = 0.1


def _bump(u: np.ndarray) -> np.ndarray:
    """h(u) = u (1 − u)² (a cubic Hermite basis: h(0) = h(1) = h'(1) = 0, h'(0) = 1)."""
    return u**3 - 2.0 * u**2 + u


def _bump_slope(u: np.ndarray) -> np.ndarray:
    """h'(u) = 3u² − 4u + 1."""
    return 3.0 * u**2 - 4.0 * u + 1.0


class StrideTimedTrajectory(Trajectory):
    """A periodic trajectory walked with strides of given lengths: one cycle per stride.

    Stride k lasts T_k (``durations``) and covers one period T of ``base``; its pace is
    P_k = T / T_k. With the stride starts t_0 = 0, t_{k+1} = t_k + T_k and the stride
    phase s = (t − t_k) / T_k ∈ [0, 1), the base is read at φ(s) T,

        r = r_b(φ T),  ṙ = ṙ_b(φ T) T φ' / T_k,
        r̈ = r̈_b(φ T) (T φ' / T_k)² + ṙ_b(φ T) T φ'' / T_k².

    At a heel strike the pace is the blend of the two strides', m_k = (P_{k−1} + P_k) / 2
    (m_0 = P_0, m_K = P_{K−1}), and it reaches the stride's own P_k ``blend`` seconds
    later (and leaves it as long before the next strike): with ε = blend / T_k,

        φ(s) = s + ε [(a_k − 1) h(s / ε) − (b_k − 1) h((1 − s) / ε)],  h(u) = u (1 − u)²

    (h taken as 0 for u > 1), a_k = m_k / P_k, b_k = m_{k+1} / P_k: φ(0) = 0, φ(1) = 1,
    φ'(0) = a_k, φ'(1) = b_k. So r and ṙ are continuous at every strike and r̈ bounded; the
    pace is P_k, and φ = s, between the blends. Every stride is the base cycle starting at
    its phase zero exactly at t_k; with equal strides a = b = 1 and φ(s) = s exactly (the
    base, time-scaled). Before t_0 and after the last stride the first and last paces
    continue.

    Args:
        base: A periodic trajectory (its ``period`` is the nominal stride T).
        durations: Stride lengths T_k [s], shape (K,), each > 0.
        blend: Time each side of a strike over which the pace changes [s], in
            (0, min T_k / 2].

    Attributes:
        period: The base's period T [s] (the nominal stride).
        stride_starts: t_0 … t_K [s], shape (K + 1,).
        durations: T_0 … T_{K−1} [s], shape (K,).
        blend: The pace blend [s].
        start_slopes: a_k, shape (K,): φ'(0) of each stride.
        end_slopes: b_k, shape (K,): φ'(1) of each stride.

    Raises:
        TrajectoryError: On a non-periodic base, no or non-positive durations, a blend
            outside (0, min T_k / 2], or consecutive strides so different (one ≥ 5× the
            other) that some a_k or b_k is outside (0, 3), where φ is not sure to rise.
    """

    def __init__(self, base: Trajectory, durations, blend: float = PACE_BLEND) -> None:
        if not getattr(base, "periodic", False):
            raise TrajectoryError("stride times need a periodic base trajectory (one cycle)")
        durations = np.asarray(durations, dtype=float)
        if (
            durations.ndim != 1
            or durations.size < 1
            or not np.all(np.isfinite(durations) & (durations > 0.0))
        ):
            raise TrajectoryError("stride durations must be one or more positive times [s]")
        if not (math.isfinite(blend) and 0.0 < blend <= durations.min() / 2.0):
            raise TrajectoryError(
                f"pace blend must be in (0, {durations.min() / 2.0:g}] s (half the shortest "
                f"stride), got {blend!r}"
            )
        self.base = base
        self.period = float(base.period)
        self.durations = durations
        self.blend = float(blend)
        self.stride_starts = np.concatenate([[0.0], np.cumsum(durations)])
        self.joint_names = list(base.joint_names)
        self.duration = float(self.stride_starts[-1])
        self.periodic = False
        pace = self.period / durations
        blend = np.concatenate([pace[:1], (pace[:-1] + pace[1:]) / 2.0, pace[-1:]])
        self.start_slopes = blend[:-1] / pace
        self.end_slopes = blend[1:] / pace
        slopes = np.concatenate([self.start_slopes, self.end_slopes])
        if not np.all((slopes > 0.0) & (slopes < 3.0)):
            k = int(np.argmax(~((slopes > 0.0) & (slopes < 3.0)))) % durations.size
            raise TrajectoryError(
                f"stride {k} ({durations[k]:g} s) differs from a neighbour by a factor of 5 or "
                "more; the smooth pace needs each stride within 5× of the next "
                f"(pace slopes must be in (0, 3), got {self.start_slopes[k]:g}, "
                f"{self.end_slopes[k]:g})"
            )

    def stride_phase(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Stride index k (clamped to the strides) and phase s = (t − t_k) / T_k, (N,) each."""
        t = np.asarray(t, dtype=float)
        k = np.searchsorted(self.stride_starts, t, side="right") - 1
        k = np.clip(k, 0, self.durations.size - 1)
        return k, (t - self.stride_starts[k]) / self.durations[k]

    def cycle_phase(self, t: np.ndarray) -> np.ndarray:
        """The base's phase φ at ``t`` (the base is read at φ T), shape (N,) [-]."""
        return self._hermite(*self.stride_phase(t))[0]

    def _hermite(self, k: np.ndarray, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """φ(s), φ'(s), φ''(s) of strides k; outside [0, 1] slope 1 (a_0 = b_{K−1} = 1)."""
        a, b = self.start_slopes[k] - 1.0, self.end_slopes[k] - 1.0
        width = self.blend / self.durations[k]  # ε, the blend as a fraction of the stride
        head = np.clip(s / width, 0.0, 1.0)  # u over the stride's first ε
        tail = np.clip((1.0 - s) / width, 0.0, 1.0)  # and its last ε, backwards
        # h(u) = u (1 − u)²: h(0) = h(1) = h'(1) = 0, h'(0) = 1
        phi = s + width * (a * _bump(head) - b * _bump(tail))
        slope = 1.0 + a * _bump_slope(head) + b * _bump_slope(tail)
        bend = a * np.where((s >= 0.0) & (s < width), 6.0 * head - 4.0, 0.0)
        bend = bend - b * np.where((s > 1.0 - width) & (s <= 1.0), 6.0 * tail - 4.0, 0.0)
        return phi, slope, bend / width

    def evaluate_times(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The base at φ T, its derivatives by the chain rule (class docstring)."""
        k, s = self.stride_phase(t)
        phi, slope, bend = self._hermite(k, s)
        T, length = self.period, self.durations[k]
        r, rd, rdd = self.base.evaluate(phi * T)
        rate = (T * slope / length)[:, None]
        accel = (T * bend / length**2)[:, None]
        return r, rd * rate, rdd * rate**2 + rd * accel


# ------------------------------------------------------------------------- CSV files
def _read_rows(path: str) -> tuple[list[str], list[tuple[int, list[str]]]]:
    """Header and (line number, cells) of every non-blank row of a CSV file."""
    try:
        with open(path, newline="", encoding="utf-8") as stream:
            rows = list(_numbered(csv.reader(stream)))
    except FileNotFoundError as exc:
        raise TrajectoryError(f"{path}: reference CSV file not found") from exc
    except (OSError, UnicodeDecodeError, csv.Error) as exc:
        raise TrajectoryError(f"{path}: cannot read reference CSV: {exc}") from exc
    rows = [(line, row) for line, row in rows if any(cell.strip() for cell in row)]
    if not rows:
        raise TrajectoryError(f"{path}: empty file; expected a header row and data rows")
    header = [cell.strip() for cell in rows[0][1]]
    return header, rows[1:]


def _numbered(reader):
    """Pairs (line number, cells) of a ``csv.reader``."""
    for row in reader:
        yield reader.line_num, row


def load_csv(
    path: str | os.PathLike,
    joint_names: Sequence[str],
    periodic: bool = False,
    duration: float | None = None,
) -> SplineTrajectory:
    """Read a reference CSV file (format in the module docstring) into a spline.

    Args:
        path: CSV file with columns ``t`` and one per joint.
        joint_names: The joints expected, in the order the trajectory's columns take.
        periodic: Fit a periodic spline (the last row must repeat the first).
        duration: Run length [s]; defaults to the time span of the file.

    Returns:
        A :class:`SplineTrajectory` over the file's samples.

    Raises:
        TrajectoryError: On a missing or unreadable file, an empty file, missing or
            unexpected columns, fewer than 4 data rows, a non-numeric, NaN or Inf cell,
            non-increasing times, or a periodic file whose last row differs from its
            first. The one-line message names the file and the data row (1-based,
            header excluded) and column.
    """
    path = os.fspath(path)
    names = [str(name) for name in joint_names]
    expected = [TIME_COLUMN, *names]
    header, rows = _read_rows(path)
    duplicated = sorted({c for c in header if header.count(c) > 1})
    if duplicated:
        raise TrajectoryError(f"{path}: duplicate column(s) {duplicated} in the header")
    missing = [c for c in expected if c not in header]
    if missing:
        raise TrajectoryError(
            f"{path}: missing column(s) {missing}; expected columns {expected} "
            f"(t in s, joints as named in the URDF)"
        )
    extra = [c for c in header if c not in expected]
    if extra:
        raise TrajectoryError(
            f"{path}: unexpected column(s) {extra}; expected exactly the columns {expected}"
        )
    if len(rows) < MIN_SAMPLES:
        raise TrajectoryError(
            f"{path}: {len(rows)} data row(s); a cubic spline needs at least {MIN_SAMPLES}"
        )
    order = [header.index(c) for c in expected]
    data = np.empty((len(rows), len(expected)))
    for i, (line, cells) in enumerate(rows):
        where = f"{path}: row {i + 1} (line {line})"
        if len(cells) != len(header):
            raise TrajectoryError(f"{where}: {len(cells)} cells, the header has {len(header)}")
        for j, k in enumerate(order):
            cell = cells[k].strip()
            try:
                value = float(cell)
            except ValueError:
                raise TrajectoryError(
                    f"{where}, column {expected[j]!r}: non-numeric value {cell!r}"
                ) from None
            if not math.isfinite(value):
                raise TrajectoryError(f"{where}, column {expected[j]!r}: non-finite value {cell!r}")
            data[i, j] = value
    t = data[:, 0]
    steps = np.diff(t)
    if np.any(steps <= 0.0):
        i = int(np.argmax(steps <= 0.0)) + 1  # 0-based index of the offending row
        kind = "repeats" if steps[i - 1] == 0.0 else "is before"
        raise TrajectoryError(
            f"{path}: row {i + 1} (line {rows[i][0]}), column {TIME_COLUMN!r}: time "
            f"{float(t[i])!r} s {kind} the previous row's {float(t[i - 1])!r} s; "
            f"times must be strictly increasing"
        )
    if periodic:
        j = periodic_mismatch(data[:, 1:])
        if j is not None:
            raise TrajectoryError(
                f"{path}: row {len(rows)} (line {rows[-1][0]}), column {names[j]!r}: a periodic "
                f"reference must end where it starts, got {float(data[-1, j + 1])!r} vs "
                f"{float(data[0, j + 1])!r} in row 1"
            )
    try:
        return SplineTrajectory.from_samples(t, data[:, 1:], names, periodic, duration)
    except TrajectoryError as exc:
        raise TrajectoryError(f"{path}: {exc}") from exc


def write_csv(path: str | os.PathLike, trajectory: Trajectory, dt: float) -> None:
    """Write a trajectory's positions sampled every ``dt`` over [0, duration].

    Args:
        path: Output CSV file (overwritten); columns ``t`` and ``trajectory.joint_names``.
        trajectory: The reference to sample.
        dt: Sampling step [s].
    """
    t, r = trajectory.sample(dt)
    with open(os.fspath(path), "w", newline="", encoding="utf-8") as stream:
        writer = csv.writer(stream, lineterminator="\n")
        writer.writerow([TIME_COLUMN, *trajectory.joint_names])
        for ti, ri in zip(t, r, strict=True):
            writer.writerow([f"{ti:.6f}", *(f"{x:.12g}" for x in ri)])


def check_duration(trajectory: Trajectory, duration: float, source: str) -> None:
    """Refuse a run longer than a non-periodic trajectory (it would hold the last sample).

    Args:
        trajectory: The reference.
        duration: Requested run length [s].
        source: How to name the reference in the message (its file name).

    Raises:
        TrajectoryError: Naming both durations and the ``--periodic`` remedy.
    """
    if not trajectory.periodic and duration > trajectory.duration + 1e-9:
        raise TrajectoryError(
            f"{source}: the run ({duration:g} s) is longer than the reference "
            f"({trajectory.duration:g} s); shorten --duration, or give a periodic reference "
            "(--periodic) to repeat it"
        )
