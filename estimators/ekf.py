"""Extended Kalman filter on the rigid-body dynamics, predicting across the device's delay.

Prediction (one tick T): the state z = (q, q̇, d) is integrated with the model of
:class:`estimators.model.PredictionModel` (the model's forward dynamics, the plane contact,
friction, the known applied command through the actuator's lag); the covariance with the
linearisation F = ∂ż/∂z at the start of the tick (the model's forward-dynamics
derivatives plus the contact stiffness; by default one semi-implicit Euler step whose
acceleration is the derivative call's), Φ = I + F T + (F T)² / 2, P ← Φ P Φᵀ + Q (Q by the rules of
:mod:`estimators.model`). Correction: the standard Kalman update on the accepted
components, P ← (I − K H) P, symmetrised. See :mod:`estimators.kalman` for the timeline,
the delay and the gating. The covariance algebra is compiled (:mod:`estimators.kernels`).
"""

from __future__ import annotations

import numpy as np

from estimators import kernels
from estimators.kalman import ModelFilter


class RigidBodyEkf(ModelFilter):
    """EKF of the module docstring; arguments as :class:`estimators.kalman.ModelFilter`."""

    name = "ekf"
    linearise = True
    predicts_ahead = True
    carries_linearised = True

    def reset_gain(self) -> None:
        """Forget the prepared posterior (:meth:`prepare_gain`)."""
        self.ready: tuple[np.ndarray, np.ndarray] | None = None  # (K, P after it)

    def predict(self, u: np.ndarray) -> None:
        """Advance z and P by one tick under command u (n,)."""
        F = self.advance_state(u).F  # (3n, 3n); computed by the last carried() if it could
        self.ready = None
        kernels.propagate_into(self.P, F, self.T, self.white, self.bias_var, self.work)

    def prepare_gain(self) -> np.ndarray | None:
        """K (3n, n) of a correction of every position, and the posterior P it gives.

        :func:`estimators.kernels.position_gain` on the prior P, then (I − K H) P
        symmetrised into a copy (:func:`estimators.kernels.subtract_gain_into`): the
        numbers the correction computes, before its sample; :meth:`posterior` takes the
        copy when the correction uses this very K. None when P[:n, :] is not finite or S
        singular (the correction then decides, as without it).
        """
        K = np.empty((3 * self.n, self.n))
        try:
            if not kernels.position_gain(self.P, self.R_q, K, self.work_nn):
                return None
        except np.linalg.LinAlgError:
            return None
        P = self.P.copy()
        kernels.subtract_gain_into(P, K, self.joints)
        self.ready = (K, P)
        return K

    def replace_prior(self, P: np.ndarray) -> None:
        """The EKF's covariance becomes P (taken over: the filter updates it in place)."""
        self.ready = None
        self.P = P

    def prior(self) -> np.ndarray:
        """The propagated covariance."""
        return self.P

    def posterior(self, K: np.ndarray | None, index: np.ndarray, complete: bool) -> None:
        """P ← (I − K H) P with H selecting ``index``, symmetrised (in place, or prepared)."""
        ready, self.ready = self.ready, None
        if ready is not None and K is ready[0]:
            self.P = ready[1]  # computed by prepare_gain, the same numbers
            return
        if K is not None:
            kernels.subtract_gain_into(self.P, K, index)
