"""Turn a leg run into a viewer playback: belt, ground reaction force, ghost, gait phase."""

from __future__ import annotations

import numpy as np

from rbc.simulation import SimulationResult
from robots.prosthesis.parameters import BELT_SPEED, NOMINAL
from viz import Playback

__all__ = ["BELT_SPEED", "STRIDE", "playback_of"]

#: Stride period of the default reference [s].
STRIDE = 1.2


def playback_of(result: SimulationResult, stride: float = STRIDE) -> Playback:
    """A :class:`viz.Playback` of a leg run, with the reference as the ghost.

    Args:
        result: A closed-loop run of the leg.
        stride: Gait cycle length [s], for the phase shown (heel strike at t = 0).
    """
    return Playback.from_result(
        result,
        plane_height=-NOMINAL.S_z,
        belt_speed=BELT_SPEED,
        phase=np.mod(result.t, stride) / stride,
    )
