"""Reproduce the paper's nominal experiment: ILC + PD-SDRE + SMC on the simulated leg.

``python -m robots.prosthesis.run`` runs 10 ILC trials of the default reference from
the paper's x_initial, prints the learning curve and the final metrics beside Table 3.
``--walk N`` walks N strides in one run instead, learning at every heel strike
(``--learning paper``: rule (27) per stride; ``--learning error``: error-driven ILC,
:mod:`controllers.error_ilc`), with metrics per stride. The options become an
:class:`app.spec.ExperimentSpec` of :data:`robots.prosthesis.definition.LEG`
(:func:`spec_from_args`), built and run by :func:`app.build.build` as from Python.
"""

from __future__ import annotations

import argparse
from dataclasses import replace

from app.cli import common as cli
from app.cli.experiment import Presenter, run_command
from app.cli.options import (
    OFFLINE,
    add_experiment_options,
    add_learning_options,
    add_reference_options,
    add_viewer_options,
    advanced_group,
    estimation_line,
)
from app.cli.spec import experiment_spec
from app.result import ExperimentResult
from app.spec import ExperimentSpec, RobotSpec
from app.trials import CONTROL_PERIOD, LearningRun, Trial
from rbc.exceptions import RbcError
from rbc.faults import Push
from rbc.simulation import MAX_STEP, OUTPUT_DT
from robots.prosthesis.definition import FEEDBACK_NOTE, LEG
from robots.prosthesis.experiment import CSV_COLUMNS, GAITS, PAPER_TABLE3
from robots.prosthesis.reference import BLEND_TIME
from robots.prosthesis.table3 import add_perturb_option, parse_perturbation
from robots.prosthesis.walking import stride_line

#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("", "section 4.1: 10 ILC trials of the designed gait beside Table 3"),
    ("--reference human --iterations 3 --out out/human", "the human gait; writes reference.csv"),
    (
        "--device osl --estimator ekf --gains device --iterations 3",
        "the OSL-class device with the EKF and device-aware gains",
    ),
    ("--reference out/human/reference.csv --periodic --no-learning", "a CSV, one trial, no ILC"),
    ("--walk 10 --learning error", "10 strides in one run, error-driven learning per stride"),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.run", __doc__.splitlines()[0], EXAMPLES)
    cli.add_iterations_option(
        p,
        None,
        "ILC trials (default: 10, Table 2; 1 with --no-learning)",
        metavar="N",
    )
    cli.add_duration_option(p, None, "trial length in seconds (default: the reference's length)")
    add_reference_options(p, GAITS, columns=CSV_COLUMNS, strides=4, blend=BLEND_TIME)
    cli.add_output_options(
        p,
        "metrics.json, timeseries.csv, reference.csv and PNG figures",
        json="the metrics JSON on stdout",
    )
    p.add_argument(
        "--no-learning",
        action="store_true",
        help="PD-SDRE + SMC without ILC (Table 3's second row): one trial unless --iterations "
        "asks for more",
    )
    walking = add_learning_options(
        p,
        "continuous walking: one run of STRIDES strides from x_initial, no reset, "
        "learning at every heel strike; per-stride metrics (--iterations does not apply)",
        "heel strikes from the belt model's contact force",
    )
    add_perturb_option(walking)
    faults = p.add_argument_group("plant faults and model error")
    faults.add_argument(
        "--push",
        action="append",
        default=[],
        type=parse_push,
        metavar="FRAME,T,DUR,FX,FY,FZ",
        help="push FRAME with a world force (FX, FY, FZ) [N] from time T [s] "
        "for DUR [s]; repeatable",
    )
    faults.add_argument(
        "--controller-urdf",
        metavar="PATH",
        default=None,
        help="the controller's model from another URDF than the plant's (a wrong model)",
    )
    add_experiment_options(p, OFFLINE, "Table 2", plant=True)
    add_viewer_options(p)
    add_timing_options(p)
    return p


def add_timing_options(p: argparse.ArgumentParser) -> None:
    """``--control-period``, ``--continuous`` and ``--max-step``, in the advanced group."""
    a = advanced_group(p)
    a.add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD,
        metavar="S",
        help="controller period [s], command held between ticks (default: %(default)s, i.e. 1 kHz)",
    )
    a.add_argument(
        "--continuous",
        action="store_true",
        help="run the controller inside the integrator instead of sampled",
    )
    a.add_argument(
        "--max-step",
        type=float,
        default=MAX_STEP,
        metavar="S",
        help="largest integrator step [s] (default: %(default)s)",
    )


def parse_push(text: str) -> Push:
    """Parse ``FRAME,T,DUR,FX,FY,FZ`` into a :class:`rbc.faults.Push`."""
    parts = text.split(",")
    if len(parts) != 6:
        raise argparse.ArgumentTypeError(
            f"expected FRAME,T,DUR,FX,FY,FZ (6 fields), got {len(parts)} in {text!r}"
        )
    try:
        time, duration, fx, fy, fz = (float(x) for x in parts[1:])
        return Push(parts[0], time, duration, (fx, fy, fz))
    except (ValueError, RbcError) as exc:
        raise argparse.ArgumentTypeError(f"bad push {text!r}: {exc}") from None


def _fmt(x: float) -> str:
    return f"{x:.4g}"


