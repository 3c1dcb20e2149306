"""The stride-indexed memory: signals over one stride by gait phase, and their filters.

A stride is mapped to the phase φ ∈ [0, 1) (heel strike at 0) and sampled on ``bins``
equally spaced phases φ_i = i / bins. Samples recorded at tick times t_j of a stride that
started at t_s and ended at t_e are placed at φ_j = (t_j − t_s) / (t_e − t_s): strides
that last longer or shorter than the nominal period are normalised onto the same grid.
The grid is periodic (φ = 1 is φ = 0 of the next stride), so filters run on the stride as
on one period of a periodic signal.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
from scipy import signal

from rbc.exceptions import ParameterError, StateShapeError


def to_phase_grid(
    times: np.ndarray, samples: np.ndarray, start: float, end: float, bins: int
) -> np.ndarray:
    """Resample one stride's samples onto the periodic phase grid.

    Args:
        times: Tick times of the samples [s], shape (M,), increasing, within [start, end).
        samples: The samples, shape (M, m).
        start: Heel strike that began the stride [s].
        end: Heel strike that ended it [s], > start.
        bins: Grid size N (phases i / N).

    Returns:
        Shape (N, m): linear interpolation in phase, periodic (the first sample closes
        the stride at φ = 1).
    """
    times = np.asarray(times, dtype=float)
    samples = np.asarray(samples, dtype=float)
    if samples.ndim != 2 or samples.shape[0] != times.size or times.size < 2:
        raise StateShapeError("stride samples", (times.size, -1), samples.shape)
    if not end > start:
        raise ParameterError(f"stride must end after it starts, got [{start}, {end}] s")
    phase = (times - start) / (end - start)  # (M,)
    grid = np.arange(bins) / bins
    # periodic in phase: a grid point before the first sample (the strike fell between two
    # ticks) lies between the stride's last sample and its first one, one period on
    return np.column_stack([np.interp(grid, phase, col, period=1.0) for col in samples.T])


@dataclass(frozen=True)
class ZeroPhaseFilter:
    """Zero-phase Butterworth low-pass on a periodic stride signal (``scipy.signal.filtfilt``).

    Run forward and backward, the filter's magnitude is |H(e^{jωΔ})|² and its phase zero.
    The stride is filtered as one period of a periodic signal: three copies side by side,
    the middle one kept, so the ends see their true periodic neighbours.

    Attributes:
        cutoff: −3 dB frequency of the one-way filter [Hz]; ``None``: no filtering.
        order: Butterworth order of the one-way filter (the zero-phase filter has twice it).
        sample_period: Grid spacing Δ [s] (nominal stride period / bins).
    """

    cutoff: float | None
    order: int
    sample_period: float
    ba: tuple[np.ndarray, np.ndarray] | None = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        if not (math.isfinite(self.sample_period) and self.sample_period > 0.0):
            raise ParameterError(f"filter sample period must be > 0 s, got {self.sample_period}")
        if int(self.order) != self.order or self.order < 1:
            raise ParameterError(f"filter order must be an integer >= 1, got {self.order}")
        ba = None
        if self.cutoff is not None:
            nyquist = 0.5 / self.sample_period
            if not (math.isfinite(self.cutoff) and 0.0 < self.cutoff < nyquist):
                raise ParameterError(
                    f"filter cutoff must be in (0, {nyquist:g}) Hz (the grid's Nyquist "
                    f"frequency), got {self.cutoff}"
                )
            ba = signal.butter(int(self.order), self.cutoff, fs=1.0 / self.sample_period)
        object.__setattr__(self, "ba", ba)

    def apply(self, x: np.ndarray) -> np.ndarray:
        """The filtered stride, same shape as ``x`` (N, m)."""
        if self.ba is None:
            return np.array(x, dtype=float)
        N = x.shape[0]
        tiled = np.concatenate([x, x, x], axis=0)
        return signal.filtfilt(*self.ba, tiled, axis=0)[N : 2 * N]

    def gain(self, omega: np.ndarray) -> np.ndarray:
        """|H(e^{jωΔ})|², the zero-phase filter's real gain at ``omega`` [rad/s], shape (F,)."""
        omega = np.asarray(omega, dtype=float)
        if self.ba is None:
            return np.ones_like(omega)
        _, h = signal.freqz(*self.ba, worN=omega * self.sample_period)
        return np.abs(h) ** 2


class PhaseMemory:
    """A signal over one stride on the periodic phase grid, read by linear interpolation.

    Args:
        bins: Grid size N (phases i / N), ≥ 4.
        n: Number of joints.

    Attributes:
        values: The stored signal, shape (N, n) [N or N m for a feedforward].
    """

    def __init__(self, bins: int, n: int) -> None:
        if int(bins) != bins or bins < 4:
            raise ParameterError(f"phase grid needs an integer >= 4 bins, got {bins}")
        self.bins = int(bins)
        self.values = np.zeros((self.bins, n))

    def at(self, phase: float) -> np.ndarray:
        """The signal at ``phase`` (clamped to [0, 1]; 1 is 0 of the next stride), (n,)."""
        x = min(max(float(phase), 0.0), 1.0) * self.bins
        k = min(int(x), self.bins - 1)
        w = x - k
        return (1.0 - w) * self.values[k] + w * self.values[(k + 1) % self.bins]
