"""Error-driven iterative learning across strides, in continuous walking.

One concept per module: heel-strike detection (:mod:`.strikes`), the phase-indexed memory
and its zero-phase filters (:mod:`.memory`), the pace-aware memory for strides of different
pace (:mod:`.pace`), the update rules — error-driven PD-type ILC
and the paper's rule (27) per stride (:mod:`.rules`) —, the convergence monitor
(:mod:`.monitor`), the learning slot that ties them together (:mod:`.law`) and the
convergence condition that chooses the learning gain (:mod:`.design`).
"""

from controllers.error_ilc.law import StrideLearning, StrideRecord
from controllers.error_ilc.memory import PhaseMemory, ZeroPhaseFilter, to_phase_grid
from controllers.error_ilc.monitor import ConvergenceMonitor, MonitorEvent
from controllers.error_ilc.pace import PacedMemory, pace_deviation, pace_scale
from controllers.error_ilc.rules import ErrorRule, PaperRule, StrideSignals
from controllers.error_ilc.strikes import (
    ContactStrikes,
    PhaseStrikes,
    reference_period,
    stride_events,
)

__all__ = [
    "ContactStrikes",
    "ConvergenceMonitor",
    "ErrorRule",
    "MonitorEvent",
    "PacedMemory",
    "PaperRule",
    "PhaseMemory",
    "PhaseStrikes",
    "StrideLearning",
    "StrideRecord",
    "StrideSignals",
    "ZeroPhaseFilter",
    "pace_deviation",
    "pace_scale",
    "reference_period",
    "stride_events",
    "to_phase_grid",
]
