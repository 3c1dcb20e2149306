"""Fault campaign: the nominal experiment under each fault at a few levels.

``python -m robots.prosthesis.fault_campaign`` prints one markdown table: for every
fault and level, whether the run completed (or why it stopped), the RMSEs, the feedback
RMSU, the time saturated, and the ratio of the thigh and knee RMSE to the fault-free
run's.

Faults: Gaussian sensor noise on q and on q̇, encoder quantisation, a measurement delay
of one tick at two controller rates, a horizontal push on the foot during swing, and a
wrong model (the controller's URDF with all link masses scaled).

The pushes start at :data:`PUSH_TIME` (0.9 s, swing of the first stride) for every
``--duration``; a run that ends before that time would equal the fault-free run, so its
push rows are skipped with the reason stated in the table instead of being run.
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import tempfile
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from app.build import build
from app.cli.common import add_output_options, command_parser, entry_point
from app.cli.experiment import build_checked, reference_files, reference_note
from app.cli.options import OFFLINE, add_experiment_options, add_reference_options
from app.cli.spec import experiment_spec
from app.output import check_output_dir, write_json, write_results
from app.spec import (
    PINOCCHIO,
    ControllerSpec,
    ExperimentSpec,
    LearningSpec,
    PlantSpec,
    ReferenceSpec,
    RobotSpec,
)
from app.trials import CONTROL_PERIOD
from rbc.exceptions import DivergenceError, NonFiniteError
from rbc.faults import Push, SensorModel
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS, GAITS, pd_sdre_name
from robots.prosthesis.parameters import NOMINAL
from robots.prosthesis.reference import BLEND_TIME
from robots.prosthesis.urdf_gen import urdf_text

#: Start of the pushes on the foot [s] (swing phase of the first stride).
PUSH_TIME = 0.9

#: Length of a push [s].
PUSH_DURATION = 0.05


@dataclass(frozen=True)
class Fault:
    """One fault at one level: a label and the keyword arguments of the experiment."""

    name: str
    level: str
    kwargs: dict


@dataclass(frozen=True)
class FaultOutcome:
    """The result of one faulty run (metrics of the last ILC iteration when completed)."""

    fault: str
    level: str
    completed: bool
    reason: str
    rmse: list[float]
    rmsu_feedback: list[float]
    saturation_fraction: list[float]
    recoveries: int
    skipped: bool = False


def scaled_mass_urdf(scale: float, directory: str) -> str:
    """Write the leg's URDF with every link mass and inertia scaled; returns its path."""
    p = NOMINAL
    params = dataclasses.replace(
        p,
        m1=p.m1 * scale,
        m2=p.m2 * scale,
        m3=p.m3 * scale,
        I2z=p.I2z * scale,
        I3z=p.I3z * scale,
    )
    path = os.path.join(directory, f"prosthesis_mass_x{scale:g}.urdf")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write(urdf_text(params))
    return path


def faults(directory: str) -> list[Fault]:
    """The campaign: each fault at a few levels (``directory`` receives wrong-model URDFs)."""
    out = [Fault("none", "-", {})]
    for std in (1e-5, 3e-5, 1e-4):
        out.append(Fault("position noise", f"{std:g} m/rad", {"sensor": SensorModel(noise_q=std)}))
    for std in (1e-3, 1e-2, 3e-2):
        out.append(
            Fault("velocity noise", f"{std:g} (m or rad)/s", {"sensor": SensorModel(noise_v=std)})
        )
    for step in (1e-5, 1e-4):
        out.append(
            Fault("quantisation", f"{step:g} m/rad", {"sensor": SensorModel(quantization=step)})
        )
    for period in (CONTROL_PERIOD / 4, CONTROL_PERIOD / 2, CONTROL_PERIOD):
        out.append(
            Fault(
                "delay 1 tick",
                f"{1e3 * period:g} ms",
                {"sensor": SensorModel(delay_ticks=1), "control_period": period},
            )
        )
    for force in (50.0, 100.0, 200.0):
        push = Push("foot", PUSH_TIME, PUSH_DURATION, (force, 0.0, 0.0))
        out.append(
            Fault(
                "push on foot (swing)",
                f"{force:g} N x {1e3 * PUSH_DURATION:g} ms",
                {"pushes": (push,)},
            )
        )
    for scale in (0.8, 1.2):
        path = scaled_mass_urdf(scale, directory)
        out.append(Fault("wrong model (masses)", f"x{scale:g}", {"controller_urdf": path}))
    return out


