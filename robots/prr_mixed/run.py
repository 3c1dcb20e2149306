"""Track the lift-turn-pitch-extend arm's reference with ILC + PD-SDRE + SMC; print metrics.

``python -m robots.prr_mixed.run``: the options of ``python -m app.track``; see
:meth:`robots.shipped.ShippedRobot.track`.
"""

from __future__ import annotations

from robots.prr_mixed.urdf_gen import SHIPPED


def main(argv: list[str] | None = None) -> int:
    """Entry point: ``python -m app.track`` with the shipped URDF and reference as defaults."""
    return SHIPPED.track(__doc__.splitlines()[0], argv)


if __name__ == "__main__":
    raise SystemExit(main())
