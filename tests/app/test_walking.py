"""Continuous walking: per-stride metrics, the walking commands and their bad input."""

from __future__ import annotations

import json

import numpy as np
import pytest

from app.walking import stride_metrics, stride_windows, window
from rbc.metrics import compute_metrics
from rbc.simulation import SimulationResult
from rbc.trajectory import ReferenceSample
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


def test_stride_metrics_of_a_period_that_is_no_whole_number_of_samples():
    """T = 0.5005 s on 1 ms samples: each stride over its own span, the last one whole."""
    result = synthetic_run(3, 0.5005)
    strides = stride_metrics(result, 0.5005)
    assert len(strides) == 3
    windows = stride_windows(result.t, np.arange(4) * 0.5005)
    assert windows == [(0, 500), (501, 1001), (1001, 1501)]  # the last ends at the run's end
    for (first, last), m in zip(windows, strides, strict=True):
        assert m.rmse == compute_metrics(window(result, first, last)).rmse
    # strides of different lengths: each over its own [t_k, t_k+1]
    assert stride_windows(result.t, [0.0, 0.4, 1.0, 1.5]) == [(0, 400), (400, 1000), (1000, 1500)]


def test_human_gait_walk_completes_and_reports_rho(capsys):
    """--reference human --learning error --walk 2 (T = 1.2333 s): strides, design, no refusal."""
    code = run_cli.main(["--reference", "human", "--learning", "error", "--walk", "2", "--json"])
    assert code == 0
    metrics = json.loads(capsys.readouterr().out)
    assert [s["stride"] for s in metrics["strides"]] == [1, 2]
    assert metrics["strides"][0]["duration"] == pytest.approx(74 / 60, abs=2e-3)
    design = metrics["learning"]["design"]
    assert design["converged"] and design["convergence_factor"] < 1.0
    assert design["fallback"] is None and 0.0 < design["bounded_by"]["frequency_hz"] <= 500.0
    assert len(metrics["learning"]["heel_strikes"]) == 1  # N strides: N − 1 strikes + none at 0


def test_fallback_to_rule_27_is_taken_and_announced(monkeypatch):
    """No convergent design on the grid searched: rule (27) per stride, and a line saying why."""
    from functools import partial

    import app.learning as learning
    from controllers.error_ilc import PaperRule
    from robots.prosthesis.experiment import leg_controller
    from robots.prosthesis.reference import STRIDE_PERIOD, default_reference
    from tests.utils import belt, leg

    real = learning.ilc_design.choose_design
    monkeypatch.setattr(
        learning.ilc_design, "choose_design", partial(real, gains=(50.0,), wide=False)
    )
    robot, reference = leg(), default_reference(2)
    design_law = leg_controller(robot, reference, STRIDE_PERIOD, learning=False)
    options = learning.LearningOptions(phases=2)
    law, design = learning.build_learning(
        "error", robot, reference, options, design_law=design_law, contact=belt(robot)
    )
    assert isinstance(law.rule, PaperRule)
    assert design.fallback == "paper" and design.factor >= 1.0
    line = design.describe()
    assert "\n" not in line and "falling back to rule (27)" in line and "rho =" in line
    assert design.as_dict()["converged"] is False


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
    (stride,) = learning["heel_strikes"]  # the run's start is no heel strike: one stride
    assert stride["action"] == "learned" and 0.0 < stride["start"] < 0.1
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
        (run_cli.main, ["--walk", "2", "--stride-variation", "0.7"], "stride_variation"),
        (
            pendulum_main,
            ["--periodic", "--walk", "2", "--stride-variation", "0.03"],
            "stride_variation",
        ),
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


def test_a_law_that_diverges_is_a_stopped_row_not_a_failed_command(capsys, tmp_path):
    """A diverging law is reported, and the other law's walk still completes.

    Computed torque on the OSL device with the difference estimator diverges early; the
    command says which law stopped and why.
    """
    argv = ["--laws", "paper,computed-torque", "--strides", "1", "--device", "osl"]
    argv += ["--estimator", "difference", "--gains", "device", "--quiet"]
    code = leg_walking.main([*argv, "--out", str(tmp_path / "w")])
    out = capsys.readouterr().out
    assert code == 0
    assert "stopped:" in out and "diverged" in out
    data = json.loads((tmp_path / "w" / "walking.json").read_text())
    assert list(data["laws"]) == ["paper"] and list(data["stopped"]) == ["computed-torque"]


def test_model_prior_of_strides_that_differ_is_the_nominal_pace_exactly():
    """The prior of a stride-timed gait is the D_d of its cycle at the nominal pace.

    The gait with its second stride 4 % long and its third 3 % short (the pace changing
    smoothly at each strike) has the constant gait's prior, not its second stride's.
    """
    from app.learning import model_feedforward, reference_pace_scale
    from controllers.ilc import desired_dynamics
    from rbc.trajectory import StrideTimedTrajectory
    from robots.prosthesis.reference import STRIDE_PERIOD, default_reference
    from tests.utils import leg

    robot, gait = leg(), default_reference(1)
    T = STRIDE_PERIOD
    timed = StrideTimedTrajectory(gait, [T, 1.04 * T, 0.97 * T])
    bins = round(T / 1e-3)
    nominal = model_feedforward(robot, gait, None, T, bins, 1e-3)
    prior = model_feedforward(robot, timed, None, T, bins, 1e-3)
    np.testing.assert_allclose(prior, nominal, rtol=1e-9, atol=1e-9 * np.abs(nominal).max())
    # the second stride's own D_d (scaled to the nominal pace) is not it: its pace varies
    phase = np.arange(bins) / bins
    r, rd, rdd = timed.evaluate(T + 1.04 * T * phase)
    stride = desired_dynamics(robot, r, rd, rdd) * 1.04**2
    assert np.abs(stride - nominal).max() > 1e-3 * np.abs(nominal).max()
    assert reference_pace_scale(gait, T) is None
    d = [(1 / 1.04) ** 2 - 1, (1 / 0.97) ** 2 - 1, 0.0]
    assert reference_pace_scale(timed, T) == pytest.approx(np.sqrt(np.mean(np.square(d))))


def test_strides_that_differ_get_the_pace_aware_memory_and_constant_ones_do_not():
    """build_learning: a stride-timed gait's law plays each stride at its own pace.

    Its pace scale δ is that of its strides; the periodic gait's law has no pace component.
    """
    from app.learning import build_learning, reference_pace_scale
    from rbc.trajectory import StrideTimedTrajectory
    from robots.prosthesis.reference import STRIDE_PERIOD, default_reference
    from tests.utils import leg

    robot, gait = leg(), default_reference(1)
    T = STRIDE_PERIOD
    timed = StrideTimedTrajectory(gait, [T, 0.97 * T, 1.03 * T, T])
    constant, _ = build_learning("paper", robot, gait)
    varying, _ = build_learning("paper", robot, timed)
    assert not constant.paced.paced
    assert varying.paced.scale == pytest.approx(reference_pace_scale(timed, T))
    zero = ReferenceSample(np.zeros(3), np.zeros(3), np.zeros(3))
    q = np.zeros(3)
    for t in np.arange(0.0, 1.5 * T, 1e-3):  # into the second stride (0.97 T)
        varying.observe(t, q, q, zero)
    assert varying.history[0].pace == 0.0
    assert varying.phase(1.5 * T) == pytest.approx(0.5 * T / (0.97 * T), abs=2e-3)