def campaign_spec(
    duration: float | None = 2.4, iterations: int = 3, plant: PlantSpec = PINOCCHIO
) -> ExperimentSpec:
    """The fault-free experiment: ILC + PD-SDRE + SMC on the designed gait, ideal device."""
    return ExperimentSpec(
        RobotSpec(definition=LEG),
        ReferenceSpec(duration=duration),
        ControllerSpec(pd_sdre_name(True)),
        learning=LearningSpec(iterations=iterations),
        plant=plant,
    )


def fault_spec(base: ExperimentSpec, fault: Fault) -> ExperimentSpec:
    """``base`` under ``fault``: its sensor faults on the device, its pushes, its model."""
    k = fault.kwargs
    spec = base
    sensor = k.get("sensor")
    if sensor is not None:
        d = spec.device
        spec = replace(
            spec,
            device=replace(
                d,
                noise_q=sensor.noise_q or d.noise_q,
                noise_v=sensor.noise_v or d.noise_v,
                quantization=sensor.quantization or d.quantization,
                delay=sensor.delay_ticks or d.delay,
            ),
        )
    if "control_period" in k:
        spec = replace(spec, timing=replace(spec.timing, control_period=k["control_period"]))
    if "pushes" in k or "controller_urdf" in k:
        robot = replace(
            spec.robot,
            pushes=spec.robot.pushes + tuple(k.get("pushes", ())),
            controller_urdf=k.get("controller_urdf", spec.robot.controller_urdf),
        )
        spec = replace(spec, robot=robot)
    return spec


def run_fault(
    fault: Fault,
    reference=None,
    duration: float | None = 2.4,
    iterations: int = 3,
    plant: PlantSpec = PINOCCHIO,
    *,
    base: ExperimentSpec | None = None,
) -> FaultOutcome:
    """Run one faulty experiment; a divergence or NaN is an outcome, not an error.

    A fault that cannot act within the run (a push starting at or after its end) is not
    run: its outcome is ``skipped`` with the reason.

    Args:
        fault: The fault.
        reference: The trajectory (None: the base's reference).
        duration: Trial length [s] (None: the reference's).
        iterations: ILC trials.
        plant: The simulated leg's engine.
        base: The fault-free experiment (the command's options); given, it replaces
            ``duration``, ``iterations`` and ``plant``.
    """
    if base is None:
        base = campaign_spec(duration, iterations, plant)
    if reference is not None:
        base = replace(base, reference=replace(base.reference, source=reference, blend=0.0))
    experiment = build(fault_spec(base, fault))
    end = experiment.duration
    late = [p for p in fault.kwargs.get("pushes", ()) if p.time >= end]
    if late:
        nan = [float("nan")] * 3
        reason = (
            f"push at {late[0].time:g} s is after the run's end ({end:g} s); "
            "give --duration > " + f"{late[0].time:g}"
        )
        return FaultOutcome(fault.name, fault.level, False, reason, nan, nan, nan, 0, True)
    try:
        run = experiment.run().run
    except (DivergenceError, NonFiniteError) as exc:
        nan = [float("nan")] * 3
        return FaultOutcome(fault.name, fault.level, False, str(exc), nan, nan, nan, 0)
    m = run.final.metrics
    return FaultOutcome(
        fault.name,
        fault.level,
        True,
        "",
        m.rmse,
        m.rmsu_feedback,
        m.saturation_fraction,
        run.metrics_dict()["recoveries"],
    )


