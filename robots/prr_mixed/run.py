"""Track the lift-turn-pitch-extend arm's reference with ILC + PD-SDRE + SMC; print metrics.

``python -m robots.prr_mixed.run`` takes the options of ``python -m robots.track``, with
``--urdf`` and ``--reference`` defaulting to the shipped files.
"""

from __future__ import annotations

import urdf
from robots.prr_mixed.urdf_gen import REFERENCE_PATH
from robots.track import main as track_main


def main(argv: list[str] | None = None) -> int:
    """Entry point: the tracking command with this robot's files as defaults."""
    return track_main(
        argv,
        prog="python -m robots.prr_mixed.run",
        description=__doc__.splitlines()[0],
        urdf_default=str(urdf.path("prr_mixed")),
        reference_default=str(REFERENCE_PATH),
    )


if __name__ == "__main__":
    raise SystemExit(main())
