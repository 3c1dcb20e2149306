"""The driver of every offline experiment command: spec → build → run → print, write, show.

``python -m app.track``, the shipped robots' ``run`` and ``python -m robots.prosthesis.run``
parse their options, turn them into a spec (:func:`app.cli.spec.experiment_spec`) and call
:func:`run_command` with what they print (a :class:`Presenter`); the experiment itself is
:func:`app.build.build` and :meth:`app.build.Experiment.run`, as from Python.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from app.build import Experiment, build
from app.device_tuning import lag_note
from app.output import (
    check_output_dir,
    check_output_file,
    json_text,
    write_reference,
    write_results,
)
from app.result import ExperimentResult
from app.spec import ExperimentSpec
from app.trials import Trial
from app.viewer import show
from rbc.exceptions import ParameterError
from rbc.trajectory import BlendedTrajectory, Trajectory

#: Spec field → the option that sets it, longest first (errors name the option).
FLAGS = {
    "reference.source": "--reference",
    "reference.periodic": "--periodic",
    "reference.duration": "--duration",
    "reference.strides": "--strides",
    "reference.blend": "--blend",
    "reference.q0": "--q0",
    "robot.armature": "--armature",
    "robot.name": "--robot",
    "robot.base": "--base",
    "robot.joint_limits": "--joint-limits",
    "robot.contact.height": "--plane-height",
    "robot.contact.stiffness": "--stiffness",
    "robot.contact.friction": "--friction",
    "robot.controller_urdf": "--controller-urdf",
    "robot.perturbation": "--perturb",
    "controller.name": "--controller",
    "controller.gains": "--gains",
    "controller.tuning": "--tuning",
    "controller.gain_timing": "--gain-timing",
    "controller.gain_hold": "--gain-hold",
    "controller.contact_force": "--contact-force",
    "device.model": "--device",
    "device.delay": "--delay",
    "device.encoder_bits": "--encoder-bits",
    "device.linear_step": "--linear-step",
    "device.velocity_sensor": "--velocity-sensor",
    "device.actuator_bandwidth": "--actuator-bandwidth",
    "device.drop_rate": "--drop-rate",
    "device.spikes": "--spike",
    "device.stuck": "--stuck",
    "device.noise_q": "--noise-q",
    "device.noise_v": "--noise-v",
    "device.quantization": "--quantization",
    "estimator.name": "--estimator",
    "learning.iterations": "--iterations",
    "learning.kind": "--learning",
    "learning.walk": "--walk",
    "learning.options.gain": "--ilc-gain",
    "learning.options.forgetting": "--forgetting",
    "plant.engine": "--plant",
    "plant.contact": "--mujoco-contact",
    "timing.control_period": "--control-period",
    "timing.max_step": "--max-step",
    "timing.integrator": "--integrator",
    "output.normalisation": "--normalisation",
}


def flag_names(message: str) -> str:
    """``message`` with every spec field named by its command-line option."""
    for name in sorted(FLAGS, key=len, reverse=True):
        message = message.replace(name, FLAGS[name])
    return message


#: The file ``--out`` writes the reference used into (every command reads it back).
REFERENCE_FILE = "reference.csv"

#: Sampling step of :data:`REFERENCE_FILE` [s].
REFERENCE_DT = 1e-3


def base_reference(reference: Trajectory) -> Trajectory:
    """The reference as a command reads it: a blend from the initial state taken off.

    The leg's commands blend every reference from x_initial (``--blend``); the file holds
    the reference before that, so reading it back blends it the same way.
    """
    return reference.base if isinstance(reference, BlendedTrajectory) else reference


def reference_files(reference: Trajectory) -> dict[str, Callable[[Path], None]]:
    """``--out``'s :data:`REFERENCE_FILE`: the reference's positions every ≤ 1 ms (t, joints)."""
    base = base_reference(reference)
    return {REFERENCE_FILE: lambda p: write_reference(p, base, REFERENCE_DT)}


def reference_note(reference: Trajectory, out: str) -> str:
    """How to read ``--out``'s reference back."""
    periodic = " --periodic" if base_reference(reference).periodic else ""
    path = f"{out}/{REFERENCE_FILE}"
    return f"reference used: {path} (read it back with --reference {path}{periodic})"


def build_checked(spec: ExperimentSpec) -> Experiment:
    """:func:`app.build.build`, its ParameterError naming the options instead of the fields."""
    try:
        return build(spec)
    except ParameterError as exc:
        raise ParameterError(flag_names(str(exc))) from None


