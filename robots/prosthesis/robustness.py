"""Section 4.2: robustness of ILC + PD-SDRE + SMC to ±30 % changes of the plant's P.

``python -m robots.prosthesis.robustness`` runs, with the controller keeping the nominal
URDF model and the plant integrating equation (2) with a perturbed P vector
(:class:`robots.prosthesis.plant.PerturbedLegPlant`):

* the nominal plant and P ±30 % all at once, ILC with ``--iterations`` trials (default
  Table 2's 10);
* each P_i ±30 % alone, ILC with ``--single-iterations`` trials (default 5, as in the
  paper): 16 runs.

It prints one table of the 2 + 16 runs (and the nominal reference row), and with ``--out``
writes robustness.csv, robustness.json and the figures of Figs 3–5 (GRF, tracking,
control) with the nominal and ±30 % runs overlaid. Runs are Dask tasks on an embedded
LocalCluster (``--workers``), an existing one (``--scheduler``), or serial (``--serial``).
"""

from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
from operator import attrgetter

from app.build import build
from app.cli import common as cli
from app.cli.experiment import build_checked, reference_files, reference_note
from app.cli.options import (
    OFFLINE,
    add_experiment_options,
    add_reference_options,
    add_sweep_options,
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
from app.spec import ExperimentSpec, ReferenceSpec, RobotSpec
from rbc.exceptions import ParameterError
from rbc.simulation import SimulationResult
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS as LEG_CSV_COLUMNS
from robots.prosthesis.experiment import GAITS
from robots.prosthesis.gains import TABLE2_ITERATIONS
from robots.prosthesis.metrics import METRICS, OUTCOME_COLUMNS, flat_metrics, fmt
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import BLEND_TIME

#: Controller of section 4.2.
CONTROLLER = "ilc-pd-sdre-smc"


@dataclass(frozen=True)
class RobustnessSpec:
    """One run of section 4.2.

    Attributes:
        label: Row label ("nominal", "all +30 %", "P3 −30 %", ...).
        scales: Parameter name → factor of the plant's P.
        iterations: ILC trials.
        duration: Trial length [s].
        strides: Strides of the default reference.
        keep_series: Return the final trial's time series (for the figures).
        base: The experiment every run shares (reference, device, estimator, gains: the
            command's options); None: the designed gait of ``strides`` strides on the
            ideal device with Table 2's gains.
    """

    label: str
    scales: tuple[tuple[str, float], ...]
    iterations: int
    duration: float | None
    strides: int = 4
    keep_series: bool = False
    base: ExperimentSpec | None = None

    def experiment(self) -> ExperimentSpec:
        """The run's spec: the base on the changed plant, ILC + PD-SDRE + SMC."""
        base = self.base or ExperimentSpec(
            RobotSpec(definition=LEG), ReferenceSpec(strides=self.strides)
        )
        return replace(
            base,
            robot=replace(base.robot, perturbation=dict(self.scales)),
            reference=replace(base.reference, duration=self.duration),
            controller=replace(base.controller, name=CONTROLLER),
            learning=replace(base.learning, iterations=self.iterations),
        )


@dataclass(frozen=True)
class RobustnessRow:
    """Outcome of one run: final- and first-trial metrics by :data:`METRICS` key.

    Attributes:
        label: Row label.
        scales: Parameter name → factor.
        iterations: ILC trials run.
        final: Metrics of the last trial.
        first: Metrics of the first trial (before any learning).
        saturation: Largest fraction of the final trial an actuator was saturated.
        recoveries: Riccati recoveries over all trials.
        series: Final trial's time series, or ``None``.
    """

    label: str
    scales: tuple[tuple[str, float], ...]
    iterations: int
    final: dict[str, float]
    first: dict[str, float]
    saturation: float
    recoveries: int
    series: SimulationResult | None = None


def run_one(spec: RobustnessSpec) -> RobustnessRow:
    """Run one perturbed plant under ILC + PD-SDRE + SMC (a Dask task)."""
    run = build(spec.experiment()).run().run
    m = run.final.metrics
    return RobustnessRow(
        spec.label,
        spec.scales,
        spec.iterations,
        flat_metrics(m),
        flat_metrics(run.trials[0].metrics),
        float(max(m.saturation_fraction)),
        int(sum(tr.metrics.recoveries for tr in run.trials)),
        run.final.result if spec.keep_series else None,
    )


def plan(
    duration: float | None,
    iterations: int = TABLE2_ITERATIONS,
    single_iterations: int = 5,
    change: float = 0.3,
    parameters: tuple[str, ...] = P_NAMES,
    base: ExperimentSpec | None = None,
) -> list[RobustnessSpec]:
    """Nominal, all ±change, and each of ``parameters`` ±change alone.

    Args:
        duration: Trial length [s] (None: the reference's).
        iterations: ILC trials of the nominal and all-at-once runs.
        single_iterations: ILC trials of the one-at-a-time runs.
        change: The relative change, in (0, 1).
        parameters: The parameters changed one at a time.
        base: The experiment every run shares (:attr:`RobustnessSpec.base`).

    Raises:
        ChoiceError: A parameter name that is not one of P1 … P8.
        ParameterError: A change outside (0, 1).
    """
    from robots.prosthesis.plant import scaled_p

    if not 0.0 < change < 1.0:
        raise ParameterError(f"change must be in (0, 1), got {change}")
    scaled_p({name: 1.0 for name in parameters})  # ChoiceError on an unknown name
    pct = round(100 * change)
    out = [
        RobustnessSpec("nominal", (), iterations, duration, keep_series=True, base=base),
        RobustnessSpec(
            f"all +{pct} %",
            tuple((p, 1 + change) for p in P_NAMES),
            iterations,
            duration,
            keep_series=True,
            base=base,
        ),
        RobustnessSpec(
            f"all −{pct} %",
            tuple((p, 1 - change) for p in P_NAMES),
            iterations,
            duration,
            keep_series=True,
            base=base,
        ),
    ]
    for name in parameters:
        for sign, factor in (("+", 1 + change), ("−", 1 - change)):
            out.append(
                RobustnessSpec(
                    f"{name} {sign}{pct} %",
                    ((name, factor),),
                    single_iterations,
                    duration,
                    base=base,
                )
            )
    return out


#: Columns of the table (a subset of :data:`METRICS`).
COLUMNS = (
    "rmse1_normalized",
    "rmse2",
    "rmse3",
    "rmsu1_feedback",
    "rmsu2_feedback",
    "rmsu3_feedback",
    "rmsu1",
    "rmsu2",
    "rmsu3",
    "peak_grf",
)


def table(rows: list[RobustnessRow]) -> str:
    """Markdown table of the runs, with the change of RMSE1 vs the nominal run."""
    nominal = next((r for r in rows if r.label == "nominal"), None)
    head = [
        "plant",
        "ILC trials",
        *(METRICS[c] for c in COLUMNS),
        "max saturated",
        "recoveries",
        "RMSE1 vs nominal",
    ]
    lines = ["| " + " | ".join(head) + " |", "| --- |" + " ---: |" * (len(head) - 1)]
    for r in rows:
        rel = "—"
        if nominal is not None and r is not nominal and r.iterations == nominal.iterations:
            base = nominal.final["rmse1_normalized"]
            rel = f"{100 * (r.final['rmse1_normalized'] / base - 1):+.1f} %"
        cells = [
            r.label,
            str(r.iterations),
            *(fmt(r.final[c]) for c in COLUMNS),
            f"{100 * r.saturation:.1f} %",
            str(r.recoveries),
            rel,
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


#: Columns of robustness.csv, one row per run: factors, final- and first-trial metrics,
#: saturation, recoveries.
CSV_COLUMNS = (
    CsvColumn("plant", attrgetter("label")),
    *(CsvColumn(p, lambda r, p=p: dict(r.scales).get(p, 1.0)) for p in P_NAMES),
    CsvColumn("iterations", attrgetter("iterations")),
    *(CsvColumn(c, lambda r, c=c: r.final[c]) for c in COLUMNS),
    *(CsvColumn(f"first_{c}", lambda r, c=c: r.first[c]) for c in COLUMNS),
    *OUTCOME_COLUMNS,
)


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("", "section 4.2: nominal, all P ±30 %, each P_i ±30 % (19 runs on 2 workers)"),
    (
        "--reference human --device osl --estimator ekf --gains device --parameters P1,P2",
        "the human gait on the OSL-class device, P1 and P2 one at a time",
    ),
    ("--serial --iterations 3 --single-iterations 2 --out out/robustness", "short, in-process"),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.robustness", __doc__.splitlines()[0], EXAMPLES)
    cli.add_duration_option(
        p, None, "trial length [s] (default: the reference's, 4.8 s for the designed gait)"
    )
    cli.add_iterations_option(
        p,
        TABLE2_ITERATIONS,
        "ILC trials of the nominal and all-at-once runs (default: %(default)s)",
    )
    p.add_argument(
        "--single-iterations",
        type=int,
        default=5,
        help="ILC trials of the one-at-a-time runs (default: %(default)s)",
    )
    p.add_argument(
        "--change",
        type=float,
        default=0.3,
        help="relative change (default: %(default)s, i.e. ±30 %%)",
    )
    p.add_argument(
        "--parameters",
        default=",".join(P_NAMES),
        help="comma-separated parameters to change one at a time (default: all of P1…P8)",
    )
    add_reference_options(p, GAITS, columns=LEG_CSV_COLUMNS, strides=4, blend=BLEND_TIME)
    add_sweep_options(
        p, "robustness.csv, robustness.json, fig3–5 PNGs and reference.csv", PLANT_REFUSAL
    )
    add_experiment_options(p, OFFLINE, "Table 2")
    return p


def run(args: argparse.Namespace) -> int:
    """Run the experiment described by parsed ``args``; returns the exit status."""
    from robots.prosthesis import figures

    cli.check_duration_option(args.duration)
    refuse_plant(args, PLANT_REFUSAL)
    if args.iterations < 1 or args.single_iterations < 1:
        raise ParameterError("--iterations and --single-iterations must be >= 1")
    if args.out is not None:  # before any run
        check_output_dir(args.out)
    names = tuple(s.strip() for s in args.parameters.split(",") if s.strip())
    base = experiment_spec(args, RobotSpec(definition=LEG), controller=CONTROLLER)
    specs = plan(args.duration, args.iterations, args.single_iterations, args.change, names, base)
    checked = build_checked(specs[1].experiment())  # every bad option, before any run
    reference = checked.reference
    rows = cli.run_cluster_tasks(run_one, specs, args)
    print(
        f"ILC + PD-SDRE + SMC ({describe_gains(base)}), nominal model in the controller, "
        f"plant = equation (2) with P changed; {checked.duration:g} s trials of "
        f"{checked.definition.describe_reference(base)}; metrics of the final trial. RMSE1 "
        "is divided by 0.02 m; RMSU fb = feedback + SMC part, RMSU total = the saturated "
        "command (includes u_add and the learned H)."
    )
    print()
    print(table(rows))
    if args.out is not None:
        runs = {r.label: r.series for r in rows if r.series is not None}
        data = {
            "settings": vars(args),
            "rows": [{k: v for k, v in asdict(r).items() if k != "series"} for r in rows],
        }
        write_results(
            args.out,
            {
                "robustness.csv": lambda p: write_columns(p, CSV_COLUMNS, rows),
                "robustness.json": lambda p: write_json(p, data),
                "fig3_grf.png": lambda p: figures.grf_figure(runs, p),
                "fig4_tracking.png": lambda p: figures.tracking_figure(runs, p),
                "fig5_control.png": lambda p: figures.control_figure(runs, p),
                **reference_files(reference),
            },
            announce=print,
        )
        print(reference_note(reference, args.out))
    return 0


def describe_gains(spec: ExperimentSpec) -> str:
    """``Table 2``, or the device-aware gains, device model and estimator of ``spec``."""
    gains = "Table 2" if spec.controller.gains == "nominal" else "device-aware gains"
    if spec.device.model == "ideal" and spec.estimator.name == "ideal":
        return gains
    return f"{gains}, device {spec.device.model}, estimator {spec.estimator.name}"


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run)


if __name__ == "__main__":
    raise SystemExit(main())
