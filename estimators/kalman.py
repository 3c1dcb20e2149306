"""What the model-based filters share: the timeline across the delay, gating, the update.

A measurement stamped t_m (the device's sample of tick k − d, arriving at tick k) is folded
in at its own time: the filter's state z = (q, q̇, d) is advanced tick by tick from its
previous time to t_m with the commands that were in force (:meth:`ModelFilter.predict`),
then corrected by the measurement (:meth:`ModelFilter.correct`). The estimate handed to
the controller is that state carried on to the present, t_k = t₀ + k T, with the commands
of the last d ticks and the actuator's known lag, so the controller acts on the current
state, not the delayed one. Each sample is folded in once, at its own tick: a sample stamped
after the present (a real-time loop that read it late) waits until the present reaches it.

The correction uses the joints whose sample is valid; a component whose innovation
exceeds ``gate`` standard deviations of S = H P Hᵀ + R is rejected. Both count as
flagged (dropped samples repaired by prediction, spikes and a stuck encoder rejected). A
live encoder rejected :data:`~estimators.model.REACQUIRE` ticks in a row is re-acquired
with its covariance grown over the gap (:meth:`ModelFilter.correct`).
Subclasses say how P and the gain are obtained (:class:`estimators.ekf.RigidBodyEkf`:
propagated covariance on the Jacobian; :class:`estimators.sdre.SdreFilter`:
state-dependent algebraic Riccati equation).

**Predicting ahead.** The next :meth:`ModelFilter.step`'s first prediction (z and its
covariance one tick on under the oldest pending command) depends on nothing the next
sample brings. :meth:`ModelFilter.prepare` runs it at once — a real-time loop calls it
after writing the tick's command, off the deadline's path — and the next step then only
corrects and carries on. The numbers are those of the step without it, bit for bit: the
same operations on the same operands, earlier (``tests/estimators/test_predict_ahead.py``
checks it tick by tick, with stale and dropped samples). Filters opt in with
:attr:`ModelFilter.predicts_ahead`.

**The linearised carry.** Given the command just written, ``prepare(u_next)`` also
prepares the next estimate (:meth:`ModelFilter.prepare_carry`): with z⁻ the prior of the
next sample's tick, the tick after it under u, f(z⁻, u), the correction's gain K from the
prior covariance and G = ∂f/∂ν (the Euler step's Jacobian from F at z⁻ times K, with the
turn of the contact Jacobian under the load that F leaves out).
On the common tick — the sample of the prior's tick, every position valid and within the
gate, one command pending, the innovations' σ within :data:`CARRY_SPREAD` × the encoder's,
the contact not crossing its kink — the step then hands the law f(z⁻, u) + G ν, not
f(z⁺, u) (:meth:`ModelFilter.prepared_update`): no model evaluation between the sample and
the command. The difference is second order in the correction (≈ 1e-5 rad/s at most on the
leg's gaits, touch-down included: ``tests/estimators/test_linear_carry.py``). The filter's
z, P and predictions are those of the exact carry, bit for bit (the posterior's tick after
is still computed, by the next prediction, after the write). Other ticks carry exactly.
A step without ``prepare`` (an offline run) computes what it would have prepared first,
so offline and real-time runs give the same numbers.
"""

from __future__ import annotations

import abc
from typing import NamedTuple

import numpy as np

from estimators import kernels
from estimators.model import (
    REACQUIRE,
    VARIANCE_FLOOR,
    Lookahead,
    PredictionModel,
    Uncertainty,
    bias_variance,
    force_scale,
)
from rbc.contact import PlaneContact
from rbc.control import Estimate, Measurement, saturate
from rbc.device import DeviceModel
from rbc.model import RobotModel

#: The linearised carry is prepared while every position's innovation σ is at most this many
#: times the encoder's own (a steady filter: 1.2–1.5×; more just after the start, a gap or a
#: re-acquisition, where a correction can be large: the carry is then the exact one).
CARRY_SPREAD = 4.0


#: How far from the contact's kink (zero penetration) the linearised carry stays [m]: the
#: penetration's first-order change is good to ≈ ½ |∂²p/∂q²| |δq|² ≲ 1e-6 m.
CONTACT_MARGIN = 1e-6


