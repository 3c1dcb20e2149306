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
from dataclasses import asdict, dataclass
from operator import attrgetter

from app.cli import common as cli
from app.cli.options import add_plant_options, refuse_plant
from app.cli.spec import plant_spec
from app.output import (
    CsvColumn,
    check_output_dir,
    write_columns,
    write_json,
    write_results,
)
from app.registry import display_label
from app.spec import PINOCCHIO, PlantSpec
from rbc.exceptions import ChoiceError, ParameterError
from robots.prosthesis.experiment import LEG_CONTROLLERS, PAPER_TABLE3, run_controller
from robots.prosthesis.gains import GAINS, GAINS_SOURCE, TABLE2_ITERATIONS
from robots.prosthesis.metrics import OUTCOME_COLUMNS, flat_metrics
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import blended_reference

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
    """

    name: str
    label: str
    trials: int
    metrics: dict[str, float]
    paper: dict[str, float] | None
    saturation: float
    recoveries: int
    gains: str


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


def run_table(
    names: list[str] | tuple[str, ...] = LEG_CONTROLLERS.names,
    duration: float | None = None,
    iterations: int = TABLE2_ITERATIONS,
    strides: int = 4,
    progress: bool = False,
    log=None,
    perturbation: dict[str, float] | None = None,
    plant: PlantSpec = PINOCCHIO,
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
    """
    reference = blended_reference(strides)
    duration = reference.duration if duration is None else duration
    rows = []
    for name in names:
        e = LEG_CONTROLLERS.entry(name)
        run = run_controller(
            name,
            reference,
            duration,
            iterations,
            gains=GAINS,
            progress=progress,
            perturbation=perturbation,
            plant=plant,
        )
        m = run.final.metrics
        rows.append(
            Table3Row(
                name,
                display_label(name, GAINS),
                len(run.trials),
                flat_metrics(m),
                dict(PAPER_TABLE3[e.label]) if e.label in PAPER_TABLE3 else None,
                float(max(m.saturation_fraction)),
                int(sum(tr.metrics.recoveries for tr in run.trials)),
                GAINS_SOURCE[name],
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
    ours0 = next((r for r in rows if r.name == PROPOSED), None)
    paper0 = PAPER_TABLE3["ILC + PD-SDRE + SMC"]
    head = ["controller", "trials"]
    for _, _, label in PAPER_METRICS:
        head += [f"{label} ours", "paper"]
    head += [label for _, label in TOTAL_METRICS] + ["max saturated", "recoveries"]
    lines = ["| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for r in rows:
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


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.table3", __doc__.splitlines()[0])
    names = LEG_CONTROLLERS.names
    cli.add_names_option(p, "--controllers", names, names, "controllers")
    cli.add_duration_option(p, None, "trial length [s] (default: the reference's, 4.8 s)")
    cli.add_iterations_option(
        p, TABLE2_ITERATIONS, "ILC trials of the learning controller (default: %(default)s)"
    )
    cli.add_strides_option(p)
    p.add_argument(
        "--perturb",
        metavar="P1=1.3,...",
        default="",
        help="run every controller on a plant whose P_i are scaled by these factors "
        "('all=1.3' scales P1…P8); the controllers keep the nominal model",
    )
    add_plant_options(p)
    cli.add_output_options(
        p, "table3.csv, table3.json and table3.md", quiet="no progress lines on stderr"
    )
    return p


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
    perturbation = parse_perturbation(args.perturb)
    if perturbation:
        refuse_plant(args, "--perturb: " + PLANT_REFUSAL)
    rows = run_table(
        names,
        args.duration,
        args.iterations,
        args.strides,
        log=log,
        perturbation=perturbation,
        plant=plant_spec(args),
    )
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
            },
            announce=print,
        )
    return 0


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run)


if __name__ == "__main__":
    raise SystemExit(main())
