"""State-dependent Riccati equation (SDRE) filter, the estimator of the paper's line of work.

What is public of it: Bavarsad, Fakharian & Menhaj (J. Cent. South Univ. 28, 2021,
"Nonlinear observer-based optimal control of an active transfemoral prosthesis"; and
Proc. IMechE I 235(3), 2021) design a joint controller/observer with the SDRE approach for
the same robot/prosthesis model and compare it with an EKF; Bavarsad & August (NOLCOS
2025) join such an estimator to the ILC PD-SDRE law. Only the abstracts are available
here, so this is the standard SDRE filter (the dual of SDRE control; Mracek, Cloutier &
D'Souza 1996), written for our model and device:

* The state z = (q, q̇, d) is predicted with the full nonlinear model (as the EKF does:
  the model's forward dynamics, contact, friction, the actuator's lag;
  :class:`estimators.model.PredictionModel`).
* The gain comes from the state-dependent coefficient (SDC) form of equation (7) of the
  paper, ż = A(z) z + …, with A = [[0, I, 0], [0, −M⁻¹C, M⁻¹], [0, 0, 0]] (M, C from
  CRBA and ``computeCoriolisMatrix`` at the estimate; G, the contact and friction are
  state-dependent inputs, not in A): the *algebraic* filter Riccati equation of the
  discrete pair Φ = I + A T, H = [I 0 0] (positions; also velocities with a velocity
  sensor), P = Φ P Φᵀ − Φ P Hᵀ (H P Hᵀ + R)⁻¹ H P Φᵀ + Q, solved on the problem scaled by
  diag(√R_q, √R_q / T, σ_d), and K = P Hᵀ (H P Hᵀ + R)⁻¹. Q and R follow the rules of
  :mod:`estimators.model`.
* The equation is solved by the compiled structure-preserving doubling,
  :func:`estimators.riccati.filter_prior_into` (the whole solve in one call, ≈ 80 µs for 9
  states on the leg, where scipy's ``solve_discrete_are`` takes ≈ 1.2 ms — more than a
  tick of a 1 kHz loop; the two agree to rounding, ~1e-14 relative), and by scipy's solver
  only if the doubling has not converged (counted in :attr:`SdreFilter.fallbacks`).
* Unlike the EKF the covariance is not propagated: P is the steady-state solution at the
  current estimate, re-solved every ``gain_hold`` ticks (default 10 ms) and held between,
  as the controller's Riccati gain is. Only while samples are missing or rejected is P
  propagated (see :meth:`SdreFilter.predict`).
"""

from __future__ import annotations

import numpy as np
from scipy.linalg import solve_discrete_are

from estimators import kernels
from estimators.kalman import ModelFilter
from estimators.model import process_noise
from estimators.riccati import filter_prior_into
from rbc.exceptions import ChoiceError, ParameterError
from rbc.sdc import sdc_from_terms

#: ``SdreFilter(solver=...)``: the compiled doubling (default) or scipy's Schur solver.
SOLVERS = ("doubling", "scipy")


def _at(ready: tuple, q: np.ndarray, v: np.ndarray) -> bool:
    """Whether a prepared (q, v, P) was solved at exactly the state (q, v)."""
    return np.array_equal(ready[0], q) and np.array_equal(ready[1], v)


