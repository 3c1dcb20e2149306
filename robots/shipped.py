"""A robot shipped with generated files: its URDF, its reference and their two commands.

Each of ``double_pendulum``, ``arm6`` and ``prr_mixed`` describes itself once
(``robots/<name>/urdf_gen.py``: a yourdfpy builder and a Fourier reference) as a
:class:`ShippedRobot`; ``python -m robots.<name>.urdf_gen`` rewrites ``urdf/<name>.urdf``
and ``robots/<name>/data/reference.csv`` (:meth:`ShippedRobot.generate`), and
``python -m robots.<name>.run`` is ``app.track`` with those files as defaults
(:meth:`ShippedRobot.track`). The tests compare the committed files with
:meth:`ShippedRobot.urdf_text` and :meth:`ShippedRobot.reference_text`.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yourdfpy

import urdf
from app.urdf_tools import generator_main, trajectory_csv, urdf_document
from rbc.trajectory import FourierTrajectory

#: The folder of the robots' packages.
ROBOTS_DIRECTORY = Path(__file__).resolve().parent


@dataclass(frozen=True)
class ShippedRobot:
    """A robot whose URDF and reference CSV are generated from code.

    Attributes:
        name: Package and URDF name (``robots/<name>``, ``urdf/<name>.urdf``).
        build: Builds the yourdfpy ``Robot``.
        joints: The moving joints' names, in configuration order.
        period: Period of the reference [s].
        dt: Sampling step of the reference CSV [s].
        coefficients: Rows [a0, a1, …, b1, …] of the reference's Fourier series per joint
            [m or rad], shape (n, 2h + 1) (see :class:`rbc.trajectory.FourierTrajectory`).
    """

    name: str
    build: Callable[[], yourdfpy.Robot]
    joints: tuple[str, ...]
    period: float
    dt: float
    coefficients: np.ndarray

    @property
    def urdf_path(self) -> Path:
        """The shipped URDF."""
        return urdf.DIRECTORY / f"{self.name}.urdf"

    @property
    def reference_path(self) -> Path:
        """The shipped reference CSV."""
        return ROBOTS_DIRECTORY / self.name / "data" / "reference.csv"

    def urdf_text(self) -> str:
        """The URDF document, as written to :attr:`urdf_path`."""
        return urdf_document(self.build(), f"robots/{self.name}/urdf_gen.py")

    def reference(self) -> FourierTrajectory:
        """The shipped reference as a Fourier series (one period)."""
        return FourierTrajectory(self.period, self.coefficients, list(self.joints))

    def reference_text(self) -> str:
        """The reference CSV, as written to :attr:`reference_path`."""
        return trajectory_csv(self.reference(), self.dt)

    def generate(self, description: str, argv: list[str] | None = None) -> int:
        """``python -m robots.<name>.urdf_gen``: write the URDF and the reference CSV.

        Args:
            description: The command's one-line description (``--help``).
            argv: Arguments (default ``sys.argv[1:]``): ``--out`` and ``--reference-out``
                override :attr:`urdf_path` and :attr:`reference_path`.
        """
        return generator_main(
            description,
            {
                "--out": (str(self.urdf_path), self.urdf_text),
                "--reference-out": (str(self.reference_path), self.reference_text),
            },
            argv,
        )

    def track_main(self, description: str):
        """The ``main(argv=None) -> int`` of ``python -m robots.<name>.run`` (:meth:`track`).

        Args:
            description: The command's module docstring; its first line is the description.
        """
        return functools.partial(self.track, description.splitlines()[0])

    def track(self, description: str, argv: list[str] | None = None) -> int:
        """``python -m robots.<name>.run``: ``app.track`` with the shipped files as defaults.

        The command takes every option of ``python -m app.track``; ``--urdf`` and
        ``--reference`` default to :attr:`urdf_path` and :attr:`reference_path`.

        Args:
            description: The command's one-line description (``--help``).
            argv: Arguments (default ``sys.argv[1:]``).
        """
        from app.track import main

        return main(
            argv,
            prog=f"python -m robots.{self.name}.run",
            description=description,
            urdf_default=str(self.urdf_path),
            reference_default=str(self.reference_path),
        )
