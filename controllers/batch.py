"""Batched control laws: the commands of B plants at once, over a leading batch axis.

For sweeps the per-tick Python overhead of B serial runs is paid once for the batch. A
batched law is the serial law with its model evaluated for a stack of states: the
dynamics come from an :class:`rbc.batch.BatchDynamics` (e.g.
``robots.prosthesis.batch_leg.BatchLeg``), the Riccati solves from
:func:`controllers.riccati.solve_care_batch`; the gains (17)–(18), the sliding mode, the
ILC rule and the compensation are the serial objects, which broadcast over the leading
axis. :func:`rbc.batch.simulate_batch` steps the plants.
"""

from __future__ import annotations

import numpy as np

from controllers.pd_sdre import PdSdre
from controllers.riccati import solve_care_batch
from controllers.sdre import GainSolve, RiccatiGain
from rbc.batch import BatchDynamics, BatchTerms
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.sdc import sdc_pair

__all__ = ["BatchContact", "BatchPdSdre", "BatchRiccatiGain"]


class BatchRiccatiGain(RiccatiGain):
    """:class:`~controllers.sdre.RiccatiGain` for a batch: K(x) of B states per tick.

    The same warm start (polynomial extrapolation of the last accepted solutions, quartic
    by default, now stacks (B, 2n, 2n)) and the same accept/hold bookkeeping; the solve is
    :func:`~controllers.riccati.solve_care_batch` (vectorised Newton–Kleinman, members
    that do not converge solved one by one). ``recoveries`` counts such member fallbacks
    after the first tick.
    """

    def sdc_pair(self, M_inv: np.ndarray, C: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """A, B of equation (7) for stacks M⁻¹, C of shape (B, n, n): (B, 2n, 2n), (B, 2n, n)."""
        return sdc_pair(M_inv, C)

    def compute(self, M_inv: np.ndarray, C: np.ndarray) -> GainSolve:
        """K(x) for every member, shape (B, 2n, 2n); pure.

        Raises:
            RiccatiError: If a member's fallback finds no stabilising solution.
        """
        A, B = self.sdc_pair(M_inv, C)
        sol = solve_care_batch(A, B, self.Q, self.R, self.predict(), tol=self.care.tol)
        fallbacks = int(np.count_nonzero(sol.fallback)) if self._history else 0
        steps = int(np.sum(sol.iterations)) if self._history else 0
        return GainSolve(sol.X, float(np.max(sol.residual)), fallbacks, steps, True)


class BatchContact:
    """The batched dynamics' contact as the compensation's contact model (T_e = −τ_ext).

    Args:
        dynamics: The controller's batched model.
    """

    def __init__(self, dynamics: BatchDynamics) -> None:
        self.dynamics = dynamics

    def generalized_force(self, q: np.ndarray) -> np.ndarray:
        """τ_ext = Jᵀf of every member, shape (B, n) [N or N m]."""
        return self.dynamics.external(q)


class BatchPdSdre(PdSdre):
    """The final law (26) for B plants at once: :class:`~controllers.pd_sdre.PdSdre` batched.

    Member by member equal to the serial law (same Q, R, gains (17)–(18), SMC, learning
    rule, compensation and saturation); q, q̇ and every part have shape (B, n).

    Args:
        robot: The controller's serial model (joint count, names, effort limits).
        dynamics: The controller's batched model: M, C, G, R and τ_ext for u_add.
        Q: State weight, shape (2n, 2n) or its diagonal (2n,).
        R: Input weight, shape (n, n) or its diagonal (n,).
        **options: As the serial law's (:class:`~controllers.sdre.RiccatiController`):
            ``sliding_mode``, ``learning`` (batched, e.g. ``IterativeLearning(...,
            batch=B)``), ``effort_limit`` and the gain timing ``gain_hold``,
            ``defer_gain``; not ``contact`` (the contact is the batched model's).

    Raises:
        ParameterError: If ``contact`` is given.
    """

    def __init__(self, robot: RobotModel, dynamics: BatchDynamics, Q, R, **options) -> None:
        if "contact" in options:
            raise ParameterError("the batched law takes its contact from dynamics, not contact=")
        super().__init__(robot, Q, R, **options)
        self.dynamics = dynamics
        self.gain = BatchRiccatiGain(robot.n, self.gain.Q, self.gain.R)
        self.compensation.contact = BatchContact(dynamics)

    def model_terms(self, q: np.ndarray, v: np.ndarray) -> BatchTerms:
        """M, C, G, R of every member at q, v (B, n)."""
        return self.dynamics.terms(q, v)

    def inverse(self, M: np.ndarray) -> np.ndarray:
        """M⁻¹ of every member, shape (B, n, n)."""
        return np.linalg.inv(M)
