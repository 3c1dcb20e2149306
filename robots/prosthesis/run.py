"""Reproduce the paper's nominal experiment: ILC + PD-SDRE + SMC on the simulated leg.

``python -m robots.prosthesis.run`` runs 10 ILC trials of the default reference from
the paper's x_initial, prints the learning curve and the final metrics beside Table 3.
``--walk N`` walks N strides in one run instead, learning at every heel strike
(``--learning paper``: rule (27) per stride; ``--learning error``: error-driven ILC,
:mod:`controllers.error_ilc`), with metrics per stride.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

from app.cli import common as cli
from app.cli.device import (
    add_device_options,
    build_estimator,
    check_device_args,
    device_from_args,
    estimation_line,
    estimation_metrics,
)
from app.device_tuning import added_delay, device_tuning, loop_margins
from app.output import (
    check_output_dir,
    check_output_file,
    json_text,
    write_json,
    write_results,
    write_timeseries,
)
from app.trials import CONTROL_PERIOD, LearningRun, Trial
from app.walking import (
    LearningOptions,
    add_learning_options,
    check_learning_args,
    stride_curve_figure,
)
from rbc.device import IDEAL
from rbc.exceptions import ParameterError, RbcError
from rbc.faults import Push, SensorModel
from rbc.feasibility import check_position_limits, feasibility_report
from rbc.model import RobotModel
from rbc.simulation import MAX_STEP, OUTPUT_DT
from rbc.trajectory import BlendedTrajectory, check_duration, load_csv
from robots.prosthesis import figures
from robots.prosthesis.experiment import (
    PAPER_TABLE3,
    belt,
    leg_model,
    nominal_experiment,
)
from robots.prosthesis.gains import TABLE2, TABLE2_ITERATIONS
from robots.prosthesis.human_gait import human_reference
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import BLEND_TIME, default_reference
from robots.prosthesis.table3 import parse_perturbation

#: Gaits selectable by name in ``--reference`` (a CSV path otherwise).
REFERENCES = {"designed": default_reference, "human": human_reference}

FEEDBACK_NOTE = (
    "RMSU (total) is the command sent to the actuators, including u_add = G + R + T_e, "
    "which carries the ~505 N weight of the leg on the hip; RMSU (feedback) is the "
    "error-driven part -K_SP e - K_SD e' - K_d sat(s/Phi). The paper's RMSU1 = 31.6 N "
    "cannot contain the weight, so compare it with the feedback column."
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.run", __doc__.splitlines()[0])
    cli.add_iterations_option(
        p, TABLE2_ITERATIONS, "ILC trials (default: %(default)s, Table 2)", metavar="N"
    )
    cli.add_duration_option(p, None, "trial length in seconds (default: the reference's length)")
    p.add_argument(
        "--reference",
        metavar="CSV",
        default=None,
        help="reference: 'designed' (the default gait), 'human' (OpenSim's subject01 "
        "walking, converted onto the leg; see robots/prosthesis/human_gait.py), or a CSV "
        "with column t [s] and one column per joint (hip_vertical [m], thigh [rad], "
        "knee [rad])",
    )
    p.add_argument(
        "--periodic",
        action="store_true",
        help="the CSV holds one gait cycle to repeat (last row = first row)",
    )
    cli.add_strides_option(p)
    p.add_argument(
        "--blend",
        type=float,
        default=BLEND_TIME,
        metavar="S",
        help="start the reference at x_initial and join the gait over this "
        "many seconds (quintic blend of position and velocity; 0: no blend, "
        "the run starts with the reference's own initial error; "
        "default: %(default)s)",
    )
    cli.add_output_options(
        p, "metrics.json, timeseries.csv and PNG figures", json="the metrics JSON on stdout"
    )
    p.add_argument("--no-learning", action="store_true", help="PD-SDRE + SMC without ILC")
    p.add_argument(
        "--max-step",
        type=float,
        default=MAX_STEP,
        metavar="S",
        help="largest integrator step [s] (default: %(default)s)",
    )
    p.add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD,
        metavar="S",
        help="controller period [s], command held between ticks (default: %(default)s, i.e. 1 kHz)",
    )
    p.add_argument(
        "--continuous",
        action="store_true",
        help="run the controller inside the integrator instead of sampled",
    )
    walking = add_learning_options(
        p,
        "continuous walking: one run of STRIDES strides from x_initial, no reset, "
        "learning at every heel strike; per-stride metrics (--iterations does not apply)",
        "heel strikes from the belt model's contact force",
    )
    walking.add_argument(
        "--perturb",
        metavar="P1=1.3,...",
        default="",
        help="with --walk: the plant's P_i scaled ('all=1.3' scales P1…P8); the "
        "controller keeps the nominal model",
    )
    faults = p.add_argument_group("faults")
    cli.add_noise_options(faults)
    faults.add_argument(
        "--delay",
        type=int,
        default=None,
        metavar="K",
        help="measurement delay in controller ticks (with --device: the device's delay)",
    )
    faults.add_argument(
        "--quantization",
        type=float,
        default=0.0,
        metavar="STEP",
        help="encoder resolution of the positions [m or rad]",
    )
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
    add_device_options(p, gains=("table2", "device"), gains_default="table2", with_delay=False)
    p.add_argument(
        "--defer-gain",
        action="store_true",
        help="solve the PD-SDRE gain after each command, for the next tick (the real-time "
        "loop's timing: python -m robots.prosthesis.realtime)",
    )
    p.add_argument(
        "--gain-hold",
        type=int,
        default=1,
        metavar="K",
        help="ticks between the PD-SDRE gain's Riccati solves, held in between (default: "
        "%(default)s, every tick)",
    )
    viz = p.add_argument_group("viewer")
    viz.add_argument(
        "--viz", action="store_true", help="serve a Meshcat view on 127.0.0.1 and play the run"
    )
    viz.add_argument(
        "--html",
        metavar="FILE",
        default=None,
        help="write a self-contained animated HTML page of the run",
    )
    viz.add_argument(
        "--viz-iteration",
        type=int,
        default=None,
        metavar="K",
        help="which ILC iteration to show, 1-based (default: the last)",
    )
    viz.add_argument("--loop", action="store_true", help="loop the live playback")
    viz.add_argument("--port", type=int, default=None, help="port of the Meshcat server")
    return p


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


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be > 0 s, got {args.duration}")
    if args.strides < 1:
        parser.error(f"--strides must be >= 1, got {args.strides}")
    if not args.blend >= 0:
        parser.error(f"--blend must be >= 0 s, got {args.blend}")
    cli.check_noise_options(parser, args)
    if not (math.isfinite(args.quantization) and args.quantization >= 0):
        parser.error(f"--quantization must be a finite number >= 0, got {args.quantization}")
    if args.delay is not None and args.delay < 0:
        parser.error(f"--delay must be >= 0 ticks, got {args.delay}")
    check_device_args(parser, args)
    if not args.control_period > 0:
        parser.error(f"--control-period must be > 0 s, got {args.control_period}")
    ratio = OUTPUT_DT / args.control_period
    if abs(ratio - round(ratio)) > 1e-9:
        parser.error(
            f"--control-period must divide the {1e3 * OUTPUT_DT:g} ms recording step (e.g. "
            f"0.001, 0.0005, 0.00025), got {args.control_period}"
        )
    if args.continuous and (args.noise_q or args.noise_v or args.quantization or args.delay):
        parser.error(
            "sensor faults (--noise-q/--noise-v/--quantization/--delay) need the "
            "sampled controller; drop --continuous"
        )
    if args.duration is not None and args.duration > 3600:
        parser.error(f"--duration must be at most 3600 s, got {args.duration}")
    if args.port is not None and not 0 < args.port < 65536:
        parser.error(f"--port must be in 1..65535, got {args.port}")
    if not args.max_step > 0:
        parser.error(f"--max-step must be > 0 s, got {args.max_step}")
    if args.viz_iteration is not None and not 1 <= args.viz_iteration <= args.iterations:
        parser.error(f"--viz-iteration must be in 1..{args.iterations}, got {args.viz_iteration}")
    if args.gain_hold < 1:
        parser.error(f"--gain-hold must be >= 1 tick, got {args.gain_hold}")
    if (args.defer_gain or args.gain_hold != 1) and args.continuous:
        parser.error("--defer-gain and --gain-hold need the sampled controller; drop --continuous")
    if args.walk is not None:
        if not 1 <= args.walk <= 3000:
            parser.error(f"--walk must be in 1..3000 strides, got {args.walk}")
        if args.continuous:
            parser.error("--walk needs the sampled controller; drop --continuous")
        if args.defer_gain or args.gain_hold != 1:
            parser.error(
                "--defer-gain and --gain-hold are for the trials of the nominal experiment; "
                "drop --walk"
            )
        if args.duration is not None:
            parser.error("--walk sets the run's length (STRIDES periods); drop --duration")
    elif args.perturb:
        parser.error("--perturb needs --walk (or see python -m robots.prosthesis.table3 --perturb)")
    check_learning_args(parser, args)
    if args.no_learning and args.learning != "paper":
        parser.error("--no-learning and --learning error contradict each other")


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


def _curve_line(trial: Trial) -> str:
    m = trial.metrics
    return (
        f"iteration {trial.index + 1:2d}: RMSE1/0.02m={m.rmse1_normalized:.4g} "
        f"RMSE2={m.rmse[1]:.4g} rad RMSE3={m.rmse[2]:.4g} rad | RMSU feedback="
        + "/".join(f"{x:.4g}" for x in m.rmsu_feedback)
        + " | RMSU total="
        + "/".join(f"{x:.4g}" for x in m.rmsu)
        + f" | recoveries={m.recoveries}"
    )


def _write_out(out: str, run: LearningRun, metrics: dict) -> None:
    final = run.final.result
    first = run.trials[0].result
    runs = {f"iteration {len(run.trials)}": final}
    if len(run.trials) > 1:
        runs = {"iteration 1": first, **runs}
    write_results(
        out,
        {
            "metrics.json": lambda p: write_json(p, metrics),
            "timeseries.csv": lambda p: write_timeseries(p, final),
            "fig3_grf.png": lambda p: figures.grf_figure(runs, p),
            "fig4_tracking.png": lambda p: figures.tracking_figure(runs, p),
            "fig5_control.png": lambda p: figures.control_figure(runs, p),
            "learning_curve.png": lambda p: figures.learning_curve_figure(metrics["iterations"], p),
        },
    )


def run(args: argparse.Namespace) -> int:
    """Run the experiment described by parsed ``args``; returns the exit status."""
    robot = leg_model()
    controller_robot = None
    if args.controller_urdf is not None:
        controller_robot = RobotModel.from_urdf(args.controller_urdf)
        if controller_robot.joint_names != robot.joint_names:
            raise ParameterError(
                f"--controller-urdf {args.controller_urdf}: joints {controller_robot.joint_names}"
                f" do not match the leg's {robot.joint_names}"
            )
    if args.out is not None:
        check_output_dir(args.out)
    if args.html is not None:
        check_output_file(args.html, "--html")
    if args.viz and args.port is not None:
        from viz.server import ensure_port_free

        ensure_port_free("127.0.0.1", args.port)
    if args.reference in REFERENCES:
        reference = REFERENCES[args.reference](strides=args.strides)
    elif args.reference is not None:
        reference = load_csv(args.reference, robot.joint_names, periodic=args.periodic)
    else:
        reference = default_reference(strides=args.strides)
    source = args.reference or "the default reference"
    check_position_limits(robot, reference, source)
    if args.walk is not None:
        return _walk(args, reference if args.reference is not None else None, controller_robot)
    duration = args.duration if args.duration is not None else reference.duration
    check_duration(reference, duration, source)
    if args.blend > 0:
        reference = BlendedTrajectory(reference, X_INITIAL[:3], X_INITIAL[3:], args.blend)
    say = (lambda *a, **k: None) if args.json else print
    report = feasibility_report(robot, reference, belt(robot))
    say("Reference feasibility (inverse dynamics + belt contact vs the URDF effort limits):")
    say(report.summary())
    if not report.within_limits:
        say("warning: the reference needs more effort than the limits allow; expect saturation")

    model_robot = controller_robot if controller_robot is not None else leg_model()
    device, estimator, tuning, margins, sensor = _measurement(args, model_robot, reference, say)
    learning_law = None
    if args.learning == "error":
        learning_law, _ = _error_learning(args, model_robot, reference, duration, tuning, device)
    run_ = nominal_experiment(
        reference,
        duration,
        args.iterations,
        learning=not args.no_learning,
        learning_law=learning_law,
        progress=not (args.quiet or args.json),
        on_trial=(lambda tr: say(_curve_line(tr))),
        max_step=args.max_step,
        control_period=None if args.continuous else args.control_period,
        sensor=sensor,
        device=None if device is None else device.device(leg_model()),
        estimator=estimator,
        tuning=tuning,
        pushes=tuple(args.push),
        controller_robot=model_robot,
        defer_gain=args.defer_gain,
        gain_hold=args.gain_hold,
    )
    metrics = run_.metrics_dict()
    metrics["rmsu_note"] = FEEDBACK_NOTE
    metrics["reference"] = args.reference or f"default ({args.strides} strides)"
    metrics.update(estimation_metrics(run_, device, args.estimator))
    metrics["gains"] = args.gains
    metrics["gain_timing"] = {"defer_gain": args.defer_gain, "gain_hold": args.gain_hold}
    if margins is not None:
        metrics["device_tuning"] = {
            **tuning.as_dict(),
            **{k: np.asarray(v).tolist() for k, v in margins._asdict().items()},
        }
    if args.out is not None:
        _write_out(args.out, run_, metrics)
    if args.json:
        print(json_text(metrics))
    else:
        print()
        first = "iteration 1 (no ILC yet)"
        if args.learning == "error":
            first = "iteration 1 (learned at its heel strikes already)"
        print(results_table(run_, first))
        print()
        print(FEEDBACK_NOTE)
        if device is not None or args.estimator != "ideal":
            print(estimation_line(args, metrics))
        if args.out is not None:
            print(f"results written to {args.out}/")
    if args.viz or args.html:
        _show(args, run_, robot)
    return 0


def _measurement(args: argparse.Namespace, model_robot: RobotModel, reference, say) -> tuple:
    """(device, estimator, tuning, margins, sensor) from the device and fault options."""
    device = device_from_args(args, args.control_period)
    estimator = build_estimator(args.estimator, model_robot, device, belt(model_robot))
    if args.gains == "device":
        on = device or IDEAL.with_(period=args.control_period)
        extra = added_delay(estimator)
        tuning = device_tuning(model_robot, reference(0.0)[0], on, added_delay=extra)
        margins = loop_margins(tuning, on, extra)
        say("device-aware gains: " + margins.describe())
    else:
        tuning, margins = TABLE2, None
    sensor = None
    if device is None:
        sensor = SensorModel(
            args.noise_q, args.noise_v, args.quantization, args.delay or 0, args.seed
        )
    return device, estimator, tuning, margins, sensor


def _error_learning(args, model_robot: RobotModel, reference, duration: float, tuning, device):
    """The error-driven stride learning for the PD-SDRE stack on ``model_robot``."""
    from robots.prosthesis.walking import leg_learning

    return leg_learning(
        "error",
        model_robot,
        reference,
        duration,
        tuning,
        LearningOptions.from_args(args),
        dt=args.control_period,
        device=device,
    )


def _walk(args: argparse.Namespace, base, controller_robot) -> int:
    """Continuous walking (``--walk``): one run of STRIDES strides; per-stride metrics."""
    from robots.prosthesis.walking import leg_walk, stride_line

    say = (lambda *a, **k: None) if args.json else print
    law = "pd-sdre-smc" if args.no_learning else args.learning
    model_robot = controller_robot if controller_robot is not None else leg_model()
    device, estimator, tuning, margins, sensor = _measurement(
        args, model_robot, base if base is not None else default_reference(1), say
    )
    walk_run = leg_walk(
        law,
        args.walk,
        perturbation=parse_perturbation(args.perturb),
        sensor=sensor,
        device=device,
        estimator=estimator,
        tuning=tuning,
        blend=args.blend,
        control_period=args.control_period,
        learning_options=LearningOptions.from_args(args),
        pushes=tuple(args.push),
        base=base,
        controller_urdf=args.controller_urdf,
        max_step=args.max_step,
    )
    metrics = walk_run.metrics_dict()
    metrics["rmsu_note"] = FEEDBACK_NOTE
    metrics["reference"] = args.reference or "default gait"
    metrics["perturbation"] = args.perturb or "none"
    metrics.update(estimation_metrics(walk_run, device, args.estimator))
    metrics["gains"] = args.gains
    if margins is not None:
        metrics["device_tuning"] = {**tuning.as_dict(), **{
            k: np.asarray(v).tolist() for k, v in margins._asdict().items()}}  # fmt: skip
    say(f"{walk_run.label}, continuous walking, {args.walk} stride(s):")
    for k, m in enumerate(walk_run.strides, start=1):
        say(stride_line(k, m))
    if walk_run.design is not None:
        d = walk_run.design
        say(
            f"learning gain {d.gain:g}: convergence factor rho = {d.factor:.3f} on the "
            f"controller's linearised loop at {d.phases} phases (Q-filter {d.q_cutoff:g} Hz)"
        )
    for event in [] if walk_run.learning is None else walk_run.learning.events:
        say(event.describe())
    if walk_run.learning is not None:
        skipped = [h for h in walk_run.learning.history if h.action == "skipped"]
        say(
            f"heel strikes: {len(walk_run.learning.history)} stride(s) closed, "
            f"{walk_run.learning.learned_strides} learned, {len(skipped)} skipped "
            "(the run's start before the first strike)"
        )
    if args.out is not None:
        strides = metrics["strides"]
        write_results(
            args.out,
            {
                "metrics.json": lambda p: write_json(p, metrics),
                "timeseries.csv": lambda p: write_timeseries(p, walk_run.result),
                "learning_curve_strides.png": lambda p: stride_curve_figure(
                    {walk_run.label: strides},
                    p,
                    ("hip", "thigh", "knee"),
                    normalised_first=True,
                    learning=metrics.get("learning"),
                ),
            },
            announce=say,
        )
    if args.json:
        print(json_text(metrics))
    if args.viz or args.html:
        from robots.prosthesis.playback import playback_of
        from viz import serve, write_html

        playback = playback_of(walk_run.result)
        robot = leg_model()
        if args.html:
            write_html(robot, playback, args.html)
            say(f"animated page of the walk written to {args.html}")
        if args.viz:
            serve(robot, playback, port=args.port, loop=args.loop,
                  announce=lambda text: print(text, file=sys.stderr if args.json else sys.stdout)
                  ).close()  # fmt: skip
    return 0


def _show(args: argparse.Namespace, run_: LearningRun, robot) -> None:
    from robots.prosthesis.playback import playback_of
    from viz import serve, write_html

    k = (args.viz_iteration or len(run_.trials)) - 1
    playback = playback_of(run_.trials[k].result)
    if args.html:
        write_html(robot, playback, args.html)
        if not args.json:
            print(f"animated page of iteration {k + 1} written to {args.html}")
    if args.viz:
        view = serve(
            robot,
            playback,
            port=args.port,
            loop=args.loop,
            announce=lambda text: print(text, file=sys.stderr if args.json else sys.stdout),
        )
        view.close()


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, run, and turn framework errors into one line on stderr."""
    parser = build_parser()
    args = parser.parse_args(argv)
    _check_args(parser, args)
    return cli.guarded(lambda: run(args))


if __name__ == "__main__":
    raise SystemExit(main())
