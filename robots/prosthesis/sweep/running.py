"""Running the sweep's samples: one plant per task, or all plants stepped together.

:func:`run_sample` is one Dask task (the leg's registry controller on
:class:`~robots.prosthesis.plant.PerturbedLegPlant`); :func:`run_batch` runs every sample's
plant in one process through :func:`app.trials.run_trials` with
:func:`rbc.batch.simulate_batch` (vectorised NumPy over the batch: one batched CARE and one
batched RK45 per tick), giving the same rows.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from rbc.exceptions import ChoiceError, ParameterError
from rbc.trajectory import Trajectory
from robots.prosthesis.metrics import flat_metrics
from robots.prosthesis.sweep.sampling import SweepSpec

#: Controllers the batch mode can step together (the PD-SDRE family of controllers.batch).
BATCH_CONTROLLERS = ("ilc-pd-sdre-smc", "pd-sdre-smc")


@dataclass(frozen=True)
class SweepRow:
    """Outcome of one sample.

    Attributes:
        index: Sample number.
        factors: Multipliers of P1 … P8.
        refused: Why the plant was refused (indefinite M_P), or ``None``.
        metrics: Final trial's metrics by :data:`robots.prosthesis.metrics.METRICS` key
            (empty when refused).
        saturated: Some actuator saturated in the final trial.
        recoveries: Riccati solves that needed a fallback, all trials.
    """

    index: int
    factors: tuple[float, ...]
    refused: str | None
    metrics: dict[str, float]
    saturated: bool
    recoveries: int


def refused_row(spec: SweepSpec, reason: str) -> SweepRow:
    """The row of a sample whose plant was refused (e.g. an indefinite M_P)."""
    return SweepRow(spec.index, tuple(spec.factors().tolist()), reason, {}, False, 0)


def run_sample(spec: SweepSpec) -> SweepRow:
    """Run one random plant (a Dask task; also called serially)."""
    from app.build import build
    from robots.prosthesis.plant import PerturbedLegPlant

    try:
        PerturbedLegPlant(spec.plant_p())  # refused before any run: an indefinite M_P
    except ParameterError as exc:
        return refused_row(spec, str(exc))
    run = build(spec.experiment()).run().run
    m = run.final.metrics
    return SweepRow(
        spec.index,
        tuple(spec.factors().tolist()),
        None,
        flat_metrics(m),
        bool(max(m.saturation_fraction) > 0.0),
        int(sum(tr.metrics.recoveries for tr in run.trials)),
    )


def batch_controller(name: str, reference: Trajectory, duration: float, batch: int):
    """The leg's controller ``name`` for ``batch`` plants at once (nominal model, Table 2).

    The one place the batched law is constructed: its SMC and ILC are those of the serial
    controller the registry builds for the leg.

    Args:
        name: One of :data:`BATCH_CONTROLLERS`.
        reference: The trajectory (the ILC's D_d).
        duration: Trial length [s].
        batch: Number of plants B.
    """
    from app.registry import build_controller
    from controllers.batch import BatchPdSdre
    from controllers.ilc import IterativeLearning
    from robots.prosthesis.batch_leg import BatchLeg
    from robots.prosthesis.experiment import leg_model, leg_setup
    from robots.prosthesis.gains import TABLE2

    robot = leg_model()
    base = build_controller(name, leg_setup(robot, reference, duration))
    learning = None
    if base.learning is not None:
        ilc = base.learning
        learning = IterativeLearning(ilc.times, ilc.desired, TABLE2.alpha, batch)
    return BatchPdSdre(
        robot,
        BatchLeg.nominal(),
        TABLE2.Q,
        TABLE2.R,
        sliding_mode=base.sliding_mode,
        learning=learning,
    )


def batch_refusal(base) -> str | None:
    """Why ``--batch`` cannot step the sweep's ``base`` experiment (None: it can).

    The batched law and plant (:mod:`rbc.batch`) are the ideal device's, with Table 2's
    gains, on the Pinocchio-free equation (2); the reference may be any.
    """
    if base is None:
        return None
    given = []
    if base.device.model != "ideal" or base.device.knobs() or base.device.delay:
        given.append(f"--device {base.device.model}")
    if base.estimator.name != "ideal":
        given.append(f"--estimator {base.estimator.name}")
    if base.controller.gains != "nominal":
        given.append(f"--gains {base.controller.gains}")
    if base.device.noise_q or base.device.noise_v or base.device.quantization:
        given.append("sensor noise")
    if not given:
        return None
    return (
        f"--batch steps every plant together on the ideal device with Table 2's gains; "
        f"{', '.join(given)} need(s) the per-plant runs: drop --batch"
    )


def batch_reference(spec: SweepSpec) -> Trajectory:
    """The reference of the sweep's base experiment (blended from x_initial)."""
    from app.build import build

    return build(spec.experiment()).reference


def run_batch(tasks: Sequence[SweepSpec], progress: bool = False) -> list[SweepRow]:
    """All samples in one process, the plants stepped together (:mod:`rbc.batch`).

    Same rows as :func:`run_sample` on each spec (the plants' equation (2) with perturbed
    P, the nominal controller model, x_initial, the blended default reference). Refused
    plants (indefinite M_P) are left out of the batch and reported as refused.

    Raises:
        ChoiceError: The controller is not one of :data:`BATCH_CONTROLLERS`.
    """
    from app.trials import batch_metrics, run_trials
    from rbc.batch import simulate_batch
    from robots.prosthesis.batch_leg import BatchLeg
    from robots.prosthesis.experiment import LEG_CONTROLLERS
    from robots.prosthesis.parameters import HIP_NORMALISATION, X_INITIAL
    from robots.prosthesis.plant import PerturbedLegPlant
    from robots.prosthesis.reference import blended_reference

    spec = tasks[0]
    if spec.controller not in BATCH_CONTROLLERS:
        raise ChoiceError("controller for --batch", spec.controller, BATCH_CONTROLLERS)
    refusal = batch_refusal(spec.base)
    if refusal is not None:
        raise ParameterError(refusal)
    rows: dict[int, SweepRow] = {}
    members, Ps = [], []
    for task in tasks:
        try:
            Ps.append(PerturbedLegPlant(task.plant_p()).P)
        except ParameterError as exc:
            rows[task.index] = refused_row(task, str(exc))
            continue
        members.append(task)
    if members:
        reference = blended_reference(spec.strides) if spec.base is None else batch_reference(spec)
        duration = reference.duration if spec.duration is None else spec.duration
        B = len(members)
        trials = spec.iterations if LEG_CONTROLLERS.entry(spec.controller).learns else 1
        run = run_trials(
            BatchLeg(np.array(Ps)),
            batch_controller(spec.controller, reference, duration, B),
            reference,
            np.tile(X_INITIAL, (B, 1)),
            duration,
            trials,
            normalisation=HIP_NORMALISATION,
            progress=progress,
            simulator=simulate_batch,
            evaluate=batch_metrics,
        )
        fallbacks = sum(tr.result.recoveries for tr in run.trials)
        for task, m in zip(members, run.final.metrics, strict=True):
            rows[task.index] = SweepRow(
                task.index,
                tuple(task.factors().tolist()),
                None,
                flat_metrics(m),
                bool(max(m.saturation_fraction) > 0.0),
                fallbacks if B == 1 else 0,
            )
    return [rows[t.index] for t in tasks]
