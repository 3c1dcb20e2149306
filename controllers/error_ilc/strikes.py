"""Heel-strike detection: where a stride of the learned memory begins.

Two detectors share one method, ``step(t, q) -> float | None``, called once per accepted
controller tick with the measured positions; it returns the time of a heel strike that
happened since the previous tick (or at it), or ``None``.

* :class:`ContactStrikes` watches the controller's own contact model
  (:class:`rbc.contact.PlaneContact`) at the measured configuration: a strike is the
  instant its normal force rises through ``threshold``, after the foot was off the plane
  for at least ``min_swing`` and at least ``refractory`` after the last strike. The time
  is interpolated between the two ticks on the signed spring force k (height − z) − threshold,
  which is linear in the foot height, so it is resolved well below one tick.
* :class:`PhaseStrikes` is the fallback without a contact model: strikes at the
  reference's own phase zero, t = offset + k · period, or at its own stride starts when
  its strides differ in length (:func:`stride_events`).

A detector's ``starts_at_strike`` says whether the run's start is itself a heel strike
(the reference's phase zero at t = 0): a contact detector's is False — the first stride
begins at the first strike it sees, never at the run's start.
"""

from __future__ import annotations

import math

import numpy as np

from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError


def _nonnegative(name: str, value: float) -> float:
    value = float(value)
    if not (math.isfinite(value) and value >= 0.0):
        raise ParameterError(f"{name} must be a finite number >= 0, got {value}")
    return value


class ContactStrikes:
    """Heel strikes from the contact force of the controller's contact model.

    Args:
        contact: The controller's model of the contact (its frame is the foot).
        threshold: Normal force that counts as contact [N], ≥ 0.
        min_swing: The foot must have been off the plane this long before a strike
            counts [s] (rejects chatter at lift-off under sensor noise).
        refractory: No strike within this long after the previous one [s].
    """

    def __init__(
        self,
        contact: PlaneContact,
        *,
        threshold: float = 0.0,
        min_swing: float = 0.1,
        refractory: float = 0.5,
    ) -> None:
        self.contact = contact
        self.threshold = _nonnegative("strike threshold", threshold)
        self.min_swing = _nonnegative("min_swing", min_swing)
        self.refractory = _nonnegative("refractory", refractory)
        self.starts_at_strike = False
        self.reset()

    def reset(self) -> None:
        """Forget the previous tick and the last strike (a new run or trial)."""
        self._last: tuple[float, float] | None = None  # (t [s], signed force [N])
        self._off_since: float | None = None  # time the foot left the plane [s]
        self._last_strike = -math.inf

    def signed_force(self, q: np.ndarray) -> float:
        """Signed force k (height − z_foot) − threshold at ``q`` [N]; > 0 in contact."""
        c = self.contact
        z = float(c.robot.frame_placement(q, c.frame).translation[2])  # [m], world z up
        return c.stiffness * (c.height - z) - self.threshold

    def step(self, t: float, q: np.ndarray) -> float | None:
        """Feed one tick at time ``t`` [s] with positions ``q`` (n,); the strike time or None."""
        f = self.signed_force(q)
        last, self._last = self._last, (float(t), f)
        if f <= 0.0:
            if self._off_since is None:
                # off the plane from the start: for as long as it takes
                self._off_since = -math.inf if last is None else float(t)
            return None
        off_since, self._off_since = self._off_since, None
        if last is None or last[1] > 0.0 or off_since is None:
            return None  # still in contact, or the run started in contact
        t0, f0 = last
        strike = t0 + (t - t0) * f0 / (f0 - f)  # f0 ≤ 0 < f: the crossing in (t0, t]
        if strike - off_since < self.min_swing or strike - self._last_strike < self.refractory:
            return None
        self._last_strike = strike
        return strike


class PhaseStrikes:
    """Heel strikes at the reference's phase zero: its stride starts, or offset + k · period.

    Args:
        period: Stride period of the reference [s], > 0 (after the last of ``events``
            the strikes go on at this period).
        offset: Time of a phase-zero instant [s] (0 for a reference starting at heel strike).
        events: The reference's own stride starts [s], increasing (a reference whose
            strides differ in length, :func:`stride_events`); None: every ``period``.

    Attributes:
        starts_at_strike: True: the run's start is a phase-zero instant when it is one of
            the strikes (offset 0, or ``events`` from 0).
    """

    def __init__(self, period: float, offset: float = 0.0, events=None) -> None:
        period = float(period)
        if not (math.isfinite(period) and period > 0.0):
            raise ParameterError(f"stride period must be a finite number > 0 s, got {period}")
        self.period = period
        self.offset = float(offset)
        self.events = None
        if events is not None:
            events = np.asarray(events, dtype=float)
            if events.ndim != 1 or events.size < 1 or np.any(np.diff(events) <= 0.0):
                raise ParameterError(
                    "stride events must be a non-empty increasing sequence of times"
                )
            self.events = events
            self.offset = float(events[0])
        self.starts_at_strike = self.offset == 0.0
        self.reset()

    def reset(self) -> None:
        """Forget the previous tick."""
        self._count: int | None = None

    def strike(self, count: int) -> float:
        """Time of phase zero number ``count`` (0: the offset) [s]."""
        if self.events is None:
            return self.offset + count * self.period
        last = self.events.size - 1
        if count <= last:
            return float(self.events[max(count, 0)])
        return float(self.events[-1]) + (count - last) * self.period

    def count(self, t: float) -> int:
        """Number of the last phase zero at or before ``t`` [s] (−1 before the first)."""
        if self.events is None:
            return math.floor((t - self.offset) / self.period + 1e-9)
        tol = 1e-9 * self.period
        k = int(np.searchsorted(self.events, t + tol, side="right")) - 1
        if k == self.events.size - 1:
            k += math.floor((t - self.events[-1]) / self.period + 1e-9)
        return k

    def stride_after(self, start: float) -> float:
        """Length of the reference's stride that begins at the strike ``start`` [s]."""
        k = self.count(start)
        return self.strike(k + 1) - self.strike(k)

    def step(self, t: float, q: np.ndarray) -> float | None:
        """Feed one tick at ``t`` [s] (``q`` unused); the phase-zero time passed, or None."""
        del q
        count = self.count(t)
        last, self._count = self._count, count
        if last is None or count <= last:
            return None
        return self.strike(count)


def stride_events(reference) -> np.ndarray | None:
    """The stride starts of a reference whose strides differ in length [s], or None.

    A reference with an attribute ``stride_starts`` (:class:`rbc.trajectory.StrideTimedTrajectory`),
    or a blend into one, has them; a periodic reference has none (its strides are its period).
    """
    for obj in (reference, getattr(reference, "base", None)):
        starts = getattr(obj, "stride_starts", None)
        if starts is not None:
            return np.asarray(starts, dtype=float)
    return None


def reference_period(reference) -> float | None:
    """The (nominal) stride period of a walkable reference [s], or None.

    A periodic reference has its period; a reference whose strides differ
    (:func:`stride_events`) has its base cycle's period, the phase grid's nominal stride.
    A :class:`~rbc.trajectory.BlendedTrajectory` has the period of its base trajectory
    (the blend changes only its start).
    """
    for obj in (reference, getattr(reference, "base", None)):
        if obj is not None and (
            getattr(obj, "periodic", False) or getattr(obj, "stride_starts", None) is not None
        ):
            return float(obj.period)
    return None
