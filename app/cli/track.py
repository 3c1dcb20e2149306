"""``python -m app.track``: any fixed-base URDF robot follows a joint-space reference.

The command loads the robot (revolute, continuous, prismatic, fixed and mimic joints, see
:mod:`rbc.model`; meshes are never loaded, so missing mesh files do not matter), reads the
reference CSV (column ``t`` [s] and one column per driving joint, SI units) or builds one
(``--reference auto``, :mod:`rbc.auto_reference`), derives the nominal tuning from the robot
(:mod:`app.tuning`, overridable with ``--tuning FILE.toml``) and runs ``--iterations`` ILC
trials of ILC + PD-SDRE + SMC (``--controller`` picks another law) with saturation at the
URDF's effort limits and, optionally, a plane contact. The controller is sampled at 1 kHz
with the command held between ticks, as for the leg. The options become an
:class:`app.spec.ExperimentSpec` (:func:`spec_from_args`) run by :func:`app.build.build`.
"""

from __future__ import annotations

import argparse
import os

from app.cli import common as cli
from app.cli.common import OneLineParser
from app.cli.experiment import Presenter, run_command
from app.cli.options import (
    OFFLINE,
    add_description_options,
    add_experiment_options,
    add_learning_options,
    add_reference_options,
    add_viewer_options,
    advanced_group,
    estimation_line,
)
from app.cli.spec import experiment_spec
from app.definition import DEFAULT_CONTROLLER, ITERATIONS
from app.registry import TRACK_CONTROLLERS
from app.result import ExperimentResult
from app.spec import ContactSpec, ExperimentSpec, RobotSpec
from app.trials import CONTROL_PERIOD, Trial
from rbc.model import RobotModel, joint_kinds
from rbc.simulation import INTEGRATORS


def build_parser(
    prog: str = "python -m app.track",
    description: str | None = None,
    urdf_default: str | None = None,
    reference_default: str | None = None,
) -> argparse.ArgumentParser:
    """The command's options; a robot's ``run`` module passes its shipped files as defaults."""
    module = prog.removeprefix("python -m ")
    p = OneLineParser(
        prog=prog,
        description=description or __doc__.splitlines()[0],
        epilog=cli.examples_epilog(module, examples_of(module, urdf_default)),
    )
    add_robot_options(p, urdf_default, reference_default)
    add_law_options(p)
    p.add_argument(
        "--iterations",
        type=int,
        default=ITERATIONS,
        metavar="N",
        help="ILC trials (default: %(default)s)",
    )
    p.add_argument(
        "--tuning",
        metavar="TOML",
        default=None,
        help="override the default tuning; keys Q, R, alpha, gamma, k_d, phi, "
        "omega, zeta, and effort_limit (the robot's, per joint; see "
        "app/tuning.py)",
    )
    p.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="trial length [s] (default: the reference's length)",
    )
    p.add_argument(
        "--normalisation",
        type=float,
        default=1.0,
        metavar="X",
        help="divisor of RMSE_1 for rmse1_normalized (default: %(default)s)",
    )
    advanced_group(p).add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD,
        metavar="S",
        help="controller period [s], command held between ticks (default: %(default)s)",
    )
    cli.add_output_options(
        p, "metrics.json, timeseries.csv and reference.csv", json="the metrics JSON on stdout"
    )
    add_learning_options(
        p,
        "continuous walking: one run of STRIDES periods of a periodic reference "
        "(--periodic), no reset, learning at every heel strike; per-stride metrics "
        "(--iterations does not apply)",
        "heel strikes from the contact force with --contact-frame (else the reference's phase)",
    )
    add_experiment_options(p, OFFLINE, "the tuning rule of app/tuning.py (or --tuning)", plant=True)
    add_viewer_options(p)
    add_contact_options(p)
    return p