def campaign(
    duration: float | None = 2.4,
    iterations: int = 3,
    on_outcome: Callable | None = None,
    plant: PlantSpec = PINOCCHIO,
    *,
    base: ExperimentSpec | None = None,
) -> list[FaultOutcome]:
    """Every fault of :func:`faults` on ``base`` (default: the designed gait on ``plant``)."""
    if base is None:
        base = campaign_spec(duration, iterations, plant)
    outcomes = []
    with tempfile.TemporaryDirectory() as tmp:
        for fault in faults(tmp):
            outcome = run_fault(fault, base=base)
            outcomes.append(outcome)
            if on_outcome is not None:
                on_outcome(outcome)
    return outcomes


def table(outcomes: list[FaultOutcome]) -> str:
    """Markdown table of the outcomes, ratios against the fault-free run."""
    base = np.array(outcomes[0].rmse)
    lines = [
        "| fault | level | completed | RMSE1 [m] | RMSE2 [rad] | RMSE3 [rad] "
        "| RMSE2, RMSE3 vs nominal | RMSU feedback (hip N, thigh N m, knee N m) "
        "| time saturated |",
        "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |",
    ]
    for o in outcomes:
        if o.skipped:
            lines.append(f"| {o.fault} | {o.level} | skipped: {o.reason} | | | | | | |")
            continue
        if not o.completed:
            lines.append(f"| {o.fault} | {o.level} | no: {o.reason} | | | | | | |")
            continue
        ratio = np.array(o.rmse) / base
        sat = max(o.saturation_fraction)
        lines.append(
            f"| {o.fault} | {o.level} | yes | {o.rmse[0]:.3g} | {o.rmse[1]:.3g} | "
            f"{o.rmse[2]:.3g} | x{ratio[1]:.3g}, x{ratio[2]:.3g} | "
            + ", ".join(f"{x:.3g}" for x in o.rmsu_feedback)
            + f" | {100 * sat:.1f} % |"
        )
    return "\n".join(lines)


#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("", "every fault on the designed gait, 2.4 s, 3 ILC trials each"),
    (
        "--reference human --device osl --estimator ekf --gains device --out out/faults",
        "the human gait on the OSL-class device with the EKF",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = command_parser("robots.prosthesis.fault_campaign", __doc__.splitlines()[0], EXAMPLES)
    p.add_argument("--duration", type=float, default=2.4, metavar="S", help="trial length [s]")
    p.add_argument("--iterations", type=int, default=3, metavar="N", help="ILC trials per run")
    add_reference_options(p, GAITS, columns=CSV_COLUMNS, strides=4, blend=BLEND_TIME)
    add_output_options(p, "faults.json, faults.md and reference.csv", quiet=None)
    add_experiment_options(p, OFFLINE, "Table 2", plant=True)
    return p


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for a bad ``--duration`` or ``--iterations``."""
    if not (math.isfinite(args.duration) and args.duration > 0):
        parser.error(f"--duration must be a finite number > 0 s, got {args.duration}")
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")


def run(args: argparse.Namespace) -> int:
    """Run the campaign of parsed ``args``; returns the exit status."""
    if args.out:  # before any run
        check_output_dir(args.out)
    base = experiment_spec(args, RobotSpec(definition=LEG), controller=pd_sdre_name(True))
    reference = build_checked(base).reference  # every bad option, before any run
    outcomes = campaign(
        on_outcome=lambda o: print(
            f"{o.fault} {o.level}: {'completed' if o.completed else 'stopped'}"
        ),
        base=base,
    )
    text = table(outcomes)
    print(text)
    if args.out:
        write_results(
            args.out,
            {
                "faults.json": lambda p: write_json(
                    p, {"outcomes": [dataclasses.asdict(o) for o in outcomes]}
                ),
                "faults.md": lambda p: p.write_text(text + "\n"),
                **reference_files(reference),
            },
        )
        print(reference_note(reference, args.out))
    return 0


#: Entry point: parse, run, and turn framework errors into one line on stderr.
main = entry_point(build_parser, run, check_args)


if __name__ == "__main__":
    raise SystemExit(main())
