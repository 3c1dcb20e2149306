"""Any fixed-base URDF robot follows a joint-space reference with the paper's controller.

``python -m app.track --urdf PATH --reference CSV`` loads the robot (revolute, continuous,
prismatic, fixed and mimic joints, see :mod:`rbc.model`; meshes are never loaded, so missing
mesh files do not matter), reads the reference CSV (column ``t`` [s] and one column per
driving joint, SI units) or builds one (``--reference auto``, :mod:`rbc.auto_reference`),
derives the default
tuning from the robot (:mod:`app.tuning`, overridable with ``--tuning FILE.toml``) and
runs ``--iterations`` ILC trials of ILC + PD-SDRE + SMC (``--controller`` picks another
law) with saturation at the URDF's effort limits and, optionally, a plane contact. The
controller is sampled at 1 kHz with the command held between ticks, as for the leg.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np

from app import walking
from app.cli import common as cli
from app.cli import device as device_cli
from app.cli.common import OneLineParser, guarded
from app.device_tuning import added_delay, device_tuning
from app.output import (
    check_output_dir,
    check_output_file,
    write_json,
    write_results,
    write_timeseries,
)
from app.registry import TRACK_CONTROLLERS, ControllerSetup, build_controller, run_registered
from app.trials import CONTROL_PERIOD, LearningRun, Trial
from app.tuning import Tuning, effort_limit_override, resolve_tuning
from rbc.auto_reference import DURATION as AUTO_DURATION
from rbc.auto_reference import auto_reference
from rbc.contact import PlaneContact
from rbc.control import ControlLaw
from rbc.device import IDEAL, DeviceModel
from rbc.exceptions import ChoiceError, NonFiniteError, ParameterError
from rbc.feasibility import FeasibilityReport, check_position_limits, feasibility_report
from rbc.model import RobotModel, joint_kinds
from rbc.simulation import INTEGRATORS, IntegratorChoice, RigidBodyPlant, choose_integrator
from rbc.trajectory import Trajectory, check_duration, load_csv

#: Default number of ILC trials: (1 − α)³ = 2.7 % of the initial feedforward error remains.
ITERATIONS = 3

#: Default controller name.
DEFAULT_CONTROLLER = "ilc-pd-sdre-smc"

#: ``--reference`` value that builds the reference from the robot (rbc.auto_reference).
AUTO_REFERENCE = "auto"


@dataclass(frozen=True)
class ContactSpec:
    """A plane contact to simulate and to model in u_add.

    Attributes:
        frame: Name of the contact frame of the URDF.
        height: World z of the plane [m].
        stiffness: Spring constant [N/m].
        friction: Ratio of tangential to normal force β [-].
    """

    frame: str
    height: float = 0.0
    stiffness: float = 1e4
    friction: float = 0.0

    def build(self, robot: RobotModel) -> PlaneContact:
        """The :class:`~rbc.contact.PlaneContact` on ``robot``."""
        return PlaneContact(robot, self.frame, self.height, self.stiffness, self.friction)


def check_effort_limits(robot: RobotModel) -> None:
    """Refuse a robot with a moving joint whose URDF effort limit is not > 0 (and finite).

    The simulated actuators saturate at the URDF's ``<limit effort=...>``; a limit of 0
    would silently switch the joint's actuator off.

    Raises:
        ParameterError: Naming the first such joint and its URDF.
    """
    for name, limit in zip(robot.joint_names, robot.effort_limit, strict=True):
        if not (math.isfinite(limit) and limit > 0.0):
            raise ParameterError(
                f"{robot.path}: joint {name!r} has effort limit {limit:g}; give "
                f"<limit effort=...> > 0 (N or N m) for every moving joint, or effort_limit "
                "in a --tuning TOML file (the actuators saturate at the effort limits)"
            )


def initial_state(reference: Trajectory, n: int, q0: list[float] | None) -> np.ndarray:
    """x₀ = (q₀, q̇₀), shape (2n,): the reference's first sample unless ``q0`` is given.

    Args:
        reference: The trajectory.
        n: Number of joints.
        q0: n positions (velocities then from the reference at t = 0) or 2n values
            (positions then velocities) [m, rad, m/s, rad/s], or ``None``.

    Raises:
        ParameterError: If ``q0`` has neither n nor 2n values.
    """
    r, rd, _ = reference(0.0)
    if q0 is None:
        return np.concatenate([r, rd])
    values = np.asarray(q0, dtype=float)
    if values.shape == (n,):
        return np.concatenate([values, rd])
    if values.shape == (2 * n,):
        return values
    raise ParameterError(
        f"--q0 has {values.size} values; give {n} positions or {2 * n} positions and velocities"
    )


@dataclass(frozen=True)
class TrackingRun:
    """A finished tracking experiment.

    Attributes:
        robot: The controller's model.
        reference: The trajectory tracked.
        tuning: The gains used.
        controller_name: Key of :data:`app.registry.TRACK_CONTROLLERS`.
        controller: The controller object (after the last trial).
        run: The trials, or the continuous walk (``walk=``).
        x0: Initial state, shape (2n,).
        feasibility: Inverse dynamics of the reference against the effort limits.
    """

    robot: RobotModel
    reference: Trajectory
    tuning: Tuning
    controller_name: str
    controller: ControlLaw
    run: LearningRun | walking.WalkRun
    x0: np.ndarray
    feasibility: FeasibilityReport | None = None

    @property
    def final_result(self):
        """The time series of the last trial, or of the whole walk."""
        if isinstance(self.run, walking.WalkRun):
            return self.run.result
        return self.run.final.result

    @property
    def final_metrics(self):
        """Metrics of the last trial, or of the walk's last stride."""
        if isinstance(self.run, walking.WalkRun):
            return self.run.last
        return self.run.final.metrics

    def metrics_dict(self) -> dict:
        """The leg's metric keys plus joint names, controller, tuning, feasibility, integrator."""
        out = self.run.metrics_dict()
        out["joint_names"] = list(self.robot.joint_names)
        out["controller"] = self.controller_name
        out["urdf"] = self.robot.path
        out["tuning"] = self.tuning.as_dict()
        if self.feasibility is not None:
            out["feasibility"] = self.feasibility.as_dict()
        out["integrator"] = self.final_result.integrator
        return out


