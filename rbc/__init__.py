"""Rigid-body core: URDF model, contact, trajectories, simulation, metrics."""

#: The framework's version, its one source (pyproject.toml reads it).
__version__ = "0.1.0"

from rbc.auto_reference import AutoReference, auto_reference
from rbc.contact import ContactForce, PlaneContact
from rbc.exceptions import RbcError
from rbc.faults import Push, SensorModel
from rbc.feasibility import FeasibilityReport, feasibility_report
from rbc.metrics import TrackingMetrics, compute_metrics
from rbc.model import DynamicsTerms, RobotModel, sdc_from_terms
from rbc.simulation import RigidBodyPlant, SimulationResult, simulate
from rbc.trajectory import (
    BlendedTrajectory,
    FourierTrajectory,
    ReferenceSample,
    SplineTrajectory,
    Trajectory,
    load_csv,
    write_csv,
)

__all__ = [
    "AutoReference",
    "BlendedTrajectory",
    "ContactForce",
    "DynamicsTerms",
    "FeasibilityReport",
    "FourierTrajectory",
    "PlaneContact",
    "Push",
    "RbcError",
    "ReferenceSample",
    "RigidBodyPlant",
    "RobotModel",
    "SensorModel",
    "SimulationResult",
    "SplineTrajectory",
    "TrackingMetrics",
    "Trajectory",
    "__version__",
    "auto_reference",
    "compute_metrics",
    "feasibility_report",
    "load_csv",
    "sdc_from_terms",
    "simulate",
    "write_csv",
]
