"""Record a :class:`~viz.scene.Scene` into a ``meshcat.animation.Animation``."""

from __future__ import annotations

import math

import meshcat
import numpy as np
from meshcat.animation import Animation, AnimationFrameVisualizer

from viz.scene import Scene

#: Gap between the two keys of a belt wrap-around [animation frames].
_WRAP_GAP = 1e-3


class AnimationSink:
    """A scene sink that records keyframes instead of sending commands.

    ``set_transform`` splits the scale off the matrix (meshcat's animation keeps only
    position and quaternion) and records it as a ``scale`` track; ``set_property``
    infers the track type from the value.
    """

    def __init__(self, frame: AnimationFrameVisualizer) -> None:
        self._frame = frame

    def __getitem__(self, path: str) -> AnimationSink:
        return AnimationSink(self._frame[path])

    def set_transform(self, matrix: np.ndarray) -> None:
        """Key the position, orientation and scale of a homogeneous ``matrix`` (4, 4)."""
        matrix = np.asarray(matrix, dtype=float)
        scale = np.linalg.norm(matrix[:3, :3], axis=0)  # (3,) column norms
        rigid = matrix.copy()
        rigid[:3, :3] = matrix[:3, :3] / scale
        self._frame.set_transform(rigid)
        self._frame.set_property("scale", "vector3", [float(s) for s in scale])

    def set_property(self, key: str, value: object) -> None:
        """Key a boolean, number or 3-vector property."""
        if isinstance(value, bool):
            self._frame.set_property(key, "boolean", value)
        elif isinstance(value, int | float):
            self._frame.set_property(key, "number", float(value))
        else:
            self._frame.set_property(key, "vector3", [float(v) for v in value])


def record_animation(scene: Scene, vis: meshcat.Visualizer, fps: float = 30.0) -> Animation:
    """Keyframes of the whole playback at ``fps`` frames per second.

    Args:
        scene: The scene, already created in ``vis``.
        vis: The visualizer the scene lives in (its root path is used).
        fps: Keyframe rate [1/s]; samples are taken at or before each frame time.

    Returns:
        The animation; frame j is at time j / fps [s] after the first sample.
    """
    playback = scene.playback
    animation = Animation(default_framerate=fps)
    n_frames = math.floor(playback.duration * fps + 1e-9) + 1
    previous = 0.0
    for j in range(n_frames):
        clock = j / fps  # [s]
        for wrap_clock, before, after in scene.belt_wraps(previous, clock):
            # the jump lies in (j − 1, j]: key both sides of it, strictly between the frames
            frame = min(max(wrap_clock * fps, j - 1 + _WRAP_GAP), j - 2 * _WRAP_GAP)
            scene.set_belt(AnimationSink(animation.at_frame(vis, frame)), before)
            scene.set_belt(AnimationSink(animation.at_frame(vis, frame + _WRAP_GAP)), after)
        k = playback.index_at(float(playback.t[0]) + clock)
        # every track keys the first and the last frame: meshcat loops each path's clip
        # over its own duration, so a label keyed only up to 0.1 s would loop alone
        last = j == n_frames - 1
        scene.apply(AnimationSink(animation.at_frame(vis, j)), k, clock, first=j == 0 or last)
        previous = clock
    return animation
