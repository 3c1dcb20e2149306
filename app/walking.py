"""Continuous walking: one run of N strides, no reset, learning between strides.

Robot-agnostic; every robot with a periodic reference walks through :func:`walk`. The run is
one :func:`rbc.simulation.simulate` call over N periods of the reference: the controller is
never reset, its ``update`` runs at every tick, so a stride-indexed learning law
(:class:`controllers.error_ilc.StrideLearning`) learns at each heel strike while the
robot walks on. Metrics are computed per stride of the reference (the windows
[k T, (k + 1) T], the same for every law, learning or not).

:func:`build_learning` makes the learning slot: ``"paper"`` — the paper's rule (27) per
stride; ``"error"`` — error-driven PD-type ILC whose Q-filter cutoff, phase lead and gain are
chosen by the convergence condition of :mod:`controllers.error_ilc.design`
(:func:`~controllers.error_ilc.design.choose_design`) on the law's own linearised loop at
:data:`DESIGN_PHASES` phases of the gait, with the device's actuator lag and delay when a
device is given.
"""

from __future__ import annotations

import dataclasses
import os
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from app.trials import Trial
from controllers import error_ilc
from controllers.error_ilc import design as ilc_design
from controllers.ilc import desired_dynamics
from rbc.contact import PlaneContact
from rbc.device import DeviceModel
from rbc.exceptions import ChoiceError, ParameterError
from rbc.metrics import TrackingMetrics, compute_metrics
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant, SimulationResult, simulate

#: Learning laws of the walking commands (``--learning``).
LEARNING_KINDS = ("paper", "error")

#: Phases of the gait where the loop is linearised for the error-driven design.
DESIGN_PHASES = 12

#: Cutoff of the Q-filter and of the stored-error filter [Hz] with a given ``gain``:
#: above the leg's gait content (its 12-harmonic reference reaches 10 Hz). Without a given
#: gain :func:`~controllers.error_ilc.design.choose_design` picks it (15 Hz down to 2 Hz).
Q_CUTOFF = 15.0

#: Butterworth order of the one-way filters (the zero-phase filters have twice it).
FILTER_ORDER = 4

#: Where the stride clock comes from: ``"contact"`` — heel strikes from the controller's
#: contact model (the reference's phase when there is none); ``"phase"`` — the reference's
#: own phase zero always (a time-based reference whose strides are exactly one period).
STRIKES = ("contact", "phase")

#: What the error-driven feedforward is before the first stride: ``"zero"`` (the feedback
#: loop alone) or ``"model"`` (a fixed prior D_d = M(r) r̈ + C(r, ṙ) ṙ by phase, what
#: rule (27) converges to; the ILC then learns only what the model gets wrong).
STARTS = ("zero", "model")


class LearningDesign(NamedTuple):
    """What the error-driven design chose.

    Attributes:
        gain: Learning gain γ.
        factor: Convergence factor ρ at that gain over the linearisations (< 1).
        tried: (cutoff [Hz], lead, best γ, its ρ) for every (cutoff, lead) evaluated.
        q_cutoff: Q- and error-filter cutoff [Hz].
        phases: Number of linearisations along the gait.
        lead: Phase lead δ [grid bins].
    """

    gain: float
    factor: float
    tried: tuple[tuple[float, int, float, float], ...]
    q_cutoff: float
    phases: int
    lead: int = 0


@dataclass(frozen=True)
class LearningOptions:
    """How the error-driven stride learning is set up (the commands' learning options).

    Attributes:
        gain: Learning gain γ (with ``q_cutoff``, no lead); None: gain, cutoff and lead
            chosen by the convergence condition.
        forgetting: Forgetting factor λ ∈ (0, 1].
        start: The memory before the first stride, one of :data:`STARTS`.
        strikes: The stride clock, one of :data:`STRIKES` (also for rule (27) per stride).
        q_cutoff: Q- and error-filter cutoff [Hz] with a given ``gain``.
        phases: Linearisations along the gait for the convergence condition.
    """

    gain: float | None = None
    forgetting: float = 1.0
    start: str = "zero"
    strikes: str = "contact"
    q_cutoff: float = Q_CUTOFF
    phases: int = DESIGN_PHASES

    def __post_init__(self) -> None:
        if self.start not in STARTS:
            raise ChoiceError("learning start", self.start, STARTS)
        if self.strikes not in STRIKES:
            raise ChoiceError("heel-strike source", self.strikes, STRIKES)


#: The learning's default settings (the gain from the convergence condition, no forgetting).
LEARNING_DEFAULTS = LearningOptions()


def walking_period(reference) -> float:
    """The stride period of a reference that can be walked [s].

    Raises:
        ParameterError: If the reference is not periodic (a CSV needs ``--periodic``).
    """
    period = error_ilc.reference_period(reference)
    if period is None:
        raise ParameterError(
            "continuous walking needs a periodic reference (one stride; give --periodic "
            "for a CSV whose last row repeats the first)"
        )
    return period


