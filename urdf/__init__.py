"""Robot descriptions shipped with the framework, as package data."""

from __future__ import annotations

from pathlib import Path

from rbc.exceptions import ChoiceError

DIRECTORY = Path(__file__).resolve().parent


def available() -> list[str]:
    """Names (without ``.urdf``) of the shipped robot descriptions, sorted."""
    return sorted(p.stem for p in DIRECTORY.glob("*.urdf"))


def path(name: str) -> Path:
    """Path of the shipped URDF called ``name`` (e.g. ``"prosthesis"``).

    Raises:
        ChoiceError: If no such description ships; the message lists those that do.
    """
    candidate = DIRECTORY / f"{name}.urdf"
    if not candidate.is_file():
        raise ChoiceError("robot description", name, available())
    return candidate
