"""The leg's experiments: Table 2's tuning (and the tuned comparison laws) on the simulated leg.

:func:`run_controller` runs any of the leg's controllers (:data:`LEG_CONTROLLERS`, Table 3's,
built through :func:`app.registry.build_controller` from :func:`leg_setup`) from
x_initial; :func:`nominal_experiment` is section 4.1's ILC + PD-SDRE + SMC run.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace

import numpy as np

import urdf
from app.registry import (
    CONTROLLERS,
    ComparisonGains,
    ControllerSetup,
    build_controller,
    run_registered,
)
from app.trials import CONTROL_PERIOD, LearningRun, Trial
from app.tuning import Tuning
from controllers.base import LearningLaw
from controllers.pd_sdre import PdSdre
from rbc.contact import PlaneContact
from rbc.control import ControlLaw
from rbc.exceptions import ParameterError
from rbc.faults import Push, push_disturbance
from rbc.model import RobotModel
from rbc.simulation import Plant, RigidBodyPlant
from rbc.trajectory import Trajectory
from robots.prosthesis.gains import GAINS, TABLE2, TABLE2_ITERATIONS
from robots.prosthesis.parameters import HIP_NORMALISATION, NOMINAL, X_INITIAL

#: Table 3 of the paper, by controller; RMSE_1 is divided by 0.02 m.
PAPER_TABLE3: dict[str, dict[str, float]] = {
    "ILC + PD-SDRE + SMC": {
        "rmse1_normalized": 0.0120,
        "rmse2": 0.0032,
        "rmse3": 0.0030,
        "rmsu1": 31.6,
        "rmsu2": 22.1,
        "rmsu3": 4.514,
    },
    "PD-SDRE + SMC": {
        "rmse1_normalized": 0.0123,
        "rmse2": 0.0035,
        "rmse3": 0.0031,
        "rmsu1": 31.8,
        "rmsu2": 25.23,
        "rmsu3": 4.358,
    },
    "Integral State Control + SDRE + SMC": {
        "rmse1_normalized": 0.26,
        "rmse2": 0.0048,
        "rmse3": 0.0011,
        "rmsu1": 142.0,
        "rmsu2": 16.28,
        "rmsu3": 2.568,
    },
    "Robust Adaptive Impedance Control": {
        "rmse1_normalized": 0.715,
        "rmse2": 0.0045,
        "rmse3": 0.0054,
        "rmsu1": 388.0,
        "rmsu2": 68.0,
        "rmsu3": 36.0,
    },
}


#: The controllers the leg has tuned values for: Table 3's rows, in order.
LEG_CONTROLLERS = CONTROLLERS.subset(
    (
        "ilc-pd-sdre-smc",
        "pd-sdre-smc",
        "integral-sdre-smc",
        "adaptive-impedance",
        "pd-gravity",
        "computed-torque",
        "lqr",
    )
)


def leg_model() -> RobotModel:
    """The leg from the shipped URDF."""
    return RobotModel.from_urdf(urdf.path("prosthesis"))


def belt(robot: RobotModel, params=NOMINAL) -> PlaneContact:
    """The treadmill belt of Table 1 under the foot: z = −S_z, k_b, β."""
    return PlaneContact(robot, "foot", -params.S_z, params.k_b, params.beta)


def leg_setup(
    robot: RobotModel,
    reference: Trajectory,
    duration: float,
    gains: ComparisonGains = GAINS,
    tuning: Tuning = TABLE2,
) -> ControllerSetup:
    """What the leg's controllers are built from: ``tuning``, the belt, x_initial, ``gains``.

    Args:
        robot: The controller's model of the leg.
        reference: The trajectory (its D_d is precomputed for the ILC).
        duration: Trial length [s].
        gains: The comparison laws' gains (default: the tuned ones).
        tuning: The PD-SDRE family's tuning (default Table 2; e.g.
            :func:`app.device_tuning.device_tuning`'s for a device).
    """
    return ControllerSetup(
        robot, reference, duration, tuning, contact=belt(robot), q0=X_INITIAL[:3], gains=gains
    )


def pd_sdre_name(learning: bool) -> str:
    """The registry name of the paper's law: with ILC (26), or without (Table 3's PD-SDRE + SMC)."""
    return "ilc-pd-sdre-smc" if learning else "pd-sdre-smc"


def leg_controller(
    robot: RobotModel, reference: Trajectory, duration: float, *, learning: bool = True
) -> ControlLaw:
    """ILC + PD-SDRE + SMC with Table 2's tuning on the controller's model ``robot``.

    Args:
        robot: The controller's model of the leg.
        reference: The trajectory (its D_d is precomputed for the ILC).
        duration: Trial length [s].
        learning: Include the ILC feedforward (False: Table 3's "PD-SDRE + SMC").
    """
    return build_controller(pd_sdre_name(learning), leg_setup(robot, reference, duration))


def leg_pd_sdre(
    robot: RobotModel,
    reference: Trajectory,
    duration: float,
    cls: type[PdSdre] = PdSdre,
    **kwargs,
) -> PdSdre:
    """:func:`leg_controller` rebuilt as the PD-SDRE class ``cls`` with extra keywords.

    The same Q, R (Table 2), contact compensation, SMC and ILC as the registry's law; for
    comparing PD-SDRE variants (``SlowPdSdre``, ``gain_hold=…``) on the leg.

    Args:
        robot: The controller's model of the leg.
        reference: The trajectory (its D_d is precomputed for the ILC).
        duration: Trial length [s].
        cls: A :class:`controllers.pd_sdre.PdSdre` class (default: ``PdSdre``).
        **kwargs: Further keywords of ``cls``.
    """
    base = leg_controller(robot, reference, duration)
    return cls(
        robot,
        np.asarray(TABLE2.Q),
        np.asarray(TABLE2.R),
        contact=base.compensation.contact,
        sliding_mode=base.sliding_mode,
        learning=base.learning,
        **kwargs,
    )


def leg_run(
    name: str,
    reference: Trajectory,
    duration: float,
    trials: int,
    *,
    plant: Plant | None = None,
    gains: ComparisonGains = GAINS,
    tuning: Tuning = TABLE2,
    controller_robot: RobotModel | None = None,
    pushes: tuple[Push, ...] = (),
    x0: np.ndarray = X_INITIAL,
    learning_law: LearningLaw | None = None,
    defer_gain: bool = False,
    gain_hold: int = 1,
    **run_kwargs,
) -> LearningRun:
    """``trials`` trials of the leg controller ``name`` from ``x0``.

    Args:
        name: Key of :data:`LEG_CONTROLLERS`.
        reference: Trajectory to track.
        duration: Trial length [s].
        trials: Number of trials, ≥ 1.
        plant: The simulated leg; default the nominal URDF leg on the belt (then a run
            leaving the URDF's position limits by more than half their range stops with
            a DivergenceError).
        gains: The comparison laws' gains.
        tuning: The PD-SDRE family's tuning (default Table 2).
        controller_robot: The controller's model when it differs from the plant's (a
            wrong model); default the shipped URDF.
        pushes: Force impulses on the URDF plant's frames.
        x0: Initial state, shape (6,).
        learning_law: Another learning law for a learning controller's slot instead of
            rule (27), built on ``controller_robot`` (``ControllerSetup.learning_law``).
        defer_gain: The PD-SDRE family solves its gain after each command, for the next
            tick, as the real-time loop runs it (``ControllerSetup.defer_gain``).
        gain_hold: Ticks between its Riccati solves (``ControllerSetup.gain_hold``).
        **run_kwargs: ``progress`` (default False), ``on_trial``, ``control_period``
            [s] (default :data:`~app.trials.CONTROL_PERIOD`; None: the controller
            inside the integrator) and the simulator's (max_step, sensor, ...).

    Raises:
        ChoiceError: ``name`` is not one of the leg's controllers.
        ParameterError: ``pushes`` with a ``plant`` other than the URDF leg.
    """
    LEG_CONTROLLERS.entry(name)  # the leg's names, before any model is loaded
    robot = controller_robot if controller_robot is not None else leg_model()
    if plant is None:
        plant_robot = leg_model()
        plant = RigidBodyPlant(plant_robot, belt(plant_robot))
        run_kwargs.setdefault("disturbance", push_disturbance(plant_robot, pushes))
        run_kwargs.setdefault("position_limits", (plant_robot.lower, plant_robot.upper))
    elif pushes:
        raise ParameterError("pushes act on the URDF leg; leave plant=None to use them")
    run_kwargs.setdefault("progress", False)
    run_kwargs.setdefault("control_period", CONTROL_PERIOD)
    setup = replace(
        leg_setup(robot, reference, duration, gains, tuning),
        learning_law=learning_law,
        defer_gain=defer_gain,
        gain_hold=gain_hold,
    )
    return run_registered(
        name,
        setup,
        plant,
        x0,
        trials,
        registry=LEG_CONTROLLERS,
        normalisation=HIP_NORMALISATION,
        **run_kwargs,
    ).run


def run_controller(
    name: str,
    reference: Trajectory,
    duration: float,
    iterations: int = TABLE2_ITERATIONS,
    **kwargs,
) -> LearningRun:
    """Table 3's run of controller ``name``: ``iterations`` trials if it learns, else one.

    Args:
        name: Key of :data:`LEG_CONTROLLERS`.
        reference: Trajectory to track.
        duration: Trial length [s].
        iterations: Trials of a learning controller.
        **kwargs: As :func:`leg_run` (plant, gains, x0, control_period, progress, ...).
    """
    learns = LEG_CONTROLLERS.entry(name).learns
    return leg_run(name, reference, duration, iterations if learns else 1, **kwargs)


def nominal_experiment(
    reference: Trajectory,
    duration: float,
    iterations: int = TABLE2_ITERATIONS,
    *,
    learning: bool = True,
    progress: bool = True,
    on_trial: Callable[[Trial], None] | None = None,
    **kwargs,
) -> LearningRun:
    """Section 4.1: the nominal leg from x_initial under ILC + PD-SDRE + SMC.

    Args:
        reference: Trajectory to track.
        duration: Trial length [s].
        iterations: Trials (Table 2: 10), also without learning.
        learning: With ILC (False: PD-SDRE + SMC, Table 3's second row).
        progress: Progress bar on stderr.
        on_trial: Callback per finished trial.
        **kwargs: As :func:`leg_run` (x0, control_period, controller_robot, pushes,
            tuning, max_step, sensor, device, estimator, ...).
    """
    return leg_run(
        pd_sdre_name(learning),
        reference,
        duration,
        iterations,
        progress=progress,
        on_trial=on_trial,
        **kwargs,
    )
