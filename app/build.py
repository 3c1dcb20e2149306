"""Build and run an experiment from its specification: :func:`build`, :func:`run`.

``build(spec)`` validates the spec (:func:`app.spec.validate`), asks the robot's
definition (:class:`app.definition.RobotDefinition`) for its models, contact, reference,
initial state and nominal gains, and assembles the device, the state estimator, the
gains (nominal or device-aware), the controller (through :mod:`app.registry`), the
learning slot and the simulator's settings into an :class:`Experiment`. ``run(spec)``
runs it — the ILC trials (:func:`app.trials.run_trials`) or one continuous walk
(:func:`app.walking.walk`) — and returns an :class:`app.result.ExperimentResult` that
writes itself. The commands, the real-time loop's parts and the Python user all go
through these two functions::

    from app import ExperimentSpec, ReferenceSpec, RobotSpec, run

    result = run(ExperimentSpec(RobotSpec(urdf="arm.urdf"), ReferenceSpec("auto")))
    result.write("out/")
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from app.definition import RobotDefinition, definition_of
from app.device_tuning import LoopMargins, estimator_gains
from app.learning import LearningDesign, build_learning
from app.registry import ControllerSetup, build_controller
from app.result import ExperimentResult
from app.spec import DeviceSpec, ExperimentSpec, validate
from app.trials import CONTROL_PERIOD, Trial, run_trials
from app.tuning import Tuning
from app.walking import walk
from estimators import make_estimator
from rbc.contact import MeasuredContact, PlaneContact
from rbc.control import ContactSensing, ControlLaw
from rbc.device import IDEAL, PRESETS, DeviceModel, preset
from rbc.exceptions import ParameterError
from rbc.faults import SensorModel, push_disturbance
from rbc.feasibility import FeasibilityReport, check_position_limits, feasibility_report
from rbc.model import RobotModel
from rbc.simulation import IntegratorChoice, Plant, choose_integrator
from rbc.trajectory import Trajectory, check_duration


def device_model(spec: DeviceSpec, period: float) -> DeviceModel | None:
    """The device ``spec`` describes at the controller ``period`` [s], or None for the ideal one.

    The sensor fields (``noise_q``, ``noise_v``, ``quantization``, ``delay``, ``seed``) that
    are given modify a non-ideal device.
    """
    if spec.model == "ideal":
        return None
    changes: dict = {"period": period}
    if spec.encoder_bits is not None:
        changes["encoder_bits"] = spec.encoder_bits
    if spec.linear_step is not None:
        changes["linear_step"] = spec.linear_step
    if spec.velocity_sensor:
        changes["velocity_sensor"] = True
    if spec.actuator_bandwidth is not None:
        bandwidth = spec.actuator_bandwidth
        changes["actuator_bandwidth"] = None if bandwidth == 0 else 2.0 * math.pi * bandwidth
    if spec.drop_rate is not None:
        changes["drop_rate"] = spec.drop_rate
    if spec.spikes:
        changes["spikes"] = tuple(spec.spikes)
    if spec.stuck:
        changes["stuck"] = tuple(spec.stuck)
    for name, key in (("noise_q", "noise_q"), ("noise_v", "noise_v"),
                      ("quantization", "resolution"), ("seed", "seed")):  # fmt: skip
        if getattr(spec, name):
            changes[key] = getattr(spec, name)
    if spec.delay is not None:
        changes["delay_ticks"] = spec.delay
    return preset(spec.model).with_(**changes)


def sensor_model(spec: DeviceSpec) -> SensorModel | None:
    """The sensor faults of an ideal device model (None when there are none or a real model)."""
    if spec.model != "ideal":
        return None
    sensor = SensorModel(spec.noise_q, spec.noise_v, spec.quantization, spec.delay or 0, spec.seed)
    return None if sensor.ideal else sensor


@dataclass(frozen=True)
class Experiment:
    """An experiment built from its spec, ready to run (:meth:`run`).

    Attributes:
        spec: The validated specification.
        definition: The robot's definition.
        robot: The controller's model.
        plant_robot: The plant's model.
        plant: The simulated robot.
        contact: The controller's contact model, or None.
        reference: The trajectory.
        duration: Trial length [s] (a walk runs ``walk`` periods).
        x0: Initial state, shape (2n,).
        tuning: The gains used.
        margins: Loop margins of device-aware gains, or None.
        device: The device model, or None for the ideal one.
        estimator: The state estimator, or None (the true state).
        controller_name: Registry name of the law.
        setup: What the law was built from.
        law: The control law.
        design: The error-driven learning design, or None.
        feasibility: Inverse dynamics of the reference against the effort limits.
        integrator: The integrator choice.
        simulate_kwargs: The simulator's keyword arguments.
    """

    spec: ExperimentSpec
    definition: RobotDefinition
    robot: RobotModel
    plant_robot: RobotModel
    plant: Plant
    contact: PlaneContact | None
    reference: Trajectory
    duration: float
    x0: np.ndarray
    tuning: Tuning
    margins: LoopMargins | None
    device: DeviceModel | None
    estimator: object
    controller_name: str
    setup: ControllerSetup
    law: ControlLaw
    design: LearningDesign | None
    feasibility: FeasibilityReport
    integrator: IntegratorChoice
    simulate_kwargs: dict = field(default_factory=dict)

    @property
    def period(self) -> float:
        """The controller (or real-time loop) period [s]."""
        return self.spec.timing.control_period or CONTROL_PERIOD

    def run(self, on_trial: Callable[[Trial], None] | None = None) -> ExperimentResult:
        """Run the trials (or the walk); a law runs once, so build again to rerun."""
        spec = self.spec
        normalisation = spec.output.normalisation or self.definition.normalisation
        kwargs = {**self.simulate_kwargs, "joint_names": self.robot.joint_names}
        if spec.learning.walk is not None:
            outcome = walk(
                self.plant,
                self.law,
                self.reference,
                self.x0,
                spec.learning.walk,
                label=self.definition.walk_label(spec, self.controller_name),
                normalisation=normalisation,
                learning=self.setup.learning_law,
                design=self.design,
                **kwargs,
            )
        else:
            outcome = run_trials(
                self.plant,
                self.law,
                self.reference,
                self.x0,
                self.duration,
                spec.learning.iterations or self.definition.default_iterations,
                normalisation=normalisation,
                progress=spec.output.progress,
                on_trial=on_trial,
                **kwargs,
            )
        return ExperimentResult(self, outcome)


def _gains(spec, definition, robot, r0, device, estimator):
    """(tuning, margins) of ``spec.controller.gains``."""
    if spec.controller.gains == "nominal":
        return definition.nominal_tuning(spec, robot, r0), None
    on = device or IDEAL.with_(period=spec.timing.control_period or CONTROL_PERIOD)
    gains = estimator_gains(robot, r0, on, estimator)
    return gains.tuning, gains.margins


def _learning(spec, definition, name, setup, device):
    """The setup with the stride learning of a walk or of error-driven ILC, and its design."""
    entry = definition.controllers.entry(name)
    if not (entry.learns and (spec.learning.kind == "error" or spec.learning.walk is not None)):
        return setup, None
    design_law = None
    if spec.learning.kind == "error":  # the same law on its own model, for the design
        design_name, design_setup = definition.design_setup(spec, name, setup)
        design_law = build_controller(design_name, design_setup, definition.controllers)
    law, design = build_learning(
        spec.learning.kind,
        setup.robot,
        setup.reference,
        spec.learning.options,
        design_law=design_law,
        contact=setup.contact,
        dt=spec.timing.control_period,
        alpha=setup.tuning.alpha,
        device=device,
    )
    return replace(setup, learning_law=law), design


def measured_contact(spec: ExperimentSpec, contact: PlaneContact | None):
    """The load cell's contact for the law and the estimator, or None (the model's force).

    Under ``contact_force`` 'measured' the law's u_add and the estimator's prediction use
    the device's reading (one :class:`rbc.contact.MeasuredContact`, which the law's ``sense``
    feeds each tick before the estimator steps), with the model's stiffness for the
    estimator's linearisation.
    """
    if spec.controller.contact_force == "model":
        return None
    if contact is None:
        raise ParameterError(
            "controller.contact_force 'measured': the robot has no contact for a load cell to read"
        )
    return MeasuredContact(contact.robot, contact.frame, model=contact)


def _check_sensing(spec: ExperimentSpec, name: str, law: ControlLaw) -> None:
    """ParameterError when 'measured' contact force is asked of a law that cannot read it."""
    if spec.controller.contact_force == "measured" and not isinstance(law, ContactSensing):
        raise ParameterError(
            f"controller.contact_force 'measured' needs a law that reads the load cell (the "
            f"PD-SDRE and SDRE laws, with or without ILC and SMC), not {name!r}"
        )


def build(spec: ExperimentSpec) -> Experiment:
    """The experiment ``spec`` describes, validated and assembled (nothing run yet).

    Raises:
        ParameterError: An invalid spec (every problem in one message).
        RbcError: Any framework error while loading (URDF, CSV, tuning file, a
            reference outside the position limits or shorter than the trial, ...).
    """
    validate(spec)
    definition = definition_of(spec)
    name = definition.controller_name(spec)
    robot, plant_robot = definition.models(spec)
    reference, source = definition.reference(spec, robot)
    # positions in degrees or mm instead of rad or m: refused naming the column
    check_position_limits(robot, reference, source)
    duration = definition.duration(spec, reference)
    if spec.learning.walk is None:
        check_duration(reference, duration, source)
    x0 = definition.initial_state(spec, reference, robot)
    contact = definition.contact(spec, robot)
    measured = measured_contact(spec, contact)
    period = spec.timing.control_period or CONTROL_PERIOD
    device = device_model(spec.device, period)
    estimator = make_estimator(
        spec.estimator.name,
        robot,
        device if device is not None else PRESETS["ideal"],
        contact if measured is None else measured,
    )
    tuning, margins = _gains(spec, definition, robot, reference(0.0)[0], device, estimator)
    setup = definition.setup(spec, robot, reference, duration, tuning, contact)
    setup, design = _learning(spec, definition, name, setup, device)
    law_setup = setup if measured is None else replace(setup, contact=measured)
    law = build_controller(name, law_setup, definition.controllers)
    _check_sensing(spec, name, law)
    plant = definition.plant(spec, plant_robot)
    # a run leaving the URDF's position limits by more than half their range stops with
    # a DivergenceError instead of reporting the RMSE of a diverged robot
    kwargs: dict = {
        "position_limits": (plant_robot.lower, plant_robot.upper),
        "control_period": spec.timing.control_period,
        "max_step": spec.timing.max_step,
        "method": spec.timing.integrator,
    }
    disturbance = push_disturbance(plant_robot, spec.robot.pushes)
    if disturbance is not None:
        kwargs["disturbance"] = disturbance
    sensor = sensor_model(spec.device)
    if sensor is not None:
        kwargs["sensor"] = sensor
    if device is not None:
        kwargs["device"] = device.device(plant_robot)
    if estimator is not None:
        kwargs["estimator"] = estimator
    step = min(spec.timing.max_step, spec.timing.control_period or np.inf)
    return Experiment(
        spec=spec,
        definition=definition,
        robot=robot,
        plant_robot=plant_robot,
        plant=plant,
        contact=contact,
        reference=reference,
        duration=duration,
        x0=x0,
        tuning=tuning,
        margins=margins,
        device=device,
        estimator=estimator,
        controller_name=name,
        setup=setup,
        law=law,
        design=design,
        feasibility=feasibility_report(robot, reference, contact),
        integrator=choose_integrator(plant, x0, step, spec.timing.integrator),
        simulate_kwargs=kwargs,
    )


def run(spec: ExperimentSpec, on_trial: Callable[[Trial], None] | None = None) -> ExperimentResult:
    """Build and run ``spec``: ``build(spec).run(on_trial)``."""
    return build(spec).run(on_trial)