def build_learning(
    kind: str,
    robot: RobotModel,
    reference,
    options: LearningOptions = LEARNING_DEFAULTS,
    *,
    design_law=None,
    contact: PlaneContact | None = None,
    dt: float = 1e-3,
    alpha: float = 0.7,
    device: DeviceModel | None = None,
) -> tuple[error_ilc.StrideLearning, LearningDesign | None]:
    """The stride-indexed learning slot ``kind`` for a law on ``robot``.

    Args:
        kind: ``"paper"`` (rule (27) per stride) or ``"error"`` (error-driven ILC).
        robot: The controller's model.
        reference: The periodic reference (or a blend into one).
        design_law: ``"error"`` only: the same law without learning, linearised on the
            controller's model (it is advanced by the design; do not reuse it).
        contact: The controller's contact model: heel strikes from its force; None: from
            the reference's phase.
        options: The stride clock (both kinds) and the error-driven design's settings.
        dt: Controller period [s]; the phase grid has round(period / dt) bins.
        alpha: Rule (27)'s learning rate.
        device: ``"error"``: the device between plant and law; its actuator lag and delay
            enter the linearised loop.

    Returns:
        (the learning law, the design for ``"error"`` or None).

    Raises:
        ChoiceError: An unknown ``kind``.
        ParameterError: A non-periodic reference, no design law for ``"error"``, or no
            gain satisfying the convergence condition.
    """
    if kind not in LEARNING_KINDS:
        raise ChoiceError("learning", kind, LEARNING_KINDS)
    period = walking_period(reference)
    bins = round(period / dt)
    by_contact = contact is not None and options.strikes == "contact"
    detector = error_ilc.ContactStrikes(contact) if by_contact else error_ilc.PhaseStrikes(period)
    common = {"period": period, "bins": bins, "detector": detector, "limit": robot.effort_limit}
    if kind == "paper":
        return error_ilc.StrideLearning(robot.n, error_ilc.PaperRule(robot, alpha), **common), None
    if design_law is None:
        raise ParameterError("error-driven learning needs a design copy of the law")
    plant = RigidBodyPlant(robot, contact)
    first = period  # one stride in: past any blend into the gait
    lag = None if device is None else device.actuator_bandwidth
    delay = 0 if device is None else device.delay_ticks
    loops = [
        ilc_design.linearise_law(
            plant, design_law, reference, first + k * period / options.phases, dt,
            actuator_bandwidth=lag, delay=delay,
        )
        for k in range(options.phases)
    ]  # fmt: skip

    def make_rule(g: float, cutoff: float, lead: int) -> error_ilc.ErrorRule:
        return error_ilc.ErrorRule(
            loops[0].feedback,
            period / bins,
            gain=g, lead=lead, q_cutoff=cutoff, error_cutoff=cutoff,
            order=FILTER_ORDER, forgetting=options.forgetting,
        )  # fmt: skip

    gain, q_cutoff, phases = options.gain, options.q_cutoff, options.phases
    if gain is None:
        c = ilc_design.choose_design(loops, make_rule)
        result = LearningDesign(c.gain, c.factor, c.tried, c.cutoff, phases, c.lead)
    else:
        factor = ilc_design.convergence_factor(loops, make_rule(gain, q_cutoff, 0)).factor
        tried = ((float(q_cutoff), 0, float(gain), factor),)
        result = LearningDesign(float(gain), factor, tried, q_cutoff, phases)
    rule = make_rule(result.gain, result.q_cutoff, result.lead)
    prior = None
    if options.start == "model":
        prior = model_feedforward(
            robot, reference, contact if by_contact else None, period, bins, dt
        )
    law = error_ilc.StrideLearning(
        robot.n, rule, monitor=error_ilc.ConvergenceMonitor(), prior=prior, **common
    )
    return law, result


def model_feedforward(
    robot: RobotModel,
    reference,
    contact: PlaneContact | None,
    period: float,
    bins: int,
    dt: float,
) -> np.ndarray:
    """D_d = M(r) r̈ + C(r, ṙ) ṙ over one stride on the phase grid, shape (bins, n).

    Phase 0 is the heel strike as the learning detects it: the reference's own foot
    touching the modelled contact (found with the same detector on r(t) at the tick
    ``dt``), or the reference's phase zero without a contact model.
    """
    start = period  # one stride in: past any blend into the gait
    offset = 0.0
    if contact is not None:
        detector = error_ilc.ContactStrikes(contact)
        for k in range(round(period / dt) + 1):
            t = start + k * dt
            strike = detector.step(t, reference(t)[0])
            if strike is not None:
                offset = strike - start
                break
    r, rd, rdd = reference.evaluate(start + offset + period * np.arange(bins) / bins)
    return desired_dynamics(robot, r, rd, rdd)


