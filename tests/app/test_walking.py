"""Continuous walking: per-stride metrics, the walking commands and their bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.walking import stride_metrics, window
from rbc.metrics import compute_metrics
from rbc.simulation import SimulationResult
from robots.double_pendulum.urdf_gen import SHIPPED as PENDULUM
from robots.prosthesis import run as run_cli
from robots.prosthesis import walking as leg_walking


def pendulum_main(argv: list[str]) -> int:
    """``python -m robots.double_pendulum.run`` with ``argv``."""
    return PENDULUM.track("double pendulum", argv)


def synthetic_run(strides: int, period: float, joints: int = 2) -> SimulationResult:
    """A recorded run (1 ms) whose error in stride k is (k + 1) · 1e-3 · sin(2π t / period)."""
    t = np.arange(round(strides * period / 1e-3) + 1) * 1e-3
    stride = np.minimum((t // period).astype(int), strides - 1)
    e = ((stride + 1) * 1e-3 * np.sin(2 * np.pi * t / period))[:, None] * np.ones(joints)
    zeros = np.zeros_like(e)
    parts = {name: zeros for name in ("feedback", "robust", "learning", "compensation")}
    return SimulationResult(
        t, e, zeros, zeros, zeros, zeros, zeros, parts, np.zeros((t.size, 3)),
        np.zeros((t.size, 3)), 3, 0, np.ones(joints), ["a", "b", "c"][:joints],
    )  # fmt: skip


def test_stride_metrics_are_the_metrics_of_each_window():
    """Stride k's metrics are compute_metrics on [k T, (k + 1) T]; RMSE grows with k here."""
    result = synthetic_run(3, 0.5)
    strides = stride_metrics(result, 0.5)
    assert len(strides) == 3
    for k, m in enumerate(strides):
        expected = compute_metrics(window(result, 500 * k, 500 * (k + 1)))
        assert m.rmse == expected.rmse
        assert m.duration == pytest.approx(0.5)
    np.testing.assert_allclose([m.rmse[0] for m in strides], np.array([1, 2, 3]) * 1e-3 / 2**0.5,
                               rtol=1e-3)  # fmt: skip


def test_leg_walk_learns_at_the_first_heel_strike_on_the_changed_plant(capsys):
    """--learning error --walk 2 on all P +30 %: per-stride JSON; stride 2 already better."""
    code = run_cli.main(["--learning", "error", "--walk", "2", "--perturb", "all=1.3", "--json"])
    assert code == 0
    metrics = json.loads(capsys.readouterr().out)
    assert [s["stride"] for s in metrics["strides"]] == [1, 2]
    for s in metrics["strides"]:
        assert {"rmse", "rmsu_feedback", "rmse1_normalized"} <= s.keys()
    first, second = (np.array(s["rmse"]) for s in metrics["strides"])
    assert np.all(second < 0.6 * first)  # learned once, at the heel strike ≈ 1.2 s
    learning = metrics["learning"]
    assert learning["rule"] == "error" and learning["learned_strides"] == 1
    assert learning["design"]["convergence_factor"] < 1.0
    before, stride = learning["heel_strikes"]  # the run's start before the foot touches
    assert before["action"] == "skipped" and stride["action"] == "learned"
    assert stride["start"] + stride["duration"] == pytest.approx(1.2, abs=2e-3)


def test_track_walks_a_periodic_reference_with_error_learning(capsys, tmp_path):
    """app.track --learning error --walk N (phase fallback): the error falls stride by stride."""
    t = np.linspace(0.0, 1.0, 101)  # a 1 s periodic swing of the double pendulum
    w = 2 * np.pi * t
    rows = np.column_stack([t, 0.35 + 0.1 * np.sin(w), 0.7 + 0.1 * np.sin(2 * w)])
    rows[-1, 1:] = rows[0, 1:]
    csv = tmp_path / "swing.csv"
    np.savetxt(csv, rows, delimiter=",", header="t,shoulder,elbow", comments="")
    argv = ["--reference", str(csv), "--periodic", "--learning", "error", "--walk", "3"]
    code = pendulum_main([*argv, "--json", "--out", str(tmp_path / "out")])
    assert code == 0
    metrics = json.loads(capsys.readouterr().out)
    rmse = np.array([s["rmse"] for s in metrics["strides"]])
    assert rmse.shape == (3, 2)
    assert np.all(rmse[1:] < 0.5 * rmse[:-1])
    assert metrics["learning"]["learned_strides"] == 3  # strikes at 1, 2 and the last tick, 3 s
    assert (tmp_path / "out" / "learning_curve_strides.png").stat().st_size > 0


@pytest.mark.parametrize(
    ("main", "argv", "needle"),
    [
        (run_cli.main, ["--walk", "0"], "--walk must be in"),
        (run_cli.main, ["--walk", "2", "--perturb", "P9=1.3"], "P9"),
        (run_cli.main, ["--walk", "2", "--continuous"], "sampled controller"),
        (run_cli.main, ["--walk", "2", "--forgetting", "0"], "--forgetting"),
        (run_cli.main, ["--learning", "other"], "invalid choice"),
        (pendulum_main, ["--walk", "2"], "--periodic"),
    ],
)
def test_bad_walking_options_are_one_line_errors(main, argv, needle, capsys):
    """Bad walking options exit 2 with one line naming the option (parser or spec)."""
    try:
        code = main(argv)
    except SystemExit as exc:  # the parser's own errors
        code = exc.code
    assert code == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0], err


def test_errors_without_a_learning_slot_or_law_name_are_refused(capsys):
    """--learning error on a law without learning, and an unknown walking law, are refused."""
    code = pendulum_main(["--periodic", "--controller", "pd-sdre", "--learning", "error"])
    assert code == 2
    assert "no learning slot" in capsys.readouterr().err
    assert leg_walking.main(["--laws", "error,nope", "--strides", "1"]) == 2
    assert "nope" in capsys.readouterr().err


def test_comparison_table_puts_stride_n_beside_rule_27():
    """The walking table gives stride 1 / stride N per law and rule (27) / law at stride N."""
    from app.walking import WalkRun

    slow, fast = synthetic_run(2, 0.5, 3), synthetic_run(2, 0.5, 3)
    runs = {
        "paper": WalkRun("rule (27)", slow, stride_metrics(slow, 0.5)),
        "error": WalkRun("error-driven", fast, stride_metrics(fast, 0.5)[::-1]),
    }
    table = leg_walking.comparison_table(runs).splitlines()
    assert len(table) == 2 + 2 * len(runs)
    paper_last, error_last = table[3], table[5]
    assert paper_last.endswith("| 0.5x, 0.5x, 0.5x | — |")  # its error doubled
    assert error_last.endswith("| 2x, 2x, 2x | 2x, 2x, 2x |")  # halved; half rule (27)'s
