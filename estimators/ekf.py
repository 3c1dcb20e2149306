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

    def predict(self, u: np.ndarray) -> None:
        """Advance z and P by one tick under command u (n,)."""
        F = self.advance_state(u).F  # (3n, 3n); computed by the last carried() if it could
        kernels.propagate_into(self.P, F, self.T, self.white, self.bias_var, self.work)

    def replace_prior(self, P: np.ndarray) -> None:
        """The EKF's covariance becomes P (taken over: the filter updates it in place)."""
        self.P = P

    def prior(self) -> np.ndarray:
        """The propagated covariance."""
        return self.P

    def posterior(self, K: np.ndarray | None, index: np.ndarray, complete: bool) -> None:
        """P ← (I − K H) P with H selecting ``index``, symmetrised, in place."""
        if K is not None:
            kernels.subtract_gain_into(self.P, K, index)
