"""The Monte Carlo sweep: seeded samples, Dask equals serial, summary statistics."""

from __future__ import annotations

import numpy as np

from robots.prosthesis import sweep


def test_samples_do_not_depend_on_the_number_of_samples():
    """Sample k's factors are the same in a sweep of 3 and of 5, and within ±spread."""
    a = sweep.specs(3, 7, 0.3, "pd-sdre-smc", 1.0, 1)
    b = sweep.specs(5, 7, 0.3, "pd-sdre-smc", 1.0, 1)
    for x, y in zip(a, b[:3], strict=True):
        np.testing.assert_array_equal(x.factors(), y.factors())
    f = np.array([s.factors() for s in b])
    assert np.all(f >= 0.7) and np.all(f <= 1.3) and np.unique(f).size == f.size


def test_dask_sweep_equals_serial_sweep():
    """The same seeds on a real 2-worker LocalCluster and in-process give equal rows."""
    tasks = sweep.specs(2, 11, 0.3, "pd-sdre-smc", 0.4, 1, strides=1)
    serial = sweep.run_tasks(sweep.run_sample, tasks, serial=True, progress=False)
    dask = sweep.run_tasks(sweep.run_sample, tasks, workers=2, progress=False)
    assert [r.index for r in dask] == [0, 1]
    for a, b in zip(serial, dask, strict=True):
        assert a.refused is None
        assert a.factors == b.factors
        for key in sweep.METRICS:
            assert np.isfinite(a.metrics[key])
            np.testing.assert_allclose(b.metrics[key], a.metrics[key], rtol=1e-12, atol=0)


def test_summary_statistics_and_counts():
    """Median, 95th percentile and worst follow numpy; refused and saturated are counted."""
    rows = [
        sweep.SweepRow(
            k, (1.0,) * 8, None, {m: float(k) for m in sweep.METRICS}, k == 3, int(k == 1)
        )
        for k in range(4)
    ]
    rows.append(sweep.SweepRow(4, (1.0,) * 8, "indefinite", {}, False, 0))
    s = sweep.summarise(rows)
    assert (s.runs, s.refused, s.saturated, s.recovered) == (5, 1, 1, 1)
    assert s.median["rmse2"] == 1.5 and s.worst["rmse2"] == 3.0
    assert s.p95["rmse2"] == np.percentile([0, 1, 2, 3], 95)
