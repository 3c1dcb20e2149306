"""The Table 3 command: every controller, finite numbers, one table; bad names refused."""

from __future__ import annotations

import csv
import json
import math

import pytest

from app.registry import display_label
from robots.prosthesis import table3
from robots.prosthesis.experiment import LEG_CONTROLLERS
from robots.prosthesis.gains import GAINS


def test_table_has_every_controller_with_finite_numbers(tmp_path, capsys):
    """All 7 rows are printed and written; every metric in the CSV is finite."""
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
    for name in LEG_CONTROLLERS:
        assert f"| {display_label(name, GAINS)} |" in out
    assert "nan" not in out.lower() and "inf" not in out.lower()
    assert "0.02 m" in out and "RMSU fb" in out and "RMSU total" in out
    with open(tmp_path / "table3.csv", newline="", encoding="utf-8") as fh:
        rows = list(csv.DictReader(fh))
    assert [r["controller"] for r in rows] == list(LEG_CONTROLLERS)
    for r in rows:
        for key in ("rmse1_normalized", "rmse2", "rmse3", "rmsu1_feedback", "rmsu1"):
            assert math.isfinite(float(r[key])), (r["controller"], key)
    data = json.loads((tmp_path / "table3.json").read_text())
    assert data["rows"][0]["trials"] == 2 and data["rows"][1]["trials"] == 1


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
