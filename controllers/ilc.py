"""Iterative learning control, equations (23)–(27).

The learned feedforward H^i(t) lives on a fixed time grid over one trial and is
interpolated linearly in between. After every whole trial the training rule (27)

    H^i = H^{i−1} − α (H^{i−1} − D_d),   0 < α < 1,

moves it toward the desired dynamics D_d(t) = M(r) r̈ + C(r, ṙ) ṙ of equation
(24), computed by RNEA on the reference with gravity excluded. Since D_d depends
on the reference only, H^i − D_d = (1 − α)^i (H^0 − D_d): the rule converges
geometrically to the reference's inverse dynamics without gravity, whatever the
tracking errors of the trials were.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from rbc.exceptions import ParameterError, StateShapeError
from rbc.jit import F8, IN_MATRIX, VECTOR, jit
from rbc.model import RobotModel


@jit(VECTOR(IN_MATRIX, numba.intp, F8))
def interpolate_row(H, k, w):  # pragma: no cover - compiled
    """(1 − w) H[k] + w H[k + 1], a new (n,) array: numpy's elementwise operations, in one call."""
    n = H.shape[1]
    out = np.empty(n)
    a = 1.0 - w
    for j in range(n):
        out[j] = a * H[k, j] + w * H[k + 1, j]
    return out


def desired_dynamics(
    robot: RobotModel, r: np.ndarray, rd: np.ndarray, rdd: np.ndarray
) -> np.ndarray:
    """D_d = M(r) r̈ + C(r, ṙ) ṙ at every sample, by RNEA without gravity.

    Args:
        robot: The controller's model.
        r: Reference positions, shape (N, n) [m or rad].
        rd: Reference velocities, shape (N, n).
        rdd: Reference accelerations, shape (N, n).

    Returns:
        Shape (N, n) [N or N m].
    """
    return np.array(
        [robot.rnea(q, v, a, gravity=False) for q, v, a in zip(r, rd, rdd, strict=True)]
    )


class IterativeLearning:
    """The learned feedforward H(t) of the final law (26) and its training rule (27).

    A :class:`~controllers.base.LearningLaw`: the feedforward depends on the time in the
    trial only, and the rule runs at :meth:`end_trial`. With ``batch=B`` it holds one H
    per member of a batch of B runs (``controllers.batch``), all trained by the same rule.

    Args:
        times: Grid over one trial [s], shape (N,), strictly increasing.
        desired: D_d on that grid, shape (N, n) (see :func:`desired_dynamics`).
        alpha: Learning rate α, 0 < α < 1 (Table 2: 0.7).
        batch: Number of members B of a batch, or None for a single run.

    Attributes:
        H: Current feedforward on the grid, shape (N, n) — (B, N, n) with ``batch`` —;
            starts at zero.
        iteration: Number of training updates applied.
    """

    def __init__(
        self, times: np.ndarray, desired: np.ndarray, alpha: float = 0.7, batch: int | None = None
    ) -> None:
        times = np.asarray(times, dtype=float)
        desired = np.asarray(desired, dtype=float)
        if not 0.0 < alpha < 1.0:
            raise ParameterError(f"ILC learning rate alpha must be in (0, 1), got {alpha}")
        if times.ndim != 1 or times.size < 2 or np.any(np.diff(times) <= 0):
            raise ParameterError("ILC time grid must be strictly increasing with >= 2 samples")
        if desired.ndim != 2 or desired.shape[0] != times.size:
            raise StateShapeError("ILC desired dynamics", (times.size, -1), desired.shape)
        self.times = times
        self.desired = desired
        if batch is not None and (int(batch) != batch or batch < 1):
            raise ParameterError(f"ILC batch size must be a whole number >= 1, got {batch!r}")
        self.alpha = float(alpha)
        self.batch = None if batch is None else int(batch)
        self.reset()
        self._t0 = float(times[0])
        self._dt = float(times[1] - times[0])
        self._uniform = bool(np.allclose(np.diff(times), self._dt, rtol=1e-9, atol=0.0))

    @classmethod
    def from_reference(
        cls,
        robot: RobotModel,
        reference,
        duration: float,
        dt: float = 1e-3,
        alpha: float = 0.7,
        batch: int | None = None,
    ) -> IterativeLearning:
        """Grid a reference over [0, duration] and compute D_d on it.

        Args:
            robot: The controller's model.
            reference: A trajectory with ``evaluate(t) -> (r, rd, rdd)``, arrays (N, n).
            duration: Trial length [s].
            dt: Grid spacing [s].
            alpha: Learning rate α.
            batch: Number of members of a batch, or None.
        """
        times = np.linspace(0.0, duration, round(duration / dt) + 1)
        r, rd, rdd = reference.evaluate(times)
        return cls(times, desired_dynamics(robot, r, rd, rdd), alpha, batch)

    def grid_point(self, t: float) -> tuple[int, float]:
        """Where ``t`` [s] falls on the grid: the row k at or before it and the weight w.

        H(t) = (1 − w) H[k] + w H[k + 1] for 0 ≤ k < N − 1; row 0 for k < 0 and the last
        row for k ≥ N − 1 (held beyond the grid's ends; w is then unused).
        """
        if self._uniform:
            x = (t - self._t0) / self._dt
            k = math.floor(x)
            return k, x - k
        times = self.times
        k = int(np.searchsorted(times, t, side="right")) - 1
        if k < 0 or k >= times.size - 1:
            return k, 0.0
        return k, (t - times[k]) / (times[k + 1] - times[k])

    def feedforward(self, t: float, q=None, v=None, ref=None) -> np.ndarray:
        """H(t), linearly interpolated on the grid (held beyond its ends), shape (n,) or (B, n).

        Only the time in the trial matters (rule (27) is indexed by t); q, v and ref
        are accepted for the :class:`~controllers.base.LearningLaw` signature.
        """
        H = self.H
        k, w = self.grid_point(t)
        if self.batch is not None:
            H = H.swapaxes(0, 1)  # (N, B, n): the grid first, as for a single run
        if k < 0:
            return H[0].copy()
        if k >= self.times.size - 1:
            return H[-1].copy()
        if H.ndim == 2:
            return interpolate_row(H, k, w)
        return (1.0 - w) * H[k] + w * H[k + 1]

    def observe(self, t, q, v, ref, out) -> None:
        """Nothing: rule (27) does not use the trial's errors (see the module docstring)."""

    def end_trial(self) -> None:
        """Training rule (27): H ← H − α (H − D_d), after a whole trial."""
        self.H = self.H - self.alpha * (self.H - self.desired)
        self.iteration += 1

    def reset(self) -> None:
        """Forget what was learned: H = 0."""
        shape = self.desired.shape if self.batch is None else (self.batch, *self.desired.shape)
        self.H = np.zeros(shape)
        self.iteration = 0
