"""The Table 3 command: every controller, the runs' numbers, one table; bad names refused."""

from __future__ import annotations

import csv
import json
import math

import pytest

from app.registry import display_label
from robots.prosthesis import table3
from robots.prosthesis.experiment import LEG_CONTROLLERS, PAPER_TABLE3, run_controller
from robots.prosthesis.gains import GAINS
from robots.prosthesis.metrics import flat_metrics

#: Table 3's metrics of the leg (ours), in the table's column order.
METRIC_KEYS = [key for key, _, _ in table3.PAPER_METRICS]
TOTAL_KEYS = [key for key, _ in table3.TOTAL_METRICS]


def _printed_rows(out: str) -> dict[str, list[str]]:
    """The printed table's cells by controller label (header and rule left out)."""
    rows = {}
    for line in out.splitlines():
        if line.startswith("| ") and not line.startswith(("| controller |", "| --- |")):
            cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
            rows[cells[0]] = cells[1:]
    return rows


def test_table_rows_are_the_runs_metrics(tmp_path, capsys, short_gait_reference):
    """All 7 rows are printed and written, and their numbers are the runs' metrics.

    CSV, JSON and the printed table agree (the cells at 4 digits, the brackets the
    reduction (row − ILC) / row); every metric is finite. The ILC row is the final trial
    of the ILC run made here, and the PD-SDRE + SMC row its first trial (H⁰ = 0, the
    README's claim), to 1e-12. Where the paper's Table 3 has ILC + PD-SDRE + SMC below
    PD-SDRE + SMC (RMSE1–3, RMSU1–2), so is ours; the paper's ordering against the other
    controllers is not reproduced (the model-based ones track better here).
    """
    status = table3.main(
        [
            "--duration",
            "0.6",
            "--iterations",
            "2",
            "--strides",
            "1",
            "--out",
            str(tmp_path),
            "--quiet",
        ]
    )
    assert status == 0
    out = capsys.readouterr().out
    assert "nan" not in out.lower() and "inf" not in out.lower()
    assert "0.02 m" in out and "RMSU fb" in out and "RMSU total" in out
    with open(tmp_path / "table3.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["controller"] for r in rows] == list(LEG_CONTROLLERS)
    data = json.loads((tmp_path / "table3.json").read_text())
    assert [r["name"] for r in data["rows"]] == list(LEG_CONTROLLERS)
    assert data["rows"][0]["trials"] == 2 and data["rows"][1]["trials"] == 1
    values = {}
    for r, written in zip(rows, data["rows"], strict=True):
        values[r["controller"]] = {k: float(r[k]) for k in (*METRIC_KEYS, *TOTAL_KEYS)}
        for key, value in values[r["controller"]].items():
            assert math.isfinite(value), (r["controller"], key)
            assert written["metrics"][key] == value, (r["controller"], key)
    printed = _printed_rows(out)
    assert list(printed) == [display_label(name, GAINS) for name in LEG_CONTROLLERS]
    ilc = values[table3.PROPOSED]
    for name in LEG_CONTROLLERS:
        cells = printed[display_label(name, GAINS)]
        ours = cells[1 : 1 + 2 * len(METRIC_KEYS) : 2]  # every other cell: ours, paper
        for key, cell in zip(METRIC_KEYS, ours, strict=True):
            value = values[name][key]
            expected = f"{value:.4g}"
            if name != table3.PROPOSED:
                expected += f" [{100 * (value - ilc[key]) / value:+.1f} %]"
            assert cell == expected, (name, key)
        totals = cells[1 + 2 * len(METRIC_KEYS) : 1 + 2 * len(METRIC_KEYS) + len(TOTAL_KEYS)]
        assert totals == [f"{values[name][k]:.4g}" for k in TOTAL_KEYS], name
    run = run_controller(table3.PROPOSED, short_gait_reference, 0.6, 2, gains=GAINS)
    for trial, name in ((run.final, table3.PROPOSED), (run.trials[0], "pd-sdre-smc")):
        metrics = flat_metrics(trial.metrics)
        for key in (*METRIC_KEYS, *TOTAL_KEYS):
            assert metrics[key] == pytest.approx(values[name][key], rel=1e-12), (name, key)
    paper_ilc, paper_pd = PAPER_TABLE3["ILC + PD-SDRE + SMC"], PAPER_TABLE3["PD-SDRE + SMC"]
    claimed = [k for k, pk, _ in table3.PAPER_METRICS if paper_ilc[pk] < paper_pd[pk]]
    assert claimed == ["rmse1_normalized", "rmse2", "rmse3", "rmsu1_feedback", "rmsu2_feedback"]
    for key in claimed:
        assert ilc[key] < values["pd-sdre-smc"][key], key


def test_unknown_controller_is_one_line_listing_the_valid_ones(capsys):
    """--controllers with an unknown name exits 2 with the valid names on stderr."""
    assert table3.main(["--controllers", "lqr,pid", "--quiet"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "'pid'" in err
    assert all(repr(name) in err for name in LEG_CONTROLLERS)


def test_perturbation_parsing_lists_the_valid_names():
    """--perturb takes NAME=FACTOR items; 'all' scales P1…P8; bad names list the choices."""
    from rbc.exceptions import ChoiceError, ParameterError
    from robots.prosthesis.table3 import parse_perturbation

    assert parse_perturbation("P1=1.3, P4=0.7") == {"P1": 1.3, "P4": 0.7}
    assert parse_perturbation("all=0.7") == {f"P{i}": 0.7 for i in range(1, 9)}
    with pytest.raises(ChoiceError, match="'P8', 'all'"):
        parse_perturbation("P9=1.1")
    with pytest.raises(ParameterError, match="not a number"):
        parse_perturbation("P1=x")


def test_a_perturbed_plant_changes_the_rows():
    """With P1 +30 % on the plant the ILC row's hip error grows (the model misjudges weight)."""
    from robots.prosthesis.table3 import run_table

    kwargs = {"duration": 0.6, "iterations": 2}
    nominal = run_table(["ilc-pd-sdre-smc"], **kwargs)[0]
    heavy = run_table(["ilc-pd-sdre-smc"], perturbation={"P1": 1.3}, **kwargs)[0]
    assert heavy.metrics["rmse1_normalized"] > 2.0 * nominal.metrics["rmse1_normalized"]


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--out", "FILE"], ["--out", "is a file"]),
        (["--duration", "inf"], ["--duration", "finite"]),
    ],
)
def test_bad_output_or_duration_is_one_line_before_any_run(tmp_path, capsys, extra, needles):
    """--out naming a file, or an infinite --duration: exit 2, one line, before any run."""
    file = tmp_path / "table.txt"
    file.write_text("keep\n")
    argv = [str(file) if a == "FILE" else a for a in extra]
    assert table3.main(["--controllers", "lqr", "--quiet", *argv]) == 2
    captured = capsys.readouterr()
    assert captured.out == "" and "Traceback" not in captured.err
    lines = captured.err.strip().splitlines()
    assert len(lines) == 1 and all(n in lines[0] for n in needles), captured.err
    assert file.read_text() == "keep\n"