# ---------------------------------------------------------------------- the run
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


def stride_metrics(
    result: SimulationResult, period: float, normalisation: float = 1.0
) -> list[TrackingMetrics]:
    """Metrics of every whole stride [k T, (k + 1) T] of the run (equation (29) per stride)."""
    dt = float(result.t[1] - result.t[0])
    per = round(period / dt)
    if abs(per * dt - period) > 1e-9 * period:
        raise ParameterError(f"stride period {period} s is not a whole number of {dt} s samples")
    count = (result.t.size - 1) // per
    return [
        compute_metrics(window(result, k * per, (k + 1) * per), normalisation) for k in range(count)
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
            }
            for h in law.history
        ],
    }
    if design is not None:
        report["design"] = {
            "gain": design.gain,
            "convergence_factor": design.factor,
            "tried": [
                {"q_cutoff_hz": c, "lead": d, "gain": g, "convergence_factor": r}
                for c, d, g, r in design.tried
            ],
            "q_cutoff_hz": design.q_cutoff,
            "lead": design.lead,
            "phases": design.phases,
        }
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
        strides: Number of strides N ≥ 1; the run lasts N periods.
        label: The law's name for the report.
        normalisation: Divisor of RMSE_1 in the metrics.
        learning: The controller's stride-indexed learning law, for the report.
        design: Its design, for the report.
        **simulate_kwargs: Passed to :func:`rbc.simulation.simulate` (control_period,
            sensor, position_limits, ...).
    """
    if int(strides) != strides or strides < 1:
        raise ParameterError(f"strides must be a whole number >= 1, got {strides!r}")
    period = walking_period(reference)
    result = simulate(plant, controller, reference, x0, strides * period, **simulate_kwargs)
    metrics = stride_metrics(result, period, normalisation)
    return WalkRun(label, result, metrics, learning, design, normalisation)


# ---------------------------------------------------------------------- figure
def stride_curve_figure(
    runs: dict[str, list[dict]],
    path: str | os.PathLike,
    joint_names: tuple[str, ...] | list[str],
    normalised_first: bool = False,
    learning: dict | None = None,
) -> None:
    """Learning curve per stride: RMSE and feedback RMSU of every joint, every run.

    Args:
        runs: Label → per-stride metric dicts (``WalkRun.metrics_dict()["strides"]``).
        path: PNG file.
        joint_names: Names of the joints (one panel row each).
        normalised_first: The first joint's RMSE is plotted as ``rmse1_normalized``.
        learning: One run's learning report (:func:`learning_report`): a third column
            shows what each stride changed in the learned feedforward and its drift from
            the anchor stride.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.ticker import MaxNLocator

    n = len(joint_names)
    cols = 2 if learning is None else 3
    fig, axes = plt.subplots(n, cols, figsize=(5 * cols, 2.4 * n + 0.6), sharex=True, squeeze=False)
    for label, strides in runs.items():
        k = [m["stride"] for m in strides]
        for j in range(n):
            if j == 0 and normalised_first:
                rmse = [m["rmse1_normalized"] for m in strides]
            else:
                rmse = [m["rmse"][j] for m in strides]
            axes[j, 0].semilogy(k, rmse, "o-", ms=3, label=label)
            axes[j, 1].semilogy(k, [m["rmsu_feedback"][j] for m in strides], "o-", ms=3)
    if learning is not None:
        # closed stride i (0: the run's start before the first strike) changed the memory
        # used from stride i + 1 on; skipped strides change nothing and are not drawn
        strikes = list(enumerate(learning["heel_strikes"]))
        for j, name in enumerate(joint_names):
            ax = axes[j, 2]
            step = [(i, h["change_rms"][j]) for i, h in strikes if h["change_rms"][j] > 0]
            drift = [(i, h["drift_rms"][j]) for i, h in strikes
                     if h["drift_rms"] and h["drift_rms"][j] > 0]  # fmt: skip
            curves = ((step, "o-", "change after the stride"),
                      (drift, "s-", "drift from the anchor stride"))  # fmt: skip
            for points, style, label in curves:
                if points:
                    ax.semilogy(*zip(*points, strict=True), style, ms=3, label=label)
            ax.set_ylabel(f"learned feedforward {name}, RMS", fontsize=8)
        axes[0, 2].legend(fontsize=7)
    for j, name in enumerate(joint_names):
        suffix = " / normalisation" if j == 0 and normalised_first else ""
        axes[j, 0].set_ylabel(f"RMSE {name}{suffix}", fontsize=8)
        axes[j, 1].set_ylabel(f"feedback RMSU {name}", fontsize=8)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[-1]:
        ax.set_xlabel("stride")
        ax.xaxis.set_major_locator(MaxNLocator(integer=True))
    fig.suptitle("continuous walking: per-stride tracking error and feedback effort", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
