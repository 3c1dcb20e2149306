"""The leg in continuous walking: N strides on the belt, learning between strides.

``python -m robots.prosthesis.walking --strides 20 --perturb all=1.3`` walks every law of
:data:`DEFAULT_LAWS` in one run each of N strides from x_initial along the blended default
reference (no reset; 1 kHz sampled control; heel strikes from the controller's belt
model), on the nominal leg or a changed plant (``--perturb``, as in
:mod:`robots.prosthesis.table3`, the controllers keeping the nominal model), and prints
each law's RMSE and feedback RMSU at stride 1 and stride N, the reduction from stride 1 and
the ratio to rule (27) at the same stride. ``--out DIR`` writes walking.json (every stride
of every law) and learning_curve_strides.png.

The laws: ``error`` — error-driven ILC + PD-SDRE + SMC (:mod:`controllers.error_ilc`, gain
from the convergence condition); ``paper`` — the paper's rule (27) per stride + PD-SDRE +
SMC; and any non-learning law of :data:`robots.prosthesis.experiment.LEG_CONTROLLERS` (computed
torque, the adaptive impedance law, ...), which learns nothing between strides (the
adaptive law adapts within the run).
"""

from __future__ import annotations

import argparse
import sys
from dataclasses import replace

from app.build import run as run_spec
from app.cli import common as cli
from app.cli.experiment import build_checked, reference_files, reference_note
from app.cli.options import (
    OFFLINE,
    add_experiment_options,
    add_reference_options,
    refuse_plant,
)
from app.cli.spec import experiment_spec
from app.figures import stride_curve_figure
from app.learning import LEARNING_DEFAULTS, LEARNING_KINDS, STARTS, LearningOptions
from app.output import check_output_dir, write_json, write_results
from app.spec import PINOCCHIO, ExperimentSpec, LearningSpec, PlantSpec, RobotSpec
from app.trials import CONTROL_PERIOD
from app.tuning import Tuning
from app.walking import WalkRun
from rbc.exceptions import ChoiceError, DivergenceError, NonFiniteError, ParameterError
from rbc.faults import Push, SensorModel
from rbc.trajectory import Trajectory
from robots.prosthesis.definition import JOINTS, LEARNING_LABELS, LEG
from robots.prosthesis.experiment import (
    CSV_COLUMNS,
    GAITS,
    LEG_CONTROLLERS,
    leg_spec,
    pd_sdre_name,
)
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import BLEND_TIME
from robots.prosthesis.table3 import add_perturb_option, parse_perturbation

#: Laws that can walk: the learning ones and the registry's non-learning ones.
LAWS = (*LEARNING_KINDS, *(name for name, e in LEG_CONTROLLERS.items() if not e.learns))

#: What ``python -m robots.prosthesis.walking`` compares by default.
DEFAULT_LAWS = ("error", "paper", "computed-torque", "adaptive-impedance")


def law_label(name: str) -> str:
    """Display name of a walking law."""
    return LEARNING_LABELS[name] if name in LEARNING_LABELS else LEG_CONTROLLERS[name].label


