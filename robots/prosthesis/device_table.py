"""The leg on the OSL-class device: every estimator with Table 2's and device-aware gains.

``python -m robots.prosthesis.device_table`` runs ILC + PD-SDRE + SMC (10 trials of one
stride of the designed gait, blended from x_initial) on :data:`rbc.device.OSL` — 14-bit
joint encoders, a 5 µm hip encoder, 1 kHz, one tick of delay, 50 Hz actuators, positions
only — for the rows {perfect state, filtered difference, EKF, SDRE filter} × {Table 2,
device-aware gains} × {nominal plant, every P +30 %}, then the human gait with the device
gains, then the three sensor faults (10 % dropped samples, a 100-step knee spike, the
thigh encoder stuck for 50 ms; 3 trials each). It prints one Markdown table: RMSE per joint,
RMSE₁ / 0.02 m, feedback RMSU, the most-saturated joint's share of time, the estimator's
RMS error in q and q̇ (what the law acted on against the truth, final trial), faults
injected and flagged, and the median tick time of estimator + controller measured in
the run. ``--out DIR`` also writes the rows as JSON and figures of the estimates
against the truth; ``--json`` prints the rows.
"""

from __future__ import annotations

import argparse
import os
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, replace

import numpy as np

from app.build import build
from app.cli import common as cli
from app.cli.common import guarded
from app.cli.experiment import build_checked, reference_files, reference_note
from app.cli.options import add_plant_options, add_reference_options, refuse_plant
from app.device_tuning import estimator_gains
from app.output import check_output_dir, json_text, write_json, write_results
from app.spec import (
    GAINS,
    ControllerSpec,
    DeviceSpec,
    EstimatorSpec,
    ExperimentSpec,
    LearningSpec,
    ReferenceSpec,
    RobotSpec,
)
from estimators import make_estimator
from rbc.device import OSL, PRESETS, Spike, StuckEncoder
from rbc.exceptions import ParameterError, RbcError
from rbc.trajectory import BlendedTrajectory
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS, GAITS, belt, leg_model, pd_sdre_name
from robots.prosthesis.human_gait import human_reference
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.plant import PLANT_REFUSAL
from robots.prosthesis.reference import BLEND_TIME, default_reference

ESTIMATOR_LABELS = {
    "ideal": "perfect state",
    "difference": "difference + filter",
    "ekf": "EKF",
    "sdre": "SDRE filter",
}

#: Why the table refuses ``--plant mujoco``.
DEVICE_TABLE_REFUSAL = "half the rows are the all-P +30 % plant: " + PLANT_REFUSAL

#: The rows' plants: ``plant`` → the spec's perturbation.
PERTURBATIONS = {"nominal": {}, "all P +30 %": {f"P{i}": 1.3 for i in range(1, 9)}}

#: The rows' gains: ``gains`` → :data:`app.spec.GAINS`.
GAINS_OF = {"table2": "nominal", "device": "device"}

#: The sensor faults of the campaign, as device changes.
FAULTS: dict[str, dict] = {
    "none": {},
    "10 % dropped": {"drop_rate": 0.1},
    "spike 100 steps": {"spikes": (Spike(2, 0.6, 100.0),)},
    "stuck 50 ms": {"stuck": (StuckEncoder(1, 0.8, 0.05),)},
}


@dataclass(frozen=True)
class Case:
    """One row: estimator, gains, plant, gait (a name or a CSV) and sensor fault."""

    estimator: str
    gains: str
    plant: str = "nominal"
    gait: str = "designed"
    fault: str = "none"
    iterations: int = 10
    strides: int = 1
    periodic: bool = False
    device: str = "osl"


class _TimedLaw:
    """A control law whose command + update time per tick is recorded [s]."""

    def __init__(self, law) -> None:
        self._law = law
        self.ticks: list[float] = []
        self._spent = 0.0

    def __getattr__(self, name):
        return getattr(self._law, name)

    def command(self, t, q, v, ref):
        start = time.perf_counter()
        out = self._law.command(t, q, v, ref)
        self._spent = time.perf_counter() - start
        return out

    def update(self, t, q, v, ref, out) -> None:
        start = time.perf_counter()
        self._law.update(t, q, v, ref, out)
        self.ticks.append(self._spent + time.perf_counter() - start)


class _TimedEstimator:
    """A state estimator whose step time is recorded [s]."""

    def __init__(self, estimator) -> None:
        self._estimator = estimator
        self.ticks: list[float] = []

    def reset(self, t0, q0, v0) -> None:
        self._estimator.reset(t0, q0, v0)

    def step(self, measurement, u_applied):
        start = time.perf_counter()
        out = self._estimator.step(measurement, u_applied)
        self.ticks.append(time.perf_counter() - start)
        return out


