"""Track the UR5-like arm's shipped reference with ILC + PD-SDRE + SMC; print the metrics.

``python -m robots.arm6.run`` takes the options of ``python -m robots.track``, with
``--urdf`` and ``--reference`` defaulting to the shipped files.
"""

from __future__ import annotations

import urdf
from robots.arm6.urdf_gen import REFERENCE_PATH
from robots.track import main as track_main


def main(argv: list[str] | None = None) -> int:
    """Entry point: the tracking command with this robot's files as defaults."""
    return track_main(
        argv,
        prog="python -m robots.arm6.run",
        description=__doc__.splitlines()[0],
        urdf_default=str(urdf.path("arm6")),
        reference_default=str(REFERENCE_PATH),
    )


if __name__ == "__main__":
    raise SystemExit(main())