def walk_spec(
    law: str,
    strides: int,
    *,
    perturbation: dict[str, float] | None = None,
    sensor: SensorModel | None = None,
    blend: float = BLEND_TIME,
    control_period: float = CONTROL_PERIOD,
    learning_options: LearningOptions = LEARNING_DEFAULTS,
    pushes: tuple[Push, ...] = (),
    base: Trajectory | None = None,
    controller_urdf: str | None = None,
    tuning: Tuning = TABLE2,
    plant: PlantSpec = PINOCCHIO,
) -> ExperimentSpec:
    """The :class:`app.spec.ExperimentSpec` of the leg walking ``strides`` strides under ``law``.

    Args:
        law: One of :data:`LAWS`.
        strides: Number of strides N ≥ 1 (1.2 s each).
        perturbation: Plant parameter factors (``{"P1": 1.3}``) for
            :class:`~robots.prosthesis.plant.PerturbedLegPlant`; None: the URDF leg.
        sensor: What the controller measures (noise, quantisation, delay).
        blend: Blend from x_initial into the gait [s] (0: none).
        control_period: Controller period [s].
        learning_options: The stride clock and the error-driven design's settings.
        pushes: Force impulses on the plant.
        base: The periodic gait to walk (one stride); default the designed gait.
        controller_urdf: The controller's model from another URDF (a wrong model).
        tuning: The PD-SDRE family's tuning (default Table 2; e.g. device-aware gains).
        plant: The simulated leg's engine.

    Raises:
        ChoiceError: An unknown law (the message lists :data:`LAWS`).
    """
    if law not in LAWS:
        raise ChoiceError("walking law", law, LAWS)
    learns = law in LEARNING_KINDS
    learning = LearningSpec(kind=law if learns else "paper", walk=strides, options=learning_options)
    return leg_spec(
        pd_sdre_name(True) if learns else law,
        base,
        None,
        None,
        blend=blend,
        strides=strides,
        learning=learning,
        perturbation=perturbation,
        sensor=sensor,
        control_period=control_period,
        pushes=pushes,
        controller_urdf=controller_urdf,
        tuning=tuning,
        plant=plant,
    )


def law_walk_spec(base: ExperimentSpec, law: str, strides: int) -> ExperimentSpec:
    """``base`` (reference, device, estimator, gains, plant) walking ``strides`` under ``law``.

    Raises:
        ChoiceError: An unknown law (the message lists :data:`LAWS`).
    """
    if law not in LAWS:
        raise ChoiceError("walking law", law, LAWS)
    learns = law in LEARNING_KINDS
    learning = replace(base.learning, kind=law if learns else "paper", walk=strides)
    name = pd_sdre_name(True) if learns else law
    return replace(base, controller=replace(base.controller, name=name), learning=learning)


def leg_walk(law: str, strides: int, **kwargs) -> WalkRun:
    """Walk the leg ``strides`` strides under ``law`` in one run from x_initial.

    Args:
        law: One of :data:`LAWS`.
        strides: Number of strides N ≥ 1 (1.2 s each).
        **kwargs: :func:`walk_spec`'s (perturbation, sensor, blend, plant, ...).

    Raises:
        ChoiceError: An unknown law (the message lists :data:`LAWS`).
        ParameterError: An invalid spec (every problem in one message).
    """
    return run_spec(walk_spec(law, strides, **kwargs)).run


def stride_line(k: int, m) -> str:
    """One stride's metrics on one line."""
    return (
        f"stride {k:3d}: RMSE1/0.02m={m.rmse1_normalized:.3g} RMSE2={m.rmse[1]:.3g} rad "
        f"RMSE3={m.rmse[2]:.3g} rad | RMSU feedback="
        + "/".join(f"{x:.3g}" for x in m.rmsu_feedback)
    )


def _ratio(a: float, b: float) -> str:
    return "—" if b == 0 else f"{a / b:.3g}x"


