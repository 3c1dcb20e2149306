"""Tracking and effort metrics of equation (29), computed on a simulation result.

RMSE_i = sqrt((1/T) ∫ (x_i − r_i)² dt) and RMSU_j = sqrt((1/T) ∫ u_j² dt), integrated
by the trapezoidal rule on the recorded grid. RMSU is given for the total command
sent to the actuators (``rmsu``, after saturation, including u_add = G + R + T_e and
the learned feedforward) and for the error-driven feedback part alone
(``rmsu_feedback``: PD-SDRE/SDRE/LQR/PD feedback plus the sliding-mode term).
"""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np
from scipy.integrate import trapezoid

from rbc.simulation import SimulationResult


def rms(t: np.ndarray, x: np.ndarray) -> np.ndarray:
    """sqrt((1/T) ∫ x² dt) per column by the trapezoidal rule; x shape (N, k) → (k,)."""
    T = t[-1] - t[0]
    return np.sqrt(trapezoid(x**2, t, axis=0) / T)


@dataclass(frozen=True)
class TrackingMetrics:
    """Metrics of one run. Per-joint values are lists of length n (JSON-ready).

    Attributes:
        rmse: RMSE_i of positions [m or rad].
        rmse1_normalized: RMSE_1 / normalisation (Table 3 divides the hip's by 0.02 m).
        rmsu: RMS of the total saturated command [N or N m].
        rmsu_feedback: RMS of the feedback + sliding-mode part [N or N m].
        rmsu_parts: RMS of each recorded command part by name.
        saturation_fraction: Fraction of the run each actuator spent saturated.
        peak_grf: Largest vertical contact force [N] (0 without contact).
        peak_horizontal_grf: Largest horizontal contact force magnitude [N].
        recoveries: Riccati solves that needed a fallback.
        duration: Length of the run [s].
    """

    rmse: list[float]
    rmse1_normalized: float
    rmsu: list[float]
    rmsu_feedback: list[float]
    rmsu_parts: dict[str, list[float]]
    saturation_fraction: list[float]
    peak_grf: float
    peak_horizontal_grf: float
    recoveries: int
    duration: float

    def as_dict(self) -> dict:
        """The metrics as a plain JSON-serialisable dict."""
        return asdict(self)


def compute_metrics(result: SimulationResult, normalisation: float = 1.0) -> TrackingMetrics:
    """Metrics of equation (29) and the extras listed in :class:`TrackingMetrics`.

    Args:
        result: A closed-loop run.
        normalisation: Divides RMSE_1 for ``rmse1_normalized`` [same unit as q1].
    """
    t = result.t
    rmse = rms(t, result.error)
    feedback = result.parts["feedback"] + result.parts["robust"]
    saturated = np.abs(result.unsaturated) > result.effort_limit
    horizontal = np.linalg.norm(result.contact_force[:, :2], axis=1)
    return TrackingMetrics(
        rmse=rmse.tolist(),
        rmse1_normalized=float(rmse[0] / normalisation),
        rmsu=rms(t, result.u).tolist(),
        rmsu_feedback=rms(t, feedback).tolist(),
        rmsu_parts={k: rms(t, v).tolist() for k, v in result.parts.items()},
        saturation_fraction=saturated.mean(axis=0).tolist(),
        peak_grf=float(result.contact_force[:, 2].max(initial=0.0)),
        peak_horizontal_grf=float(horizontal.max(initial=0.0)),
        recoveries=int(result.recoveries),
        duration=float(t[-1] - t[0]),
    )
