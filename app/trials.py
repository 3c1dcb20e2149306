"""Repeated trials of one closed-loop experiment, for iterative learning.

Robot-agnostic: every robot's command calls :func:`run_trials`, serially
(:func:`rbc.simulation.simulate`, one plant) or for a batch of plants stepped together
(``simulator=rbc.batch.simulate_batch``, ``evaluate=batch_metrics``). The
shared control period lives here (:data:`CONTROL_PERIOD`); the recording grid and
integrator step defaults are the simulator's (:data:`rbc.simulation.OUTPUT_DT`, ``MAX_STEP``).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from tqdm.auto import tqdm

from rbc.batch import BatchResult
from rbc.exceptions import ParameterError
from rbc.metrics import TrackingMetrics, compute_metrics
from rbc.simulation import OUTPUT_DT, Plant, SimulationResult, simulate

#: Default controller period [s]: 1 kHz with zero-order hold, for every robot. On the leg,
#: halving it changes the RMSEs by < 1 % (tests/robots/test_closed_loop.py): converged at this rate.
CONTROL_PERIOD = 1e-3


@dataclass(frozen=True)
class Trial:
    """One trial: its index (0-based), time series and metrics.

    Attributes:
        index: Trial number, 0-based.
        result: The simulator's record (a :class:`~rbc.batch.BatchResult` for a batch).
        metrics: Its metrics (a tuple, one per member, for a batch).
    """

    index: int
    result: SimulationResult | BatchResult
    metrics: TrackingMetrics | tuple[TrackingMetrics, ...]


@dataclass(frozen=True)
class LearningRun:
    """All trials of an ILC experiment, in order; the last one is the result."""

    trials: list[Trial]

    @property
    def final(self) -> Trial:
        """The last trial."""
        return self.trials[-1]

    def metrics_dict(self) -> dict:
        """Final metrics plus ``iterations``: the same keys for every trial (serial runs)."""
        out = self.final.metrics.as_dict()
        out["iterations"] = [tr.metrics.as_dict() for tr in self.trials]
        out["recoveries"] = int(sum(tr.metrics.recoveries for tr in self.trials))
        return out


def batch_metrics(result: BatchResult, normalisation: float) -> tuple[TrackingMetrics, ...]:
    """:func:`rbc.metrics.compute_metrics` of every member of a batched run, in order.

    Args:
        result: B runs on a shared time grid.
        normalisation: Divisor of RMSE_1 [m or rad].
    """
    return tuple(compute_metrics(result.member(i), normalisation) for i in range(result.q.shape[0]))


def run_trials(
    plant: Plant,
    controller,
    reference,
    x0: np.ndarray,
    duration: float,
    iterations: int,
    *,
    normalisation: float = 1.0,
    progress: bool = True,
    on_trial: Callable[[Trial], None] | None = None,
    simulator: Callable = simulate,
    evaluate: Callable = compute_metrics,
    **simulate_kwargs,
) -> LearningRun:
    """Run ``iterations`` whole trials from the same initial state.

    Before each trial the controller is reset (warm starts, counters; not what it
    learned) and told the trial starts; after each trial its ``end_trial`` hook applies
    the learning update (the :class:`rbc.control.ControlLaw` contract).

    Args:
        plant: The simulated robot (a :class:`rbc.batch.BatchDynamics` for a batch).
        controller: A control law (a batched one for a batch).
        reference: The trajectory to track (see :func:`rbc.simulation.simulate`).
        x0: Initial state (q, q̇), shape (2n,) (or (B, 2n) for a batch).
        duration: Length of each trial [s].
        iterations: Number of trials, ≥ 1.
        normalisation: Divisor of RMSE_1 in the metrics.
        progress: Show progress bars on stderr (trials, and ticks inside a long trial).
        on_trial: Called with each finished trial (e.g. to print a learning curve).
        simulator: ``simulator(plant, controller, reference, x0, duration, **kwargs)``:
            :func:`rbc.simulation.simulate` (default) or :func:`rbc.batch.simulate_batch`.
        evaluate: ``evaluate(result, normalisation)``: the trial's metrics;
            :func:`rbc.metrics.compute_metrics` (default) or :func:`batch_metrics`.
        **simulate_kwargs: Passed to ``simulator`` (``output_dt`` defaults to
            :data:`OUTPUT_DT`).

    Raises:
        ParameterError: ``iterations`` < 1.
    """
    if iterations < 1:
        raise ParameterError(f"iterations must be >= 1, got {iterations}")
    simulate_kwargs.setdefault("output_dt", OUTPUT_DT)
    if simulator is simulate:  # a bar inside each (long) trial too
        simulate_kwargs.setdefault("progress", progress)
    trials = []
    for i in tqdm(range(iterations), desc="ILC trials", unit="trial", disable=not progress):
        controller.reset()
        controller.start_trial(i)
        result = simulator(plant, controller, reference, x0, duration, **simulate_kwargs)
        trial = Trial(i, result, evaluate(result, normalisation))
        controller.end_trial(i)
        trials.append(trial)
        if on_trial is not None:
            on_trial(trial)
    return LearningRun(trials)