def track(
    urdf_path: str | os.PathLike,
    reference: str | os.PathLike | Trajectory,
    *,
    controller: str = DEFAULT_CONTROLLER,
    iterations: int = ITERATIONS,
    q0: list[float] | None = None,
    contact: ContactSpec | None = None,
    tuning: str | os.PathLike | Tuning | None = None,
    duration: float | None = None,
    periodic: bool = False,
    control_period: float | None = CONTROL_PERIOD,
    normalisation: float = 1.0,
    progress: bool = False,
    on_trial: Callable[[Trial], None] | None = None,
    on_report: Callable[[FeasibilityReport], None] | None = None,
    on_integrator: Callable[[IntegratorChoice], None] | None = None,
    method: str = "auto",
    base: str = "auto",
    armature: float | list[float] | None = None,
    learning: str = "paper",
    walk: int | None = None,
    learning_options: walking.LearningOptions = walking.LEARNING_DEFAULTS,
    device: DeviceModel | None = None,
    estimator: str = "ideal",
    gains: str = "rule",
    **simulate_kwargs,
) -> TrackingRun:
    """Load a robot and a reference and run the tracking experiment.

    Args:
        urdf_path: Fixed-base URDF (see :mod:`rbc.model` for its joints).
        reference: CSV path (columns ``t`` and the driving joints' names), a trajectory
            whose joint names are the robot's, in the robot's order, or ``"auto"``
            (:func:`rbc.auto_reference.auto_reference`: period 4 s, run ``duration`` or 4 s).
        controller: Key of :data:`app.registry.TRACK_CONTROLLERS`.
        iterations: ILC trials, ≥ 1.
        q0: Initial state (see :func:`initial_state`).
        contact: Plane contact of a frame, or ``None``.
        tuning: A TOML override file, a :class:`~app.tuning.Tuning`, or ``None`` for
            the default rule.
        duration: Trial length [s]; default the reference's.
        periodic: The CSV holds one period (last row = first row).
        control_period: Controller period [s]; ``None`` runs it inside the integrator.
        normalisation: Divisor of RMSE_1 in the metrics [m or rad].
        progress: Progress bar on stderr.
        on_trial: Called with each finished trial.
        on_report: Called with the reference's feasibility report before the trials.
        on_integrator: Called with the integrator choice before the trials.
        method: Integrator (:data:`rbc.simulation.INTEGRATORS`; ``"auto"`` takes Radau for a
            stiff plant).
        base: ``"auto"`` refuses a floating base, ``"fixed"`` welds it to the world.
        armature: Rotor inertia added to M's diagonal [kg m² or kg], one value or n.
        learning: ``"paper"`` (rule (27): trial-wise, per stride when walking) or
            ``"error"`` (error-driven ILC across strides, :mod:`controllers.error_ilc`).
        walk: Continuous walking: one run of this many periods of a periodic reference,
            no reset, learning at each heel strike (from the contact model, else the
            reference's phase); None: ``iterations`` trials.
        learning_options: The stride clock and the error-driven design's settings.
        device: The device between plant and law (encoders, delay, actuators), or None.
        estimator: Name of the state estimator (:data:`estimators.NAMES`; ``"ideal"``:
            the law gets the true state).
        gains: ``"rule"`` (:func:`app.tuning.default_tuning`, or ``tuning``) or
            ``"device"`` (:func:`app.device_tuning.device_tuning` for ``device``).
        **simulate_kwargs: Passed to the simulator (``max_step``, ...).

    Raises:
        RbcError: Any framework error (bad URDF, CSV, tuning file, controller name, ...),
            a moving joint without a positive effort limit, a reference outside the URDF's
            position limits or shorter than ``duration`` (non-periodic), a robot the
            automatic reference cannot hold (InfeasibleReferenceError), and a run that
            leaves the position limits by more than half their range (DivergenceError).
    """
    entry = TRACK_CONTROLLERS.entry(controller)  # ChoiceError before any expensive work
    if learning not in walking.LEARNING_KINDS:
        raise ChoiceError("learning", learning, walking.LEARNING_KINDS)
    if learning == "error" and not entry.learns:
        learners = [name for name, e in TRACK_CONTROLLERS.items() if e.learns]
        raise ParameterError(
            f"controller {controller!r} has no learning slot; --learning error needs one of "
            + ", ".join(learners)
        )
    if walk is not None and control_period is None:
        raise ParameterError("continuous walking needs the sampled controller (a control period)")
    robot = RobotModel.from_urdf(urdf_path, base=base, armature=armature)
    plant_robot = RobotModel.from_urdf(urdf_path, base=base, armature=armature)
    limits = effort_limit_override(None if isinstance(tuning, Tuning) else tuning, robot)
    if limits is not None:
        robot.set_effort_limit(limits)
        plant_robot.set_effort_limit(limits)
    check_effort_limits(robot)
    if isinstance(reference, str) and reference == AUTO_REFERENCE:
        trajectory = auto_reference(robot, AUTO_DURATION, duration).trajectory
        source = "automatic reference"
    elif isinstance(reference, Trajectory):
        trajectory = reference
        if list(trajectory.joint_names) != robot.joint_names:
            raise ParameterError(
                f"reference joints {trajectory.joint_names} are not the robot's joints "
                f"{robot.joint_names} in order"
            )
        source = "reference"
    else:
        trajectory = load_csv(reference, robot.joint_names, periodic=periodic)
        source = os.fspath(reference)
    # positions in degrees or mm instead of rad or m: refused naming the column
    check_position_limits(robot, trajectory, source)
    run_duration = trajectory.duration if duration is None else float(duration)
    if not (math.isfinite(run_duration) and run_duration > 0.0):
        raise ParameterError(f"duration must be a finite number > 0 s, got {run_duration}")
    check_duration(trajectory, run_duration, source)
    x0 = initial_state(trajectory, robot.n, q0)
    r0 = trajectory(0.0)[0]
    if gains not in ("rule", "device"):
        raise ChoiceError("gains", gains, ["rule", "device"])
    model_contact = None if contact is None else contact.build(robot)
    report = feasibility_report(robot, trajectory, model_contact)
    if on_report is not None:
        on_report(report)
    law_estimator = device_cli.build_estimator(estimator, robot, device, model_contact)
    if gains == "device":
        if tuning is not None:
            raise ParameterError("give either a tuning or device-aware gains, not both")
        on = device or IDEAL.with_(period=control_period or CONTROL_PERIOD)
        gains = device_tuning(robot, r0, on, added_delay=added_delay(law_estimator))
    elif isinstance(tuning, Tuning):
        gains = tuning
    else:
        gains = resolve_tuning(robot, r0, control_period=control_period, path=tuning)
    plant_contact = None if contact is None else contact.build(plant_robot)
    dt = control_period or CONTROL_PERIOD
    setup = ControllerSetup(
        robot, trajectory, run_duration, gains, contact=model_contact, ilc_dt=dt
    )
    design = None
    if entry.learns and (learning == "error" or walk is not None):
        design_law = None
        if learning == "error":  # the same law on its own model, for the design
            design_robot = RobotModel.from_urdf(urdf_path)
            design_law = build_controller(
                controller,
                replace(
                    setup,
                    robot=design_robot,
                    contact=None if contact is None else contact.build(design_robot),
                ),
                TRACK_CONTROLLERS,
            )
        stride_law, design = walking.build_learning(
            learning,
            robot,
            trajectory,
            contact=model_contact,
            dt=dt,
            alpha=gains.alpha,
            options=learning_options,
            design_law=design_law,
            device=device,
        )
        setup = replace(setup, learning_law=stride_law)
    # a run leaving the URDF's position limits by more than half their range stops with
    # a DivergenceError instead of reporting the RMSE of a diverged robot
    simulate_kwargs.setdefault("position_limits", (plant_robot.lower, plant_robot.upper))
    if device is not None:
        simulate_kwargs["device"] = device.device(plant_robot)
    if law_estimator is not None:
        simulate_kwargs["estimator"] = law_estimator
    plant = RigidBodyPlant(plant_robot, plant_contact)
    step = min(simulate_kwargs.get("max_step", 1e-3), control_period or np.inf)
    choice = choose_integrator(plant, x0, step, method)
    if on_integrator is not None:
        on_integrator(choice)
    if walk is not None:
        law = build_controller(controller, setup, TRACK_CONTROLLERS)
        walked = walking.walk(
            plant,
            law,
            trajectory,
            x0,
            walk,
            label=controller,
            normalisation=normalisation,
            learning=setup.learning_law,
            design=design,
            joint_names=robot.joint_names,
            control_period=control_period,
            **simulate_kwargs,
        )
        return TrackingRun(robot, trajectory, gains, controller, law, walked, x0, report)
    law, run = run_registered(
        controller,
        setup,
        plant,
        x0,
        iterations,
        registry=TRACK_CONTROLLERS,
        normalisation=normalisation,
        progress=progress,
        on_trial=on_trial,
        control_period=control_period,
        method=choice.method,
        **simulate_kwargs,
    )
    return TrackingRun(robot, trajectory, gains, controller, law, run, x0, report)


