"""Section 4.2: the plan of 2 + 16 runs, a short run, and bad parameter names."""

from __future__ import annotations

import csv

import pytest

from rbc.exceptions import ChoiceError
from robots.prosthesis import robustness
from robots.prosthesis.parameters import P_NAMES


def test_plan_has_nominal_two_all_at_once_and_sixteen_single_runs():
    """Nominal + all ±30 % at Table 2's 10 trials, then each P_i ±30 % at 5 trials."""
    specs = robustness.plan(4.8)
    assert len(specs) == 3 + 16
    assert [s.iterations for s in specs[:3]] == [10, 10, 10]
    assert all(s.iterations == 5 and len(s.scales) == 1 for s in specs[3:])
    assert {s.scales[0] for s in specs[3:]} == {(p, f) for p in P_NAMES for f in (1.3, 0.7)}
    assert dict(specs[1].scales) == {p: 1.3 for p in P_NAMES}


def test_unknown_parameter_lists_the_valid_ones(capsys):
    """--parameters P9 is refused naming P1…P8 (API: ChoiceError; CLI: one line, exit 2)."""
    with pytest.raises(ChoiceError):
        robustness.plan(1.0, parameters=("P9",))
    assert robustness.main(["--parameters", "P9", "--serial", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert all(repr(p) in err for p in P_NAMES)


def test_short_robustness_run_writes_table_and_figures(tmp_path, capsys):
    """Five short runs (P2 alone) all track, RMSE1/0.02 m < 0.05; CSV and figures written.

    0.6 s, one trial each: nominal, all ±30 %, P2 ±30 %.
    """
    status = robustness.main(
        [
            "--duration",
            "0.6",
            "--iterations",
            "1",
            "--single-iterations",
            "1",
            "--parameters",
            "P2",
            "--serial",
            "--quiet",
            "--out",
            str(tmp_path),
        ]
    )
    assert status == 0
    out = capsys.readouterr().out
    assert "| all +30 % |" in out and "| P2 −30 % |" in out
    with open(tmp_path / "robustness.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 5
    assert all(float(r["rmse1_normalized"]) < 0.05 for r in rows)
    for name in ("fig3_grf.png", "fig4_tracking.png", "fig5_control.png"):
        assert (tmp_path / name).stat().st_size > 1000
