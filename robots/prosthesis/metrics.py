"""The leg's metrics as flat records: one float per joint metric, keys and labels in one place.

The sweep, the robustness study and Table 3 report the same :data:`METRICS` of a trial's
:class:`rbc.metrics.TrackingMetrics` (RMSU_fb: the feedback + SMC part of the command).
"""

from __future__ import annotations

from operator import attrgetter

from app.output import CsvColumn
from rbc.metrics import TrackingMetrics

#: Metrics of the leg's tables, with their labels and units.
METRICS = {
    "rmse1_normalized": "RMSE1 / 0.02 m",
    "rmse2": "RMSE2 [rad]",
    "rmse3": "RMSE3 [rad]",
    "rmsu1_feedback": "RMSU1 fb [N]",
    "rmsu2_feedback": "RMSU2 fb [N m]",
    "rmsu3_feedback": "RMSU3 fb [N m]",
    "rmsu1": "RMSU1 total [N]",
    "rmsu2": "RMSU2 total [N m]",
    "rmsu3": "RMSU3 total [N m]",
    "peak_grf": "peak GRF [N]",
}


def flat_metrics(m: TrackingMetrics) -> dict[str, float]:
    """The :data:`METRICS` of one trial of the leg, as floats, in :data:`METRICS` order."""
    out = {
        "rmse1_normalized": m.rmse1_normalized,
        "rmse2": m.rmse[1],
        "rmse3": m.rmse[2],
        "peak_grf": m.peak_grf,
    }
    for j in range(3):
        out[f"rmsu{j + 1}_feedback"] = m.rmsu_feedback[j]
        out[f"rmsu{j + 1}"] = m.rmsu[j]
    return {k: float(out[k]) for k in METRICS}


def fmt(x: float) -> str:
    """A table cell of a metric: four significant digits."""
    return f"{x:.4g}"


#: The last columns of the robustness and Table 3 CSVs: a row's largest saturated fraction
#: of the command (``saturation``, 0–1) and its Riccati recoveries (``recoveries``).
OUTCOME_COLUMNS = (
    CsvColumn("max_saturation", attrgetter("saturation")),
    CsvColumn("recoveries", attrgetter("recoveries")),
)