# ---------------------------------------------------------------- command line
def build_parser(
    prog: str = "python -m app.track",
    description: str | None = None,
    urdf_default: str | None = None,
    reference_default: str | None = None,
) -> argparse.ArgumentParser:
    """The command's options; a robot's ``run`` module passes its shipped files as defaults."""
    p = OneLineParser(prog=prog, description=description or __doc__.splitlines()[0])
    p.add_argument(
        "--urdf",
        metavar="PATH",
        default=urdf_default,
        required=urdf_default is None,
        help="fixed-base URDF (revolute, continuous, prismatic, fixed and mimic "
        "joints)" + (" (default: the shipped one)" if urdf_default else ""),
    )
    p.add_argument(
        "--reference",
        metavar="CSV",
        default=reference_default,
        required=reference_default is None,
        help="reference CSV: column t [s] and one column per driving URDF joint (m or "
        "rad), or 'auto': a smooth motion around a pose the effort limits hold"
        + (" (default: the shipped one)" if reference_default else ""),
    )
    p.add_argument(
        "--fixed-base",
        action="store_true",
        help="weld a floating base (floating joint, or legs) to the world",
    )
    p.add_argument(
        "--armature",
        type=float,
        nargs="+",
        default=None,
        metavar="X",
        help="rotor inertia added to M's diagonal [kg m² or kg], one value or n",
    )
    p.add_argument(
        "--integrator",
        default="auto",
        metavar="NAME",
        help="plant integrator, one of: "
        + ", ".join(INTEGRATORS)
        + " (default: %(default)s: Radau for a stiff plant, else RK45)",
    )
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
        "--periodic",
        action="store_true",
        help="the CSV holds one period to repeat (last row = first row)",
    )
    p.add_argument(
        "--normalisation",
        type=float,
        default=1.0,
        metavar="X",
        help="divisor of RMSE_1 for rmse1_normalized (default: %(default)s)",
    )
    p.add_argument(
        "--control-period",
        type=float,
        default=CONTROL_PERIOD,
        metavar="S",
        help="controller period [s], command held between ticks (default: %(default)s)",
    )
    cli.add_output_options(p, "metrics.json and timeseries.csv", json="the metrics JSON on stdout")
    walking.add_learning_options(
        p,
        "continuous walking: one run of STRIDES periods of a periodic reference "
        "(--periodic), no reset, learning at every heel strike; per-stride metrics "
        "(--iterations does not apply)",
        "heel strikes from the contact force with --contact-frame (else the reference's phase)",
    )
    device_cli.add_device_options(p, gains=("rule", "device"), gains_default="rule")
    v = p.add_argument_group("viewer")
    v.add_argument(
        "--html",
        metavar="FILE",
        default=None,
        help="write a self-contained animated HTML page of the last trial",
    )
    v.add_argument(
        "--viz",
        action="store_true",
        help="serve a Meshcat view on 127.0.0.1 and play the last trial",
    )
    v.add_argument("--port", type=int, default=None, help="port of the Meshcat server")
    v.add_argument(
        "--package-dir",
        action="append",
        default=None,
        metavar="DIR",
        help="folder searched for package:// meshes (repeatable; default: the "
        "URDF's folder, its parent and ROS_PACKAGE_PATH); missing meshes are drawn "
        "as capsules",
    )
    add_contact_options(p)
    return p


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