def examples_of(module: str, urdf_default: str | None) -> tuple[tuple[str, str], ...]:
    """``--help``'s examples of ``python -m module`` (a robot's own command has its URDF)."""
    urdf = "" if urdf_default else "--urdf urdf/arm6.urdf "
    return (
        (f"{urdf}--reference auto", "an automatic reference, 3 ILC trials"),
        (
            f"{urdf}--reference auto --device osl --estimator ekf --gains device",
            "the OSL-class device with the EKF and device-aware gains",
        ),
        (
            f"{urdf}--reference auto --out out/track",
            "writes metrics.json, timeseries.csv and reference.csv (read it back with "
            "--reference out/track/reference.csv --periodic)",
        ),
    )


def add_robot_options(
    p: argparse.ArgumentParser, urdf_default: str | None, reference_default: str | None
) -> None:
    """``--urdf``, ``--reference``, ``--fixed-base``, ``--armature``, ``--integrator``."""
    p.add_argument(
        "--urdf",
        metavar="PATH",
        default=urdf_default,
        help="fixed-base URDF (revolute, continuous, prismatic, fixed and mimic "
        "joints)" + (" (default: the shipped one)" if urdf_default else " (or --robot)"),
    )
    add_description_options(p)
    add_reference_options(p, default=reference_default, required=reference_default is None)
    p.add_argument(
        "--fixed-base",
        dest="base",
        action="store_const",
        const="fixed",
        help="the same as --base fixed",
    )
    p.add_argument(
        "--armature",
        type=float,
        nargs="+",
        default=None,
        metavar="X",
        help="rotor inertia added to M's diagonal [kg m² or kg], one value or n",
    )
    advanced_group(p).add_argument(
        "--integrator",
        default="auto",
        metavar="NAME",
        help="plant integrator, one of: "
        + ", ".join(INTEGRATORS)
        + " (default: %(default)s: Radau for a stiff plant, else RK45)",
    )


def add_law_options(p: argparse.ArgumentParser) -> None:
    """Add ``--controller`` and ``--q0`` (checked by :func:`check_law_args`)."""
    p.add_argument(
        "--controller",
        default=DEFAULT_CONTROLLER,
        metavar="NAME",
        help="control law, one of: " + ", ".join(TRACK_CONTROLLERS) + " (default: %(default)s)",
    )
    p.add_argument(
        "--q0",
        type=float,
        nargs="+",
        default=None,
        metavar="X",
        help="initial positions (n values) or positions and velocities (2n); "
        "default: the reference's first sample and velocity",
    )


def add_contact_options(p: argparse.ArgumentParser) -> None:
    """Add the contact options (``--contact-frame`` …; read by :func:`contact_spec`)."""
    c = p.add_argument_group("contact (a spring plane z = height under one frame)")
    c.add_argument("--contact-frame", metavar="F", default=None, help="URDF frame in contact")
    c.add_argument(
        "--plane-height",
        type=float,
        default=None,
        metavar="Z",
        help="world z of the plane [m] (default: 0)",
    )
    c.add_argument(
        "--stiffness",
        type=float,
        default=None,
        metavar="K",
        help="plane stiffness [N/m] (default: 1e4)",
    )
    c.add_argument(
        "--friction",
        type=float,
        default=None,
        metavar="B",
        help="tangential / normal force ratio [-] (default: 0)",
    )


