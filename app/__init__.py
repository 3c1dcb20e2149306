"""The application layer: experiments built from specifications, their commands and outputs.

Robot-agnostic; it sits below :mod:`robots` (the concrete robots) and above :mod:`rbc`,
:mod:`controllers`, :mod:`estimators`, :mod:`viz`, :mod:`urdf` and :mod:`realtime`, and never
imports :mod:`robots`. What any command does, Python does in a few lines::

    from app import ExperimentSpec, ReferenceSpec, RobotSpec, run

    result = run(ExperimentSpec(RobotSpec(urdf="arm.urdf"), ReferenceSpec("auto")))
    result.write("out/")  # metrics.json, timeseries.csv, figures

Specification: :mod:`app.spec`; robots: :mod:`app.definition`; assembly: :mod:`app.build`;
results: :mod:`app.result`; real time: :mod:`app.realtime`; the command line: :mod:`app.cli`.
"""

from app.build import Experiment, build, run
from app.definition import RobotDefinition
from app.result import ExperimentResult
from app.spec import (
    ContactSpec,
    ControllerSpec,
    DeviceSpec,
    EstimatorSpec,
    ExperimentSpec,
    LearningSpec,
    OutputSpec,
    PlantSpec,
    ReferenceSpec,
    RobotSpec,
    TimingSpec,
    validate,
)

__all__ = [
    "ContactSpec",
    "ControllerSpec",
    "DeviceSpec",
    "EstimatorSpec",
    "Experiment",
    "ExperimentResult",
    "ExperimentSpec",
    "LearningSpec",
    "OutputSpec",
    "PlantSpec",
    "ReferenceSpec",
    "RobotDefinition",
    "RobotSpec",
    "TimingSpec",
    "build",
    "run",
    "validate",
]
