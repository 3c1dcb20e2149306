"""The paper's nominal experiment in closed loop (section 4.1), on short runs."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from app.trials import CONTROL_PERIOD
from robots.prosthesis.experiment import nominal_experiment
from robots.prosthesis.reference import blended_reference


@pytest.fixture(scope="module")
def reference():
    return blended_reference()


@pytest.fixture(scope="module")
def learning_run(reference):
    return nominal_experiment(reference, 2.4, 4, progress=False)


def test_nominal_tracking_meets_the_bounds(learning_run):
    """Thigh and knee RMSE < 0.01 rad and RMSE1 / 0.02 m < 0.05 in every iteration."""
    for trial in learning_run.trials:
        m = trial.metrics
        assert m.rmse[1] < 0.01 and m.rmse[2] < 0.01
        assert m.rmse1_normalized < 0.05
        assert max(m.saturation_fraction) == 0.0


def test_ilc_learning_curve_falls_geometrically(learning_run):
    """Each ILC iteration cuts every RMSE and the feedback RMSU to below half of the last.

    With rule (27) as printed, H^i → D_d like (1 − α)^i = 0.3^i, and u_add + D_d is the
    nominal inverse dynamics of the reference, so the error left for the feedback falls
    by about 0.3 per iteration.
    """
    curve = [tr.metrics for tr in learning_run.trials]
    for before, after in itertools.pairwise(curve):
        assert np.all(np.array(after.rmse) < 0.5 * np.array(before.rmse))
        assert np.all(np.array(after.rmsu_feedback) < 0.5 * np.array(before.rmsu_feedback))


def test_halving_the_control_period_changes_rmse_by_under_5_percent(reference):
    """1 kHz vs 2 kHz sampling, and vs the controller inside the integrator: < 5 % apart."""
    runs = {
        "1 kHz": nominal_experiment(reference, 1.2, 1, progress=False),
        "2 kHz": nominal_experiment(
            reference, 1.2, 1, progress=False, control_period=CONTROL_PERIOD / 2
        ),
        "continuous": nominal_experiment(reference, 1.2, 1, progress=False, control_period=None),
    }
    base = np.array(runs["1 kHz"].final.metrics.rmse)
    for name in ("2 kHz", "continuous"):
        other = np.array(runs[name].final.metrics.rmse)
        assert np.all(np.abs(other - base) < 0.05 * base), name


def test_the_run_records_every_part_of_the_command(learning_run):
    """U before saturation is the sum of its recorded parts; u_add carries the weight."""
    res = learning_run.final.result
    total = sum(res.parts.values())
    np.testing.assert_allclose(res.unsaturated, total, rtol=1e-12, atol=1e-9)
    swing = res.contact_force[:, 2] == 0.0
    assert swing.any() and (~swing).any()
    # off the belt the hip's u_add is the leg's weight, about −505 N (q1 points down)
    assert np.median(res.parts["compensation"][swing, 0]) == pytest.approx(-505, abs=40)


def test_a_duration_off_the_tick_grid_compares_matching_instants(reference):
    """A 1.2004 s run gives the 1.2 s run's RMSE (states and reference at the same times)."""
    on = nominal_experiment(reference, 1.2, 1, progress=False).final
    off = nominal_experiment(reference, 1.2004, 1, progress=False).final
    np.testing.assert_allclose(off.result.t, on.result.t)
    np.testing.assert_allclose(off.metrics.rmse, on.metrics.rmse, rtol=0.01)