def check_contact_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for contact options without ``--contact-frame`` (the spec checks values)."""
    if args.contact_frame is None:
        given = [
            o
            for o, v in (
                ("--plane-height", args.plane_height),
                ("--stiffness", args.stiffness),
                ("--friction", args.friction),
            )
            if v is not None
        ]
        if given:
            parser.error(f"{', '.join(given)} need(s) --contact-frame")


def contact_spec(args: argparse.Namespace) -> ContactSpec | None:
    """The contact of ``--contact-frame`` (None without one), unset values at their defaults."""
    if args.contact_frame is None:
        return None
    defaults = ContactSpec(args.contact_frame)
    return ContactSpec(
        args.contact_frame,
        defaults.height if args.plane_height is None else args.plane_height,
        defaults.stiffness if args.stiffness is None else args.stiffness,
        defaults.friction if args.friction is None else args.friction,
    )


def units(robot: RobotModel) -> list[tuple[str, str]]:
    """(position unit, effort unit) per joint."""
    return [("m", "N") if k == "prismatic" else ("rad", "N m") for k in joint_kinds(robot)]


def curve_line(trial: Trial) -> str:
    """One finished trial: RMSE and feedback RMSU per joint, recoveries."""
    m = trial.metrics
    return (
        f"iteration {trial.index + 1:2d}: RMSE="
        + "/".join(f"{x:.3g}" for x in m.rmse)
        + " | RMSU feedback="
        + "/".join(f"{x:.3g}" for x in m.rmsu_feedback)
        + f" | recoveries={m.recoveries}"
    )


def results_table(result: ExperimentResult) -> str:
    """Markdown table per joint: RMSE, RMSU total and feedback, time saturated."""
    m = result.final_metrics
    where = (
        f"stride {len(result.run.strides)} of a continuous walk"
        if result.walked
        else f"iteration {len(result.run.trials)}"
    )
    lines = [
        f"| joint | RMSE | RMSU total | RMSU feedback | time saturated |  "
        f"({result.controller_name}, {where})",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for j, (name, (pu, eu)) in enumerate(
        zip(result.robot.joint_names, units(result.robot), strict=True)
    ):
        lines.append(
            f"| {name} | {m.rmse[j]:.4g} {pu} | {m.rmsu[j]:.4g} {eu} | "
            f"{m.rmsu_feedback[j]:.4g} {eu} | {100 * m.saturation_fraction[j]:.1f}% |"
        )
    return "\n".join(lines)


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for options that only make sense together (the spec checks values)."""
    check_contact_args(parser, args)
    if (args.urdf is None) == (args.robot is None):
        parser.error("give one of --urdf PATH or --robot NAME")
    for folder in args.package_dir or []:
        if not os.path.isdir(folder):
            parser.error(f"--package-dir {folder!r} is not a folder")
    if args.walk is not None and not args.periodic:
        parser.error(
            "--walk needs a periodic reference: give --periodic (one period in "
            "the CSV, last row = first row)"
        )


def robot_spec(args: argparse.Namespace) -> RobotSpec:
    """The URDF robot of the options (its base, armature and contact)."""
    return RobotSpec(
        urdf=args.urdf,
        contact=contact_spec(args),
        base=args.base,
        armature=None if args.armature is None else tuple(args.armature),
        name=args.robot,
        joint_limits=args.joint_limits,
    )


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The experiment of the parsed options."""
    return experiment_spec(args, robot_spec(args))


def summary(result: ExperimentResult, metrics: dict) -> str:
    """The text report: the tuning, the results table, the estimator line."""
    spec = result.experiment.spec
    lines = [
        "tuning: omega = "
        + ", ".join(f"{w:.3g}" for w in result.tuning.omega)
        + " rad/s, zeta = "
        + f"{result.tuning.zeta:g}",
        results_table(result),
    ]
    if spec.device.model != "ideal" or spec.estimator.name != "ideal":
        lines.append(estimation_line(metrics, spec.device.model))
    return "\n".join(lines)


def stride_line(k: int, m) -> str:
    """One stride of a walk: RMSE and feedback RMSU per joint."""
    return (
        f"stride {k:3d}: RMSE="
        + "/".join(f"{x:.3g}" for x in m.rmse)
        + " | RMSU feedback="
        + "/".join(f"{x:.3g}" for x in m.rmsu_feedback)
    )


PRESENTER = Presenter(curve_line, stride_line, summary)


def run(args: argparse.Namespace) -> int:
    """Run the experiment of parsed ``args``; returns the exit status."""
    if args.robot is not None:  # the public robot's meshes for --html / --viz
        from app.public_robots import public_robot

        args.package_dir = [*(args.package_dir or []), *public_robot(args.robot).package_dirs]
    return run_command(args, spec_from_args(args), PRESENTER)


def main(
    argv: list[str] | None = None,
    *,
    prog: str = "python -m app.track",
    description: str | None = None,
    urdf_default: str | None = None,
    reference_default: str | None = None,
) -> int:
    """Entry point: parse, run, and turn framework errors into one line on stderr."""
    parser = build_parser(prog, description, urdf_default, reference_default)
    return cli.command_main(parser, run, argv, check=check_args)
