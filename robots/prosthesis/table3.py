"""Table 3 of the paper, reproduced: every controller on the same reference and x_initial.

``python -m robots.prosthesis.table3`` runs each controller of
:data:`robots.prosthesis.experiment.LEG_CONTROLLERS` on the nominal leg (URDF plant and model,
belt of Table 1, 1 kHz sampled control) from x_initial along the blended default
reference, and prints one markdown table: our value and the paper's beside it for each of
Table 3's metrics, with the reduction that ILC + PD-SDRE + SMC achieves over that
controller in brackets, (row − ILC) / row, ours and the paper's. RMSE_1 is divided by
0.02 m as in the paper. Table 3's RMSU is compared with our *feedback* RMSU (the
error-driven part: feedback + robust term), because the paper's 31.6 N hip RMSU cannot
include the ≈ 505 N weight that every total command carries; the total RMSU is listed
too. ``--out DIR`` writes table3.csv, table3.json and table3.md.
"""

from __future__ import annotations

import argparse
import math
from dataclasses import asdict, dataclass, replace
from operator import attrgetter

from app.build import build
from app.cli import common as cli
from app.cli.experiment import build_checked, reference_files, reference_note
from app.cli.options import (
    OFFLINE,
    add_experiment_options,
    add_reference_options,
    refuse_plant,
)
from app.cli.spec import experiment_spec
from app.output import (
    CsvColumn,
    check_output_dir,
    write_columns,
    write_json,
    write_results,
)
from app.registry import display_label
from app.spec import PINOCCHIO, ExperimentSpec, PlantSpec, ReferenceSpec, RobotSpec
from rbc.exceptions import ChoiceError, DivergenceError, NonFiniteError, ParameterError
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS as LEG_CSV_COLUMNS
from robots.prosthesis.experiment import GAITS, LEG_CONTROLLERS, PAPER_TABLE3
from robots.prosthesis.gains import GAINS, GAINS_SOURCE, TABLE2_ITERATIONS
from robots.prosthesis.metrics import OUTCOME_COLUMNS, flat_metrics
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import BLEND_TIME

#: Table 3's metrics: (our key, paper key, label).
PAPER_METRICS = (
    ("rmse1_normalized", "rmse1_normalized", "RMSE1 / 0.02 m"),
    ("rmse2", "rmse2", "RMSE2 [rad]"),
    ("rmse3", "rmse3", "RMSE3 [rad]"),
    ("rmsu1_feedback", "rmsu1", "RMSU1 fb [N]"),
    ("rmsu2_feedback", "rmsu2", "RMSU2 fb [N m]"),
    ("rmsu3_feedback", "rmsu3", "RMSU3 fb [N m]"),
)
#: Total-command RMSU (no paper counterpart).
TOTAL_METRICS = (
    ("rmsu1", "RMSU1 total [N]"),
    ("rmsu2", "RMSU2 total [N m]"),
    ("rmsu3", "RMSU3 total [N m]"),
)

#: The proposed controller, against which the reductions are computed.
PROPOSED = "ilc-pd-sdre-smc"

NOTE = (
    "Cells: ours [reduction by ILC + PD-SDRE + SMC over this row, (row - ILC)/row]; "
    "paper [the same from the paper's values]. RMSE1 is divided by 0.02 m (the paper's "
    "'maximal hip displacement'). 'RMSU fb' is the error-driven part of our command "
    "(feedback + SMC/robust term), compared with Table 3's RMSU; 'RMSU total' is the "
    "saturated command sent to the actuators, which includes u_add = G + R + T_e (the "
    "~505 N leg weight on the hip) and, for ILC, the learned H, or for the adaptive law "
    "Y theta_hat, or for computed torque the inverse dynamics."
)


@dataclass(frozen=True)
class Table3Row:
    """One controller's result.

    Attributes:
        name: Registry key.
        label: Display name.
        trials: Trials run (ILC iterations; 1 for the others).
        metrics: Final trial's metrics (robots.prosthesis.metrics.METRICS keys).
        paper: The paper's Table 3 values for this controller, or ``None``.
        saturation: Largest fraction of the run an actuator was saturated.
        recoveries: Riccati recoveries, all trials.
        gains: Where the gains come from.
        stopped: Why the run stopped before its end (a divergence), or "" (its metrics NaN).
    """

    name: str
    label: str
    trials: int
    metrics: dict[str, float]
    paper: dict[str, float] | None
    saturation: float
    recoveries: int
    gains: str
    stopped: str = ""


def parse_perturbation(text: str) -> dict[str, float]:
    """``"P1=1.3,P4=0.7"`` (or ``"all=1.3"``) → {name: factor}; errors list P1…P8."""
    out: dict[str, float] = {}
    for item in filter(None, (s.strip() for s in text.split(","))):
        name, sep, value = item.partition("=")
        if not sep:
            raise ParameterError(f"--perturb item {item!r} is not NAME=FACTOR")
        try:
            factor = float(value)
        except ValueError:
            raise ParameterError(
                f"--perturb factor of {name!r} is not a number: {value!r}"
            ) from None
        names = P_NAMES if name == "all" else (name,)
        for n in names:
            if n not in P_NAMES:
                raise ChoiceError("parameter", n, (*P_NAMES, "all"))
            out[n] = factor
    return out