def comparison_table(runs: dict[str, WalkRun]) -> str:
    """Markdown: stride 1 and stride N per law, reduction from stride 1, ratio to rule (27)."""
    paper = runs.get("paper")
    lines = [
        "| law | stride | RMSE1 / 0.02 m | RMSE2 [rad] | RMSE3 [rad] | RMSU fb (N, N m, N m) "
        "| stride 1 / stride N (hip, thigh, knee) | rule (27) / this at stride N |",
        "| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for name, run in runs.items():
        for k, m in ((1, run.first), (len(run.strides), run.last)):
            cells = [
                run.label if k == 1 else "",
                str(k),
                f"{m.rmse1_normalized:.3g}",
                f"{m.rmse[1]:.3g}",
                f"{m.rmse[2]:.3g}",
                ", ".join(f"{x:.3g}" for x in m.rmsu_feedback),
            ]
            if k == 1:
                cells += ["", ""]
            else:
                cells.append(
                    ", ".join(_ratio(a, b) for a, b in zip(run.first.rmse, m.rmse, strict=True))
                )
                cells.append(
                    "—"
                    if paper is None or name == "paper"
                    else ", ".join(
                        _ratio(a, b) for a, b in zip(paper.last.rmse, m.rmse, strict=True)
                    )
                )
            lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("--strides 20 --perturb all=1.3", "every default law, 20 strides, a plant 30 % heavier"),
    (
        "--reference human --laws error,paper --strides 10",
        "the two learning laws on the human gait",
    ),
    (
        "--device osl --estimator ekf --gains device --laws error --strides 10",
        "error-driven learning on the OSL-class device with the EKF",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.walking", __doc__.splitlines()[0], EXAMPLES)
    cli.add_names_option(p, "--laws", LAWS, DEFAULT_LAWS, "laws")
    add_reference_options(
        p,
        GAITS,
        columns=CSV_COLUMNS,
        strides=20,
        strides_help="strides walked, each one period of the reference",
        blend=BLEND_TIME,
    )
    add_perturb_option(p)
    p.add_argument("--ilc-start", choices=STARTS, default="zero",
                   help="error-driven memory before stride 1: zero, or the model's D_d "
                   "(default: %(default)s)")  # fmt: skip
    cli.add_output_options(
        p, "walking.json, learning_curve_strides.png and reference.csv", "no progress lines"
    )
    add_experiment_options(p, OFFLINE, "Table 2", plant=True)
    return p


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The experiment every law walks, of the parsed options (the first law's)."""
    first = cli.parse_names(args.laws, "--laws", LAWS, "walking law")[0]
    perturbation = parse_perturbation(args.perturb)
    if perturbation:
        refuse_plant(args, "--perturb: " + PLANT_REFUSAL)
    base = experiment_spec(args, RobotSpec(definition=LEG, perturbation=perturbation))
    return law_walk_spec(base, first, args.strides)


def run(args: argparse.Namespace) -> int:
    """Walk every law of ``args``; returns the exit status."""
    names = cli.parse_names(args.laws, "--laws", LAWS, "walking law")
    if args.strides < 1:
        raise ParameterError(f"--strides must be >= 1, got {args.strides}")
    if args.out is not None:
        check_output_dir(args.out)
    base = spec_from_args(args)
    reference = build_checked(base).reference  # every bad option, before any walk
    runs: dict[str, WalkRun] = {}
    stopped: dict[str, str] = {}  # a law whose walk diverged: an outcome, not an error
    for name in names:
        try:
            runs[name] = run_spec(law_walk_spec(base, name, args.strides)).run
        except (DivergenceError, NonFiniteError) as exc:
            stopped[name] = str(exc)
            print(f"{law_label(name)}: stopped ({exc})", file=sys.stderr, flush=True)
            continue
        if not args.quiet:
            print(f"{law_label(name)}: {args.strides} strides walked", file=sys.stderr, flush=True)
    print(comparison_table(runs))
    for name, why in stopped.items():
        print(f"{law_label(name)}: stopped: {why}")
    for run_ in runs.values():
        for event in [] if run_.learning is None else run_.learning.events:
            print(f"{run_.label}: {event.describe()}")
        if run_.design is not None:
            print(f"{run_.label}: {run_.design.describe()}")
    if args.out is not None:
        data = {
            "settings": vars(args),
            "laws": {name: run_.metrics_dict() for name, run_ in runs.items()},
            "stopped": stopped,
        }
        curves = {run_.label: run_.metrics_dict()["strides"] for run_ in runs.values()}
        write_results(
            args.out,
            {
                "walking.json": lambda p: write_json(p, data),
                "learning_curve_strides.png": lambda p: stride_curve_figure(
                    curves, p, JOINTS, normalised_first=True
                ),
                **reference_files(reference),
            },
            announce=print,
        )
        print(reference_note(reference, args.out))
    return 0


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run, cli.check_noise_options)


if __name__ == "__main__":
    raise SystemExit(main())
