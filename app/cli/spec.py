"""Parsed command-line options → an :class:`app.spec.ExperimentSpec`: the one conversion.

Every experiment command (``run``, ``track``, the robots' ``run``, ``realtime``) parses its
options and calls :func:`experiment_spec` with the robot it runs; the spec is then
validated once (:func:`app.spec.validate`) and built by :func:`app.build.build`. An option
a command does not have takes the spec's default.
"""

from __future__ import annotations

import argparse

from app import spec as specs
from app.learning import LearningOptions


def _get(args: argparse.Namespace, name: str, default=None):
    return getattr(args, name, default)


def learning_options(args: argparse.Namespace) -> LearningOptions:
    """The stride learning's settings of the learning options."""
    base = LearningOptions()
    return LearningOptions(
        _get(args, "ilc_gain", base.gain),
        _get(args, "forgetting", base.forgetting),
        _get(args, "ilc_start", base.start),
        _get(args, "strikes", base.strikes),
    )


def device_spec(args: argparse.Namespace) -> specs.DeviceSpec:
    """The device model and sensor faults of the device options."""
    base = specs.DeviceSpec()
    return specs.DeviceSpec(
        model=_get(args, "device", base.model),
        delay=_get(args, "delay"),
        encoder_bits=_get(args, "encoder_bits"),
        linear_step=_get(args, "linear_step"),
        velocity_sensor=bool(_get(args, "velocity_sensor", False)),
        actuator_bandwidth=_get(args, "actuator_bandwidth"),
        drop_rate=_get(args, "drop_rate"),
        spikes=tuple(_get(args, "spike", ()) or ()),
        stuck=tuple(_get(args, "stuck", ()) or ()),
        noise_q=_get(args, "noise_q", 0.0),
        noise_v=_get(args, "noise_v", 0.0),
        quantization=_get(args, "quantization", 0.0),
        seed=_get(args, "seed", 0),
    )


def plant_spec(args: argparse.Namespace) -> specs.PlantSpec:
    """The simulated robot's engine of ``--plant`` and ``--mujoco-contact``."""
    return specs.PlantSpec(
        engine=_get(args, "plant", "pinocchio"), contact=_get(args, "mujoco_contact")
    )


def experiment_spec(
    args: argparse.Namespace,
    robot: specs.RobotSpec,
    *,
    controller: str | None = None,
    source=None,
    strides: int | None = None,
) -> specs.ExperimentSpec:
    """The spec of parsed ``args`` for ``robot``.

    Args:
        args: The command's parsed options (any subset of the shared ones).
        robot: The robot the command runs (its URDF or definition, contact, faults).
        controller: The law, when the command chooses it (else ``--controller``).
        source: The reference, when the command chooses it (else ``--reference``).
        strides: Strides of the robot's default gait (else ``--strides``).
    """
    continuous = bool(_get(args, "continuous", False))
    timing = specs.TimingSpec()
    return specs.ExperimentSpec(
        robot=robot,
        reference=specs.ReferenceSpec(
            source=source if source is not None else _get(args, "reference"),
            periodic=bool(_get(args, "periodic", False)),
            duration=_get(args, "duration"),
            strides=strides or _get(args, "strides", 4),
            blend=_get(args, "blend"),
            q0=None if _get(args, "q0") is None else tuple(args.q0),
            stride_variation=_get(args, "stride_variation", 0.0),
        ),
        controller=specs.ControllerSpec(
            name=controller or _get(args, "controller"),
            gains=_get(args, "gains", "nominal"),
            tuning=_get(args, "tuning"),
            gain_timing=_get(args, "gain_timing", "tick"),
            gain_hold=_get(args, "gain_hold", 1),
            contact_force=_get(args, "contact_force", "model"),
        ),
        device=device_spec(args),
        estimator=specs.EstimatorSpec(_get(args, "estimator", "ideal")),
        learning=specs.LearningSpec(
            iterations=_get(args, "iterations"),
            kind=_get(args, "learning", "paper"),
            walk=_get(args, "walk"),
            options=learning_options(args),
        ),
        timing=specs.TimingSpec(
            control_period=None if continuous else _get(args, "control_period", 1e-3),
            max_step=_get(args, "max_step", timing.max_step),
            integrator=_get(args, "integrator", timing.integrator),
        ),
        output=specs.OutputSpec(
            normalisation=_get(args, "normalisation"),
            progress=not (_get(args, "quiet", False) or _get(args, "json", False)),
        ),
        plant=plant_spec(args),
    )
