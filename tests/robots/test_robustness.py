"""Section 4.2: the plan of 2 + 16 runs, a short run, and bad parameter names."""

from __future__ import annotations

import csv

import pytest

from app import tasks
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


def test_out_naming_a_file_is_one_line_before_any_run(tmp_path, capsys, monkeypatch):
    """--out naming a file: exit 2, one line naming --out, no run started."""
    file = tmp_path / "robustness.txt"
    file.write_text("keep\n")
    monkeypatch.setattr(tasks, "run_tasks", _must_not_run)
    assert robustness.main(["--serial", "--quiet", "--out", str(file)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert "Traceback" not in captured.err and len(lines) == 1, captured.err
    assert "--out" in lines[0] and "is a file" in lines[0]
    assert file.read_text() == "keep\n"


def _must_not_run(*args, **kwargs):
    raise AssertionError("the experiment started before --out was checked")


# ---------------------------------------------------------------- fault campaign
def test_fault_campaign_out_naming_a_file_is_one_line(tmp_path, capsys, monkeypatch):
    """fault_campaign --out naming a file: exit 2, one line, before any run."""
    from robots.prosthesis import fault_campaign

    file = tmp_path / "faults.txt"
    file.write_text("keep\n")
    monkeypatch.setattr(fault_campaign, "campaign", _must_not_run)
    assert fault_campaign.main(["--out", str(file)]) == 2
    captured = capsys.readouterr()
    lines = captured.err.strip().splitlines()
    assert "Traceback" not in captured.err and len(lines) == 1, captured.err
    assert "--out" in lines[0] and "is a file" in lines[0]


def test_push_after_the_end_of_a_short_run_is_skipped_with_the_reason(tmp_path):
    """A push at 0.9 s in a 0.5 s run is skipped (not reported as equal to nominal)."""
    from robots.prosthesis import fault_campaign

    pushes = [f for f in fault_campaign.faults(str(tmp_path)) if "pushes" in f.kwargs]
    assert len(pushes) == 3
    assert all(f.kwargs["pushes"][0].time == fault_campaign.PUSH_TIME for f in pushes)
    outcome = fault_campaign.run_fault(pushes[0], None, 0.5, 1)  # never simulated
    assert outcome.skipped and not outcome.completed
    assert "push at 0.9 s is after the run's end (0.5 s)" in outcome.reason
    nominal = fault_campaign.FaultOutcome("none", "-", True, "", [1.0] * 3, [1.0] * 3, [0.0] * 3, 0)
    text = fault_campaign.table([nominal, outcome])
    assert "| skipped: push at 0.9 s is after the run's end" in text
