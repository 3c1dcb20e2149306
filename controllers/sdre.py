"""SDRE control, equations (8)–(13), and the per-tick Riccati gain it needs.

The SDC pair is equation (7): A(x) = [[0, I], [0, −M⁻¹C]], B(x) = [[0], [M⁻¹]].
"""

from __future__ import annotations

import numpy as np

from controllers.base import Controller, ReferenceSample
from controllers.compensation import ModelCompensation
from controllers.ilc import IterativeLearning
from controllers.riccati import solve_care
from controllers.sliding_mode import SlidingMode
from rbc.contact import PlaneContact
from rbc.exceptions import ParameterError, RiccatiError
from rbc.model import DynamicsTerms, RobotModel


def _spd(name: str, value, size: int) -> np.ndarray:
    """A symmetric positive definite weight from a scalar, a diagonal or a matrix."""
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.ndim == 1:
        if arr.shape != (size,):
            raise ParameterError(f"{name} diagonal must have {size} entries, got {arr.shape[0]}")
        arr = np.diag(arr)
    if arr.shape != (size, size) or not np.allclose(arr, arr.T):
        raise ParameterError(f"{name} must be a symmetric {size}x{size} matrix")
    if not np.all(np.isfinite(arr)) or np.linalg.eigvalsh(arr).min() <= 0.0:
        raise ParameterError(f"{name} must be positive definite")
    return arr


class RiccatiGain:
    """K(x) of equation (10), solved at every tick, warm-started from the last tick.

    Args:
        n: Number of joints (the state has 2n entries).
        Q: State weight, shape (2n, 2n), or its diagonal (2n,).
        R: Input weight, shape (n, n), or its diagonal (n,), or a scalar.

    Attributes:
        recoveries: Solves where the first-choice method failed and a fallback (or the
            last good gain) was used, since :meth:`reset`.
        solves: Number of solves since :meth:`reset`.
        max_residual: Largest relative CARE residual accepted since :meth:`reset`.
    """

    def __init__(self, n: int, Q, R) -> None:
        self.n = n
        self.Q = _spd("Q", Q, 2 * n)
        self.R = _spd("R", R, n)
        self.R_inv = np.linalg.inv(self.R)
        self._A = np.zeros((2 * n, 2 * n))
        self._A[:n, n:] = np.eye(n)
        self._B = np.zeros((2 * n, n))
        self.reset()

    def reset(self) -> None:
        """Forget the warm start and the counters."""
        self.X: np.ndarray | None = None
        self.recoveries = 0
        self.solves = 0
        self.max_residual = 0.0

    def sdc_pair(self, M_inv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A, B of equation (7) from M⁻¹ (n, n) and C (n, n); reuses two buffers."""
        n = self.n
        self._A[n:, n:] = -M_inv @ C
        self._B[n:, :] = M_inv
        return self._A, self._B

    def solve(self, M_inv: np.ndarray, C: np.ndarray) -> np.ndarray:
        """K(x), the stabilising CARE solution at the state, shape (2n, 2n)."""
        A, B = self.sdc_pair(M_inv, C)
        self.solves += 1
        try:
            sol = solve_care(A, B, self.Q, self.R, X0=self.X)
        except RiccatiError:
            if self.X is None:
                raise
            self.recoveries += 1  # hold the last good gain
            return self.X
        if sol.recovered:
            self.recoveries += 1
        self.max_residual = max(self.max_residual, sol.residual)
        self.X = sol.X
        return sol.X


class _RiccatiController(Controller):
    """Shared structure of the SDRE-family laws: gain, SMC, ILC, compensation."""

    def __init__(
        self,
        robot: RobotModel,
        Q,
        R,
        *,
        contact: PlaneContact | None = None,
        sliding_mode: SlidingMode | None = None,
        learning: IterativeLearning | None = None,
        effort_limit: np.ndarray | None = None,
    ) -> None:
        super().__init__(robot, effort_limit)
        self.gain = RiccatiGain(robot.n, Q, R)
        self.compensation = ModelCompensation(contact)
        self.sliding_mode = sliding_mode
        self.learning = learning

    def reset(self) -> None:
        """Forget the warm start and the counters (the learned H is kept)."""
        super().reset()
        self.gain.reset()

    @property
    def recoveries(self) -> int:
        """Riccati solves that needed a fallback since :meth:`reset`."""
        return self.gain.recoveries

    def end_trial(self, trial: int) -> None:
        """Apply the ILC training rule (27) after a whole trial."""
        if self.learning is not None:
            self.learning.update()

    def feedback(
        self, e: np.ndarray, e_dot: np.ndarray, M_inv: np.ndarray, K: np.ndarray
    ) -> np.ndarray:
        """The optimal feedback part from the Riccati solution K, shape (n,)."""
        raise NotImplementedError

    def parts(self, t, q, v, ref: ReferenceSample, terms: DynamicsTerms):
        """Feedback from K(x), sliding mode, learned H(t) and u_add."""
        e = q - ref.r
        e_dot = v - ref.rd
        M_inv = np.linalg.inv(terms.M)
        K = self.gain.solve(M_inv, terms.C)
        feedback = self.feedback(e, e_dot, M_inv, K)
        robust = self._zero if self.sliding_mode is None else self.sliding_mode.term(e, e_dot)
        learning = self._zero if self.learning is None else self.learning.feedforward(t)
        return feedback, robust, learning, self.compensation(q, terms)


class Sdre(_RiccatiController):
    """SDRE tracking control, equations (9) and (13): u = −R⁻¹BᵀK[e; ė] + u_add.

    Args:
        robot: The controller's model.
        Q: State weight (2n, 2n) or its diagonal; Table 2 for the leg.
        R: Input weight (n, n), diagonal or scalar.
        contact: The modelled contact for T_e in u_add, or ``None``.
        sliding_mode: Optional robust term added to the command.
        learning: Optional ILC feedforward H(t).
        effort_limit: Saturation limits (n,); default the URDF's.
    """

    def feedback(self, e, e_dot, M_inv, K):
        """−R⁻¹ M⁻¹ (K12ᵀ e + K22 ė), i.e. −R⁻¹BᵀK[e; ė]."""
        n = self.robot.n
        return -self.gain.R_inv @ (M_inv @ (K[n:, :n] @ e + K[n:, n:] @ e_dot))
