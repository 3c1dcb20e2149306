"""The pace-aware stride memory: a base and a pace component per phase bin.

A stride walked at its own constant pace p_k = T / T_k (T the nominal stride, T_k this
stride's length) is the same cycle in phase, but the forces it needs are not: the
inertial and Coriolis torques scale with p_k² (r̈ and ṙ ṙ do), gravity and other static
parts do not. A memory indexed by phase alone holds one feedforward for every pace; over
strides of different pace it learns their average and leaves the rest as error.

:class:`PacedMemory` holds two signals on the phase grid, the base A(φ) and the pace
component B(φ), and plays a stride of pace deviation

    d_k = (T / T_k)² − 1    (:func:`pace_deviation`; 0 for a nominal stride)

as H_k(φ) = A(φ) + d_k B(φ) — exact for a correction c₀(φ) + p² c₂(φ) (the model error
of M r̈ + C ṙ ṙ + g), and to O(d²) for one linear in p (viscous friction).

**Learning.** After stride k any stride rule (:mod:`controllers.error_ilc.rules`) gives
the next feedforward for the *played* H_k, H⁺ = rule(H_k); its step Δ = H⁺ − H_k is shared
between the components by the normalised (projected) rule

    A ← A + Δ / (1 + (d_k/δ)²),    B ← B + (d_k/δ²) Δ / (1 + (d_k/δ)²),

δ the pace scale (:attr:`PacedMemory.scale`). Then A + d_k B = H⁺ exactly: the stride
just walked sees the stride rule itself, so its learning error contracts by the rule's own
factor E(ω) (ρ of :mod:`controllers.error_ilc.design`), and the update moves (A, B) only
along φ_k = (1, d_k) in the metric ‖(A, B)‖² = ‖A‖² + δ²‖B‖² (the P = diag(1, δ⁻²) of a
normalised LMS step). If the correction the strides need is A* + d B*, the error
(A − A*, B − B*) does not grow in that metric at any stride and shrinks by ρ along the
played direction; two strides of different pace span both directions, so it converges
over strides whose paces differ. With d_k = 0 (every stride nominal) B never moves and
the memory is the phase-only one, update for update.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.error_ilc.memory import PhaseMemory
from rbc.exceptions import ParameterError, StateShapeError


def pace_deviation(period: float, duration: float) -> float:
    """The pace deviation d = (T / T_k)² − 1 of a stride of ``duration`` T_k; T = ``period`` [s]."""
    return (float(period) / float(duration)) ** 2 - 1.0


def pace_scale(period: float, durations) -> float | None:
    """The pace scale δ of a sequence of strides: the RMS of their d (None when all are 0).

    Args:
        period: Nominal stride T [s].
        durations: Stride lengths T_k [s], shape (K,).
    """
    d = np.array([pace_deviation(period, x) for x in np.asarray(durations, dtype=float)])
    scale = float(np.sqrt(np.mean(d**2))) if d.size else 0.0
    return scale if scale > 0.0 else None


class PacedMemory:
    """A base and a pace component on the periodic phase grid: H(φ, d) = A(φ) + d B(φ).

    Args:
        bins: Grid size N (phases i / N), ≥ 4.
        n: Number of joints.
        scale: Pace scale δ > 0 (a typical |d|: the pace component is weighted like the
            base at d = ±δ); None: no pace component (d is taken as 0, B stays 0).

    Attributes:
        base: A, the feedforward at the nominal pace (N, n) [N or N m].
        pace: B, its change per unit of d (N, n) [N or N m].
    """

    def __init__(self, bins: int, n: int, scale: float | None = None) -> None:
        if scale is not None and not (math.isfinite(scale) and scale > 0.0):
            raise ParameterError(f"pace scale must be a finite number > 0, got {scale}")
        self.scale = None if scale is None else float(scale)
        self.base = PhaseMemory(bins, n)
        self.pace = PhaseMemory(bins, n)
        self.bins = self.base.bins

    @property
    def paced(self) -> bool:
        """True when the memory has a pace component."""
        return self.scale is not None

    def at(self, phase: float, d: float) -> np.ndarray:
        """H(φ, d) at ``phase`` for pace deviation ``d``, shape (n,)."""
        if d == 0.0:
            return self.base.at(phase)
        return self.base.at(phase) + d * self.pace.at(phase)

    def played(self, d) -> np.ndarray:
        """H(·, d) over the grid, shape (N, n); ``d`` a number or one per bin, shape (N,)."""
        if np.ndim(d) == 0 and d == 0.0:
            return self.base.values
        return self.base.values + self._column(d) * self.pace.values

    def weights(self, d) -> tuple[np.ndarray, np.ndarray]:
        """The shares (w_A, w_B) = (1, d / δ²) / (1 + (d/δ)²) of a step (w_A + d w_B = 1).

        Shape (N, 1) each, or scalars for a number ``d``.
        """
        d = self._column(d)
        if self.scale is None:
            return np.ones_like(d), np.zeros_like(d)
        norm = 1.0 + (d / self.scale) ** 2
        return 1.0 / norm, d / self.scale**2 / norm

    def learn(self, d, target: np.ndarray) -> None:
        """Move (A, B) so that H(·, d) becomes ``target`` (N, n), by the projected step.

        Args:
            d: The pace deviation each bin was played with: a number, or shape (N,) (the
                bins about a heel strike were played partly at the last stride's pace).
            target: The rule's update of :meth:`played` ``(d)``, shape (N, n).
        """
        if self.scale is None or not np.any(d):
            self.base.values = np.array(target, dtype=float)
            return
        step = np.asarray(target, dtype=float) - self.played(d)
        w_base, w_pace = self.weights(d)
        self.base.values = self.base.values + w_base * step
        self.pace.values = self.pace.values + w_pace * step

    def _column(self, d) -> np.ndarray:
        d = np.asarray(d, dtype=float)
        if d.ndim == 0:
            return d
        if d.shape != (self.bins,):
            raise StateShapeError("pace deviation per bin", (self.bins,), d.shape)
        return d[:, None]

    def state(self) -> tuple[np.ndarray, np.ndarray]:
        """Copies of (A, B)."""
        return self.base.values.copy(), self.pace.values.copy()

    def restore(self, state: tuple[np.ndarray, np.ndarray]) -> None:
        """Set (A, B) to copies of ``state``."""
        self.base.values, self.pace.values = state[0].copy(), state[1].copy()