def _one_side(depth: float, ends: np.ndarray) -> bool:
    """Whether the penetration ``depth`` [m] and each of ``ends`` (n,) are on one side of 0.

    By more than :data:`CONTACT_MARGIN` (both in contact or both out of it).
    """
    if depth > CONTACT_MARGIN:
        return bool((ends > CONTACT_MARGIN).all())
    return depth < -CONTACT_MARGIN and bool((ends < -CONTACT_MARGIN).all())


def _own_copy(m: Measurement) -> Measurement:
    """``m`` with its own arrays (kept past the tick, whatever the caller does with its own)."""
    v = None if m.v is None else np.array(m.v, dtype=float)
    return Measurement(m.t, np.array(m.q, dtype=float), v, np.array(m.valid, dtype=bool))


class CarryBase(NamedTuple):
    """What :meth:`ModelFilter.prepare_carry` prepares for the next correction.

    Attributes:
        u: The filter's own copy of the command pending after the correction, (n,).
        step: The tick after the prior under ``u``, with its F
            (:meth:`estimators.model.PredictionModel.lookahead`).
        f: Its (q, v), (2n,).
        K: The correction's gain at the prior, (3n, n).
        G: The tick's end per unit innovation, (2n, n)
            (:meth:`estimators.model.PredictionModel.carry_gain`).
        depth: The contact's penetration at the prior [m], and ``rate`` its change per unit
            innovation, (n,) (the same).
    """

    u: np.ndarray
    step: Lookahead
    f: np.ndarray
    K: np.ndarray
    G: np.ndarray
    depth: float
    rate: np.ndarray