def results_table(run: LearningRun, first_label: str = "iteration 1 (no ILC yet)") -> str:
    """Markdown table: ours (ILC final and first trial) beside Table 3's columns."""
    final = run.final.metrics
    first = run.trials[0].metrics
    paper = PAPER_TABLE3["ILC + PD-SDRE + SMC"]
    paper0 = PAPER_TABLE3["PD-SDRE + SMC"]
    rows = [
        ("RMSE1 / 0.02 m", final.rmse1_normalized, first.rmse1_normalized, "rmse1_normalized"),
        ("RMSE2 [rad]", final.rmse[1], first.rmse[1], "rmse2"),
        ("RMSE3 [rad]", final.rmse[2], first.rmse[2], "rmse3"),
    ]
    for j, unit in enumerate(("N", "N m", "N m")):
        rows.append(
            (
                f"RMSU{j + 1} feedback [{unit}]",
                final.rmsu_feedback[j],
                first.rmsu_feedback[j],
                f"rmsu{j + 1}",
            )
        )
    for j, unit in enumerate(("N", "N m", "N m")):
        rows.append((f"RMSU{j + 1} total [{unit}]", final.rmsu[j], first.rmsu[j], None))
    n = len(run.trials)
    lines = [
        f"| metric | ours, ILC iteration {n} | paper ILC + PD-SDRE + SMC "
        f"| ours, {first_label} | paper PD-SDRE + SMC |",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for label, ours, ours0, key in rows:
        p, p0 = ("—", "—") if key is None else (_fmt(paper[key]), _fmt(paper0[key]))
        lines.append(f"| {label} | {_fmt(ours)} | {p} | {_fmt(ours0)} | {p0} |")
    lines.append(
        f"| peak vertical GRF [N] | {_fmt(final.peak_grf)} | — | {_fmt(first.peak_grf)} | — |"
    )
    sat = ", ".join(f"{100 * s:.1f}%" for s in final.saturation_fraction)
    lines.append(f"| time saturated (hip, thigh, knee) | {sat} | — | — | — |")
    lines.append(
        f"| Riccati recoveries (all trials) | {run.metrics_dict()['recoveries']} | — | — | — |"
    )
    return "\n".join(lines)


def curve_line(trial: Trial) -> str:
    """One finished trial: the paper's RMSEs and RMSUs, recoveries."""
    m = trial.metrics
    return (
        f"iteration {trial.index + 1:2d}: RMSE1/0.02m={m.rmse1_normalized:.4g} "
        f"RMSE2={m.rmse[1]:.4g} rad RMSE3={m.rmse[2]:.4g} rad | RMSU feedback="
        + "/".join(f"{x:.4g}" for x in m.rmsu_feedback)
        + " | RMSU total="
        + "/".join(f"{x:.4g}" for x in m.rmsu)
        + f" | recoveries={m.recoveries}"
    )


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for options of this command that the spec does not check."""
    if args.control_period > 0:
        ratio = OUTPUT_DT / args.control_period
        if abs(ratio - round(ratio)) > 1e-9:
            parser.error(
                f"--control-period must divide the {1e3 * OUTPUT_DT:g} ms recording step (e.g. "
                f"0.001, 0.0005, 0.00025), got {args.control_period}"
            )
    if args.duration is not None and args.duration > 3600:
        parser.error(f"--duration must be at most 3600 s, got {args.duration}")
    if args.no_learning and args.learning != "paper":
        parser.error("--no-learning and --learning error contradict each other")


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The leg's experiment of the parsed options."""
    robot = RobotSpec(
        definition=LEG,
        controller_urdf=args.controller_urdf,
        pushes=tuple(args.push),
        perturbation=parse_perturbation(args.perturb),
    )
    spec = experiment_spec(args, robot, controller="pd-sdre-smc" if args.no_learning else None)
    if args.no_learning and args.iterations is None:  # one trial: nothing learns
        spec = replace(spec, learning=replace(spec.learning, iterations=1))
    return spec


def summary(result: ExperimentResult, metrics: dict) -> str:
    """Table 3 beside ours, the note on the RMSUs, the estimator line."""
    spec = result.experiment.spec
    lines = []
    if result.walked:
        lines.append(f"{result.run.label}, continuous walking, {len(result.run.strides)} stride(s)")
    else:
        first = "iteration 1 (no ILC yet)"
        if spec.learning.kind == "error":
            first = "iteration 1 (learned at its heel strikes already)"
        lines.append(results_table(result.run, first))
    lines += ["", FEEDBACK_NOTE]
    if result.experiment.margins is not None:
        lines.append("device-aware gains: " + result.experiment.margins.describe())
    if spec.device.model != "ideal" or spec.estimator.name != "ideal":
        lines.append(estimation_line(metrics, spec.device.model))
    return "\n".join(lines)


PRESENTER = Presenter(
    curve_line,
    stride_line,
    summary,
    "Reference feasibility (inverse dynamics + belt contact vs the URDF effort limits):",
)


def run(args: argparse.Namespace) -> int:
    """Run the experiment described by parsed ``args``; returns the exit status."""
    return run_command(args, spec_from_args(args), PRESENTER)


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run, check_args)


if __name__ == "__main__":
    raise SystemExit(main())
