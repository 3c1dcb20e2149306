"""Any fixed-base URDF robot follows a joint-space reference with the paper's controller.

:func:`track` is the Python form of ``python -m app.track`` (the command is
:mod:`app.cli.track`): an :class:`app.spec.ExperimentSpec` of a URDF robot, built and run
by :func:`app.build.build`.
"""

from __future__ import annotations

import os
from collections.abc import Callable

from app import spec as specs
from app.build import build
from app.cli.track import main
from app.definition import DEFAULT_CONTROLLER, ITERATIONS, check_effort_limits, initial_state
from app.learning import LEARNING_DEFAULTS, LearningOptions
from app.registry import TRACK_CONTROLLERS
from app.result import ExperimentResult, check_finite_metrics
from app.spec import ContactSpec
from app.trials import CONTROL_PERIOD, Trial
from app.tuning import Tuning
from rbc.feasibility import FeasibilityReport
from rbc.simulation import MAX_STEP, IntegratorChoice
from rbc.trajectory import Trajectory

#: The ideal device model (the law gets the true state).
NO_DEVICE = specs.DeviceSpec()

__all__ = [
    "ContactSpec",
    "check_effort_limits",
    "check_finite_metrics",
    "initial_state",
    "main",
    "track",
]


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
    max_step: float = MAX_STEP,
    normalisation: float = 1.0,
    progress: bool = False,
    on_trial: Callable[[Trial], None] | None = None,
    on_report: Callable[[FeasibilityReport], None] | None = None,
    on_integrator: Callable[[IntegratorChoice], None] | None = None,
    method: str = "auto",
    base: str = "fixed",
    armature: float | list[float] | None = None,
    learning: str = "paper",
    walk: int | None = None,
    learning_options: LearningOptions = LEARNING_DEFAULTS,
    device: specs.DeviceSpec = NO_DEVICE,
    estimator: str = "ideal",
    gains: str = "nominal",
    plant: specs.PlantSpec = specs.PINOCCHIO,
) -> ExperimentResult:
    """Load a robot and a reference and run the tracking experiment.

    Args:
        urdf_path: Fixed-base URDF (see :mod:`rbc.model` for its joints).
        reference: CSV path (columns ``t`` and the driving joints' names), a trajectory
            whose joint names are the robot's, in the robot's order, or ``"auto"``
            (:func:`rbc.auto_reference.auto_reference`: period 4 s, run ``duration`` or 4 s).
        controller: Key of :data:`app.registry.TRACK_CONTROLLERS`.
        iterations: ILC trials, ≥ 1.
        q0: Initial state (see :func:`app.definition.initial_state`).
        contact: Plane contact of a frame, or ``None``.
        tuning: A TOML override file, a :class:`~app.tuning.Tuning`, or ``None`` for
            the default rule.
        duration: Trial length [s]; default the reference's.
        periodic: The CSV holds one period (last row = first row).
        control_period: Controller period [s]; ``None`` runs it inside the integrator.
        max_step: Largest integrator step [s].
        normalisation: Divisor of RMSE_1 in the metrics [m or rad].
        progress: Progress bar on stderr.
        on_trial: Called with each finished trial.
        on_report: Called with the reference's feasibility report before the trials.
        on_integrator: Called with the integrator choice before the trials.
        method: Integrator (:data:`rbc.simulation.INTEGRATORS`; ``"auto"`` takes Radau for a
            stiff plant).
        base: ``"fixed"`` welds a floating base to the world, ``"auto"`` refuses it.
        armature: Rotor inertia added to M's diagonal [kg m² or kg], one value or n.
        learning: ``"paper"`` (rule (27)) or ``"error"`` (error-driven ILC across strides).
        walk: Continuous walking: one run of this many periods of a periodic reference.
        learning_options: The stride clock and the error-driven design's settings.
        device: The device model between plant and law (:class:`app.spec.DeviceSpec`).
        estimator: Name of the state estimator (:data:`estimators.NAMES`).
        gains: ``"nominal"`` (the tuning rule, or ``tuning``) or ``"device"``.
        plant: The simulated robot's engine (:class:`app.spec.PlantSpec`: Pinocchio, or
            MuJoCo with its own contact under ``contact`` or the spring as a force).

    Raises:
        ChoiceError: An unknown ``controller`` (the message lists the names).
        RbcError: Any framework error (see :func:`app.build.build`).
    """
    TRACK_CONTROLLERS.entry(controller)
    spec = specs.ExperimentSpec(
        robot=specs.RobotSpec(
            urdf=urdf_path,
            contact=contact,
            base=base,
            armature=tuple(armature) if isinstance(armature, list) else armature,
        ),
        reference=specs.ReferenceSpec(
            reference, periodic, duration, q0=None if q0 is None else tuple(q0)
        ),
        controller=specs.ControllerSpec(controller, gains, tuning),
        device=device,
        estimator=specs.EstimatorSpec(estimator),
        learning=specs.LearningSpec(iterations, learning, walk, learning_options),
        timing=specs.TimingSpec(control_period, max_step, method),
        output=specs.OutputSpec(normalisation, progress),
        plant=plant,
    )
    experiment = build(spec)
    if on_report is not None:
        on_report(experiment.feasibility)
    if on_integrator is not None:
        on_integrator(experiment.integrator)
    return experiment.run(on_trial)


if __name__ == "__main__":
    raise SystemExit(main())
