"""How a robot enters an experiment: its models, contact, reference, start and nominal gains.

:class:`RobotDefinition` is the generic definition of any fixed-base URDF robot (the
tuning rule of :mod:`app.tuning`, the reference from a CSV or built from the robot, the
start on the reference, the laws of :data:`app.registry.TRACK_CONTROLLERS`). A robot with
its own values subclasses it and overrides the hooks (the leg:
``robots.prosthesis.definition.LegDefinition``: Table 2, the belt, x_initial, the blend
into the gait, the tuned comparison laws). :func:`app.build.build` calls the hooks; the
application layer never imports a concrete robot.
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.figures import stride_curve_figure
from app.registry import TRACK_CONTROLLERS, ControllerSetup, Registry
from app.tuning import Tuning, effort_limit_override, resolve_tuning
from rbc.auto_reference import DURATION as AUTO_DURATION
from rbc.auto_reference import auto_reference
from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.simulation import Plant, RigidBodyPlant
from rbc.trajectory import Trajectory, load_csv
from rbc.urdf_ingest import raise_problems

if TYPE_CHECKING:
    from app.spec import ExperimentSpec, PlantSpec

#: Default number of ILC trials: (1 − α)³ = 2.7 % of the initial feedforward error remains.
ITERATIONS = 3

#: Default controller name.
DEFAULT_CONTROLLER = "ilc-pd-sdre-smc"


def effort_limit_problems(robot: RobotModel) -> list[ParameterError]:
    """The moving joints whose effort limit is not > 0 (and finite), as one problem.

    The simulated actuators saturate at the URDF's ``<limit effort=...>``; a limit of 0
    would silently switch the joint's actuator off.
    """
    bad = [
        (name, limit)
        for name, limit in zip(robot.joint_names, robot.effort_limit, strict=True)
        if not (math.isfinite(limit) and limit > 0.0)
    ]
    if not bad:
        return []
    listed = ", ".join(f"joint {name!r} has effort limit {limit:g}" for name, limit in bad)
    return [
        ParameterError(
            f"{robot.path}: {listed}; give <limit effort=...> > 0 (N or N m) for every moving "
            "joint, or effort_limit in a --tuning TOML file (the actuators saturate at the "
            "effort limits)"
        )
    ]


def check_effort_limits(robot: RobotModel) -> None:
    """Refuse a robot with a moving joint whose effort limit is not > 0 (and finite).

    Raises:
        ParameterError: Naming every such joint and its URDF.
    """
    for problem in effort_limit_problems(robot):
        raise problem


def initial_state(reference: Trajectory, n: int, q0) -> np.ndarray:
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
        f"reference.q0 has {values.size} values; give {n} positions or {2 * n} positions and "
        "velocities"
    )


def mujoco_plant(
    spec: PlantSpec,
    robot: RobotModel,
    contact: PlaneContact | None,
    belt_speed: float = 0.0,
) -> Plant:
    """The :class:`rbc.mujoco_plant.MujocoPlant` of ``spec`` for ``robot`` and its contact.

    Args:
        spec: The plant's MuJoCo options (contact mode, integrator, step, friction, ζ).
        robot: The plant's model (MuJoCo compiles its URDF file).
        contact: The contact plane, or None.
        belt_speed: Speed of the plane along its belt direction [m/s] (MuJoCo's own
            contact; 0: a ground at rest).
    """
    from rbc.mujoco_plant import MujocoOptions, MujocoPlant  # MuJoCo only when asked for

    options = MujocoOptions(spec.integrator, spec.timestep, spec.friction)
    return MujocoPlant(
        robot,
        contact,
        mode=spec.contact_mode,
        belt_speed=belt_speed,
        damping_ratio=spec.damping_ratio,
        impedance=spec.impedance,
        options=options,
    )


class RobotDefinition:
    """The generic definition of a fixed-base URDF robot; subclass it for a robot's own values.

    Attributes:
        name: The robot's name in reports.
        controllers: The laws it has tuned values for.
        default_controller: The law of a spec without ``controller.name``.
        default_iterations: Trials of a spec without ``learning.iterations``.
        normalisation: Divisor of RMSE_1 of a spec without ``output.normalisation``.
        nominal_label: What ``gains="nominal"`` is for this robot (``--help``, reports).
        strict_metrics: Refuse metrics with a NaN or Inf (NonFiniteError) before a report.
        belt_speed: Speed of the contact plane along its belt direction in MuJoCo's own
            contact [m/s] (0: a ground at rest).
        needs_effort_limits: Refuse a model with an effort limit that is not > 0.
    """

    name = "urdf"
    controllers: Registry = TRACK_CONTROLLERS
    default_controller = DEFAULT_CONTROLLER
    default_iterations = ITERATIONS
    normalisation = 1.0
    nominal_label = "the tuning rule"
    strict_metrics = True
    belt_speed = 0.0
    needs_effort_limits = True

    # ------------------------------------------------------------ checks
    def problems(self, spec: ExperimentSpec) -> list[str]:
        """The problems of ``spec`` for this robot, one line each (before any model loads)."""
        found = []
        name = self.controller_name(spec)
        if name not in self.controllers:
            found.append(
                f"controller.name {name!r} is not one of {', '.join(map(repr, self.controllers))}"
            )
        elif spec.learning.kind == "error" and not self.controllers[name].learns:
            learners = [n for n, e in self.controllers.items() if e.learns]
            found.append(
                f"controller.name {name!r} has no learning slot; learning.kind 'error' needs "
                "one of " + ", ".join(learners)
            )
        if spec.robot.perturbation:
            found.append(f"robot.perturbation: the {self.name} robot has no parameter factors")
        if spec.robot.controller_urdf is not None and spec.robot.definition is None:
            found.append("robot.controller_urdf is for a robot definition")
        return found

    def controller_name(self, spec: ExperimentSpec) -> str:
        """The spec's law, or the default."""
        return spec.controller.name or self.default_controller

    # ------------------------------------------------------------ models
    def urdf_path(self, spec: ExperimentSpec) -> str | os.PathLike:
        """The plant's URDF (of ``robot.name``: the public robot's, :mod:`app.public_robots`)."""
        if spec.robot.urdf is None and spec.robot.name is not None:
            from app.public_robots import public_robot

            return public_robot(spec.robot.name).urdf
        return spec.robot.urdf

    def load(self, spec: ExperimentSpec, path: str | os.PathLike | None = None) -> RobotModel:
        """A model of the robot from ``path`` (default :meth:`urdf_path`), limits applied.

        Every problem of the description is reported at once (those of
        :meth:`rbc.model.RobotModel.from_urdf` and the effort limits, after the tuning
        file's ``effort_limit``), each with the option or TOML entry that fixes it.

        Raises:
            RbcError: The one problem, or a RobotDescriptionError listing them all.
        """
        r = spec.robot
        armature = r.armature
        if isinstance(armature, list | tuple) and len(armature) == 1:
            armature = armature[0]
        path = os.fspath(path or self.urdf_path(spec))
        options = {"base": r.base, "armature": armature, "joint_limits": r.joint_limits}
        robot, problems = RobotModel.inspect_urdf(path, **options)
        tuning = spec.controller.tuning
        limits = effort_limit_override(None if isinstance(tuning, Tuning) else tuning, robot)
        if limits is not None:
            robot.set_effort_limit(limits)
        if self.needs_effort_limits:
            problems += effort_limit_problems(robot)
        raise_problems(path, problems)
        return robot

    def models(self, spec: ExperimentSpec) -> tuple[RobotModel, RobotModel]:
        """(the controller's model, the plant's model): two instances, never shared."""
        plant_robot = self.load(spec)
        if spec.robot.controller_urdf is None:
            robot = self.load(spec)
        else:
            robot = self.load(spec, spec.robot.controller_urdf)
            if robot.joint_names != plant_robot.joint_names:
                raise ParameterError(
                    f"robot.controller_urdf {spec.robot.controller_urdf}: joints "
                    f"{robot.joint_names} do not match the plant's {plant_robot.joint_names}"
                )
        return robot, plant_robot

    def contact(self, spec: ExperimentSpec, robot: RobotModel) -> PlaneContact | None:
        """The contact on ``robot`` (the plant's and, on its own model, the controller's)."""
        c = spec.robot.contact
        return None if c is None else c.build(robot)

    def plant(self, spec: ExperimentSpec, plant_robot: RobotModel) -> Plant:
        """The simulated robot on the spec's engine (``spec.plant``), with its contact."""
        contact = self.contact(spec, plant_robot)
        if spec.plant.engine == "mujoco":
            return mujoco_plant(spec.plant, plant_robot, contact, self.belt_speed)
        return RigidBodyPlant(plant_robot, contact)

    # ------------------------------------------------------------ reference and start
    def reference(self, spec: ExperimentSpec, robot: RobotModel) -> tuple[Trajectory, str]:
        """(the trajectory, where it comes from, for messages)."""
        source = spec.reference.source
        if spec.reference.stride_variation:
            raise ParameterError(
                "reference.stride_variation (--stride-variation): the leg's walks only; give "
                "a rbc.trajectory.StrideTimedTrajectory as the reference instead"
            )
        if source is None:
            raise ParameterError("reference.source: give a CSV, a trajectory or 'auto'")
        if isinstance(source, str) and source == "auto":
            trajectory = auto_reference(robot, AUTO_DURATION, spec.reference.duration).trajectory
            return trajectory, "automatic reference"
        if isinstance(source, Trajectory):
            if list(source.joint_names) != robot.joint_names:
                raise ParameterError(
                    f"reference joints {source.joint_names} are not the robot's joints "
                    f"{robot.joint_names} in order"
                )
            return source, "reference"
        trajectory = load_csv(source, robot.joint_names, periodic=spec.reference.periodic)
        return trajectory, os.fspath(source)

    def describe_reference(self, spec: ExperimentSpec) -> str:
        """The reference in the metrics (``reference`` key)."""
        source = spec.reference.source
        return "trajectory" if isinstance(source, Trajectory) else os.fspath(source)

    def duration(self, spec: ExperimentSpec, reference: Trajectory) -> float:
        """Trial length [s]: the spec's, or the reference's."""
        given = spec.reference.duration
        return reference.duration if given is None else float(given)

    def initial_state(
        self, spec: ExperimentSpec, reference: Trajectory, robot: RobotModel
    ) -> np.ndarray:
        """x₀, shape (2n,) (see :func:`initial_state`)."""
        return initial_state(reference, robot.n, spec.reference.q0)

    # ------------------------------------------------------------ controller
    def nominal_tuning(self, spec: ExperimentSpec, robot: RobotModel, r0: np.ndarray) -> Tuning:
        """``gains="nominal"``: the spec's Tuning, or the rule (with a TOML override)."""
        tuning = spec.controller.tuning
        if isinstance(tuning, Tuning):
            return tuning
        return resolve_tuning(robot, r0, control_period=spec.timing.control_period, path=tuning)

    def setup(
        self,
        spec: ExperimentSpec,
        robot: RobotModel,
        reference: Trajectory,
        duration: float,
        tuning: Tuning,
        contact: PlaneContact | None,
    ) -> ControllerSetup:
        """What the controller is built from (learning grid: the control period)."""
        return ControllerSetup(
            robot,
            reference,
            duration,
            tuning,
            contact=contact,
            ilc_dt=spec.timing.control_period or 1e-3,
            defer_gain=spec.controller.gain_timing == "deferred",
            gain_hold=spec.controller.gain_hold,
            gains=spec.controller.law_gains,
        )

    def design_setup(
        self, spec: ExperimentSpec, name: str, setup: ControllerSetup
    ) -> tuple[str, ControllerSetup]:
        """The law and its setup, on a model of its own, that the error-driven design linearises."""
        robot = self.load(spec, setup.robot.path)
        return name, replace(setup, robot=robot, contact=self.contact(spec, robot))

    def walk_label(self, spec: ExperimentSpec, name: str) -> str:
        """The law's name in a walk's report."""
        return name

    # ------------------------------------------------------------ outputs
    def metrics(self, result) -> dict:
        """The robot's entries of ``result.metrics()``: joints, law, URDF, tuning, feasibility."""
        e = result.experiment
        out = {
            "joint_names": list(e.robot.joint_names),
            "controller": e.controller_name,
            "urdf": e.robot.path,
            "tuning": e.tuning.as_dict(),
            "feasibility": e.feasibility.as_dict(),
            "integrator": result.final_result.integrator,
        }
        return out

    def playback(self, experiment, sim):
        """The :class:`viz.Playback` of one run ``sim`` (the plane drawn under a contact)."""
        from viz import Playback

        contact = experiment.spec.robot.contact
        return Playback.from_result(sim, plane_height=None if contact is None else contact.height)

    def figures(self, result, metrics: dict) -> dict[str, Callable[[Path], None]]:
        """File name → writer(path) of the figures of ``result``: a walk's learning curve."""
        if not result.walked:
            return {}
        joints = result.experiment.robot.joint_names
        return {
            "learning_curve_strides.png": lambda p: stride_curve_figure(
                {result.experiment.controller_name: metrics["strides"]}, p, joints
            )
        }


#: The generic definition of a URDF robot (``RobotSpec(urdf=...)``).
URDF_ROBOT = RobotDefinition()


def definition_of(spec: ExperimentSpec) -> RobotDefinition:
    """The spec's robot definition, or the generic one of its URDF."""
    return spec.robot.definition or URDF_ROBOT
