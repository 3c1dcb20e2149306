"""Input validators shared by every layer: per-joint vectors, weight matrices, settings.

Each returns a fresh float array of the checked shape or raises
:class:`~rbc.exceptions.ParameterError` naming the argument and the bad value.
"""

from __future__ import annotations

import numpy as np

from rbc.exceptions import ParameterError

__all__ = [
    "nonnegative_per_joint",
    "outside_limits",
    "positive_fields",
    "positive_per_joint",
    "spd_matrix",
]


def positive_per_joint(name: str, value, n: int) -> np.ndarray:
    """A strictly positive, finite per-joint vector from a scalar or a length-n vector.

    Args:
        name: Argument name for the error message.
        value: Scalar or shape (n,).
        n: Number of joints.

    Returns:
        Shape (n,).
    """
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr <= 0.0):
        raise ParameterError(f"{name} must be strictly positive and finite, got {arr.tolist()}")
    return arr


def nonnegative_per_joint(name: str, value, n: int) -> np.ndarray:
    """A finite per-joint vector ≥ 0 from a scalar or a length-n vector, shape (n,)."""
    arr = np.broadcast_to(np.asarray(value, dtype=float), (n,)).copy()
    if not np.all(np.isfinite(arr)) or np.any(arr < 0.0):
        raise ParameterError(f"{name} must be finite and >= 0, got {arr.tolist()}")
    return arr


def spd_matrix(name: str, value, size: int) -> np.ndarray:
    """A symmetric positive definite weight from a scalar, a diagonal or a matrix.

    Args:
        name: Argument name for the error message.
        value: Scalar (times I), shape (size,) (a diagonal) or (size, size).
        size: Matrix dimension.

    Returns:
        Shape (size, size).
    """
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(size, float(arr))
    if arr.ndim == 1:
        if arr.shape != (size,):
            raise ParameterError(f"{name} diagonal must have {size} entries, got {arr.shape[0]}")
        arr = np.diag(arr)
    if arr.shape != (size, size) or not np.allclose(arr, arr.T):
        raise ParameterError(f"{name} must be a symmetric {size}x{size} matrix")
    if not np.all(np.isfinite(arr)) or np.linalg.eigvalsh(arr).min() <= 0.0:
        raise ParameterError(f"{name} must be positive definite")
    return arr


def positive_fields(settings, names: tuple[str, ...], what: str) -> None:
    """Check that the scalar attributes ``names`` of ``settings`` are finite and > 0.

    Args:
        settings: An object (e.g. a frozen dataclass being initialised).
        names: Its attributes to check.
        what: What the settings are, for the message (e.g. ``"safety"``).

    Raises:
        ParameterError: Naming ``what``, the attribute and its value.
    """
    for name in names:
        value = getattr(settings, name)
        if not (np.isfinite(value) and value > 0.0):
            raise ParameterError(f"{what} {name} must be finite and > 0, got {value}")


def outside_limits(q: np.ndarray, lower: np.ndarray, upper: np.ndarray) -> np.ndarray:
    """Which positions lie outside [lower, upper]: bool, shape of ``q`` (n,) [m or rad]."""
    return (q < lower) | (q > upper)
