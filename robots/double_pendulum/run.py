"""Track the double pendulum's shipped reference with ILC + PD-SDRE + SMC; print metrics.

``python -m robots.double_pendulum.run`` takes the options of ``python -m robots.track``, with
``--urdf`` and ``--reference`` defaulting to the shipped files.
"""

from __future__ import annotations

import urdf
from robots.double_pendulum.urdf_gen import REFERENCE_PATH
from robots.track import main as track_main


def main(argv: list[str] | None = None) -> int:
    """Entry point: the tracking command with this robot's files as defaults."""
    return track_main(
        argv,
        prog="python -m robots.double_pendulum.run",
        description=__doc__.splitlines()[0],
        urdf_default=str(urdf.path("double_pendulum")),
        reference_default=str(REFERENCE_PATH),
    )


if __name__ == "__main__":
    raise SystemExit(main())
