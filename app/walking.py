"""Continuous walking: one run of N strides, no reset, learning between strides.

Robot-agnostic; every robot with a periodic reference walks through :func:`walk`. The run is
one :func:`rbc.simulation.simulate` call over N periods of the reference: the controller is
never reset, its ``update`` runs at every tick, so a stride-indexed learning law
(:class:`controllers.error_ilc.StrideLearning`, built by :func:`app.learning.build_learning`)
learns at each heel strike while the robot walks on. Metrics are computed per stride of the
reference, each over its own span (the windows [t_k, t_{k+1}] of the reference's stride
starts: k T for a periodic reference of any period T, whole number of samples or not;
the reference's own stride starts when its strides differ), the same for every law.
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from dataclasses import dataclass

import numpy as np

from app.learning import LearningDesign, walking_period
from app.trials import Trial
from controllers import error_ilc
from rbc.exceptions import ParameterError
from rbc.metrics import TrackingMetrics, compute_metrics
from rbc.simulation import SimulationResult, simulate


def window(result: SimulationResult, start: int, stop: int) -> SimulationResult:
    """The samples ``start`` … ``stop`` (inclusive) of a run, as a run of its own.

    Every time series (shape (N, ...)) is cut; the counters of the whole run are kept,
    except ``recoveries`` (0: it is counted for the whole run).
    """
    cut = slice(start, stop + 1)
    N = result.t.shape[0]
    fields = {}
    for f in dataclasses.fields(result):
        value = getattr(result, f.name)
        if f.name == "recoveries":
            value = 0
        elif f.name == "parts":
            value = {k: v[cut] for k, v in value.items()}
        elif f.name != "effort_limit" and isinstance(value, np.ndarray) and value.shape[0] == N:
            value = value[cut]
        fields[f.name] = value
    return SimulationResult(**fields)


def stride_bounds(reference, strides: int) -> np.ndarray:
    """Start times of ``strides`` strides of the reference and the end of the last [s].

    The reference's own stride starts when its strides differ in length
    (:func:`controllers.error_ilc.stride_events`), else k · T of its period T; shape
    (strides + 1,), from 0.
    """
    events = error_ilc.stride_events(reference)
    if events is None or events.size < strides + 1:
        period = walking_period(reference)
        return np.arange(strides + 1) * period
    return events[: strides + 1] - events[0]


def stride_windows(t: np.ndarray, bounds) -> list[tuple[int, int]]:
    """Sample ranges (first, last, inclusive) of the strides [b_k, b_{k+1}] within ``t``.

    Args:
        t: Recorded times [s], shape (N,), uniform.
        bounds: Stride boundaries [s], shape (K + 1,), increasing; or a period T [s]
            (boundaries k T over the run).

    Returns:
        One (first, last) per whole stride: the samples from the first at or after
        b_k to the last at or before b_{k+1}; a stride ending less than one sample
        after the run's last sample ends there (a period that is no whole number of
        samples); one ending later is not whole and is left out.
    """
    t = np.asarray(t, dtype=float)
    step = float(t[1] - t[0])
    if np.ndim(bounds) == 0:
        period = float(bounds)
        if not period > 0.0:
            raise ParameterError(f"stride period must be > 0 s, got {period}")
        bounds = np.arange(math.floor((t[-1] - t[0]) / period + 1e-9) + 2) * period + t[0]
    bounds = np.asarray(bounds, dtype=float)
    tol = 1e-6 * step
    windows = []
    for a, b in itertools.pairwise(bounds):
        if b > t[-1] + step - tol:
            break
        first = int(np.searchsorted(t, a - tol, side="left"))
        last = min(int(np.searchsorted(t, b + tol, side="right")) - 1, t.size - 1)
        if last > first:
            windows.append((first, last))
    return windows


def stride_metrics(
    result: SimulationResult, bounds, normalisation: float = 1.0
) -> list[TrackingMetrics]:
    """Metrics of every whole stride of the run, each over its own span (equation (29) per stride).

    Args:
        result: The run.
        bounds: Stride boundaries [s], shape (K + 1,), or the period T [s]
            (:func:`stride_windows`); any period, a whole number of samples or not.
        normalisation: Divisor of RMSE_1.
    """
    return [
        compute_metrics(window(result, first, last), normalisation)
        for first, last in stride_windows(result.t, bounds)
    ]


@dataclass(frozen=True)
class WalkRun:
    """A finished continuous-walking run.

    Attributes:
        label: The law's name.
        result: The whole run's time series.
        strides: Metrics per stride of the reference, in order.
        learning: The stride-indexed learning law (its history and events), or None.
        design: The error-driven design, or None.
        normalisation: Divisor of RMSE_1 in the metrics.
    """

    label: str
    result: SimulationResult
    strides: list[TrackingMetrics]
    learning: error_ilc.StrideLearning | None = None
    design: LearningDesign | None = None
    normalisation: float = 1.0

    @property
    def trials(self) -> list[Trial]:
        """The whole walk as one trial, for what reads a :class:`~app.trials.LearningRun`."""
        return [Trial(0, self.result, compute_metrics(self.result, self.normalisation))]

    @property
    def final(self) -> Trial:
        """The whole walk as one trial (see :attr:`trials`)."""
        return self.trials[-1]

    @property
    def first(self) -> TrackingMetrics:
        """Metrics of stride 1."""
        return self.strides[0]

    @property
    def last(self) -> TrackingMetrics:
        """Metrics of the last stride."""
        return self.strides[-1]

    def metrics_dict(self) -> dict:
        """JSON-ready: ``strides`` (one dict per stride), ``first``, ``final``, learning."""
        strides = []
        for k, m in enumerate(self.strides):
            d = m.as_dict()
            d["stride"] = k + 1
            strides.append(d)
        first, last = np.asarray(self.first.rmse), np.asarray(self.last.rmse)
        out = {
            "mode": "walk",
            "controller": self.label,
            "strides": strides,
            "first": strides[0],
            "final": strides[-1],
            "rmse_reduction": [
                float(a / b) if b > 0 else None for a, b in zip(first, last, strict=True)
            ],
            "recoveries": int(self.result.recoveries),
        }
        if self.learning is not None:
            out["learning"] = learning_report(self.learning, self.design)
        return out


def learning_report(law: error_ilc.StrideLearning, design: LearningDesign | None) -> dict:
    """The learning law's rule, design, heel strikes and monitor events, JSON-ready."""
    report = {
        "rule": law.rule.name,
        "pace_scale": law.paced.scale,
        "learned_strides": law.learned_strides,
        "frozen": law.frozen,
        "events": [e.describe() for e in law.events],
        "heel_strikes": [
            {
                "start": h.start,
                "duration": h.duration,
                "action": h.action,
                "error_norm": h.error_norm,
                "feedforward_rms": list(h.feedforward_rms),
                "change_rms": list(h.change_rms),
                "drift_rms": list(h.drift_rms),
                "pace": h.pace,
                "pace_rms": list(h.pace_rms),
            }
            for h in law.history
        ],
    }
    if design is not None:
        report["design"] = design.as_dict()
    return report


