"""Robot-agnostic control laws: they receive an rbc.RobotModel, never a file.

The paper's stack is :class:`PdSdre` with a :class:`SlidingMode` term and
:class:`IterativeLearning` feedforward (final law (26)); the comparison laws of
Table 3 and the reference points share the :class:`Controller` base class.
"""

from controllers.adaptive_impedance import AdaptiveImpedance
from controllers.base import Controller, ControlOutput, ReferenceSample, saturate
from controllers.compensation import ModelCompensation
from controllers.computed_torque import ComputedTorque
from controllers.ilc import IterativeLearning, desired_dynamics
from controllers.integral_sdre import AugmentedRiccatiGain, IntegralSdre
from controllers.lqr import FixedLqr
from controllers.pd_gravity import PdGravity
from controllers.pd_sdre import PdSdre, pd_gains
from controllers.riccati import CareSolution, CareSolver, care_residual, solve_care
from controllers.sdre import ColdRiccatiGain, RiccatiGain, Sdre
from controllers.sliding_mode import SlidingMode

__all__ = [
    "AdaptiveImpedance",
    "AugmentedRiccatiGain",
    "CareSolution",
    "CareSolver",
    "ColdRiccatiGain",
    "ComputedTorque",
    "ControlOutput",
    "Controller",
    "FixedLqr",
    "IntegralSdre",
    "IterativeLearning",
    "ModelCompensation",
    "PdGravity",
    "PdSdre",
    "ReferenceSample",
    "RiccatiGain",
    "Sdre",
    "SlidingMode",
    "care_residual",
    "desired_dynamics",
    "pd_gains",
    "saturate",
    "solve_care",
]