def check_law_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` for bad law and contact options (``--q0``, ``--stiffness`` …)."""
    for dest in ("plane_height", "stiffness", "friction"):
        value = getattr(args, dest)
        if value is not None and not math.isfinite(value):
            parser.error(f"--{dest.replace('_', '-')} must be a finite number, got {value}")
    if args.q0 is not None and not all(math.isfinite(x) for x in args.q0):
        parser.error(f"--q0 values must be finite numbers, got {args.q0}")
    if args.stiffness is not None and not args.stiffness >= 0:
        parser.error(f"--stiffness must be >= 0 N/m, got {args.stiffness}")
    if args.friction is not None and not args.friction >= 0:
        parser.error(f"--friction must be >= 0, got {args.friction}")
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
    if args.controller not in TRACK_CONTROLLERS:
        parser.error(str(ChoiceError("controller", args.controller, TRACK_CONTROLLERS.names)))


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


#: Float options that must be finite (argparse's ``float`` accepts "nan" and "inf").
FINITE_OPTIONS = ("duration", "control_period", "normalisation")


def _check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    for dest in FINITE_OPTIONS:
        value = getattr(args, dest)
        if value is not None and not math.isfinite(value):
            parser.error(f"--{dest.replace('_', '-')} must be a finite number, got {value}")
    if args.armature is not None and not all(math.isfinite(x) and x >= 0 for x in args.armature):
        parser.error(f"--armature values must be finite and >= 0, got {args.armature}")
    for folder in args.package_dir or []:
        if not os.path.isdir(folder):
            parser.error(f"--package-dir {folder!r} is not a folder")
    if args.iterations < 1:
        parser.error(f"--iterations must be >= 1, got {args.iterations}")
    if args.duration is not None and not args.duration > 0:
        parser.error(f"--duration must be > 0 s, got {args.duration}")
    if not args.control_period > 0:
        parser.error(f"--control-period must be > 0 s, got {args.control_period}")
    if not args.normalisation > 0:
        parser.error(f"--normalisation must be > 0, got {args.normalisation}")
    check_law_args(parser, args)
    if args.integrator not in INTEGRATORS:
        parser.error(str(ChoiceError("integrator", args.integrator, list(INTEGRATORS))))
    if args.walk is not None:
        if not 1 <= args.walk <= 3000:
            parser.error(f"--walk must be in 1..3000 periods, got {args.walk}")
        if not args.periodic:
            parser.error(
                "--walk needs a periodic reference: give --periodic (one period in "
                "the CSV, last row = first row)"
            )
        if args.duration is not None:
            parser.error("--walk sets the run's length (N periods); drop --duration")
    walking.check_learning_args(parser, args)
    device_cli.check_device_args(parser, args)
    if args.gains == "device" and args.tuning is not None:
        parser.error("--gains device and --tuning exclude each other")


def _units(robot: RobotModel) -> list[tuple[str, str]]:
    """(position unit, effort unit) per joint."""
    return [("m", "N") if k == "prismatic" else ("rad", "N m") for k in joint_kinds(robot)]


def _curve_line(trial: Trial) -> str:
    m = trial.metrics
    return (
        f"iteration {trial.index + 1:2d}: RMSE="
        + "/".join(f"{x:.3g}" for x in m.rmse)
        + " | RMSU feedback="
        + "/".join(f"{x:.3g}" for x in m.rmsu_feedback)
        + f" | recoveries={m.recoveries}"
    )


def results_table(result: TrackingRun) -> str:
    """Markdown table per joint: RMSE, RMSU total and feedback, time saturated."""
    m = result.final_metrics
    where = (
        f"stride {len(result.run.strides)} of a continuous walk"
        if isinstance(result.run, walking.WalkRun)
        else f"iteration {len(result.run.trials)}"
    )
    lines = [
        f"| joint | RMSE | RMSU total | RMSU feedback | time saturated |  "
        f"({result.controller_name}, {where})",
        "| --- | ---: | ---: | ---: | ---: |",
    ]
    for j, (name, (pu, eu)) in enumerate(
        zip(result.robot.joint_names, _units(result.robot), strict=True)
    ):
        lines.append(
            f"| {name} | {m.rmse[j]:.4g} {pu} | {m.rmsu[j]:.4g} {eu} | "
            f"{m.rmsu_feedback[j]:.4g} {eu} | {100 * m.saturation_fraction[j]:.1f}% |"
        )
    return "\n".join(lines)


def check_finite_metrics(value, where: str = "metrics") -> None:
    """Refuse a NaN or Inf anywhere in the metrics before they are printed or written.

    Args:
        value: A metrics dict (nested dicts, lists and floats).
        where: Path of ``value`` in the message.

    Raises:
        NonFiniteError: Naming the first non-finite entry, e.g. ``metrics.rmse[1]``.
    """
    if isinstance(value, dict):
        for key, item in value.items():
            check_finite_metrics(item, f"{where}.{key}")
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            check_finite_metrics(item, f"{where}[{k}]")
    elif isinstance(value, float | np.floating) and not math.isfinite(value):
        raise NonFiniteError(where, "the end of the run")


def run(args: argparse.Namespace) -> int:
    """Run the experiment described by parsed ``args``; returns the exit status."""
    say = (lambda *a, **k: None) if args.json else print
    if args.out is not None:  # before any expensive work
        check_output_dir(args.out)
    if args.html is not None:
        check_output_file(args.html, "--html")
    if args.viz and args.port is not None:
        if not 0 < args.port < 65536:
            raise ParameterError(f"--port must be in 1..65535, got {args.port}")
        from viz.server import ensure_port_free

        ensure_port_free("127.0.0.1", args.port)
    contact = contact_spec(args)
    device = device_cli.device_from_args(args, args.control_period)

    def show_report(report: FeasibilityReport) -> None:
        say("Reference feasibility (inverse dynamics vs the effort limits):")
        say(report.summary())
        if not report.within_limits:
            say("warning: the reference needs more effort than the limits allow; expect saturation")

    armature = None
    if args.armature is not None:
        armature = args.armature[0] if len(args.armature) == 1 else args.armature
    result = track(
        args.urdf,
        args.reference,
        controller=args.controller,
        iterations=args.iterations,
        q0=args.q0,
        contact=contact,
        tuning=args.tuning,
        duration=args.duration,
        periodic=args.periodic,
        control_period=args.control_period,
        normalisation=args.normalisation,
        progress=not (args.quiet or args.json),
        on_trial=lambda tr: say(_curve_line(tr)),
        on_report=show_report,
        on_integrator=lambda choice: say(choice.describe()),
        method=args.integrator,
        base="fixed" if args.fixed_base else "auto",
        armature=armature,
        learning=args.learning,
        walk=args.walk,
        learning_options=walking.LearningOptions.from_args(args),
        device=device,
        estimator=args.estimator,
        gains=args.gains,
    )
    if isinstance(result.run, walking.WalkRun):
        for k, m in enumerate(result.run.strides, start=1):
            say(
                f"stride {k:3d}: RMSE="
                + "/".join(f"{x:.3g}" for x in m.rmse)
                + " | RMSU feedback="
                + "/".join(f"{x:.3g}" for x in m.rmsu_feedback)
            )
        learner = result.run.learning
        for event in [] if learner is None else learner.events:
            say(event.describe())
        if result.run.design is not None:
            say(
                f"learning gain {result.run.design.gain:g}: convergence factor rho = "
                f"{result.run.design.factor:.3f} on the linearised loop"
            )
    metrics = result.metrics_dict()
    metrics["reference"] = os.fspath(args.reference)
    metrics.update(device_cli.estimation_metrics(result.run, device, args.estimator))
    metrics["gains"] = args.gains
    check_finite_metrics(metrics)
    if args.out is not None:
        final = result.final_result
        files = {
            "metrics.json": lambda p: write_json(p, metrics),
            "timeseries.csv": lambda p: write_timeseries(p, final),
        }
        if isinstance(result.run, walking.WalkRun):
            files["learning_curve_strides.png"] = lambda p: walking.stride_curve_figure(
                {result.controller_name: metrics["strides"]}, p, result.robot.joint_names
            )
        write_results(args.out, files)
    if args.json:
        print(json.dumps(metrics, indent=2, allow_nan=False))
    else:
        print()
        print(
            "tuning: omega = "
            + ", ".join(f"{w:.3g}" for w in result.tuning.omega)
            + " rad/s, zeta = "
            + f"{result.tuning.zeta:g}"
        )
        print(results_table(result))
        if device is not None or args.estimator != "ideal":
            print(device_cli.estimation_line(args, metrics))
        if args.out is not None:
            print(f"results written to {args.out}/")
    if args.html is not None or args.viz:
        _show(args, result, contact)
    return 0


def _show(args: argparse.Namespace, result: TrackingRun, contact) -> None:
    """Write the page and/or serve the live view of the last trial."""
    from viz import Playback, serve, write_html

    plane = None if contact is None else contact.height
    playback = Playback.from_result(result.final_result, plane_height=plane)
    out = sys.stderr if args.json else sys.stdout

    def notice(text: str) -> None:
        print(text, file=out)

    if args.html is not None:
        write_html(result.robot, playback, args.html, package_dirs=args.package_dir, notice=notice)
        if not args.json:
            print(f"animated page written to {args.html}")
    if args.viz:
        serve(
            result.robot,
            playback,
            port=args.port,
            package_dirs=args.package_dir,
            announce=notice,
            notice=notice,
        ).close()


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
    args = parser.parse_args(argv)
    _check_args(parser, args)
    return guarded(lambda: run(args))


if __name__ == "__main__":
    raise SystemExit(main())
