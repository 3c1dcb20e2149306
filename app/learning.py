"""The stride-indexed learning slot of a walk or of error-driven ILC: :func:`build_learning`.

``"paper"`` — the paper's rule (27) per stride; ``"error"`` — error-driven PD-type ILC whose
Q-filter cutoff, phase lead and gain are chosen by the convergence condition of
:mod:`controllers.error_ilc.design` (:func:`~controllers.error_ilc.design.choose_design`) on
the law's own linearised loop at :data:`DESIGN_PHASES` phases of the gait, with the device's
actuator lag and delay when a device is given. :class:`LearningOptions` are the commands'
learning settings (``--ilc-gain``, ``--forgetting``, ``--ilc-start``, ``--strikes``).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from controllers import error_ilc
from controllers.error_ilc import design as ilc_design
from controllers.ilc import desired_dynamics
from rbc.contact import PlaneContact
from rbc.device import DeviceModel
from rbc.exceptions import ChoiceError, ParameterError
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant
from rbc.trajectory import StrideTimedTrajectory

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
        factor: Convergence factor ρ of the design over the linearisations (< 1 when it
            converges; with a fallback, the smallest ρ the search found).
        tried: (cutoff [Hz], lead, best γ, its ρ) for every (cutoff, lead) evaluated.
        q_cutoff: Q- and error-filter cutoff [Hz].
        phases: Number of linearisations along the gait.
        lead: Phase lead δ [grid bins].
        omega: Frequency where ρ is reached [rad/s]: what bounds it.
        loop: Linearisation (0-based, of ``phases`` along the stride) where it is reached.
        weights: Norm weights per joint of the norm ρ is measured in (all 1: plain).
        search: ``"grid"``, ``"wide"`` (:func:`~controllers.error_ilc.design.choose_design`)
            or ``"given"`` (a given gain).
        fallback: None, or the law used instead because nothing converges (``"paper"``:
            rule (27) per stride).
    """

    gain: float
    factor: float
    tried: tuple[tuple[float, int, float, float], ...]
    q_cutoff: float
    phases: int
    lead: int = 0
    omega: float = float("nan")
    loop: int = 0
    weights: tuple[float, ...] = ()
    search: str = "grid"
    fallback: str | None = None

    def describe(self) -> str:
        """One line: the design and what bounds its ρ, or the fallback and why."""
        where = (
            f"at {self.omega / (2 * np.pi):.3g} Hz, phase {self.loop}/{self.phases} of the stride"
        )
        if self.fallback is not None:
            return (
                f"error-driven learning: no gain, Q-filter cutoff and lead converge (best rho = "
                f"{self.factor:.3g} {where}, {len(self.tried)} designs tried); falling back to "
                "rule (27) per stride"
            )
        norm = (
            ""
            if self.search != "wide"
            else " in the weighted norm " + "/".join(f"{w:.3g}" for w in self.weights)
        )
        return (
            f"learning gain {self.gain:g}: convergence factor rho = {self.factor:.3f}{norm} on "
            f"the controller's linearised loop at {self.phases} phases (Q-filter "
            f"{self.q_cutoff:g} Hz, lead {self.lead}; bounded {where})"
        )

    def as_dict(self) -> dict:
        """JSON-ready: the choice, its ρ, what bounds it and every design tried."""
        return {
            "gain": self.gain,
            "convergence_factor": self.factor,
            "converged": self.factor < 1.0,
            "bounded_by": {
                "frequency_hz": self.omega / (2 * np.pi),
                "omega_rad_s": self.omega,
                "phase": self.loop / self.phases,
            },
            "norm_weights": list(self.weights),
            "search": self.search,
            "fallback": self.fallback,
            "tried": [
                {"q_cutoff_hz": c, "lead": d, "gain": g, "convergence_factor": r}
                for c, d, g, r in self.tried
            ],
            "q_cutoff_hz": self.q_cutoff,
            "lead": self.lead,
            "phases": self.phases,
        }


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
        ParameterError: A non-periodic reference or no design law for ``"error"``.

    When no error-driven design converges (ρ ≥ 1 everywhere the search looked), the
    learning is rule (27) per stride, and the design says so (``fallback``,
    :meth:`LearningDesign.describe`).

    A reference whose strides differ in length (:func:`controllers.error_ilc.stride_events`)
    gets a pace-aware memory (:class:`controllers.error_ilc.PacedMemory`, its scale δ the
    RMS pace deviation of the reference's strides, :func:`reference_pace_scale`), both
    laws; a periodic one the phase-only memory.
    """
    if kind not in LEARNING_KINDS:
        raise ChoiceError("learning", kind, LEARNING_KINDS)
    period = walking_period(reference)
    bins = round(period / dt)
    by_contact = contact is not None and options.strikes == "contact"
    events = error_ilc.stride_events(reference)
    detector = (
        error_ilc.ContactStrikes(contact)
        if by_contact
        else error_ilc.PhaseStrikes(period, events=events)
    )
    pace = reference_pace_scale(reference, period)
    common = {"period": period, "bins": bins, "detector": detector, "limit": robot.effort_limit,
              "pace_scale": pace}  # fmt: skip
    if kind == "paper":
        return error_ilc.StrideLearning(robot.n, error_ilc.PaperRule(robot, alpha), **common), None
    if design_law is None:
        raise ParameterError("error-driven learning needs a design copy of the law")
    loops = design_loops(robot, reference, design_law, contact, period, options.phases, dt, device)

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
        result = LearningDesign(
            c.gain, c.factor, c.tried, c.cutoff, phases, c.lead, c.omega, c.loop, c.weights,
            c.search, None if c.converged else "paper",
        )  # fmt: skip
        if not c.converged:  # the paper's law, which needs no convergence condition
            law = error_ilc.StrideLearning(robot.n, error_ilc.PaperRule(robot, alpha), **common)
            return law, result
    else:
        c = ilc_design.convergence_factor(loops, make_rule(gain, q_cutoff, 0))
        tried = ((float(q_cutoff), 0, float(gain), c.factor),)
        result = LearningDesign(float(gain), c.factor, tried, q_cutoff, phases, 0, c.omega,
                                c.loop, (1.0,) * robot.n, "given")  # fmt: skip
    rule = make_rule(result.gain, result.q_cutoff, result.lead)
    rule.weights = np.asarray(result.weights, dtype=float)
    prior = None
    if options.start == "model":
        prior = model_feedforward(
            robot, reference, contact if by_contact else None, period, bins, dt
        )
    law = error_ilc.StrideLearning(
        robot.n, rule, monitor=error_ilc.ConvergenceMonitor(), prior=prior,
        prior_model=None if prior is None or pace is None else ReferencePrior(robot), **common,
    )  # fmt: skip
    return law, result


class ReferencePrior:
    """The model's D_d = M(r) r̈ + C(r, ṙ) ṙ at the reference sample itself (RNEA, no gravity).

    The prior of ``--ilc-start model`` on a reference whose strides differ: the stride's
    own pace and the blends between strides included, where the phase table of
    :func:`model_feedforward` holds the base cycle only.

    Args:
        robot: The controller's model.
    """

    def __init__(self, robot: RobotModel) -> None:
        self.robot = robot

    def __call__(self, ref) -> np.ndarray:
        """D_d at ``ref`` (a :class:`rbc.trajectory.ReferenceSample`), shape (n,)."""
        return self.robot.rnea(ref.r, ref.rd, ref.rdd, gravity=False)


def reference_pace_scale(reference, period: float) -> float | None:
    """Pace scale δ of a reference whose strides differ: RMS of (T / T_k)² − 1, else None."""
    events = error_ilc.stride_events(reference)
    if events is None or events.size < 2:
        return None
    return error_ilc.pace_scale(period, np.diff(events))


def design_loops(robot, reference, design_law, contact, period, phases, dt, device):
    """The law's loop linearised on its own model at ``phases`` phases of the second stride.

    One stride in (past any blend into the gait); with a device, its actuator lag and
    delay in the loop (:func:`controllers.error_ilc.design.linearise_law`).
    """
    plant = RigidBodyPlant(robot, contact)
    lag = None if device is None else device.actuator_bandwidth
    delay = 0 if device is None else device.delay_ticks
    return [
        ilc_design.linearise_law(
            plant, design_law, reference, period + k * period / phases, dt,
            actuator_bandwidth=lag, delay=delay,
        )
        for k in range(phases)
    ]  # fmt: skip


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
    ``dt``), or the reference's phase zero without a contact model. For a stride-timed
    reference (:class:`rbc.trajectory.StrideTimedTrajectory`), D_d of its base cycle: the
    nominal pace.
    """
    if isinstance(reference, StrideTimedTrajectory):
        reference = reference.base
    start = span = period  # one stride in: past any blend into the gait
    offset = 0.0
    if contact is not None:
        detector = error_ilc.ContactStrikes(contact)
        for k in range(round(period / dt) + 1):
            t = start + k * dt
            strike = detector.step(t, reference(t)[0])
            if strike is not None:
                offset = strike - start
                break
    r, rd, rdd = reference.evaluate(start + offset + span * np.arange(bins) / bins)
    return desired_dynamics(robot, r, rd, rdd)
