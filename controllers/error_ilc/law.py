"""Learning across strides in continuous walking: the learning slot of the PD-SDRE stack.

:class:`StrideLearning` keeps a feedforward H(φ) over one stride, indexed by gait phase φ
(heel strike at 0), not by time since the start. It follows the learning protocol of the
control stack (``controllers.base.LearningLaw``):

* ``feedforward(t, q, v, ref)`` — pure: H at the current phase φ = (t − t_s) / T̂, t_s
  the last heel strike and T̂ the expected stride duration (the last accepted stride's,
  at first the reference's period); φ is held at 1 if the next strike is late.
* ``observe(t, q, v, ref, out)`` — once per accepted tick: feeds the heel-strike detector
  (:mod:`controllers.error_ilc.strikes`) and stores (e, ė) and the rule's own signal.
  At a heel strike the stride just ended is resampled onto the phase grid (phase
  normalisation: any duration maps to φ ∈ [0, 1)), the rule
  (:mod:`controllers.error_ilc.rules`) updates H, H is bounded by the effort limits,
  and the convergence monitor (:mod:`controllers.error_ilc.monitor`) may stop learning.
* ``end_trial()`` — after a whole trial: the stride in progress is closed at the trial's
  end (if long enough) and the stride clock restarts with the next trial.
* ``reset()`` — forget what was learned.

The first stride: the memory starts at ``initial`` (zero by default), so stride 1 is the
feedback loop alone. With a detector whose ``starts_at_strike`` is False (heel strikes
from contact) the run's start is not a heel strike: the samples before the first detected
strike belong to no known phase and are neither learned nor counted as a stride; with the
reference's phase clock the run starts at phase zero. A stride whose duration is outside
``duration_range`` × the period (a missed or spurious strike) is not learned; the clock
restarts at its end.

Strides of any length: every closed stride is resampled onto the same N phases over its
own span, so a stride 3 % longer than the last lands its errors at the same phases. T̂ is
the reference's own stride length when the detector knows it (``stride_after``, the
reference's phase events), else the last accepted stride's.

Strides of different pace (``pace_scale``): the memory is
:class:`~controllers.error_ilc.pace.PacedMemory`, a base A and a pace component B per
phase bin; a stride of expected length T̂ plays A + d B + (1 + d) × prior with
d = (T / T̂)² − 1, and the rule's update of that played feedforward is shared between A
and B by the projected step of :mod:`controllers.error_ilc.pace` (the played stride sees
the rule itself; ρ is the rule's). Without it d = 0 at every stride. A prior given as a
function of the reference sample (``prior_model``, e.g. the model's D_d(r, ṙ, r̈)) is
played as that function at every tick instead of (1 + d) × prior: exact at any pace and
through the blends between strides, which (1 + d) × D_d(φ) of the base cycle is not.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np

from controllers.error_ilc.memory import PhaseMemory, to_phase_grid
from controllers.error_ilc.monitor import ConvergenceMonitor, MonitorEvent
from controllers.error_ilc.pace import PacedMemory, pace_deviation
from controllers.error_ilc.rules import StrideSignals
from controllers.error_ilc.strikes import PhaseStrikes
from rbc.exceptions import ParameterError, StateShapeError
from rbc.trajectory import ReferenceSample


class StrideRecord(NamedTuple):
    """One closed stride.

    Attributes:
        index: Stride number in the run, 0-based (every closed stride, learned or not).
        start: Heel strike that began it [s].
        duration: Its length [s].
        rmse: RMS of the position error q − r over the stride, shape (n,) as a tuple
            [m or rad].
        error_norm: The rule's stored-error norm (NaN when not evaluated).
        action: ``"learned"``, ``"frozen"`` (learning stopped earlier), ``"skipped"``
            (too short or too long to learn from) or the monitor's ``"freeze"``/``"reset"``.
        feedforward_rms: RMS over the phase grid of the memory after this stride, per
            joint [N or N m].
        change_rms: RMS of what this stride changed in the memory, per joint [N or N m]
            (the learning's step: it falls to the noise level when learning has converged).
        drift_rms: RMS of the memory minus the memory after stride ``anchor`` (see
            :class:`StrideLearning`), per joint [N or N m]; empty before it. Noise that
            accumulated would make it grow like √k × the step; converged learning keeps it
            at the step's size.
        pace: The stride's pace deviation d = (T / T̂)² − 1 as played (T̂ its expected
            length; 0 without a pace component).
        pace_rms: RMS of the memory's pace component B after this stride, per joint
            [N or N m] (empty without one).
    """

    index: int
    start: float
    duration: float
    rmse: tuple[float, ...]
    error_norm: float
    action: str
    feedforward_rms: tuple[float, ...] = ()
    change_rms: tuple[float, ...] = ()
    drift_rms: tuple[float, ...] = ()
    pace: float = 0.0
    pace_rms: tuple[float, ...] = ()


class StrideLearning:
    """A stride-indexed learned feedforward updated at every heel strike.

    Args:
        n: Number of joints.
        rule: The update rule (:class:`~controllers.error_ilc.rules.ErrorRule` or
            :class:`~controllers.error_ilc.rules.PaperRule`).
        period: Nominal stride period [s] (the reference's).
        bins: Phase-grid size N (bins per stride); ``round(period / dt)`` for a tick dt.
        detector: Heel-strike detector with ``step(t, q) -> float | None`` and ``reset()``;
            default :class:`~controllers.error_ilc.strikes.PhaseStrikes` at the period.
        limit: Effort limits, shape (n,) [N or N m]: H is clipped to [−limit, limit].
        monitor: Convergence monitor, or None for none.
        initial: Memory at the start and after :meth:`reset`, shape (N, n); default 0.
        prior: A fixed feedforward over the stride added to the memory, shape (N, n)
            (e.g. the model's D_d by phase); the rule then learns only the correction,
            so the Q-filter and the forgetting act on what was learned, not on the prior.
            H + prior is what :meth:`feedforward` returns and what the limits bound.
        duration_range: Stride durations learned from, as fractions of ``period``.
        anchor: Closed-stride index (0-based) whose memory the later strides' drift is
            measured from (:attr:`StrideRecord.drift_rms`).
        pace_scale: Pace scale δ of a pace-aware memory
            (:class:`~controllers.error_ilc.pace.PacedMemory`: the stride of expected
            length T̂ is played as A + d B with d = (T / T̂)² − 1, and the prior as
            (1 + d) × prior, the model's D_d scaling with the pace squared); None: the
            memory is indexed by phase alone (d = 0 for every stride).
        prior_model: ``ReferenceSample -> (n,)``, the prior at the reference sample
            itself [N or N m], played instead of ``prior`` (which then only bounds the
            memory); None: ``prior`` by phase.

    Attributes:
        memory: The learned feedforward on the phase grid (the base A of a paced memory).
        paced: The whole memory (:class:`~controllers.error_ilc.pace.PacedMemory`).
        history: Every closed stride, in order (:class:`StrideRecord`).
        frozen: True once the monitor stopped learning.
    """

    def __init__(
        self,
        n: int,
        rule,
        *,
        period: float,
        bins: int,
        detector=None,
        limit: np.ndarray | None = None,
        monitor: ConvergenceMonitor | None = None,
        initial: np.ndarray | None = None,
        prior: np.ndarray | None = None,
        duration_range: tuple[float, float] = (0.7, 1.3),
        anchor: int = 10,
        pace_scale: float | None = None,
        prior_model=None,
    ) -> None:
        if not (math.isfinite(period) and period > 0.0):
            raise ParameterError(f"stride period must be a finite number > 0 s, got {period}")
        low, high = duration_range
        if not 0.0 < low < 1.0 < high:
            raise ParameterError(
                f"duration_range must satisfy 0 < low < 1 < high, got {duration_range}"
            )
        sample_period = getattr(rule, "sample_period", None)
        if sample_period is not None and not math.isclose(
            sample_period, period / bins, rel_tol=1e-9
        ):
            raise ParameterError(
                f"the rule's filters are designed for a {sample_period:g} s grid, but "
                f"{bins} bins over {period:g} s give {period / bins:g} s"
            )
        self.n = int(n)
        self.rule = rule
        self.period = float(period)
        self.paced = PacedMemory(bins, self.n, pace_scale)
        self.memory = self.paced.base
        self.bins = self.memory.bins
        self.detector = PhaseStrikes(period) if detector is None else detector
        self.limit = None if limit is None else np.asarray(limit, dtype=float)
        if self.limit is not None and self.limit.shape != (self.n,):
            raise StateShapeError("effort limit", self.n, self.limit.shape)
        self.monitor = monitor
        self.prior = PhaseMemory(bins, self.n)
        if prior is not None:
            prior = np.asarray(prior, dtype=float)
            if prior.shape != (self.bins, self.n):
                raise StateShapeError("prior feedforward", (self.bins, self.n), prior.shape)
            self.prior.values = prior.copy()
        if initial is None:
            initial = np.zeros((self.bins, self.n))
        initial = np.asarray(initial, dtype=float)
        if initial.shape != (self.bins, self.n):
            raise StateShapeError("initial memory", (self.bins, self.n), initial.shape)
        self.prior_model = prior_model
        self.initial = self._bounded(initial)
        self.duration_range = (float(low), float(high))
        self.anchor = int(anchor)
        self.reset()

    # ------------------------------------------------------------------ protocol
    def reset(self) -> None:
        """Forget what was learned: the initial memory, no history, learning on."""
        self.paced.restore(self._initial_state())
        self.history: list[StrideRecord] = []
        self.frozen = False
        self._best = self._initial_state()
        self._learned = 0
        self._expected = self.period
        self._pace = 0.0
        self._anchor_memory: np.ndarray | None = None
        if self.monitor is not None:
            self.monitor.reset()
        self._restart_clock()

    def feedforward(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample
    ) -> np.ndarray:
        """The learned feedforward now, shape (n,) [N or N m]; pure."""
        del q, v
        phase, d = self.phase(t), self._pace
        learned = self.memory.at(phase) if d == 0.0 else self.paced.at(phase, d)
        if self.prior_model is not None:
            return learned + self.prior_model(ref)
        return learned + (1.0 + d) * self.prior.at(phase)

    def observe(
        self, t: float, q: np.ndarray, v: np.ndarray, ref: ReferenceSample, out=None
    ) -> None:
        """One accepted tick: detect a heel strike, store the errors, learn at a strike."""
        del out
        t = float(t)
        played = self._pace  # the pace this tick's feedforward was read at
        strike = self.detector.step(t, q)
        if self._start is None:
            if strike is None and not getattr(self.detector, "starts_at_strike", True):
                return  # before the first heel strike: no known phase, not a stride
            self._start = t if strike is None else strike
            self._set_expected(self._start)
        elif strike is not None and strike > self._start:
            self._close(strike)
            self._start = strike
        self._times.append(t)
        self._errors.append(np.concatenate([q - ref.r, v - ref.rd]))
        extra = self.rule.extra(t, q, v, ref)
        if extra is not None:
            self._extra.append(extra)
        if self.paced.paced:
            self._paces.append(played)

    def end_trial(self) -> None:
        """Close the stride in progress at the trial's end; the clock restarts next trial."""
        times = self._times
        if self._start is not None and len(times) >= 2:
            self._close(times[-1] + (times[-1] - times[-2]))
        self._restart_clock()

    # ------------------------------------------------------------------ reading
    def phase(self, t: float) -> float:
        """Gait phase at ``t`` [s]: (t − t_s) / T̂, in [0, 1] (held at 1 when late)."""
        start = t if self._start is None else self._start
        return min(max((t - start) / self._expected, 0.0), 1.0)

    @property
    def events(self) -> list[MonitorEvent]:
        """What the convergence monitor reported (empty without a monitor)."""
        return [] if self.monitor is None else list(self.monitor.events)

    @property
    def learned_strides(self) -> int:
        """Strides whose errors updated the memory."""
        return self._learned

    # ------------------------------------------------------------------ internals
    def _restart_clock(self) -> None:
        self._start: float | None = None
        self._times: list[float] = []
        self._errors: list[np.ndarray] = []
        self._extra: list[np.ndarray] = []
        self._paces: list[float] = []
        self.detector.reset()

    def _set_expected(self, start: float) -> None:
        """T̂ of the stride beginning at ``start``: the reference's own, if it knows it."""
        known = getattr(self.detector, "stride_after", None)
        if known is not None:
            self._expected = float(known(start))
        if self.paced.paced:
            self._pace = pace_deviation(self.period, self._expected)

    def _initial_state(self) -> tuple[np.ndarray, np.ndarray]:
        return self.initial.copy(), np.zeros_like(self.initial)

    def _bounded(self, H: np.ndarray) -> np.ndarray:
        """H such that H + prior lies within the effort limits, shape (N, n)."""
        if self.limit is None:
            return H
        prior = self.prior.values
        return np.clip(H + prior, -self.limit, self.limit) - prior

    def _learn(self, stride: StrideSignals, d) -> None:
        """The rule on the played memory, shared by the paced memory, then bounded.

        ``d``: the pace deviation each bin was played at (0, or shape (N,)).

        The pace component is bounded to ±limit / δ (±limit at d = ±δ).
        """
        self.paced.learn(d, self.rule.update(self.paced.played(d), stride))
        self.memory.values = self._bounded(self.memory.values)
        if self.limit is not None and self.paced.paced:
            bound = self.limit / self.paced.scale
            self.paced.pace.values = np.clip(self.paced.pace.values, -bound, bound)

    def _close(self, end: float) -> None:
        """The stride [start, end) is over: learn from it if its duration is plausible."""
        start = self._start
        times = np.array(self._times)
        keep = times < end
        errors = np.array(self._errors).reshape(-1, 2 * self.n)[keep]
        extra = np.array(self._extra)[keep] if self._extra else None
        paces = np.array(self._paces)[keep] if self._paces else None
        times = times[keep]
        self._times, self._errors, self._extra, self._paces = [], [], [], []
        duration = end - start
        index = len(self.history)
        rmse = tuple(np.sqrt(np.mean(errors[:, : self.n] ** 2, axis=0))) if len(times) else ()
        low, high = self.duration_range
        before, played = self.memory.values, self._pace

        def record(norm: float, action: str) -> None:
            pace_rms = ()
            if self.paced.paced:
                pace_rms = tuple(np.sqrt(np.mean(self.paced.pace.values**2, axis=0)))
            after = self.memory.values
            if index == self.anchor:
                self._anchor_memory = after.copy()
            drift = ()
            if self._anchor_memory is not None:
                drift = tuple(np.sqrt(np.mean((after - self._anchor_memory) ** 2, axis=0)))
            self.history.append(
                StrideRecord(index, start, duration, rmse, norm, action,
                             tuple(np.sqrt(np.mean(after**2, axis=0))),
                             tuple(np.sqrt(np.mean((after - before) ** 2, axis=0))), drift,
                             played, pace_rms)
            )  # fmt: skip

        if times.size < 4 or not low <= duration / self.period <= high:
            record(math.nan, "skipped")
            self._set_expected(end)
            return
        grid = to_phase_grid(times, errors, start, end, self.bins)
        grid_extra = None if extra is None else to_phase_grid(times, extra, start, end, self.bins)
        stride = StrideSignals(grid, grid_extra, duration)
        norm = self.rule.error_norm(stride)
        self._expected = duration
        self._set_expected(end)
        if self.frozen:
            record(norm, "frozen")
            return
        action = "learned"
        event = None if self.monitor is None else self.monitor.check(self._learned, norm)
        if event is not None:
            self.frozen = True
            action = event.action
            self.paced.restore(self._best if action == "freeze" else self._initial_state())
        else:
            if self.monitor is None or self.monitor.best_stride == self._learned:
                self._best = self.paced.state()  # the memory that gave this stride
            bins_played = 0.0
            if paces is not None:
                bins_played = to_phase_grid(times, paces[:, None], start, end, self.bins)[:, 0]
            self._learn(stride, bins_played)
        self._learned += 1
        record(norm, action)
