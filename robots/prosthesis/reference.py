"""Default walking reference of the prosthesis, consistent with the treadmill belt.

The paper's gait data are not public. This module designs a stride from typical
treadmill-walking curves and, crucially, chooses the hip slide q1 *together with* the
angles, so that the spring belt of equation (2) (depth S_z = 0.905 m, k_b = 37 kN/m)
carries about one body weight in stance and the foot clears it in swing. A reference
built from angle curves alone puts a near-vertical leg (l2 + l3 = 0.952 m) 4.7 cm into
the belt, 1.7 kN of spring force, beyond the 1200 N hip limit.

Design (paper coordinates: q1 hip slide positive downward [m], q2 = π/2 − thigh angle
from the vertical [rad], q3 knee flexion [rad]; phase φ = t / 1.2 s, heel strike at 0):

1. Thigh angle and knee flexion are periodic cubic splines through the knots
   :data:`THIGH_KNOTS` and :data:`KNEE_KNOTS` (degrees): thigh +25.2° at heel strike
   (x_initial's 1.13 rad), −9° at φ ≈ 0.56, +26.7° at φ ≈ 0.87 with a small terminal-swing
   retraction; knee 5° at heel strike, an 18° loading-response bump at φ ≈ 0.15, 4.5° at
   φ ≈ 0.45 and a 64° swing peak at φ ≈ 0.75. Compared with able-bodied data the
   push-off knee flexion is delayed slightly (22° at lift-off instead of ≈ 35°): the
   model's foot is a point at the end of the shank, without an ankle, so a flexed knee
   would lift it off the belt early or need a large hip drop.
2. A penetration profile d(φ) for stance (:data:`PENETRATION_KNOTS`): zero at heel strike
   and at lift-off (φ = 0.6), rising with finite slope (the spring force has no jump),
   with two humps of ≈ 1.95 cm and ≈ 2.0 cm and a 1.4 cm valley at mid-stance.
3. In stance, q1 = S_z + d − l2 sin q2 − l3 sin(q2 + q3) exactly (1 % steps). In swing
   q1 is free; it passes through :data:`HIP_SWING_KNOTS`, tuned (Nelder–Mead) to
   minimise the peak hip force subject to ≥ 0.8 cm clearance in the middle of swing.
   The critical instant is φ ≈ 0.88, when the extending shank passes the vertical and
   the leg is longest (≈ 0.907 m). One periodic cubic spline runs through all of it.
4. Each joint is fitted by a 12-harmonic Fourier series (exact least squares on 2400
   samples per stride), so r, ṙ, r̈ are smooth and analytic. Fit error ≤ 0.4 mm (q1),
   0.16 mrad (thigh), 1.1 mrad (knee).

Measured on the Fourier series (4 strides, :func:`rbc.feasibility.feasibility_report`
with ``PlaneContact(robot, "foot", -0.905, 37000, 0.2)`` and the URDF model, dt = 1 ms):

* vertical GRF: peaks 724 N (φ = 0.13) and 747 N (φ = 0.46), valley 523 N (φ = 0.31);
  contact from φ ≈ 0.001 to 0.599, stance fraction 59.9 %; peak penetration 2.02 cm.
* swing clearance: 12.3 cm at most (φ ≈ 0.74), 7.4 cm at φ = 0.8, ≥ 0.83 cm over the
  middle half of swing, ≥ 0.53 cm from φ = 0.65 to φ = 0.95.
* q1 from −2.99 cm to +4.60 cm (7.6 cm range; real hip height ranges ≈ 4 cm, the point
  foot without ankle and the 25° heel-strike thigh angle cost the rest); |q̇1| ≤ 0.41 m/s,
  |q̈1| ≤ 11.4 m/s². Thigh −9.0° … +26.7° from the vertical, knee 4.5° … 63.9°.
* required efforts (inverse dynamics with contact and friction), peak / RMS / limit:
  hip 757 / 420 / 1200 N (63 %; the gravity load is ≈ 505 N, the peaks at heel strike and
  just after lift-off are the hip decelerating), thigh 246 / 102 / 900 N m (27 %),
  knee 150 / 67 / 400 N m (38 %).
* q(0) = (0.0258 m, 1.1309 rad, 0.0876 rad) vs x_initial's (0.019, 1.13, 0.09):
  6.8 mm, 0.9 mrad, 2.4 mrad apart (x_initial has the foot 7 mm above the belt, the
  reference puts it on the belt at t = 0). q̇(0) = (−0.015 m/s, 0.21 rad/s, 0.57 rad/s)
  vs x_initial's (0.09, 0, 1.6): the closed loop starts with a small velocity error.

``python -m robots.prosthesis.reference`` writes one stride at 100 Hz to
``robots/prosthesis/data/reference.csv`` (columns t, hip_vertical, thigh, knee; SI
units; the last row repeats the first, so it loads with ``periodic=True``).
"""