def check_output_options(args: argparse.Namespace, trials: int | None = None) -> None:
    """Refuse, before any work, bad ``--out``, ``--html``, ``--viz-iteration``, ``--port``.

    Args:
        args: The parsed options.
        trials: The trials the run will have (None: ``--iterations``, or 1).
    """
    if getattr(args, "out", None) is not None:
        check_output_dir(args.out)
    if getattr(args, "html", None) is not None:
        check_output_file(args.html, "--html")
    shown = getattr(args, "viz_iteration", None)
    trials = trials or getattr(args, "iterations", None) or 1
    if shown is not None and (getattr(args, "walk", None) is not None or not 1 <= shown <= trials):
        raise ParameterError(f"--viz-iteration must be in 1..{trials} (and no --walk), got {shown}")
    port = getattr(args, "port", None)
    if getattr(args, "viz", False) and port is not None:
        if not 0 < port < 65536:
            raise ParameterError(f"--port must be in 1..65535, got {port}")
        from viz.server import ensure_port_free

        ensure_port_free("127.0.0.1", port)


@dataclass(frozen=True)
class Presenter:
    """What a command prints around the run.

    Attributes:
        curve_line: One finished trial, one line.
        stride_line: One stride of a walk (1-based index, metrics), one line.
        summary: The text report after the run (result, metrics).
        feasibility: The heading of the reference's feasibility report.
    """

    curve_line: Callable[[Trial], str]
    stride_line: Callable[[int, object], str]
    summary: Callable[[ExperimentResult, dict], str]
    feasibility: str = "Reference feasibility (inverse dynamics vs the effort limits):"


def walk_lines(result: ExperimentResult, stride_line: Callable[[int, object], str]) -> list[str]:
    """The per-stride lines, the learning's events and design, and its heel strikes."""
    walk = result.run
    lines = [stride_line(k, m) for k, m in enumerate(walk.strides, start=1)]
    if walk.design is not None:
        lines.append(walk.design.describe())
    learner = walk.learning
    lines += [] if learner is None else [event.describe() for event in learner.events]
    if learner is not None:
        skipped = [h for h in learner.history if h.action == "skipped"]
        lines.append(
            f"heel strikes: {len(learner.history)} stride(s) closed, "
            f"{learner.learned_strides} learned, {len(skipped)} skipped "
            "(too short or too long to learn from)"
        )
    return lines


def learning_lag_note(experiment: Experiment) -> str | None:
    """:func:`app.device_tuning.lag_note` for the trials of a learning law, else None."""
    spec, definition = experiment.spec, experiment.definition
    if spec.learning.walk is not None:
        return None
    if not definition.controllers.entry(experiment.controller_name).learns:
        return None
    trials = spec.learning.iterations or definition.default_iterations
    return lag_note(experiment.tuning, experiment.estimator, trials)


def run_command(args: argparse.Namespace, spec: ExperimentSpec, presenter: Presenter) -> int:
    """Build and run ``spec``, print what ``presenter`` says, write ``--out``, show; exit 0."""
    quiet = bool(getattr(args, "json", False))
    say = (lambda *a, **k: None) if quiet else print
    experiment = build_checked(spec)
    check_output_options(args, spec.learning.iterations or experiment.definition.default_iterations)
    for line in experiment.plant_robot.notices:  # what the loader tolerated, one line each
        print(f"notice: {line}", file=sys.stderr)
    say(presenter.feasibility)
    say(experiment.feasibility.summary())
    if not experiment.feasibility.within_limits:
        say("warning: the reference needs more effort than the limits allow; expect saturation")
    say(experiment.integrator.describe())
    note = learning_lag_note(experiment)
    if note is not None:
        say(note)
    result = experiment.run(on_trial=lambda trial: say(presenter.curve_line(trial)))
    if result.walked:
        for line in walk_lines(result, presenter.stride_line):
            say(line)
    metrics = result.metrics()
    if getattr(args, "out", None) is not None:
        write_results(args.out, {**result.files(), **reference_files(experiment.reference)})
    if quiet:
        print(json_text(metrics))
    else:
        print()
        print(presenter.summary(result, metrics))
        if args.out is not None:
            print(f"results written to {args.out}/")
            print(reference_note(experiment.reference, args.out))
    if getattr(args, "html", None) is not None or getattr(args, "viz", False):
        viz_trial = getattr(args, "viz_iteration", None)
        show(
            result,
            html=args.html,
            live=args.viz,
            port=args.port,
            package_dirs=getattr(args, "package_dir", None),
            loop=getattr(args, "loop", False),
            trial=None if viz_trial is None else viz_trial - 1,
            notice=lambda text: print(text, file=sys.stderr if quiet else sys.stdout),
        )
    return 0