class ModelFilter(abc.ABC):
    """A filter on z = (q, q̇, d) with the model of :class:`estimators.model.PredictionModel`.

    Args:
        robot: The estimator's model of the robot.
        device: The device (period, delay, encoder resolution, noise, actuator).
        contact: The modelled contact (e.g. the belt), or None.
        uncertainty: The covariance rules.
        integrator: ``"euler"``, ``"heun"`` or ``"rk4"`` for the prediction.

    Attributes:
        flagged_total: Measurements rejected or repaired since :meth:`reset`.
        added_delay: Delay this estimator adds to the loop [s]: 0, it predicts across the
            device's delay to the present.
    """

    added_delay = 0.0

    #: Whether :meth:`lookahead` also linearises (the EKF's prediction needs F).
    linearise = False

    #: Whether :meth:`prepare` predicts the next tick ahead (see the module docstring).
    predicts_ahead = False

    #: Whether the common tick's estimate is the linearised carry (module docstring; it
    #: needs :attr:`predicts_ahead`, :attr:`linearise` and :meth:`prepare_gain`).
    carries_linearised = False

    def __init__(
        self,
        robot: RobotModel,
        device: DeviceModel,
        contact: PlaneContact | None = None,
        uncertainty: Uncertainty = Uncertainty(),  # noqa: B008 (frozen)
        integrator: str = "euler",
    ) -> None:
        self.robot = robot
        self.device = device
        self.n = robot.n
        self.T = float(device.period)
        self.uncertainty = uncertainty
        self.dynamics = PredictionModel(robot, device, contact, integrator)
        self.actuator = device.actuator(robot)
        self.R_q = np.maximum(device.position_variance(robot), VARIANCE_FLOOR)  # (n,)
        noise_v = np.broadcast_to(np.asarray(device.noise_v, dtype=float), (self.n,))
        self.R_v = np.maximum(noise_v**2, VARIANCE_FLOOR)
        scale = force_scale(robot)
        self.white = uncertainty.white * scale  # (n,) [N or N m]
        self.bias = uncertainty.bias * scale
        self.flagged_total = 0
        self.joints = np.arange(self.n)
        self.gate2 = uncertainty.gate**2
        self.bias_var = bias_variance(self.bias, self.T, uncertainty.bias_time, self.n)
        self.K = np.empty((3 * self.n, self.n))  # the compiled update's gain
        self.work = np.empty((3, 3 * self.n, 3 * self.n))  # the kernels' scratch
        self.work_nn = self.work[0, : self.n, : self.n]
        self.linear_carry = self.carries_linearised and integrator == "euler"
        self.carry_spread = CARRY_SPREAD * np.sqrt(self.R_q)  # (n,)
        self.reset(0.0, np.zeros(self.n), np.zeros(self.n))

    # ----------------------------------------------------------------- protocol
    def reset(self, t0: float, q0: np.ndarray, v0: np.ndarray) -> None:
        """Start from (q0, v0) at ``t0`` [s] with the covariance of the rules."""
        n = self.n
        self.t0 = float(t0)
        self.tick = 0  # step() calls so far
        self.filter_tick = 0  # the tick the state z refers to
        self.ahead_ticks = 0  # 1: z is already the prior of filter_tick (prepare)
        self.pending: list[np.ndarray] = []  # commands of the ticks after filter_tick
        self.corrected = 0  # the tick of the last sample folded in (tick 0's may be 0)
        self.waiting: list[tuple[int, Measurement]] = []  # samples stamped after the present
        self.z = np.concatenate([q0, v0, np.zeros(n)]).astype(float)
        self.z_parts = (self.z[:n], self.z[n : 2 * n], self.z[2 * n :])  # views: q, q̇, d
        self.P = np.diag(
            np.concatenate([self.R_q, np.full(n, self.uncertainty.initial_speed**2), self.bias**2])
        )
        self.actuator.reset()
        self.flagged_total = 0
        self.rejections = np.zeros(n, dtype=int)  # consecutive gated ticks per joint
        self.accepted_at = np.zeros(n, dtype=int)  # the tick of each joint's last accepted q
        self.last_reading = np.full(n, np.nan)
        self.ahead: tuple[np.ndarray, Lookahead] | None = None  # see lookahead()
        self.base: CarryBase | None = None  # see prepare_carry()
        self.matched: np.ndarray | None = None  # the caller's u it last found equal to base.u
        self.carry_out: tuple[np.ndarray, np.ndarray] | None = None  # (u, the linear carry)
        self.reset_gain()

    def step(self, measurement: Measurement, u_applied: np.ndarray) -> Estimate:
        """Fold in one tick's measurement and return the estimate at the present tick.

        A sample is folded in once, at its own tick: again the same sample (no new one)
        changes nothing; one stamped after the present tick (the loop read it late, after
        the device had ticked on) waits until the filter's present reaches its stamp —
        folded in earlier it would be compared with the state of an earlier tick.

        Args:
            measurement: The device's sample (stamped with its own time).
            u_applied: The command in force since the previous tick, (n,) (ignored at the
                first tick).
        """
        if self.tick > 0:
            self.matched = None
            if self.linear_carry:
                self.prepare(u_applied)  # what the loop's prepare ran, or lazily now
            if self.matched is u_applied:  # equal to base.u, just compared by prepare_carry
                self.pending.append(self.base.u)
            else:
                self.pending.append(np.array(u_applied, dtype=float))  # the filter's own copy
        self.carry_out = None
        present = self.filter_tick + len(self.pending)
        flagged = 0
        waiting = self.waiting
        while waiting and waiting[0][0] <= present:
            m_tick, sample = waiting.pop(0)
            if m_tick > self.corrected:  # (not overtaken by a sample stamped before it)
                flagged += self.fold_in(m_tick, sample)
        m_tick = round((measurement.t - self.t0) / self.T)
        if m_tick > self.corrected or (self.tick == 0 and m_tick == self.corrected):
            if m_tick <= present:
                flagged += self.fold_in(m_tick, measurement)
            elif not waiting or m_tick > waiting[-1][0]:
                waiting.append((m_tick, _own_copy(measurement)))
        out = self.carry_out
        if out is not None and len(self.pending) == 1 and self.pending[0] is out[0]:
            n = self.n
            q, v = out[1][:n], out[1][n:]  # (a fresh array each tick)
        else:
            q, v = self.carried()
        self.tick += 1
        self.flagged_total += flagged
        return Estimate(q, v, flagged)

    def fold_in(self, m_tick: int, measurement: Measurement) -> int:
        """Predict to the sample's tick ``m_tick`` and correct; returns how many were flagged.

        When samples are missing between the last one folded in and this one, the filter is
        told after the first tick's prediction (:meth:`open_gap`): its covariance must grow
        over the ticks without a sample.
        """
        gap_from = self.corrected + 1 if m_tick > self.corrected + 1 else None
        while self.filter_tick < m_tick and self.pending:
            if self.filter_tick == gap_from:
                self.open_gap()
            self.predict(self.pending.pop(0))
            self.filter_tick += 1
        self.ahead_ticks = 0
        self.corrected = m_tick
        return self.correct(measurement)

    def prepare(self, u_next: np.ndarray | None = None) -> None:
        """Run the next step's first prediction now (module docstring); idempotent.

        Nothing is done for a filter that does not :attr:`predict ahead <predicts_ahead>`,
        with no command pending, or when it was done since the last correction. With the
        command just written, ``u_next`` (n,), a filter that :attr:`carries_linearised`
        also prepares the next estimate's carry (:meth:`prepare_carry`).
        """
        if not self.predicts_ahead:
            return
        if not self.ahead_ticks and self.pending:
            self.predict(self.pending.pop(0))
            self.filter_tick += 1
            self.ahead_ticks = 1
        if u_next is not None and self.linear_carry and self.ahead_ticks and not self.pending:
            self.prepare_carry(u_next)

    def prepare_carry(self, u_next: np.ndarray) -> None:
        """What the next estimate's linearised carry needs, from the prior alone; idempotent.

        z is the prior z⁻ of the next sample's tick and ``u_next`` (n,) the one command that
        will be pending after it. Prepared: the tick after the prior under it, f(z⁻, u), with
        its F; the correction's gain K (:meth:`prepare_gain`); G (2n, n), the tick's end
        moved per unit innovation (:meth:`estimators.model.PredictionModel.carry_gain`: the
        Euler step's Jacobian from F times K, with the contact Jacobian's turn F leaves
        out); and the contact's penetration with its rate per unit innovation. The next
        correction, when it is the common one, hands the law f(z⁻, u) + G ν
        (:meth:`prepared_update`). Nothing is prepared (the exact carry) when an
        innovation's σ exceeds :data:`CARRY_SPREAD` × the encoder's or a correction of one σ
        would cross the contact's kink.
        """
        base = self.base
        if base is not None and base.u.tobytes() == np.asarray(u_next, dtype=float).tobytes():
            self.matched = u_next
            return
        self.base = None
        scales = np.sqrt(np.diagonal(self.prior())[: self.n] + self.R_q)  # the innovations' σ
        if not (scales <= self.carry_spread).all():
            return  # a large correction may come: the exact carry
        K = self.prepare_gain()
        if K is None:
            return
        u = np.array(u_next, dtype=float)  # the filter's own copy, pending next
        act = self.actuator
        u_lim = saturate(u, act.limit)
        tau0 = u_lim if act.fresh else act.tau
        q, v, d = self.z_parts
        step = self.dynamics.lookahead(q, v, d, u_lim, tau0, True)
        G, depth, rate = self.dynamics.carry_gain(q, step.F, K, scales)
        if not _one_side(depth, depth + rate * scales):
            return  # a correction of one σ would cross the contact's kink: the exact carry
        f = np.concatenate([step.q, step.v])
        self.base = CarryBase(u, step, f, K, G, depth, rate)
        self.matched = u_next

    # ---------------------------------------------------------------- machinery
    def carried(self) -> tuple[np.ndarray, np.ndarray]:
        """The filter's state carried over the pending ticks to the present, each (n,).

        The tick after the last correction is :meth:`lookahead`'s (the next prediction's,
        F included); the later ones are integrated without F. After :meth:`prepare` that
        first tick is already in z (its prior), so every pending tick is a later one.
        """
        pending = self.pending
        if not pending:
            return self.z_parts[0].copy(), self.z_parts[1].copy()
        if self.ahead_ticks:
            q, v, tau, later = self.z_parts[0], self.z_parts[1], self.actuator.tau, pending
        else:
            first = self.lookahead(pending[0])
            q, v, tau, later = first.q, first.v, first.tau, pending[1:]
        if later:
            d, limit = self.z_parts[2], self.actuator.limit
            for u in later:
                q, v, tau = self.dynamics.lookahead(q, v, d, saturate(u, limit), tau, False)[:3]
        return q.copy(), v.copy()

    def lookahead(self, u: np.ndarray, defer_contact: bool = True) -> Lookahead:
        """The tick after z under the pending command u (n,), computed once for two uses.

        :meth:`carried` needs it for the estimate and the next :meth:`predict` (the same
        state z and command, once the next sample arrives) for the filter: it is kept until
        z or the actuator's state changes (:meth:`advance_state`, :meth:`correct`,
        :meth:`reset`). ``u`` is one of the filter's own pending copies. The contact's
        stiffness in F is added when F is used (``defer_contact``; see
        :meth:`estimators.model.PredictionModel.add_contact_stiffness`).
        """
        if self.ahead is not None and self.ahead[0] is u:
            return self.ahead[1]
        act = self.actuator
        u_lim = saturate(u, act.limit)
        tau0 = u_lim if act.fresh else act.tau
        q, v, d = self.z_parts
        result = self.dynamics.lookahead(q, v, d, u_lim, tau0, self.linearise, defer_contact)
        self.ahead = (u, result)
        return result

    def advance_state(self, u: np.ndarray) -> Lookahead:
        """Move z one tick on under command u (the actuator's state follows); returns the tick.

        The actuator ends as after ``hold(u)`` and ``advance(hold, T)``.
        """
        step = self.lookahead(u, defer_contact=False)
        self.ahead = self.base = self.carry_out = None
        if self.linearise and step.F is None:  # kept without F (not the Euler integrator)
            step = self.lookahead(u, defer_contact=False)
            self.ahead = None
        if step.stiffness_jacobian is not None:  # due in F (lookahead deferred it)
            self.dynamics.add_contact_stiffness(step.F, step.stiffness_jacobian)
        q, v, _ = self.z_parts
        if self.linearise:
            q[:], v[:] = step.q_lin, step.v_lin
        else:
            q[:], v[:] = step.q, step.v
        self.actuator.fresh = False
        self.actuator.tau = step.tau
        return step

    def rows(self, measurement: Measurement) -> tuple[np.ndarray, np.ndarray, np.ndarray, int]:
        """The measured components: state indices (m,), values (m,), variances (m,), dropped."""
        n = self.n
        valid = np.asarray(measurement.valid, dtype=bool)
        if measurement.v is None and np.count_nonzero(valid) == n:  # the common case
            return self.joints, np.asarray(measurement.q, dtype=float), self.R_q, 0
        index = [np.nonzero(valid)[0]]
        values = [np.asarray(measurement.q, dtype=float)[valid]]
        variances = [self.R_q[valid]]
        if measurement.v is not None:
            index.append(n + np.nonzero(valid)[0])
            values.append(np.asarray(measurement.v, dtype=float)[valid])
            variances.append(self.R_v[valid])
        dropped = int(n - valid.sum())
        return np.concatenate(index), np.concatenate(values), np.concatenate(variances), dropped

    def correct(self, measurement: Measurement) -> int:
        """Update z with the accepted components; returns how many were flagged.

        Re-acquisition: a joint whose reading keeps changing but whose innovation has been
        beyond the gate for :data:`REACQUIRE` samples in a row — or on two or more in a row
        spanning :data:`REACQUIRE` ticks, when samples come late or are dropped — is taken
        to have an estimate that drifted, not a bad encoder (a spike is one sample). Its
        covariance is grown over the gap τ since its last accepted sample — the position's
        variance by ν², the velocity's by (ν / τ)²
        (the drift as a velocity error held over the gap) — and the reading accepted: the
        next samples are gated on that grown covariance, so the velocity is re-estimated
        from them instead of the joint being rejected again. A frozen reading (a stuck
        encoder) never counts towards it.
        """
        self.ahead = self.carry_out = None  # z changes
        base, self.base = self.base, None
        index, y, r, dropped = self.rows(measurement)
        if index.size == 0:
            self.posterior(None, index, complete=False)
            return dropped
        n = self.n
        P = self.prior()  # (3n, 3n)
        if index is self.joints and self.prepared_update(base, P, y, r):
            return 0
        if index is self.joints and kernels.position_update(
            P, self.z, index, y, r, self.gate2, self.K, self.work_nn
        ):  # every position, nothing else, all within the gate: no bookkeeping
            self.rejections[:] = 0
            self.accepted_at[:] = self.corrected
            self.last_reading[:] = y
            self.posterior(self.K, index, complete=dropped == 0)
            return dropped
        nu = y - self.z[index]
        ok = nu**2 <= self.gate2 * (P[index, index] + r)
        rejected = int((~ok).sum())
        pos = index < n
        for row in np.nonzero(~ok & pos)[0]:
            j = index[row]
            if y[row] != self.last_reading[j]:  # the encoder is alive
                self.rejections[j] += 1
            gap_ticks = self.corrected - self.accepted_at[j]
            if self.rejections[j] >= REACQUIRE or (
                self.rejections[j] >= 2 and gap_ticks >= REACQUIRE
            ):
                P = P.copy()
                gap = max(gap_ticks, 1) * self.T
                P[j, j] += nu[row] ** 2
                P[n + j, n + j] += (nu[row] / gap) ** 2
                self.replace_prior(P)
                ok[row] = True
                self.rejections[j] = 0
        self.rejections[index[ok & pos]] = 0
        self.accepted_at[index[ok & pos]] = self.corrected
        self.last_reading[index[pos]] = y[pos]
        index, r = index[ok], r[ok]
        K = None
        if index.size:
            K = np.empty((3 * n, index.size))
            kernels.kalman_update(P, self.z, index, y[ok], r, K, self.work[0])
        self.posterior(K, index, complete=dropped + rejected == 0)
        return dropped + rejected

    def prepared_update(self, base: CarryBase | None, P: np.ndarray, y, r) -> bool:
        """The common correction with the gain of :meth:`prepare_carry`; whether it was made.

        Every position, nothing else, all within the gate, on the prior ``base`` was
        prepared at, with its command the one pending: z and P become exactly those of
        :func:`estimators.kernels.position_update`'s path, and :attr:`carry_out` the
        linearised carry (the estimate of this tick).
        """
        if base is None or len(self.pending) != 1 or self.pending[0] is not base.u:
            return False
        out = np.empty(2 * self.n)
        done = kernels.prepared_position_update(
            P, self.z, y, r, self.gate2, base.K, base.G, base.f, out, base.depth, base.rate,
            CONTACT_MARGIN,
        )  # fmt: skip
        if not done:
            return False
        self.rejections[:] = 0
        self.accepted_at[:] = self.corrected
        self.last_reading[:] = y
        self.posterior(base.K, self.joints, complete=True)
        if done == 1:  # (2: across the contact's kink, the exact carry)
            self.carry_out = (base.u, out)
        return True

    # ------------------------------------------------------------------- hooks
    def prepare_gain(self) -> np.ndarray | None:
        """The gain (3n, n) of a correction of every position from the prior; None: none.

        For :meth:`prepare_carry`; a filter that :attr:`carries_linearised` gives it (and
        then takes the posterior for it in :meth:`posterior`).
        """
        return None

    def reset_gain(self) -> None:  # noqa: B027 (optional hook)
        """Forget any gain cache (called by :meth:`reset`)."""

    def open_gap(self) -> None:  # noqa: B027 (optional hook)
        """The next predictions cross ticks without a sample (the EKF's P grows anyway)."""

    @abc.abstractmethod
    def predict(self, u: np.ndarray) -> None:
        """Advance z (and whatever the gain needs) by one tick under command u (n,)."""

    @abc.abstractmethod
    def replace_prior(self, P: np.ndarray) -> None:
        """Use ``P`` (3n, 3n) as the prior from now on (after a re-acquisition)."""

    @abc.abstractmethod
    def prior(self) -> np.ndarray:
        """The a-priori covariance used for this correction, (3n, 3n)."""

    @abc.abstractmethod
    def posterior(self, K: np.ndarray | None, index: np.ndarray, complete: bool) -> None:
        """After the correction with gain K (3n, m) on the state components ``index`` (m,).

        K is None when nothing was accepted; ``complete`` is False when some sample was
        missing or rejected.
        """
