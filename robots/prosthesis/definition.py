"""The leg as an experiment's robot: :data:`LEG`, a :class:`app.definition.RobotDefinition`.

``ExperimentSpec(RobotSpec(definition=LEG))`` is section 4.1's nominal experiment: the
shipped URDF on the treadmill belt of Table 1, Table 2's tuning (``gains="nominal"``), the
default 4-stride gait blended from the paper's x_initial over 0.2 s, 10 ILC trials of
ILC + PD-SDRE + SMC, RMSE_1 divided by 0.02 m; the tuned comparison laws of Table 3 by
name; ``perturbation={"P1": 1.3}`` changes the plant only
(:class:`~robots.prosthesis.plant.PerturbedLegPlant`).
"""

from __future__ import annotations

import os
from dataclasses import replace

import numpy as np

import urdf
from app.definition import RobotDefinition, initial_state
from app.figures import stride_curve_figure
from app.registry import ControllerSetup
from app.spec import AUTO_REFERENCE
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.trajectory import BlendedTrajectory, Trajectory, load_csv
from robots.prosthesis import figures
from robots.prosthesis.experiment import LEG_CONTROLLERS, belt, leg_setup
from robots.prosthesis.gains import GAINS, TABLE2, TABLE2_ITERATIONS
from robots.prosthesis.human_gait import human_reference
from robots.prosthesis.parameters import BELT_SPEED, HIP_NORMALISATION, X_INITIAL
from robots.prosthesis.plant import PerturbedLegPlant
from robots.prosthesis.reference import BLEND_TIME, JOINT_NAMES, default_reference, stride_timed

#: Gaits selectable by name in ``ReferenceSpec.source`` (a CSV path otherwise).
REFERENCES = {"designed": default_reference, "human": human_reference}

#: Learning laws on the PD-SDRE + SMC stack, by ``LearningSpec.kind`` (walk labels).
LEARNING_LABELS = {
    "error": "Error-driven ILC + PD-SDRE + SMC",
    "paper": "Rule (27) per stride + PD-SDRE + SMC",
}

FEEDBACK_NOTE = (
    "RMSU (total) is the command sent to the actuators, including u_add = G + R + T_e, "
    "which carries the ~505 N weight of the leg on the hip; RMSU (feedback) is the "
    "error-driven part -K_SP e - K_SD e' - K_d sat(s/Phi). The paper's RMSU1 = 31.6 N "
    "cannot contain the weight, so compare it with the feedback column."
)

#: The joints of the leg, for figures.
JOINTS = ("hip", "thigh", "knee")