def reference_of(gait: str, strides: int) -> BlendedTrajectory:
    """The gait blended from x_initial over the default blend time."""
    base = (default_reference if gait == "designed" else human_reference)(strides=strides)
    return BlendedTrajectory(base, X_INITIAL[:3], X_INITIAL[3:], BLEND_TIME)


def osl_trial(gait: str = "designed"):
    """One stride of the leg on the OSL-class device: device-aware gains, the EKF in the loop.

    The recorded trial of the estimator's benchmarks and tests: the PD-SDRE + SMC law on the
    Pinocchio plant with the belt, sampled at the device's period through
    :data:`rbc.device.OSL`, from x_initial, one trial.

    Args:
        gait: ``"designed"`` or ``"human"`` (:func:`reference_of`, one stride).

    Returns:
        (the run's :class:`rbc.simulation.SimulationResult`, the reference, the law's setup).
    """
    from app.device_tuning import device_tuning
    from app.registry import build_controller
    from app.trials import run_trials
    from rbc.simulation import RigidBodyPlant
    from robots.prosthesis.experiment import leg_setup
    from robots.prosthesis.parameters import HIP_NORMALISATION

    robot = leg_model()
    reference = reference_of(gait, 1)
    duration = reference.base.duration
    tuning = device_tuning(robot, reference(0.0)[0], OSL)
    setup = leg_setup(robot, reference, duration, tuning=tuning)
    plant = leg_model()
    run = run_trials(
        RigidBodyPlant(plant, belt(plant)),
        build_controller(pd_sdre_name(True), setup),
        reference,
        X_INITIAL,
        duration,
        1,
        normalisation=HIP_NORMALISATION,
        progress=False,
        control_period=OSL.period,
        device=OSL.device(plant),
        estimator=make_estimator("ekf", robot, OSL, belt(robot)),
    ).final.result
    return run, reference, setup


def case_spec(case: Case) -> ExperimentSpec:
    """The :class:`app.spec.ExperimentSpec` of one row (the OSL device with its fault)."""
    fault = FAULTS[case.fault]
    return ExperimentSpec(
        RobotSpec(definition=LEG, perturbation=PERTURBATIONS[case.plant]),
        ReferenceSpec(case.gait, periodic=case.periodic, strides=case.strides),
        ControllerSpec(pd_sdre_name(True), gains=GAINS_OF[case.gains]),
        DeviceSpec(model=case.device, seed=1, **fault),
        EstimatorSpec(case.estimator),
        LearningSpec(iterations=case.iterations),
    )


def run_case(case: Case, keep_series: bool = False) -> dict:
    """Run one row; a diverged run is a row with ``completed`` False and the reason."""
    experiment = build(case_spec(case))
    law = _TimedLaw(experiment.law)
    timed = None if experiment.estimator is None else _TimedEstimator(experiment.estimator)
    kwargs = {**experiment.simulate_kwargs, "estimator": timed}
    experiment = replace(experiment, law=law, simulate_kwargs=kwargs)
    row = {**asdict(case), "completed": True, "reason": ""}
    try:
        run = experiment.run().run
    except RbcError as exc:
        row.update(completed=False, reason=str(exc).split(":")[0][:80])
        return row
    final = run.final.result
    m = run.final.metrics
    if final.estimate_q is None:
        eq = ev = np.zeros(3)
    else:
        eq = np.sqrt(np.mean((final.estimate_q - final.q) ** 2, axis=0))
        ev = np.sqrt(np.mean((final.estimate_v - final.v) ** 2, axis=0))
    ticks = np.array(law.ticks)
    if timed is not None:
        ticks = ticks + np.array(timed.ticks)
    row.update(
        rmse=m.rmse,
        rmse1_normalized=m.rmse1_normalized,
        rmsu_feedback=m.rmsu_feedback,
        saturation=m.saturation_fraction,
        estimator_rmse_q=eq.tolist(),
        estimator_rmse_v=ev.tolist(),
        faults_injected=sum(tr.result.faults for tr in run.trials),
        faults_flagged=sum(tr.result.flagged for tr in run.trials),
        tick_median_us=float(np.median(ticks) * 1e6),
        recoveries=int(sum(tr.metrics.recoveries for tr in run.trials)),
    )
    if keep_series and final.estimate_q is not None:
        row["series"] = {
            k: getattr(final, k).tolist() for k in ("t", "q", "v", "estimate_q", "estimate_v")
        }
    return row


