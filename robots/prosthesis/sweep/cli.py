"""Monte Carlo robustness sweep: random plants within ±spread of the nominal P1…P8, one task each.

This is the command line of ``python -m robots.prosthesis.sweep``.

By default the tasks run on an embedded ``dask.distributed.LocalCluster`` (worker
processes, 127.0.0.1, dashboard disabled); ``--scheduler ADDRESS`` uses an existing
cluster (its workers must be able to import this repository); ``--serial`` runs the
same tasks in this process; ``--batch`` steps all plants together in this process.
"""

from __future__ import annotations

import argparse
from collections.abc import Sequence
from dataclasses import asdict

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
from app.output import check_output_dir, write_csv, write_json, write_results
from app.spec import RobotSpec
from rbc.exceptions import ParameterError
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS, GAITS, LEG_CONTROLLERS
from robots.prosthesis.metrics import METRICS
from robots.prosthesis.parameters import P_NAMES
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import BLEND_TIME
from robots.prosthesis.sweep.plots import histogram_figure
from robots.prosthesis.sweep.running import SweepRow, batch_refusal, run_batch, run_sample
from robots.prosthesis.sweep.sampling import specs
from robots.prosthesis.sweep.statistics import rows_table, summarise, summary_table


def csv_rows(rows: Sequence[SweepRow]) -> list[list]:
    """One CSV row per sample: factors, metrics, saturated, recoveries, refusal."""
    return [
        [
            r.index,
            *r.factors,
            *(r.metrics.get(k, "") for k in METRICS),
            int(r.saturated),
            r.recoveries,
            r.refused or "",
        ]
        for r in rows
    ]


#: Header of sweep.csv.
CSV_HEADER = ("index", *P_NAMES, *METRICS, "saturated", "recoveries", "refused")


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("--samples 16", "16 random plants within ±30 % on 2 Dask workers"),
    ("--samples 64 --batch", "64 plants stepped together in this process"),
    (
        "--samples 8 --serial --reference human --device osl --estimator ekf --gains device",
        "the human gait on the OSL-class device with the EKF",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.sweep", __doc__.splitlines()[0], EXAMPLES)
    p.add_argument("--samples", "-n", type=int, default=16, metavar="N",
                   help="random plants (default: %(default)s)")  # fmt: skip
    p.add_argument(
        "--spread",
        type=float,
        default=0.3,
        help="factor range 1 ± spread (default: %(default)s, i.e. ±30 %%)",
    )
    p.add_argument(
        "--controller",
        default="ilc-pd-sdre-smc",
        help=f"controller, one of {', '.join(LEG_CONTROLLERS)} (default: %(default)s)",
    )
    cli.add_iterations_option(
        p, 5, "ILC trials per plant (default: %(default)s, as in section 4.2)"
    )
    cli.add_duration_option(p, 2.4, "trial length [s] (default: %(default)s, two strides)")
    p.add_argument(
        "--batch",
        action="store_true",
        help="step all plants together in this process (vectorised; PD-SDRE controllers, "
        "the ideal device and Table 2's gains)",
    )
    add_reference_options(p, GAITS, columns=CSV_COLUMNS, strides=4, blend=BLEND_TIME)
    add_sweep_options(
        p, "sweep.csv, sweep.json, sweep_histogram.png and reference.csv", PLANT_REFUSAL
    )
    add_experiment_options(
        p, OFFLINE, "Table 2", seed="base seed of the plants' draws and of the sensor noise, >= 0"
    )
    return p


def run(args: argparse.Namespace) -> int:
    """Run the sweep described by parsed ``args``; returns the exit status."""
    LEG_CONTROLLERS.entry(args.controller)
    cli.check_duration_option(args.duration)
    refuse_plant(args, PLANT_REFUSAL)
    if args.iterations < 1:
        raise ParameterError(f"--iterations must be >= 1, got {args.iterations}")
    if args.samples < 1:
        raise ParameterError(f"--samples must be >= 1, got {args.samples}")
    if args.seed < 0:
        raise ParameterError(f"--seed must be >= 0, got {args.seed}")
    if not 0.0 <= args.spread < 1.0:
        raise ParameterError(f"--spread must be in [0, 1), got {args.spread}")
    if args.out is not None:  # before any run
        check_output_dir(args.out)
    base = experiment_spec(args, RobotSpec(definition=LEG), controller=args.controller)
    if args.batch and batch_refusal(base) is not None:
        raise ParameterError(batch_refusal(base))
    tasks = specs(
        args.samples,
        args.seed,
        args.spread,
        args.controller,
        args.duration,
        args.iterations,
        args.strides,
        base,
    )
    reference = build_checked(tasks[0].experiment()).reference  # every bad option at once
    if args.batch:
        rows = run_batch(tasks, progress=not args.quiet)
    else:
        rows = cli.run_cluster_tasks(run_sample, tasks, args)
    summary = summarise(rows)
    print(
        f"controller {args.controller}, {args.samples} plants, P_i x U[{1 - args.spread:g}, "
        f"{1 + args.spread:g}], seed {args.seed}, {args.duration:g} s, "
        f"{args.iterations} iteration(s) (ILC only); metrics of the final trial; "
        "RMSU fb = feedback + SMC part, RMSU total = the saturated command."
    )
    print()
    print(rows_table(rows))
    print()
    print(summary_table(summary))
    if args.out is not None:
        data = {
            "settings": vars(args),
            "summary": asdict(summary),
            "rows": [asdict(r) for r in rows],
        }
        write_results(
            args.out,
            {
                "sweep.csv": lambda p: write_csv(p, CSV_HEADER, csv_rows(rows)),
                "sweep.json": lambda p: write_json(p, data),
                "sweep_histogram.png": lambda p: histogram_figure(rows, p),
                **reference_files(reference),
            },
            announce=print,
        )
        print(reference_note(reference, args.out))
    return 0


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = cli.entry_point(build_parser, run)
