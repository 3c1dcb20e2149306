"""Every leg command takes every input of the spec, with one definition of each flag.

The reference (designed, human, auto, a CSV with ``--periodic``), the device model, the
estimator, the gains and the plant are the same options, with the same choices and help, in
every command; a combination a command cannot run is refused in one line saying why;
``--out`` writes the reference used, which every command reads back to the same result.
"""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

from app.cli import realtime as rt_cli
from app.cli.options import reference_metavar
from app.realtime import parts
from robots.prosthesis import device_table, run, table3, walking
from robots.prosthesis.sweep import cli as sweep_cli

#: The leg's commands, by module.
LEG_COMMANDS = (
    "robots.prosthesis.run",
    "robots.prosthesis.table3",
    "robots.prosthesis.walking",
    "robots.prosthesis.robustness",
    "robots.prosthesis.sweep.cli",
    "robots.prosthesis.fault_campaign",
    "robots.prosthesis.device_table",
    "robots.prosthesis.realtime",
)

#: Options every leg command has, with the run command's definition.
SHARED = ("--reference", "--periodic", "--device")

#: Options of the spec every leg command but the device table has as the run command has them
#: (the device table's --estimator and --gains pick its rows; its --device refuses 'ideal').
EXPERIMENT = ("--estimator", "--gains", "--noise-q", "--delay", "--blend")


def actions(module: str) -> dict:
    """Option string → argparse action of a command's parser."""
    parser = importlib.import_module(module).build_parser()
    return {s: a for a in parser._actions for s in a.option_strings}


@pytest.mark.parametrize("module", LEG_COMMANDS)
def test_every_leg_command_takes_the_reference_and_device_as_run_does(module):
    """Same choices, metavar and help as ``robots.prosthesis.run`` (one definition each)."""
    ours, base = actions(module), actions("robots.prosthesis.run")
    shared = SHARED if module.endswith("device_table") else SHARED + EXPERIMENT
    for option in shared:
        assert option in ours, (module, option)
        a, b = ours[option], base[option]
        if option == "--device" and module.endswith(("device_table", "realtime")):
            assert a.choices == b.choices  # the default differs: a device, the real-time loop
            continue
        if option in ("--estimator", "--gains") and module.endswith("realtime"):
            assert a.choices == b.choices  # real-time defaults (ekf, device) stated in help
            continue
        assert (a.choices, a.metavar, a.help, a.default) == (
            b.choices,
            b.metavar,
            b.help,
            b.default,
        )
    assert (
        ours["--reference"].metavar
        == "{designed,human,auto}|CSV"
        == reference_metavar(("designed", "human"))
    )


def test_the_urdf_commands_take_auto_or_a_csv():
    """``app.track`` and ``app.realtime``: ``--reference {auto}|CSV``, required."""
    for module in ("app.cli.track", "app.cli.realtime"):
        reference = actions(module)["--reference"]
        assert reference.metavar == "{auto}|CSV" and reference.required


def test_realtime_builds_the_auto_reference_of_a_urdf():
    """``python -m app.realtime --reference auto`` builds its loop's parts (no CSV needed)."""
    parser = rt_cli.build_parser()
    args = parser.parse_args(["--urdf", "urdf/double_pendulum.urdf", "--reference", "auto"])
    spec = rt_cli.spec_from_args(args, rt_cli.RobotSpec(urdf=args.urdf))
    built = parts(spec)
    assert built.reference.duration > 0 and built.estimator is not None


def run_json(capsys, main, argv) -> dict:
    """``main(argv)`` with ``--json``: exit 0 and the metrics."""
    capsys.readouterr()
    assert main([*argv, "--json"]) == 0
    return json.loads(capsys.readouterr().out)


def test_no_learning_runs_one_trial_unless_more_are_asked(capsys):
    """``--no-learning``: one trial; ``--no-learning --iterations 2``: two identical ones."""
    argv = ["--no-learning", "--duration", "0.3", "--quiet"]
    one = run_json(capsys, run.main, argv)
    assert len(one["iterations"]) == 1
    two = run_json(capsys, run.main, [*argv, "--iterations", "2"])
    assert len(two["iterations"]) == 2
    assert two["iterations"][0]["rmse"] == two["iterations"][1]["rmse"] == one["rmse"]


def test_the_leg_tracks_an_auto_reference(capsys):
    """``run --reference auto``: a motion built from the leg's model, blended from x_initial."""
    m = run_json(capsys, run.main, ["--reference", "auto", "--no-learning", "--duration", "0.4"])
    assert m["reference"] == "auto" and max(m["rmse"]) < 0.05


def test_the_reference_written_by_one_command_is_read_back_by_others(tmp_path, capsys):
    """Run --out writes reference.csv; table3 and run read it back to the same result.

    The file holds the human gait every 1 ms (4 strides, last row = first row): read back
    with --periodic, run and table3 agree exactly with each other, and with the named gait to
    the spline's interpolation error of the 1 ms samples.
    """
    common = ["--duration", "0.6", "--iterations", "2"]
    named = run_json(
        capsys, run.main, ["--reference", "human", *common, "--out", str(tmp_path / "a")]
    )
    csv = tmp_path / "a" / "reference.csv"
    rows = csv.read_text().splitlines()
    assert (
        rows[0] == "t,hip_vertical,thigh,knee" and rows[1].split(",")[1:] == rows[-1].split(",")[1:]
    )
    again = run_json(capsys, run.main, ["--reference", str(csv), "--periodic", *common])
    capsys.readouterr()
    assert table3.main(
        ["--reference", str(csv), "--periodic", *common, "--controllers", "ilc-pd-sdre-smc",
         "--quiet", "--out", str(tmp_path / "b")]
    ) == 0  # fmt: skip
    row = json.loads((tmp_path / "b" / "table3.json").read_text())["rows"][0]
    assert [row["metrics"][f"rmse{j}"] for j in (2, 3)] == again["rmse"][1:]
    assert again["rmse"] == pytest.approx(named["rmse"], rel=1e-3)
    # the table wrote the reference it used: the file's gait over its 0.6 s run
    first, second = (
        np.loadtxt(p, delimiter=",", skiprows=1) for p in (csv, tmp_path / "b" / csv.name)
    )
    assert second[-1, 0] == pytest.approx(0.6) and np.allclose(second[0], first[0], atol=1e-9)


@pytest.mark.parametrize(
    ("main", "argv", "needles"),
    [
        (device_table.main, ["--device", "ideal"], ["--device ideal", "give --device osl"]),
        (sweep_cli.main, ["--batch", "--device", "osl", "--serial"], ["--batch", "drop --batch"]),
        (
            walking.main,
            ["--reference", "robots/prosthesis/data/human_gait.csv", "--laws", "paper"],
            ["periodic", "--periodic"],
        ),
        (table3.main, ["--reference", "human", "--periodic"], ["--periodic", "CSV"]),
        (
            run.main,
            ["--reference", "robots/prosthesis/data/opensim_subject01_walk1.csv"],
            ["missing column", "hip_vertical"],
        ),
        (run.main, ["--reference", "auto", "--periodic"], ["--periodic", "CSV"]),
    ],
)
def test_a_combination_that_makes_no_sense_is_refused_in_one_line(capsys, main, argv, needles):
    """Exit 2, one line on stderr naming the option and why, before any run."""
    status = main([*argv, "--quiet"] if main is not device_table.main else argv)
    err = capsys.readouterr().err
    assert status == 2 and err.count("\n") == 1, err
    assert all(n in err for n in needles), err