def cases(
    iterations: int,
    strides: int,
    fault_iterations: int,
    gait: str = "designed",
    periodic: bool = False,
    estimators: tuple[str, ...] = tuple(ESTIMATOR_LABELS),
    gains: tuple[str, ...] = tuple(GAINS_OF),
) -> list[Case]:
    """The rows of the table, in order.

    Args:
        iterations: ILC trials per row.
        strides: Strides of each trial.
        fault_iterations: ILC trials of the fault rows.
        gait: The main rows' gait (a name or a CSV); the designed gait adds the human
            gait's rows.
        periodic: The CSV holds one period.
        estimators: The estimators' rows to keep (of :data:`ESTIMATOR_LABELS`).
        gains: The gains' rows to keep (of :data:`GAINS_OF`).
    """
    ref = {"gait": gait, "periodic": periodic, "strides": strides}
    rows = [
        Case(e, g, p, iterations=iterations, **ref)
        for p in ("nominal", "all P +30 %")
        for g in ("table2", "device")
        for e in ESTIMATOR_LABELS
    ]
    if gait == "designed":
        rows += [
            Case(e, "device", p, "human", iterations=iterations, strides=strides)
            for p in ("nominal", "all P +30 %")
            for e in ("ekf", "sdre")
        ]
    rows += [
        Case(e, "device", "nominal", fault=f, iterations=fault_iterations, **ref)
        for f in list(FAULTS)[1:]
        for e in ("difference", "ekf", "sdre")
    ]
    return [r for r in rows if r.estimator in estimators and r.gains in gains]


def _f(x: float) -> str:
    return f"{x:.3g}"


def table(rows: list[dict]) -> str:
    """The Markdown table of the rows."""
    lines = [
        "| estimator | gains | plant | gait | fault | completed | RMSE hip [m], thigh, knee "
        "[rad] | RMSE1/0.02 m | RMSU feedback [N, N m, N m] | max time saturated | "
        "estimator RMS error q [m, rad, rad] | estimator RMS error q̇ [m/s, rad/s, rad/s] | "
        "faults injected / flagged | tick median [µs] |",
        "| --- | --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: "
        "| ---: |",
    ]
    for r in rows:
        head = (
            f"| {ESTIMATOR_LABELS[r['estimator']]} | {r['gains']} | {r['plant']} | "
            f"{r['gait']} | {r['fault']} | "
        )
        if not r["completed"]:
            lines.append(head + f"no ({r['reason']}) | — | — | — | — | — | — | — | — |")
            continue
        lines.append(
            head + "yes | " + ", ".join(map(_f, r["rmse"])) + f" | {_f(r['rmse1_normalized'])}"
            " | "
            + ", ".join(map(_f, r["rmsu_feedback"]))
            + f" | {100 * max(r['saturation']):.1f} % | "
            + ", ".join(map(_f, r["estimator_rmse_q"]))
            + " | "
            + ", ".join(map(_f, r["estimator_rmse_v"]))
            + f" | {r['faults_injected']} / {r['faults_flagged']} | {r['tick_median_us']:.0f} |"
        )
    return "\n".join(lines)


def estimates_figure(rows: list[dict], path: str) -> None:
    """Estimate minus truth of q and q̇ per joint, for every row that kept its series."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 2, figsize=(11, 7.5), sharex=True)
    units = (("m", "m/s"), ("rad", "rad/s"), ("rad", "rad/s"))
    names = ("hip", "thigh", "knee")
    for r in rows:
        s = r.get("series")
        if s is None:
            continue
        label = f"{ESTIMATOR_LABELS[r['estimator']]} ({r['plant']})"
        t = np.array(s["t"])
        for j in range(3):
            axes[j, 0].plot(
                t, np.array(s["estimate_q"])[:, j] - np.array(s["q"])[:, j], lw=0.8, label=label
            )
            axes[j, 1].plot(
                t, np.array(s["estimate_v"])[:, j] - np.array(s["v"])[:, j], lw=0.8, label=label
            )
    for j in range(3):
        axes[j, 0].set_ylabel(f"{names[j]} q̂ − q [{units[j][0]}]")
        axes[j, 1].set_ylabel(f"{names[j]} q̂̇ − q̇ [{units[j][1]}]")
    for ax in axes[-1]:
        ax.set_xlabel("time [s]")
    axes[0, 1].legend(fontsize=7, loc="upper right")
    fig.suptitle(
        "Estimates against the truth on the OSL-class device (device gains, final ILC trial)"
    )
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def margins_text() -> str:
    """The device-aware gains' bandwidths and margins on the OSL device, per estimator."""
    robot = leg_model()
    q0 = reference_of("designed", 1)(0.0)[0]
    lines = []
    for name, label in ESTIMATOR_LABELS.items():
        gains = estimator_gains(robot, q0, OSL, make_estimator(name, robot, OSL, belt(robot)))
        lines.append(
            f"device-aware gains on osl with {label} (added delay "
            f"{1e3 * gains.added_delay:.2f} ms): " + gains.margins.describe()
        )
    return "\n".join(lines)


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("", "every estimator x both gains x nominal and all P +30 %, then the faults"),
    ("--reference human --gains device --iterations 3", "the human gait, device-aware gains"),
    ("--estimator ekf --iterations 3 --fault-iterations 1 --workers 1", "the EKF's rows only"),
)