class SdreFilter(ModelFilter):
    """SDRE filter of the module docstring.

    Args:
        *args: As :class:`estimators.kalman.ModelFilter`.
        gain_hold: Ticks between Riccati solves (≥ 1).
        solver: One of :data:`SOLVERS`: ``"doubling"``, or ``"scipy"`` for scipy's
            ``solve_discrete_are`` on every solve (the reference the doubling is measured
            against: the same P to rounding, ≈ 15× the time).
        **kwargs: As :class:`estimators.kalman.ModelFilter`.

    Attributes:
        solves: Riccati solves since :meth:`reset`.
        on_path: Of them, those solved inside a correction, not ahead by :meth:`prepare`.
        fallbacks: Solves since :meth:`reset` for which the doubling did not converge and
            scipy's ``solve_discrete_are`` solved instead.
    """

    name = "sdre"

    def __init__(self, *args, gain_hold: int = 10, solver: str = "doubling", **kwargs) -> None:
        if int(gain_hold) != gain_hold or gain_hold < 1:
            raise ParameterError(f"gain_hold must be a whole number >= 1, got {gain_hold}")
        if solver not in SOLVERS:
            raise ChoiceError("SDRE filter solver", solver, SOLVERS)
        self.gain_hold = int(gain_hold)
        self.solver = solver
        super().__init__(*args, **kwargs)

    def reset_gain(self) -> None:
        """Solve at the next correction."""
        self.P_ss: np.ndarray | None = None
        self.P_open: np.ndarray | None = None
        self.since = 0
        self.solves = 0
        self.fallbacks = 0
        self.on_path = 0
        self.ready: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None  # see prepare()

    def predict(self, u: np.ndarray) -> None:
        """Advance z by one tick under command u (n,); the gain ages by one tick.

        While samples are missing or rejected the algebraic P no longer describes the error
        (it assumes a measurement every tick), so P is propagated with the same SDC pair,
        P ← Φ P Φᵀ + Q, until a complete sample is accepted again; without this a rejected
        encoder would stay locked out once the prediction had drifted past the gate.
        """
        if self.P_open is not None:
            A, M_inv = self.sdc_matrix()
            Phi = np.eye(3 * self.n) + A * self.T
            Q = process_noise(M_inv, self.T, self.white, self.bias, self.uncertainty.bias_time)
            P = Phi @ self.P_open @ Phi.T + Q
            self.P_open = 0.5 * (P + P.T)
        self.advance_state(u)
        self.since += 1

    def prior(self) -> np.ndarray:
        """The SDRE solution at the estimate, or the propagated P while samples are missing.

        The algebraic solution is re-solved every ``gain_hold`` ticks.
        """
        if self.P_open is not None:
            return self.P_open
        if self.P_ss is None or self.since >= self.gain_hold:
            n, ready = self.n, self.ready
            self.ready = None
            if ready is not None and _at(ready, self.z[:n], self.z[n : 2 * n]):
                self.P_ss = ready[2]  # solved after the last write, at this very state
            else:
                self.P_ss = self.solve()
                self.on_path += 1
            self.since = 0
            self.solves += 1
        return self.P_ss

    def prepare(self, u_next: np.ndarray | None = None) -> None:
        """Solve the next correction's Riccati equation now, off the deadline's path.

        The real-time loop calls this after each tick's write
        (:meth:`realtime.stages.LoopTick.prepare`). When the next correction is due to
        re-solve, the state it will solve at is already known: the tick after z under the
        first pending command, which the estimate of this tick computed
        (:meth:`estimators.kalman.ModelFilter.lookahead`) and the next prediction reuses,
        array for array. P is solved there now and used by :meth:`prior` if the correction
        does come at that state (the next sample one tick on, none missing), so the numbers
        are those of a filter that solves in the tick, bit for bit; otherwise :meth:`prior`
        solves as before (counted in :attr:`on_path`). ``u_next``, the command just written,
        is not needed (the SDRE filter carries exactly: :meth:`carried`).
        """
        due = self.P_ss is None or self.since + 1 >= self.gain_hold
        ahead, pending = self.ahead, self.pending
        if not due or self.P_open is not None or ahead is None or not pending:
            return
        if pending[0] is not ahead[0] or self.ready is not None:
            return
        step = ahead[1]
        self.ready = (step.q.copy(), step.v.copy(), self.solve_at(step.q, step.v))

    def open_gap(self) -> None:
        """No sample for a tick or more: propagate P over the gap from the algebraic prior.

        The algebraic P assumes a sample every tick; over ticks without one the error
        grows, and the sample after the gap is gated and weighed on the grown P
        (:meth:`predict`), until a complete sample is accepted again.
        """
        if self.P_open is None:
            self.P_open = self.prior().copy()

    def replace_prior(self, P: np.ndarray) -> None:
        """Carry P on by propagation until a complete sample is accepted."""
        self.P_open = P

    def posterior(self, K: np.ndarray | None, index: np.ndarray, complete: bool) -> None:
        """Back to the algebraic P after a complete sample; else carry (I − K H) P on."""
        if complete:
            self.P_open = None
            return
        P = (self.prior() if self.P_open is None else self.P_open).copy()
        if K is not None:
            kernels.subtract_gain_into(P, K, index)
        self.P_open = P

    def sdc_matrix(
        self, q: np.ndarray | None = None, v: np.ndarray | None = None
    ) -> tuple[np.ndarray, np.ndarray]:
        """A(z) of the SDC form at the estimate (or at (q, v)), (3n, 3n), and M⁻¹ (n, n).

        A = [[A₇, B₇], [0, 0]] with (A₇, B₇) equation (7)'s pair (:func:`rbc.sdc.sdc_from_terms`):
        d enters as the actuators do.
        """
        n = self.n
        if q is None:
            q, v = self.z[:n], self.z[n : 2 * n]
        terms = self.robot.terms(q, v)
        A7, B7 = sdc_from_terms(terms.M, terms.C)
        A = np.zeros((3 * n, 3 * n))
        A[: 2 * n, : 2 * n] = A7
        A[: 2 * n, 2 * n :] = B7
        return A, B7[n:]

    def solve(self) -> np.ndarray:
        """The a-priori P of the filter DARE at the estimate, (3n, 3n).

        :func:`estimators.riccati.filter_prior_into` in one compiled call; with
        ``solver="scipy"`` (or should the doubling not converge) scipy's
        ``solve_discrete_are`` on the same scaled problem (:meth:`scipy_solve`).
        """
        n = self.n
        return self.solve_at(self.z[:n], self.z[n : 2 * n])

    def solve_at(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """:meth:`solve` at the state (q, v), each (n,) (P depends on z through them only)."""
        n = self.n
        if self.solver == "doubling":
            terms = self.robot.terms(q, v)
            P = np.empty((3 * n, 3 * n))
            scale, gain = self.scaling()
            if (
                filter_prior_into(
                    P, terms.M, terms.C, self.T, self.white, self.bias_var, scale, gain
                )
                >= 0
            ):
                return P
            self.fallbacks += 1
        return self.scipy_solve(q, v)

    def scaling(self) -> tuple[np.ndarray, np.ndarray]:
        """The scaled problem's D = (√R_q, √R_q / T, σ_d), (3n,), and diag(D Hᵀ R⁻¹ H D)."""
        n, T = self.n, self.T
        sq = np.sqrt(self.R_q)
        D = np.concatenate([sq, sq / T, self.bias])
        gain = np.zeros(3 * n)
        gain[:n] = D[:n] ** 2 / self.R_q
        if self.device.velocity_sensor:
            gain[n : 2 * n] = D[n : 2 * n] ** 2 / self.R_v
        return D, gain

    def scipy_solve(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """P at (q, v) by scipy's ``solve_discrete_are`` on the scaled problem, (3n, 3n)."""
        n, T = self.n, self.T
        A, M_inv = self.sdc_matrix(q, v)
        Phi = np.eye(3 * n) + A * T
        Q = process_noise(M_inv, T, self.white, self.bias, self.uncertainty.bias_time)
        D, gain = self.scaling()
        measured = np.nonzero(gain)[0]
        Phi_s = Phi * (D[None, :] / D[:, None])  # D⁻¹ Φ D
        H_s = np.zeros((measured.size, 3 * n))
        H_s[np.arange(measured.size), measured] = np.sqrt(gain[measured])
        Q_s = Q / np.outer(D, D)
        P_s = solve_discrete_are(Phi_s.T, H_s.T, Q_s, np.eye(measured.size))
        P = P_s * np.outer(D, D)
        return 0.5 * (P + P.T)
