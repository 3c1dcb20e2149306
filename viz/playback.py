"""What the viewer plays: a time series of configurations and contact signals.

:class:`Playback` depends on nothing but NumPy, so a simulation result, a CSV log or a
synthetic trajectory can be turned into one without the viewer knowing the controller.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from rbc.exceptions import ParameterError, StateShapeError


def _as_array(name: str, value: object, shape: tuple[int | None, ...]) -> np.ndarray:
    """Return ``value`` as a read-only finite float copy of ``shape`` (``None``: any length).

    Raises:
        StateShapeError: On a wrong number of dimensions or a wrong length.
        ParameterError: On a NaN or Inf.
    """
    array = np.array(value, dtype=float)  # a copy: the playback owns its data
    if array.ndim != len(shape) or any(
        want is not None and got != want for got, want in zip(array.shape, shape, strict=True)
    ):
        lengths = ["any" if s is None else str(s) for s in shape]
        expected = "(" + ", ".join(lengths) + ("," if len(lengths) == 1 else "") + ")"
        raise StateShapeError(f"playback field {name!r}", expected, array.shape)  # type: ignore[arg-type]
    if not np.all(np.isfinite(array)):
        raise ParameterError(f"playback field {name!r} contains NaN or Inf")
    array.setflags(write=False)
    return array


@dataclass(frozen=True)
class Playback:
    """A run to show: N samples of time, configuration and optional contact signals.

    Arrays are copied, made read-only and checked in ``__post_init__``: a wrong shape
    raises :class:`~rbc.exceptions.StateShapeError` naming the field, a NaN, a
    non-increasing ``t`` or a phase outside [0, 1] raises
    :class:`~rbc.exceptions.ParameterError`.

    Attributes:
        t: Sample times, shape (N,), strictly increasing [s].
        q: Joint positions, shape (N, n) [m or rad].
        q_ref: Reference joint positions drawn as a translucent ghost, shape (N, n),
            or ``None``.
        contact_force: Ground reaction force on the robot in world axes, shape (N, 3)
            [N], or ``None``.
        contact_point: Where that force acts, in the world, shape (N, 3) [m], or
            ``None`` (then the arrow is not drawn).
        plane_height: World z of the contact plane (the treadmill belt) [m], or
            ``None`` for no belt.
        belt_speed: Speed of the belt surface towards −x [m/s]; 0 for still ground.
        phase: Gait phase in [0, 1], shape (N,), or ``None``.
    """

    t: np.ndarray
    q: np.ndarray
    q_ref: np.ndarray | None = None
    contact_force: np.ndarray | None = None
    contact_point: np.ndarray | None = None
    plane_height: float | None = None
    belt_speed: float = 0.0
    phase: np.ndarray | None = None

    @classmethod
    def from_result(
        cls,
        result,
        *,
        plane_height: float | None = None,
        belt_speed: float = 0.0,
        phase: np.ndarray | None = None,
    ) -> Playback:
        """The playback of a :class:`rbc.simulation.SimulationResult`, reference as ghost.

        Args:
            result: A closed-loop run.
            plane_height: World z of the contact plane [m], or None (then no belt and no
                force arrow are drawn).
            belt_speed: Belt speed towards −x [m/s].
            phase: Gait phase per sample in [0, 1], shape (N,), or None.
        """
        contact = plane_height is not None
        return cls(
            t=result.t,
            q=result.q,
            q_ref=result.r,
            contact_force=result.contact_force if contact else None,
            contact_point=result.contact_point if contact else None,
            plane_height=plane_height,
            belt_speed=belt_speed,
            phase=phase,
        )

    def __post_init__(self) -> None:
        t = _as_array("t", self.t, (None,))
        if t.shape[0] < 1:
            raise ParameterError("playback field 't' needs at least one sample")
        steps = np.diff(t)  # (N-1,) [s]
        if np.any(steps <= 0.0):
            k = int(np.argmax(steps <= 0.0))
            raise ParameterError(
                f"playback field 't' must be strictly increasing: t[{k + 1}] = {t[k + 1]} "
                f"<= t[{k}] = {t[k]}"
            )
        n_samples = t.shape[0]
        q = _as_array("q", self.q, (n_samples, None))
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "q", q)
        optional = {
            "q_ref": (n_samples, q.shape[1]),
            "contact_force": (n_samples, 3),
            "contact_point": (n_samples, 3),
            "phase": (n_samples,),
        }
        for name, shape in optional.items():
            value = getattr(self, name)
            if value is not None:
                object.__setattr__(self, name, _as_array(name, value, shape))
        if self.phase is not None and (np.any(self.phase < 0.0) or np.any(self.phase > 1.0)):
            raise ParameterError("playback field 'phase' must lie in [0, 1]")
        if self.plane_height is not None:
            height = float(self.plane_height)
            if not np.isfinite(height):
                raise ParameterError(f"plane_height must be finite, got {height}")
            object.__setattr__(self, "plane_height", height)
        speed = float(self.belt_speed)
        if not np.isfinite(speed):
            raise ParameterError(f"belt_speed must be finite, got {speed} m/s")
        object.__setattr__(self, "belt_speed", speed)

    @property
    def n_samples(self) -> int:
        """Number of samples N."""
        return int(self.t.shape[0])

    @property
    def duration(self) -> float:
        """Time from the first to the last sample [s]."""
        return float(self.t[-1] - self.t[0])

    def index_at(self, time: float) -> int:
        """Index of the last sample at or before ``time`` [s] (clipped to 0 … N−1)."""
        k = int(np.searchsorted(self.t, time, side="right")) - 1
        return min(max(k, 0), self.n_samples - 1)
