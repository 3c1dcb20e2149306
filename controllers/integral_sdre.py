"""Integral State Control + SDRE + SMC (after Bavarsad et al., 2020).

The tracking error is augmented with its integral, z = [σ; e; ė] with σ = ∫ e dt
(shape (3n,)), and the SDC pair of equation (7) is extended accordingly:

    ż = A_I(x) z + B_I(x) u,   A_I = [[0, I, 0], [0, 0, I], [0, 0, −M⁻¹C]],
    B_I = [[0], [0], [M⁻¹]].

At every tick the CARE of (A_I, B_I, Q_I, R) with Q_I = blockdiag(Q_σ, Q) is solved
(warm-started Newton–Kleinman by :func:`controllers.riccati.solve_care`) and

    u = −R⁻¹ B_Iᵀ K_I z − K_d sat(Φ⁻¹ s) + u_add,   u_add = G + R + T_e.

The integral σ is a controller state: a command at time t uses σ advanced from the last
accepted tick by the elapsed time (rectangle rule, the error at t), and ``update`` keeps
it; a command at a time not later than the last accepted tick does not advance it.
"""

from __future__ import annotations

import numpy as np

from controllers.base import Controller, ReferenceSample, same_point
from controllers.compensation import ModelCompensation
from controllers.riccati import solve_care
from controllers.sdre import GainSolve
from controllers.sliding_mode import SlidingMode
from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError, RiccatiError
from rbc.model import DynamicsTerms, RobotModel
from rbc.sdc import sdc_pair
from rbc.validation import spd_matrix


class AugmentedRiccatiGain:
    """K_I(x) of the integral-augmented SDC pair, warm-started from the last tick.

    Args:
        n: Number of joints (the augmented state has 3n entries).
        Q: Augmented state weight, shape (3n, 3n), or its diagonal (3n,): the
            integral's weight first, then the (e, ė) weight.
        R: Input weight, shape (n, n), its diagonal, or a scalar.

    Attributes:
        recoveries: Solves where the first-choice method failed, since :meth:`reset`.
        solves: Number of solves since :meth:`reset`.
    """

    def __init__(self, n: int, Q, R) -> None:
        self.n = n
        self.Q = spd_matrix("Q (augmented)", Q, 3 * n)
        self.R = spd_matrix("R", R, n)
        self.R_inv = np.linalg.inv(self.R)
        self._A = np.zeros((3 * n, 3 * n))
        self._A[:n, n : 2 * n] = np.eye(n)
        self._B = np.zeros((3 * n, n))
        self._A[n : 2 * n, 2 * n :] = np.eye(n)  # with the (e, ė) block: equation (7)'s A
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the counters."""
        self.X: np.ndarray | None = None
        self.recoveries = 0
        self.solves = 0

    def sdc_pair(self, M_inv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A_I (3n, 3n) and B_I (3n, n) from M⁻¹ and C, each (n, n); reuses buffers.

        The (e, ė) rows and columns are equation (7)'s pair (:func:`rbc.sdc.sdc_pair`).
        """
        n = self.n
        sdc_pair(M_inv, C, out=(self._A[n:, n:], self._B[n:]))
        return self._A, self._B

    def compute(self, M_inv: np.ndarray, C: np.ndarray) -> GainSolve:
        """K_I at the state, shape (3n, 3n), warm from the last accepted solution; pure."""
        A, B = self.sdc_pair(M_inv, C)
        try:
            sol = solve_care(A, B, self.Q, self.R, X0=self.X)
        except RiccatiError:
            if self.X is None:
                raise
            return GainSolve(self.X, 0.0, True, 0, False)  # hold the last good gain
        return GainSolve(sol.X, sol.residual, sol.recovered, sol.iterations, True)

    def accept(self, result: GainSolve) -> np.ndarray:
        """Take a :meth:`compute` result: the next warm start and the counters."""
        self.solves += 1
        self.recoveries += int(result.recovered)
        self.X = result.X
        return result.X


