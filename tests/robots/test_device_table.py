"""robots.prosthesis.device_table: a row runs end to end and reports what it measured."""

from __future__ import annotations

import numpy as np

from robots.prosthesis.device_table import Case, run_case, table


def test_a_device_row_runs_and_its_estimator_error_is_measured_against_the_truth():
    """An EKF row with device-aware gains completes unsaturated, with finite metrics.

    Its estimator error is measured against the plant's truth: nonzero (an estimate)
    and small, and the table renders the row.
    """
    row = run_case(Case("ekf", "device", iterations=1))
    assert row["completed"], row["reason"]
    assert np.all(np.isfinite(row["rmse"])) and max(row["saturation"]) == 0.0
    eq, ev = np.asarray(row["estimator_rmse_q"]), np.asarray(row["estimator_rmse_v"])
    assert np.all(eq > 0.0) and np.all(eq < 1e-3)  # below a milliradian / millimetre
    assert np.all(ev > 0.0) and np.all(ev < 0.5)
    assert row["tick_median_us"] > 0.0
    assert "| EKF | device | nominal | designed | none | yes |" in table([row])


def test_table2_gains_on_the_device_are_reported_as_diverged_not_raised():
    """Table 2's gains diverge on the OSL device (README); the row says so instead of failing."""
    row = run_case(Case("ideal", "table2", iterations=1))
    assert not row["completed"] and "diverged" in row["reason"]
