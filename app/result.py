"""A finished experiment that reports and writes itself: :class:`ExperimentResult`.

``result.metrics()`` is the JSON-ready dict the commands print with ``--json``;
``result.to_json()`` its strict JSON text; ``result.write(directory)`` writes
``metrics.json``, ``timeseries.csv`` and the figures (the robot definition's, e.g. the
leg's Figs 3–5, and the learning curve per stride of a walk) through a staging folder,
moved into place only when complete (:func:`app.output.write_results`).
"""

from __future__ import annotations

import math
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from app.output import json_text, write_json, write_results, write_timeseries
from app.trials import LearningRun
from app.walking import WalkRun
from rbc.exceptions import NonFiniteError
from rbc.metrics import TrackingMetrics
from rbc.simulation import SimulationResult

if TYPE_CHECKING:
    from app.build import Experiment


def check_finite_metrics(value, where: str = "metrics") -> None:
    """Refuse a NaN or Inf anywhere in the metrics before they are printed or written.

    Args:
        value: A metrics dict (nested dicts, lists and floats).
        where: Path of ``value`` in the message.

    Raises:
        NonFiniteError: Naming the first non-finite entry, e.g. ``metrics.rmse[1]``.
    """
    if isinstance(value, dict):
        for key, item in value.items():
            check_finite_metrics(item, f"{where}.{key}")
    elif isinstance(value, (list, tuple)):
        for k, item in enumerate(value):
            check_finite_metrics(item, f"{where}[{k}]")
    elif isinstance(value, float | np.floating) and not math.isfinite(value):
        raise NonFiniteError(where, "the end of the run")


def estimation_metrics(run: LearningRun | WalkRun, device, estimator: str) -> dict:
    """JSON-ready estimator statistics of a run: RMS errors of what the law acted on.

    Keys: ``device`` (its numbers), ``estimator``, ``estimator_rmse_q`` and
    ``estimator_rmse_v`` (final trial, per joint [m or rad, m/s or rad/s]; zeros when the
    law got the true state), ``faults_flagged`` and ``faults_injected`` (all trials).
    """
    final = run.final.result
    n = final.q.shape[1]
    if final.estimate_q is None:
        rmse_q, rmse_v = np.zeros(n), np.zeros(n)
    else:
        rmse_q = np.sqrt(np.mean((final.estimate_q - final.q) ** 2, axis=0))
        rmse_v = np.sqrt(np.mean((final.estimate_v - final.v) ** 2, axis=0))
    return {
        "device": None if device is None else device.describe(),
        "estimator": estimator,
        "estimator_rmse_q": rmse_q.tolist(),
        "estimator_rmse_v": rmse_v.tolist(),
        "faults_flagged": int(sum(tr.result.flagged for tr in run.trials)),
        "faults_injected": int(sum(tr.result.faults for tr in run.trials)),
    }


#: Parts of the experiment a result gives by name (result name → Experiment field):
#: ``robot`` the controller's model, ``reference`` the trajectory, ``controller`` the law
#: after its last trial, ``controller_name`` its registry name, ``x0`` the initial state
#: (2n,), ``tuning`` the gains used.
FROM_EXPERIMENT = {
    "robot": "robot",
    "reference": "reference",
    "controller": "law",
    "controller_name": "controller_name",
    "x0": "x0",
    "tuning": "tuning",
}


@dataclass(frozen=True)
class ExperimentResult:
    """What :func:`app.build.run` returns.

    Attributes:
        experiment: The experiment that ran (spec, models, law after its last trial, ...).
        run: The trials (:class:`~app.trials.LearningRun`) or the walk
            (:class:`~app.walking.WalkRun`).
        robot, reference, controller, controller_name, x0, tuning: The experiment's
            (:data:`FROM_EXPERIMENT`).
    """

    experiment: Experiment
    run: LearningRun | WalkRun

    def __getattr__(self, name: str):
        """The experiment's parts by the names of :data:`FROM_EXPERIMENT`."""
        if name in FROM_EXPERIMENT:
            return getattr(self.experiment, FROM_EXPERIMENT[name])
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    @property
    def walked(self) -> bool:
        """The run was one continuous walk."""
        return isinstance(self.run, WalkRun)

    @property
    def final_result(self) -> SimulationResult:
        """The time series of the last trial, or of the whole walk."""
        return self.run.result if self.walked else self.run.final.result

    @property
    def final_metrics(self) -> TrackingMetrics:
        """Metrics of the last trial, or of the walk's last stride."""
        return self.run.last if self.walked else self.run.final.metrics

    def metrics(self) -> dict:
        """The run's metrics, JSON-ready (the keys of ``--json``).

        Raises:
            NonFiniteError: A NaN or Inf in the metrics of a robot that checks them.
        """
        e = self.experiment
        spec = e.spec
        out = self.run.metrics_dict()
        out.update(e.definition.metrics(self))
        out["reference"] = e.definition.describe_reference(spec)
        out.update(estimation_metrics(self.run, e.device, spec.estimator.name))
        out["gains"] = spec.controller.gains
        out["plant"] = spec.plant.describe()
        out["gain_timing"] = {
            "gain_timing": spec.controller.gain_timing,
            "gain_hold": spec.controller.gain_hold,
        }
        if e.margins is not None:
            out["device_tuning"] = {
                **e.tuning.as_dict(),
                **{k: np.asarray(v).tolist() for k, v in e.margins._asdict().items()},
            }
        if e.definition.strict_metrics:
            check_finite_metrics(out)
        return out

    def to_json(self) -> str:
        """:meth:`metrics` as strict JSON text (NaN and infinities as null)."""
        return json_text(self.metrics())

    def files(self) -> dict[str, Callable[[Path], None]]:
        """File name → writer(path): metrics.json, timeseries.csv and the robot's figures."""
        metrics = self.metrics()
        final = self.final_result
        return {
            "metrics.json": lambda p: write_json(p, metrics),
            "timeseries.csv": lambda p: write_timeseries(p, final),
            **self.experiment.definition.figures(self, metrics),
        }

    def write(
        self, directory: str | os.PathLike, announce: Callable[[str], None] | None = None
    ) -> list[Path]:
        """Write :meth:`files` into ``directory``, staged and moved in when complete.

        Args:
            directory: Destination folder (created if missing).
            announce: Called with "results written to DIR/" once all files are in place.

        Returns:
            The paths written.
        """
        return write_results(directory, self.files(), announce=announce)