def walk(
    plant,
    controller,
    reference,
    x0: np.ndarray,
    strides: int,
    *,
    label: str = "",
    normalisation: float = 1.0,
    learning: error_ilc.StrideLearning | None = None,
    design: LearningDesign | None = None,
    **simulate_kwargs,
) -> WalkRun:
    """Walk ``strides`` periods of the reference in one run from ``x0``, no reset.

    Args:
        plant: The simulated robot.
        controller: The control law (its learning slot, if any, learns at heel strikes).
        reference: The periodic reference (its period is the stride).
        x0: Initial state (q, q̇), shape (2n,).
        strides: Number of strides N ≥ 1; the run lasts N strides of the reference.
        label: The law's name for the report.
        normalisation: Divisor of RMSE_1 in the metrics.
        learning: The controller's stride-indexed learning law, for the report.
        design: Its design, for the report.
        **simulate_kwargs: Passed to :func:`rbc.simulation.simulate` (control_period,
            sensor, position_limits, ...).
    """
    if int(strides) != strides or strides < 1:
        raise ParameterError(f"strides must be a whole number >= 1, got {strides!r}")
    bounds = stride_bounds(reference, int(strides))
    result = simulate(plant, controller, reference, x0, float(bounds[-1]), **simulate_kwargs)
    metrics = stride_metrics(result, bounds, normalisation)
    return WalkRun(label, result, metrics, learning, design, normalisation)