#: Why ``--device ideal`` is refused.
IDEAL_REFUSAL = (
    "--device ideal: the table compares estimators on a device model; give --device osl "
    "(the perfect-state rows are in the table; robots.prosthesis.run --device ideal runs one)"
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.device_table", __doc__.splitlines()[0], EXAMPLES)
    p.add_argument(
        "--iterations",
        type=int,
        default=10,
        metavar="N",
        help="ILC trials per row (default: %(default)s)",
    )
    p.add_argument(
        "--fault-iterations",
        type=int,
        default=3,
        metavar="N",
        help="ILC trials of the fault rows (default: %(default)s)",
    )
    add_reference_options(
        p,
        GAITS,
        columns=CSV_COLUMNS,
        strides=1,
        strides_help="strides of each trial",
    )
    p.add_argument(
        "--device",
        default="osl",
        choices=sorted(PRESETS),
        help="the device model of every row ('ideal' is refused: the table is about a "
        "device) (default: %(default)s)",
    )
    p.add_argument(
        "--estimator",
        default=None,
        choices=tuple(ESTIMATOR_LABELS),
        help="only this estimator's rows (default: every estimator)",
    )
    p.add_argument(
        "--gains",
        default=None,
        choices=GAINS,
        help="only the rows of these gains: 'nominal' = Table 2, 'device' = device-aware "
        "(default: both)",
    )
    p.add_argument(
        "--workers",
        type=int,
        default=2,
        metavar="N",
        help="processes running rows side by side (default: %(default)s; tick "
        "times are measured under that load, see bench/ for clean ones)",
    )
    add_plant_options(p, contact=False, refused=DEVICE_TABLE_REFUSAL)
    cli.add_output_options(
        p, "table.md, rows.json, estimates.png and reference.csv", None, "the rows as JSON"
    )
    return p


def cases_of(args: argparse.Namespace) -> list[Case]:
    """The rows the parsed options ask for."""
    if args.device == "ideal":
        raise ParameterError(IDEAL_REFUSAL)
    table2 = {"nominal": "table2", "device": "device"}
    todo = cases(
        args.iterations,
        args.strides,
        args.fault_iterations,
        gait=args.reference or "designed",
        periodic=args.periodic,
        estimators=tuple(ESTIMATOR_LABELS) if args.estimator is None else (args.estimator,),
        gains=tuple(GAINS_OF) if args.gains is None else (table2[args.gains],),
    )
    return [replace(c, device=args.device) for c in todo]


def _run_row(args: tuple[Case, bool]) -> dict:
    return run_case(*args)


def run(args: argparse.Namespace) -> int:
    """Run every row and print the table."""
    refuse_plant(args, DEVICE_TABLE_REFUSAL)
    if args.out is not None:
        check_output_dir(args.out)
    todo = cases_of(args)
    reference = build_checked(case_spec(todo[0])).reference  # every bad option at once
    keep = [
        c.gains == "device"
        and c.gait == "designed"
        and c.fault == "none"
        and c.estimator != "ideal"
        for c in todo
    ]
    if args.workers > 1:
        with ProcessPoolExecutor(max_workers=args.workers) as pool:
            rows = list(pool.map(_run_row, zip(todo, keep, strict=True)))
    else:
        rows = [run_case(c, k) for c, k in zip(todo, keep, strict=True)]
    text = table(rows) + "\n\n" + margins_text()
    public = [{k: v for k, v in r.items() if k != "series"} for r in rows]
    if args.out is not None:
        outputs = {
            "table.md": lambda p: p.write_text(text + "\n", encoding="utf-8"),
            "rows.json": lambda p: write_json(p, public),
            "estimates.png": lambda p: estimates_figure(rows, p),
            **reference_files(reference),
        }
        write_results(args.out, outputs)
    if args.json:
        print(json_text(public))
    else:
        print(text)
        if args.out is not None:
            print(f"results written to {os.fspath(args.out)}/")
            print(reference_note(reference, os.fspath(args.out)))
    return 0


def main(argv: list[str] | None = None) -> int:
    """Entry point."""
    parser = build_parser()
    args = parser.parse_args(argv)
    for name in ("iterations", "fault_iterations", "strides", "workers"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1, got {getattr(args, name)}")
    return guarded(lambda: run(args))


if __name__ == "__main__":
    raise SystemExit(main())