from __future__ import annotations

import argparse
import functools
import math
from pathlib import Path

import numpy as np
from scipy.interpolate import CubicSpline

from rbc.exceptions import ParameterError
from rbc.trajectory import (
    BlendedTrajectory,
    FourierTrajectory,
    StrideTimedTrajectory,
    Trajectory,
    write_csv,
)
from robots.prosthesis.parameters import NOMINAL, X_INITIAL, ProsthesisParameters

#: Joint names of the prosthesis URDF, in configuration order.
JOINT_NAMES = ("hip_vertical", "thigh", "knee")

#: Stride period [s].
STRIDE_PERIOD = 1.2

#: Lift-off of the designed stance, as a fraction of the stride (heel strike at 0).
LIFT_OFF = 0.6

#: Harmonics of the Fourier series of every joint.
HARMONICS = 12

#: Thigh angle from the vertical, positive forward [deg], at stride phases [-].
THIGH_KNOTS = (
    (0.00, 25.2), (0.10, 22.0), (0.20, 15.5), (0.30, 8.0), (0.40, 1.0), (0.50, -6.5),
    (0.56, -9.0), (0.62, -6.0), (0.68, 2.0), (0.75, 13.5), (0.82, 23.0), (0.87, 26.5),
    (0.93, 26.0),
)  # fmt: skip

#: Knee flexion [deg] at stride phases [-].
KNEE_KNOTS = (
    (0.00, 5.0), (0.05, 10.0), (0.10, 15.5), (0.15, 18.0), (0.20, 17.0), (0.30, 11.0),
    (0.40, 5.5), (0.45, 4.5), (0.50, 6.5), (0.55, 12.0), (0.60, 22.0), (0.65, 38.0),
    (0.70, 56.0), (0.74, 63.5), (0.78, 62.0), (0.82, 52.0), (0.86, 34.0), (0.90, 17.0),
    (0.95, 7.0),
)  # fmt: skip

#: Designed foot penetration into the belt during stance [m] at stride phases [-]
#: (zero at heel strike and lift-off; the knot after lift-off only shapes the spline).
PENETRATION_KNOTS = (
    (0.00, 0.0), (0.04, 0.009), (0.08, 0.016), (0.13, 0.0195), (0.20, 0.017),
    (0.30, 0.0142), (0.40, 0.017), (0.48, 0.0200), (0.54, 0.013), (0.60, 0.0),
    (0.80, -0.05),
)  # fmt: skip

#: Hip slide q1 during swing [m] (positive downward) at stride phases [-].
HIP_SWING_KNOTS = (
    (0.68, 0.046), (0.75, 0.036), (0.82, 0.006), (0.88, -0.010), (0.94, 0.014),
)  # fmt: skip

#: Samples per stride used to design the stride and fit the series.
DESIGN_SAMPLES = 2400


def _periodic_spline(knots: tuple[tuple[float, float], ...]) -> CubicSpline:
    """Periodic cubic spline over phase [0, 1] through (phase, value) knots."""
    phase, value = np.array(knots, dtype=float).T
    return CubicSpline(np.append(phase, 1.0), np.append(value, value[0]), bc_type="periodic")


def leg_extent(
    q2: np.ndarray, q3: np.ndarray, params: ProsthesisParameters = NOMINAL
) -> np.ndarray:
    """Vertical extent l2 sin q2 + l3 sin(q2 + q3) of the leg below the hip axis [m].

    Args:
        q2: Thigh angles from the horizontal [rad], shape (N,).
        q3: Knee angles [rad], shape (N,).
        params: Leg lengths l2, l3.
    """
    return params.l2 * np.sin(q2) + params.l3 * np.sin(q2 + q3)