def add_perturb_option(parser, what: str = "the plant") -> None:
    """``--perturb P1=1.3,...``: the plant's parameters scaled (:func:`parse_perturbation`)."""
    parser.add_argument(
        "--perturb",
        metavar="P1=1.3,...",
        default="",
        help=f"{what} with P_i scaled by these factors ('all=1.3' scales P1…P8); the "
        "controller keeps the nominal model (default: none)",
    )


def table_spec(
    duration: float | None = None,
    strides: int = 4,
    perturbation: dict[str, float] | None = None,
    plant: PlantSpec = PINOCCHIO,
) -> ExperimentSpec:
    """The table's experiment before each row picks its law: the leg from x_initial.

    Args:
        duration: Trial length [s] (default: the reference's).
        strides: Strides of the designed gait.
        perturbation: Plant parameter factors, e.g. ``{"P1": 1.3}``
            (:class:`~robots.prosthesis.plant.PerturbedLegPlant`); None: the URDF leg.
        plant: The simulated leg's engine (Pinocchio or MuJoCo).
    """
    return ExperimentSpec(
        RobotSpec(definition=LEG, perturbation=dict(perturbation or {})),
        ReferenceSpec(duration=duration, strides=strides),
        plant=plant,
    )


def row_spec(base: ExperimentSpec, name: str, iterations: int) -> ExperimentSpec:
    """``base`` for the law ``name``: ``iterations`` trials if it learns, else one."""
    learns = LEG_CONTROLLERS.entry(name).learns
    return replace(
        base,
        controller=replace(base.controller, name=name, law_gains=GAINS),
        learning=replace(base.learning, iterations=iterations if learns else 1),
    )


def run_table(
    names: list[str] | tuple[str, ...] = LEG_CONTROLLERS.names,
    duration: float | None = None,
    iterations: int = TABLE2_ITERATIONS,
    strides: int = 4,
    progress: bool = False,
    log=None,
    perturbation: dict[str, float] | None = None,
    plant: PlantSpec = PINOCCHIO,
    *,
    base: ExperimentSpec | None = None,
) -> list[Table3Row]:
    """Run every controller in ``names`` and collect the rows (in order).

    Args:
        names: Registry keys of the controllers.
        duration: Trial length [s] (default: the reference's).
        iterations: Trials of the learning controllers.
        strides: Strides of the default reference.
        progress: Progress bars on stderr.
        log: Called with a line per finished controller.
        perturbation: Plant parameter factors, e.g. ``{"P1": 1.3}``: every controller
            then runs on :class:`~robots.prosthesis.plant.PerturbedLegPlant` (equation (2)
            with the perturbed P) while keeping the nominal model. None: nominal URDF plant.
        plant: The simulated leg's engine (Pinocchio or MuJoCo).
        base: The experiment every row shares (reference, device, estimator, gains,
            plant: e.g. the command's options); given, it replaces ``duration``,
            ``strides``, ``perturbation`` and ``plant``.
    """
    if base is None:
        base = table_spec(duration, strides, perturbation, plant)
    base = replace(base, output=replace(base.output, progress=progress))
    device_gains = base.controller.gains == "device"
    rows = []
    for name in names:
        e = LEG_CONTROLLERS.entry(name)
        source = GAINS_SOURCE[name]
        paper = dict(PAPER_TABLE3[e.label]) if e.label in PAPER_TABLE3 else None
        gains = source.replace("Table 2", "device-aware") if device_gains else source
        try:
            run = build(row_spec(base, name, iterations)).run().run
        except (DivergenceError, NonFiniteError) as exc:  # an outcome of this row, not an error
            nan = dict.fromkeys(CSV_METRICS, float("nan"))
            label = display_label(name, GAINS)
            rows.append(Table3Row(name, label, 0, nan, paper, float("nan"), 0, gains, str(exc)))
            if log is not None:
                log(f"{name}: stopped ({exc})")
            continue
        m = run.final.metrics
        rows.append(
            Table3Row(
                name,
                display_label(name, GAINS),
                len(run.trials),
                flat_metrics(m),
                paper,
                float(max(m.saturation_fraction)),
                int(sum(tr.metrics.recoveries for tr in run.trials)),
                gains,
            )
        )
        if log is not None:
            log(f"{name}: done ({len(run.trials)} trial(s))")
    return rows


def _fmt(x: float | None) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "—"
    return f"{x:.4g}"


def _reduction(row_value: float, proposed_value: float) -> str:
    if row_value == 0:
        return "—"
    return f"{100 * (row_value - proposed_value) / row_value:+.1f} %"


