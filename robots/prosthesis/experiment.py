"""The leg's experiments: Table 2's tuning (and the tuned comparison laws) on the simulated leg.

:func:`run_controller` runs any of the leg's controllers (:data:`LEG_CONTROLLERS`, Table 3's,
built through :func:`app.registry.build_controller` from :func:`leg_setup`) from
x_initial; :func:`nominal_experiment` is section 4.1's ILC + PD-SDRE + SMC run. Both are
:func:`leg_spec` (an :class:`app.spec.ExperimentSpec` of :data:`robots.prosthesis.LEG`) built
by :func:`app.build.build`: one way to build an experiment.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Mapping
from dataclasses import replace

import numpy as np

import urdf
from app import spec as specs
from app.build import build
from app.registry import CONTROLLERS, ComparisonGains, ControllerSetup, build_controller
from app.spec import PINOCCHIO, PlantSpec
from app.trials import CONTROL_PERIOD, LearningRun, Trial
from app.tuning import Tuning
from controllers.pd_sdre import PdSdre
from rbc.contact import PlaneContact
from rbc.control import ControlLaw
from rbc.faults import Push, SensorModel
from rbc.model import RobotModel
from rbc.simulation import MAX_STEP
from rbc.trajectory import Trajectory
from robots.prosthesis.gains import GAINS, TABLE2, TABLE2_ITERATIONS
from robots.prosthesis.parameters import NOMINAL, X_INITIAL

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


#: The leg's gaits by name (``ReferenceSpec.source``, ``--reference``): what each is.
GAITS = {
    "designed": "the paper's gait, 1.2 s strides",
    "human": "OpenSim's subject01 walking converted onto the leg, 1.23 s strides",
}

#: The joint columns of a leg reference CSV, for ``--reference``'s help.
CSV_COLUMNS = "hip_vertical [m], thigh [rad], knee [rad] (paper coordinates)"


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


def leg_spec(
    name: str,
    reference: Trajectory | str | None,
    duration: float | None,
    trials: int | None,
    *,
    blend: float = 0.0,
    strides: int = 4,
    learning: specs.LearningSpec | None = None,
    plant: PlantSpec = PINOCCHIO,
    perturbation: Mapping[str, float] | None = None,
    gains: ComparisonGains | None = None,
    tuning: Tuning = TABLE2,
    controller_urdf: str | os.PathLike | None = None,
    pushes: tuple[Push, ...] = (),
    x0: np.ndarray | None = None,
    sensor: SensorModel | None = None,
    gain_timing: str = "tick",
    gain_hold: int = 1,
    control_period: float | None = CONTROL_PERIOD,
    max_step: float = MAX_STEP,
    progress: bool = False,
) -> specs.ExperimentSpec:
    """The :class:`app.spec.ExperimentSpec` of ``trials`` trials of the leg law ``name``.

    Args:
        name: Key of :data:`LEG_CONTROLLERS`.
        reference: Trajectory to track, a gait's name (``designed``, ``human``) or None
            (the designed gait of ``strides`` strides).
        duration: Trial length [s]; None: the reference's.
        trials: Number of trials, ≥ 1 (None: the leg's 10).
        blend: Blend from x_initial into the reference [s] (0: the reference as it is).
        strides: Strides of a gait by name.
        learning: The learning instead of ``trials`` trials of rule (27) (a walk, the
            error-driven ILC).
        plant: The simulated leg's engine (default: the URDF leg in Pinocchio).
        perturbation: Factors of the plant's P1 … P8 (the analytic plant of equation (2),
            :class:`~robots.prosthesis.plant.PerturbedLegPlant`); the controller keeps
            the nominal model.
        gains: The comparison laws' gains (default: the tuned ones).
        tuning: The PD-SDRE family's tuning (default Table 2).
        controller_urdf: The controller's model from another URDF (a wrong model).
        pushes: Force impulses on the URDF plant's frames.
        x0: Initial state, shape (6,) (default x_initial).
        sensor: Sensor faults of the ideal device (noise, quantisation, delay, seed).
        gain_timing: One of :data:`app.spec.GAIN_TIMINGS`.
        gain_hold: Ticks between the Riccati solves.
        control_period: Controller period [s]; None: the controller inside the integrator.
        max_step: Largest integrator step [s].
        progress: Progress bars on stderr.
    """
    from robots.prosthesis.definition import LEG  # the definition builds on this module

    sensor = sensor or SensorModel()
    return specs.ExperimentSpec(
        specs.RobotSpec(
            definition=LEG,
            controller_urdf=controller_urdf,
            pushes=tuple(pushes),
            perturbation=dict(perturbation or {}),
        ),
        specs.ReferenceSpec(
            reference,
            duration=duration,
            strides=strides,
            blend=blend,
            q0=None if x0 is None else tuple(x0),
        ),
        specs.ControllerSpec(
            name, tuning=tuning, gain_timing=gain_timing, gain_hold=gain_hold, law_gains=gains
        ),
        specs.DeviceSpec(
            noise_q=sensor.noise_q,
            noise_v=sensor.noise_v,
            quantization=sensor.quantization,
            delay=sensor.delay_ticks or None,
            seed=sensor.seed,
        ),
        learning=learning or specs.LearningSpec(iterations=trials),
        timing=specs.TimingSpec(control_period=control_period, max_step=max_step),
        output=specs.OutputSpec(progress=progress),
        plant=plant,
    )


def leg_run(
    name: str,
    reference: Trajectory,
    duration: float,
    trials: int,
    *,
    on_trial: Callable[[Trial], None] | None = None,
    simulator: Mapping | None = None,
    **kwargs,
) -> LearningRun:
    """``trials`` trials of the leg controller ``name``: :func:`leg_spec` built and run.

    Args:
        name: Key of :data:`LEG_CONTROLLERS`.
        reference: Trajectory to track.
        duration: Trial length [s].
        trials: Number of trials, ≥ 1.
        on_trial: Callback per finished trial.
        simulator: Simulator keywords the spec has no field for, laid over the built
            experiment's (a benchmark's own device or estimator object, ``output_dt``).
        **kwargs: :func:`leg_spec`'s (plant, perturbation, gains, tuning, x0, sensor, ...).

    Raises:
        ChoiceError: ``name`` is not one of the leg's controllers.
        ParameterError: An invalid spec (every problem in one message) or plant.
    """
    LEG_CONTROLLERS.entry(name)  # the leg's names, before any model is loaded
    experiment = build(leg_spec(name, reference, duration, trials, **kwargs))
    if simulator:
        kwargs = {**experiment.simulate_kwargs, **simulator}
        experiment = replace(experiment, simulate_kwargs=kwargs)
    return experiment.run(on_trial).run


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
        **kwargs: As :func:`leg_spec` (plant, perturbation, gains, x0, control_period, ...).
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
        **kwargs: As :func:`leg_run` (x0, control_period, controller_urdf, pushes,
            tuning, max_step, sensor, plant, perturbation, simulator, ...).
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
