"""The headline numbers of the docs are pinned by a committed fingerprint, re-run here.

``tests/golden/headline.json`` holds, per ILC iteration, the metrics of the docs' table
"The nominal experiment (section 4.1)" (``docs/paper.md``), as printed by the command it names
(``python -m robots.prosthesis.run --json --quiet``: 10 trials of 4.8 s, 1 kHz). Three
checks: the docs' table prints the fingerprint's numbers (at its 4 significant digits);
a re-run of the command's first two trials gives the fingerprint's iterations 1 and 2 to
1e-9 relative (≈ 12 s: a 2-trial run's trials are the 10-trial run's first two, bit for
bit); and, with ``--run-slow``, the whole 10-trial command (≈ 55 s) gives all of it.

Regenerate (after a change that is meant to move the results, with the docs updated):
``OPENBLAS_NUM_THREADS=1 python -m tests.test_golden --write``.
"""

from __future__ import annotations

import json
import re
import shlex
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from tests.utils import run_module

ROOT = Path(__file__).resolve().parents[1]
FINGERPRINT = Path(__file__).resolve().parent / "golden" / "headline.json"
PAGE = ROOT / "docs" / "paper.md"
COMMAND = "python -m robots.prosthesis.run --json --quiet"
#: Relative tolerance of the true-state numbers (the refactoring contract).
RTOL = 1e-9
#: The metrics of one iteration that the fingerprint keeps.
KEYS = (
    "rmse1_normalized",
    "rmse",
    "rmsu_feedback",
    "rmsu",
    "peak_grf",
    "saturation_fraction",
    "recoveries",
)
#: Table row label → (metric key, joint index or None).
ROWS = {
    "RMSE1 / 0.02 m": ("rmse1_normalized", None),
    "RMSE2 [rad]": ("rmse", 1),
    "RMSE3 [rad]": ("rmse", 2),
    "RMSU1 feedback [N]": ("rmsu_feedback", 0),
    "RMSU2 feedback [N m]": ("rmsu_feedback", 1),
    "RMSU3 feedback [N m]": ("rmsu_feedback", 2),
    "RMSU1 total [N]": ("rmsu", 0),
    "RMSU2 total [N m]": ("rmsu", 1),
    "RMSU3 total [N m]": ("rmsu", 2),
    "peak vertical GRF [N]": ("peak_grf", None),
}


def headline(metrics: dict) -> dict:
    """The fingerprint's part of a ``--json`` metrics document: iterations and run totals."""
    return {
        "iterations": [{key: trial[key] for key in KEYS} for trial in metrics["iterations"]],
        "recoveries": metrics["recoveries"],
        "duration": metrics["duration"],
    }


def run_command(*extra: str) -> dict:
    """The fingerprint's command in a subprocess (``extra`` appended); its JSON metrics."""
    module_and_args = shlex.split(COMMAND)[2:]  # after "python -m"
    proc = run_module(*module_and_args, *extra, timeout=900)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def fingerprint() -> dict:
    data = json.loads(FINGERPRINT.read_text(encoding="utf-8"))
    assert data["command"] == COMMAND
    return data


def _readme_table() -> dict[str, list[str]]:
    """The cells of the docs' nominal-results table, by row label."""
    text = PAGE.read_text(encoding="utf-8")
    section = text.split("## The nominal experiment (section 4.1)", 1)[1]
    assert f"`{COMMAND.split(' --json')[0]}`" in section.split("\n\n", 2)[1]
    rows = {}
    for line in section.split("\n\n", 3)[2].splitlines():
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        rows[cells[0]] = cells[1:]
    return rows


def _assert_close(actual: dict, expected: dict, what: str) -> None:
    for key in KEYS:
        np.testing.assert_allclose(
            np.asarray(actual[key], float),
            np.asarray(expected[key], float),
            rtol=RTOL,
            atol=0.0,
            err_msg=f"{what}: {key}",
        )


def test_readme_table_prints_the_fingerprint(fingerprint):
    """Each number of the docs' table is the fingerprint's, as the command prints it.

    Columns "ours, ILC iteration 10" and "ours, iteration 1" at 4 significant digits
    (``robots.prosthesis.run.results_table``), the saturation row in per cent with one
    decimal, the Riccati recoveries of all trials.
    """
    iterations = fingerprint["iterations"]
    first, last = iterations[0], iterations[-1]
    table = _readme_table()
    header = table["metric"]
    assert header[0] == f"ours, ILC iteration {len(iterations)}"
    assert header[2] == "ours, iteration 1 (no ILC yet)"
    for label, (key, joint) in ROWS.items():
        for cell, trial in ((table[label][0], last), (table[label][2], first)):
            value = trial[key] if joint is None else trial[key][joint]
            assert cell == f"{value:.4g}", (label, cell, value)
    saturated = [
        float(x) for x in re.findall(r"[0-9.]+", table["time saturated (hip, thigh, knee)"][0])
    ]
    assert saturated == [round(100 * s, 1) for s in last["saturation_fraction"]]
    assert table["Riccati recoveries (all trials)"][0] == str(fingerprint["recoveries"])


def test_first_two_iterations_reproduce_the_fingerprint(fingerprint):
    """The command's first two trials (``--iterations 2``) are the fingerprint's, to 1e-9."""
    metrics = run_command("--iterations", "2")
    assert metrics["duration"] == fingerprint["duration"]
    for i in range(2):
        _assert_close(metrics["iterations"][i], fingerprint["iterations"][i], f"iteration {i + 1}")


@pytest.mark.slow
def test_whole_command_reproduces_the_fingerprint(fingerprint):
    """The whole command (10 trials × 4.8 s, ≈ 55 s) gives every number of the fingerprint."""
    got = headline(run_command())
    assert len(got["iterations"]) == len(fingerprint["iterations"])
    for i, (actual, expected) in enumerate(
        zip(got["iterations"], fingerprint["iterations"], strict=True)
    ):
        _assert_close(actual, expected, f"iteration {i + 1}")
    assert got["recoveries"] == fingerprint["recoveries"]


def write() -> None:
    """Run the command and write the fingerprint (``python -m tests.test_golden --write``)."""
    commit = subprocess.run(
        ["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True, cwd=ROOT
    ).stdout.strip()
    data = {
        "command": COMMAND,
        "environment": "OPENBLAS_NUM_THREADS=1",
        "tree": f"{commit} (regenerate with python -m tests.test_golden --write)",
        "note": "docs/paper.md 'The nominal experiment (section 4.1)': iteration 1 and the "
        "last; numbers as the command's --json prints them (true state, no device model)",
        **headline(run_command()),
    }
    FINGERPRINT.parent.mkdir(exist_ok=True)
    FINGERPRINT.write_text(json.dumps(data, indent=1) + "\n", encoding="utf-8")
    print(f"wrote {FINGERPRINT}")


if __name__ == "__main__":
    if sys.argv[1:] != ["--write"]:
        raise SystemExit("usage: python -m tests.test_golden --write")
    write()