class IntegralSdre(Controller):
    """SDRE on [∫e; e; ė] plus sliding mode and u_add.

    Args:
        robot: The controller's model.
        Q_integral: Weight of σ = ∫e dt, diagonal (n,) or scalar [cost/(m² s² or rad² s²)].
        Q: Weight of (e, ė), (2n, 2n) or its diagonal; Table 2 for the leg.
        R: Input weight (n, n), diagonal or scalar.
        contact: The modelled contact for T_e in u_add, or ``None``.
        sliding_mode: Optional robust term −K_d sat(Φ⁻¹ s).
        integral_limit: Anti-windup bound on |σ_i| [m s or rad s], scalar or (n,);
            ``None`` for none.
        effort_limit: Saturation limits (n,); default the URDF's.
    """

    def __init__(
        self,
        robot: RobotModel,
        Q_integral,
        Q,
        R,
        *,
        contact: PlaneContact | None = None,
        sliding_mode: SlidingMode | None = None,
        integral_limit=None,
        effort_limit: np.ndarray | None = None,
    ) -> None:
        super().__init__(robot, effort_limit)
        n = robot.n
        q_int = np.broadcast_to(np.asarray(Q_integral, dtype=float), (n,))
        Q = spd_matrix("Q", Q, 2 * n)
        Q_aug = np.zeros((3 * n, 3 * n))
        Q_aug[:n, :n] = np.diag(q_int)
        Q_aug[n:, n:] = Q
        self.gain = AugmentedRiccatiGain(n, Q_aug, R)
        if integral_limit is None:
            self.integral_limit = np.full(n, np.inf)
        else:
            self.integral_limit = np.broadcast_to(
                np.asarray(integral_limit, dtype=float), (n,)
            ).copy()
            if np.any(~(self.integral_limit > 0)):
                raise ParameterError(
                    f"integral_limit must be > 0, got {self.integral_limit.tolist()}"
                )
        self.sliding_mode = sliding_mode
        self.compensation = ModelCompensation(contact)
        self.reset()

    def reset(self) -> None:
        """Zero the integral and forget the warm start."""
        super().reset()
        self.gain.reset()
        self.sigma = np.zeros(self.robot.n)  # ∫ e dt [m s or rad s]
        self._t_last: float | None = None
        self._memo: tuple | None = None  # (q, v, σ, K) of the last command

    @property
    def recoveries(self) -> int:
        """Riccati solves that needed a fallback since :meth:`reset`."""
        return self.gain.recoveries

    def integral(self, t: float, e: np.ndarray) -> np.ndarray:
        """σ at ``t``: the accepted σ advanced by (t − t_last) e, anti-windup clipped; pure."""
        if self._t_last is not None and t > self._t_last:
            return np.clip(
                self.sigma + (t - self._t_last) * e, -self.integral_limit, self.integral_limit
            )
        return self.sigma

    def parts(self, t, q, v, ref: ReferenceSample, terms: DynamicsTerms):
        """Feedback −R⁻¹B_IᵀK_I z, sliding mode and u_add, each shape (n,); pure."""
        n = self.robot.n
        e, e_dot = q - ref.r, v - ref.rd
        sigma = self.integral(t, e)
        M_inv = np.linalg.inv(terms.M)
        result = self.gain.compute(M_inv, terms.C)
        self._memo = (q, v, sigma, result)
        z = np.concatenate([sigma, e, e_dot])
        feedback = -self.gain.R_inv @ (M_inv @ (result.X[2 * n :, :] @ z))
        robust = self._zero if self.sliding_mode is None else self.sliding_mode.term(e, e_dot)
        return feedback, robust, self._zero, self.compensation(q, terms)

    def update(self, t, q, v, ref: ReferenceSample, out) -> None:
        """Accept the tick: σ advances, the Riccati solution becomes the warm start."""
        memo = self._memo
        if memo is None or not (same_point(memo[0], q) and same_point(memo[1], v)):
            self.parts(t, q, v, ref, self.model_terms(q, v))
            memo = self._memo
        self.sigma = memo[2]
        if self._t_last is None or t > self._t_last:
            self._t_last = t
        self.gain.accept(memo[3])
        self._memo = None