class LegDefinition(RobotDefinition):
    """The leg's values for the generic experiment (see the module docstring)."""

    name = "prosthesis"
    controllers = LEG_CONTROLLERS
    default_iterations = TABLE2_ITERATIONS
    normalisation = HIP_NORMALISATION
    nominal_label = "Table 2"
    strict_metrics = False
    belt_speed = BELT_SPEED

    def problems(self, spec) -> list[str]:
        """The generic checks, minus the perturbation and controller URDF the leg has."""
        found = super().problems(spec)
        found = [p for p in found if not p.startswith(("robot.perturbation", "robot.controller"))]
        source = spec.reference.source
        if spec.reference.periodic and isinstance(source, str) and source in REFERENCES:
            found.append(f"reference.periodic is for a CSV file (the {source} gait repeats itself)")
        if isinstance(spec.controller.tuning, str | os.PathLike):
            found.append("controller.tuning files are for URDF robots; give the leg a Tuning")
        return found

    def urdf_path(self, spec):
        """The spec's URDF of the leg (e.g. other masses, :func:`urdf_text`), or the shipped one."""
        return urdf.path("prosthesis") if spec.robot.urdf is None else spec.robot.urdf

    def models(self, spec):
        """The generic models, refused in one line unless their joints are the leg's."""
        robot, plant_robot = super().models(spec)
        if tuple(plant_robot.joint_names) != JOINT_NAMES:
            raise ParameterError(
                f"robot.urdf {spec.robot.urdf}: the leg's joints are {list(JOINT_NAMES)}, the "
                f"file has {plant_robot.joint_names}"
            )
        return robot, plant_robot

    def contact(self, spec, robot: RobotModel):
        """The treadmill belt of Table 1 under the foot."""
        return belt(robot)

    def plant(self, spec, plant_robot: RobotModel):
        """The URDF leg on the belt (Pinocchio or MuJoCo), or the plant with scaled parameters."""
        if spec.robot.perturbation:
            return PerturbedLegPlant.scaled(dict(spec.robot.perturbation))
        return super().plant(spec, plant_robot)

    def _strides(self, spec) -> int:
        return spec.learning.walk or spec.reference.strides

    def reference(self, spec, robot: RobotModel) -> tuple[Trajectory, str]:
        """A gait by name, ``auto`` or a CSV, blended from x_initial (``blend``, default 0.2 s)."""
        source = spec.reference.source
        if isinstance(source, str) and source == AUTO_REFERENCE:
            gait, where = super().reference(spec, robot)
        elif source is None or (isinstance(source, str) and source in REFERENCES):
            gait = REFERENCES[source or "designed"](strides=self._strides(spec))
            where = "the default reference" if source is None else f"the {source} gait"
        elif isinstance(source, Trajectory):
            gait, where = source, "reference"
        else:
            periodic = spec.reference.periodic  # a periodic CSV repeats for the whole run
            run = spec.reference.duration if periodic else None
            gait = load_csv(source, robot.joint_names, periodic=periodic, duration=run)
            where = str(source)
        if spec.reference.stride_variation:
            gait = stride_timed(gait, spec.reference.stride_variation, spec.learning.walk)
        blend = BLEND_TIME if spec.reference.blend is None else spec.reference.blend
        if blend > 0:
            gait = BlendedTrajectory(gait, X_INITIAL[:3], X_INITIAL[3:], blend)
        return gait, where

    def describe_reference(self, spec) -> str:
        """``default (N strides)``, the gait's name or the CSV."""
        source = spec.reference.source
        if source is None:
            return f"default ({self._strides(spec)} strides)"
        return "trajectory" if isinstance(source, Trajectory) else str(source)

    def initial_state(self, spec, reference: Trajectory, robot: RobotModel) -> np.ndarray:
        """The paper's x_initial (or ``reference.q0``)."""
        if spec.reference.q0 is None:
            return X_INITIAL
        return initial_state(reference, robot.n, spec.reference.q0)

    def nominal_tuning(self, spec, robot, r0):
        """Table 2 (or the spec's Tuning)."""
        tuning = spec.controller.tuning
        return TABLE2 if tuning is None or isinstance(tuning, str) else tuning

    def setup(self, spec, robot, reference, duration, tuning, contact) -> ControllerSetup:
        """:func:`~robots.prosthesis.experiment.leg_setup` with the spec's grid and gain timing."""
        generic = super().setup(spec, robot, reference, duration, tuning, contact)
        return replace(
            leg_setup(robot, reference, duration, spec.controller.law_gains or GAINS, tuning),
            contact=contact,
            ilc_dt=generic.ilc_dt,
            defer_gain=generic.defer_gain,
            gain_hold=generic.gain_hold,
        )

    def design_setup(self, spec, name: str, setup: ControllerSetup):
        """PD-SDRE + SMC (no ILC) on a model of its own, for the error-driven design."""
        robot = RobotModel.from_urdf(setup.robot.path)
        return "pd-sdre-smc", replace(setup, robot=robot, contact=belt(robot))

    def walk_label(self, spec, name: str) -> str:
        """The learning law's label, or the registry's."""
        if self.controllers[name].learns:
            return LEARNING_LABELS[spec.learning.kind]
        return self.controllers[name].label

    def metrics(self, result) -> dict:
        """The note on the two RMSUs (and the perturbation of a walk)."""
        out: dict = {"rmsu_note": FEEDBACK_NOTE}
        if result.walked:
            perturbation = result.experiment.spec.robot.perturbation
            out["perturbation"] = ",".join(f"{k}={v:g}" for k, v in perturbation.items()) or "none"
        return out

    def figures(self, result, metrics: dict) -> dict:
        """Figs 3–5 and the learning curve (a walk: the learning curve per stride)."""
        if result.walked:
            strides = metrics["strides"]
            label = result.run.label
            return {
                "learning_curve_strides.png": lambda p: stride_curve_figure(
                    {label: strides}, p, JOINTS, normalised_first=True,
                    learning=metrics.get("learning"),
                )
            }  # fmt: skip
        trials = result.run.trials
        runs = {f"iteration {len(trials)}": trials[-1].result}
        if len(trials) > 1:
            runs = {"iteration 1": trials[0].result, **runs}
        return {
            "fig3_grf.png": lambda p: figures.grf_figure(runs, p),
            "fig4_tracking.png": lambda p: figures.tracking_figure(runs, p),
            "fig5_control.png": lambda p: figures.control_figure(runs, p),
            "learning_curve.png": lambda p: figures.learning_curve_figure(metrics["iterations"], p),
        }

    def playback(self, experiment, sim):
        """The leg's playback: the belt moving, the reference as the ghost."""
        from robots.prosthesis.playback import playback_of

        return playback_of(sim)


#: The leg.
LEG = LegDefinition()
