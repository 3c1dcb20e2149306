"""Meshcat geometry that meshcat-python 0.3.2 lacks: a flat plane and a text texture.

The viewer's JavaScript draws a texture of type ``"_text"`` into a 256 × 256 canvas
(black, centred, shrunk to fit the width), so text renders offline without fonts or
images being shipped.
"""

from __future__ import annotations

import meshcat.geometry as mg
import numpy as np


class PlaneGeometry(mg.Geometry):
    """A ``width`` × ``height`` rectangle in the local x-y plane, normal +z [m]."""

    def __init__(self, width: float, height: float) -> None:
        super().__init__()
        self.width = float(width)
        self.height = float(height)

    def lower(self, object_data: object) -> dict:
        """Three.js JSON of the geometry."""
        return {
            "uuid": self.uuid,
            "type": "PlaneGeometry",
            "width": self.width,
            "height": self.height,
            "widthSegments": 1,
            "heightSegments": 1,
        }


class TextTexture(mg.Texture):
    """A canvas texture with one line of ``text`` drawn by the browser."""

    def __init__(self, text: str, font_size: int = 64, font_face: str = "sans-serif") -> None:
        super().__init__()
        self.text = str(text)
        self.font_size = int(font_size)
        self.font_face = str(font_face)

    def lower(self, object_data: object) -> dict:
        """Meshcat's special-texture JSON."""
        return {
            "uuid": self.uuid,
            "type": "_text",
            "text": self.text,
            "font_size": self.font_size,
            "font_face": self.font_face,
        }


def text_label(text: str, size: float, font_size: int = 64) -> mg.Mesh:
    """A square ``size`` × ``size`` [m] transparent plane with ``text`` across its middle."""
    material = mg.MeshBasicMaterial(
        map=TextTexture(text, font_size=font_size), transparent=True, side=2
    )
    return mg.Mesh(PlaneGeometry(size, size), material)


def transform(
    translation: np.ndarray | tuple[float, float, float] = (0.0, 0.0, 0.0),
    rotation: np.ndarray | None = None,
    scale: np.ndarray | tuple[float, float, float] = (1.0, 1.0, 1.0),
) -> np.ndarray:
    """Homogeneous matrix T · R · S, shape (4, 4): ``scale`` acts along the local axes."""
    matrix = np.eye(4)
    rotation_matrix = np.eye(3) if rotation is None else np.asarray(rotation, dtype=float)
    matrix[:3, :3] = rotation_matrix * np.asarray(scale, dtype=float)  # scales columns
    matrix[:3, 3] = translation
    return matrix


def rotation_y_to(direction: np.ndarray) -> np.ndarray:
    """Rotation, shape (3, 3), taking the local +y axis (meshcat cylinders) to ``direction``."""
    d = np.asarray(direction, dtype=float)
    d = d / np.linalg.norm(d)
    y = np.array([0.0, 1.0, 0.0])
    axis = np.cross(y, d)
    s, c = np.linalg.norm(axis), float(y @ d)
    if s < 1e-12:
        return np.eye(3) if c > 0.0 else np.diag([1.0, -1.0, -1.0])
    k = axis / s
    skew = np.array([[0.0, -k[2], k[1]], [k[2], 0.0, -k[0]], [-k[1], k[0], 0.0]])
    return np.eye(3) + s * skew + (1.0 - c) * skew @ skew