def design_stride(phase: np.ndarray, params: ProsthesisParameters = NOMINAL) -> np.ndarray:
    """The designed stride before its Fourier fit, at stride phases in [0, 1).

    Args:
        phase: Stride phases [-], shape (N,).
        params: Leg lengths and belt depth.

    Returns:
        Joint positions (q1 [m], q2 [rad], q3 [rad]), shape (N, 3).
    """
    thigh = _periodic_spline(THIGH_KNOTS)  # [deg] from the vertical
    knee = _periodic_spline(KNEE_KNOTS)  # [deg]

    def angles(phi: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        return np.pi / 2 - np.radians(thigh(phi)), np.radians(knee(phi))

    q2, q3 = angles(phase)
    penetration = _periodic_spline(PENETRATION_KNOTS)  # [m]
    stance = np.linspace(0.0, LIFT_OFF, round(100 * LIFT_OFF) + 1)  # 1 % steps
    q1_stance = params.S_z + penetration(stance) - leg_extent(*angles(stance), params)
    swing_phase, swing_q1 = np.array(HIP_SWING_KNOTS).T
    hip = CubicSpline(
        np.concatenate([stance, swing_phase, [1.0]]),
        np.concatenate([q1_stance, swing_q1, [q1_stance[0]]]),
        bc_type="periodic",
    )
    return np.column_stack([hip(phase), q2, q3])


@functools.lru_cache(maxsize=8)
def _coefficients(harmonics: int) -> np.ndarray:
    phase = np.arange(DESIGN_SAMPLES) / DESIGN_SAMPLES
    q = design_stride(phase)
    return FourierTrajectory.fit(q, STRIDE_PERIOD, harmonics, JOINT_NAMES).coefficients


def default_reference(strides: int = 4, harmonics: int = HARMONICS) -> FourierTrajectory:
    """The default walking reference: ``strides`` identical strides from heel strike.

    Args:
        strides: Number of strides of the run, ≥ 1 (its duration is strides × 1.2 s).
        harmonics: Harmonics of the Fourier series per joint, ≥ 1.

    Returns:
        A periodic :class:`~rbc.trajectory.FourierTrajectory` with joints
        ``hip_vertical`` [m], ``thigh`` [rad], ``knee`` [rad].

    Raises:
        ParameterError: If ``strides`` or ``harmonics`` is not a positive integer.
    """
    if int(strides) != strides or strides < 1:
        raise ParameterError(f"strides must be a positive integer, got {strides!r}")
    if int(harmonics) != harmonics or not 1 <= harmonics < DESIGN_SAMPLES // 2:
        raise ParameterError(
            f"harmonics must be an integer in [1, {DESIGN_SAMPLES // 2 - 1}], got {harmonics!r}"
        )
    return FourierTrajectory(
        STRIDE_PERIOD, _coefficients(int(harmonics)), JOINT_NAMES, int(strides) * STRIDE_PERIOD
    )


#: The shipped CSV: one stride of the default reference at 100 Hz.
CSV_PATH = Path(__file__).resolve().parent / "data" / "reference.csv"


#: Default length of the blend from x_initial into the gait [s] (the run's ``--blend``).
BLEND_TIME = 0.2


def blended_reference(strides: int = 4, blend: float = BLEND_TIME) -> BlendedTrajectory:
    """The default gait started at the paper's x_initial (position and velocity).

    Args:
        strides: Strides of :func:`default_reference`.
        blend: Length of the quintic blend from x_initial into the gait [s], > 0.
    """
    return BlendedTrajectory(default_reference(strides), X_INITIAL[:3], X_INITIAL[3:], blend)


#: Golden-ratio step of the fixed stride-time pattern (:func:`stride_times`).
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def stride_times(strides: int, period: float, variation: float) -> np.ndarray:
    """The fixed stride-time sequence T_k = T (1 + a sin(2π k g)), g = (√5 − 1) / 2.

    Stride 0 lasts T; the others spread over T (1 ± a) without repeating (the golden-ratio
    step), the next stride up to 2 a longer or shorter than the last — the stride-to-stride
    variation of real walking, the same sequence every run.

    Args:
        strides: Number of strides K ≥ 1.
        period: Nominal stride T [s], > 0.
        variation: Amplitude a ∈ [0, 0.5) [-] (0.03: ±3 %).

    Returns:
        T_0 … T_{K−1} [s], shape (K,).
    """
    if int(strides) != strides or strides < 1:
        raise ParameterError(f"strides must be a positive integer, got {strides!r}")
    if not (math.isfinite(variation) and 0.0 <= variation < 0.5):
        raise ParameterError(f"stride variation must be in [0, 0.5), got {variation}")
    k = np.arange(int(strides))
    return period * (1.0 + variation * np.sin(2.0 * np.pi * k * _GOLDEN))


def stride_timed(gait: Trajectory, variation: float, strides: int | None = None) -> Trajectory:
    """``gait`` (periodic) walked with the stride times of :func:`stride_times`.

    Args:
        gait: One periodic cycle (its period is the nominal stride).
        variation: Amplitude a [-]; 0 returns ``gait`` unchanged.
        strides: Strides K; default the gait's duration in periods.
    """
    if variation == 0.0:
        return gait
    if not getattr(gait, "periodic", False):
        raise ParameterError("stride variation needs a periodic gait (a CSV needs --periodic)")
    K = strides or max(1, round(gait.duration / gait.period))
    return StrideTimedTrajectory(gait, stride_times(K, gait.period, variation))


def main(argv: list[str] | None = None) -> None:
    """Write one stride of the default reference, sampled at 100 Hz, to a CSV file."""
    parser = argparse.ArgumentParser(description=main.__doc__)
    parser.add_argument("path", nargs="?", default=str(CSV_PATH), help="output CSV file")
    parser.add_argument("--dt", type=float, default=0.01, help="sampling step [s]")
    args = parser.parse_args(argv)
    write_csv(args.path, default_reference(strides=1), args.dt)
    print(f"wrote {args.path}")


if __name__ == "__main__":
    main()