def markdown(rows: list[Table3Row]) -> str:
    """The side-by-side markdown table (see :data:`NOTE`)."""
    ours0 = next((r for r in rows if r.name == PROPOSED and not r.stopped), None)
    paper0 = PAPER_TABLE3["ILC + PD-SDRE + SMC"]
    head = ["controller", "trials"]
    for _, _, label in PAPER_METRICS:
        head += [f"{label} ours", "paper"]
    head += [label for _, label in TOTAL_METRICS] + ["max saturated", "recoveries"]
    lines = ["| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for r in rows:
        if r.stopped:
            cells = [r.label, f"stopped: {r.stopped}"] + ["—"] * (len(head) - 2)
            lines.append("| " + " | ".join(cells) + " |")
            continue
        cells = [r.label, str(r.trials)]
        for key, pkey, _ in PAPER_METRICS:
            ours = _fmt(r.metrics[key])
            if ours0 is not None and r is not ours0:
                ours += f" [{_reduction(r.metrics[key], ours0.metrics[key])}]"
            if r.paper is None:
                paper = "—"
            else:
                paper = _fmt(r.paper[pkey])
                if r.name != PROPOSED:
                    paper += f" [{_reduction(r.paper[pkey], paper0[pkey])}]"
            cells += [ours, paper]
        cells += [_fmt(r.metrics[k]) for k, _ in TOTAL_METRICS]
        cells += [f"{100 * r.saturation:.1f} %", str(r.recoveries)]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: Metric columns of table3.csv.
CSV_METRICS = (*(k for k, _, _ in PAPER_METRICS), *(k for k, _ in TOTAL_METRICS), "peak_grf")

#: Columns of table3.csv, one row per controller: metrics, the paper's values, saturation,
#: gains.
CSV_COLUMNS = (
    CsvColumn("controller", attrgetter("name")),
    CsvColumn("label", attrgetter("label")),
    CsvColumn("trials", attrgetter("trials")),
    *(CsvColumn(k, lambda r, k=k: r.metrics[k]) for k in CSV_METRICS),
    *(
        CsvColumn(f"paper_{p}", lambda r, p=p: "" if r.paper is None else r.paper[p])
        for _, p, _ in PAPER_METRICS
    ),
    *OUTCOME_COLUMNS,
    CsvColumn("gains", attrgetter("gains")),
)


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("", "Table 3: every controller on the designed gait, 10 ILC trials"),
    (
        "--reference human --device osl --estimator ekf --gains device",
        "the human gait on the OSL-class device, EKF, device-aware gains",
    ),
    ("--perturb all=1.3 --controllers ilc-pd-sdre-smc,lqr", "two laws on a plant 30 % heavier"),
    (
        "--reference robots/prosthesis/data/human_gait.csv --periodic --out out/table3",
        "a gait CSV (one stride, repeated); writes the tables and reference.csv",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.table3", __doc__.splitlines()[0], EXAMPLES)
    names = LEG_CONTROLLERS.names
    cli.add_names_option(p, "--controllers", names, names, "controllers")
    cli.add_duration_option(p, None, "trial length [s] (default: the reference's, 4.8 s)")
    cli.add_iterations_option(
        p, TABLE2_ITERATIONS, "ILC trials of the learning controller (default: %(default)s)"
    )
    add_reference_options(p, GAITS, columns=LEG_CSV_COLUMNS, strides=4, blend=BLEND_TIME)
    add_perturb_option(p, "run every controller on a plant")
    cli.add_output_options(
        p,
        "table3.csv, table3.json, table3.md and reference.csv",
        quiet="no progress lines on stderr",
    )
    add_experiment_options(p, OFFLINE, "Table 2", plant=True)
    return p


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The experiment every row shares, of the parsed options."""
    perturbation = parse_perturbation(args.perturb)
    if perturbation:
        refuse_plant(args, "--perturb: " + PLANT_REFUSAL)
    robot = RobotSpec(definition=LEG, perturbation=perturbation)
    return experiment_spec(args, robot, controller=PROPOSED)


def run(args: argparse.Namespace) -> int:
    """Run the comparison described by parsed ``args``; returns the exit status."""
    import sys

    names = cli.parse_names(args.controllers, "--controllers", LEG_CONTROLLERS.names, "controller")
    cli.check_duration_option(args.duration)
    if args.iterations < 1 or args.strides < 1:
        raise ParameterError("--iterations and --strides must be >= 1")
    if args.out is not None:  # before any run
        check_output_dir(args.out)
    log = None if args.quiet else (lambda s: print(s, file=sys.stderr, flush=True))
    base = spec_from_args(args)
    reference = build_checked(base).reference  # every bad option, before any run
    rows = run_table(names, iterations=args.iterations, log=log, base=base)
    text = markdown(rows)
    print(text)
    print()
    print(NOTE)
    if args.out is not None:
        data = {
            "settings": vars(args),
            "note": NOTE,
            "gains": asdict(GAINS),
            "rows": [asdict(r) for r in rows],
        }
        write_results(
            args.out,
            {
                "table3.csv": lambda p: write_columns(p, CSV_COLUMNS, rows),
                "table3.json": lambda p: write_json(p, data),
                "table3.md": lambda p: p.write_text(text + "\n\n" + NOTE + "\n", encoding="utf-8"),
                **reference_files(reference),
            },
            announce=print,
        )
        print(reference_note(reference, args.out))
    return 0


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run)


if __name__ == "__main__":
    raise SystemExit(main())
