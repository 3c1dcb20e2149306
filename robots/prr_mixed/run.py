"""Track the lift-turn-pitch-extend arm's reference with ILC + PD-SDRE + SMC; print metrics.

``python -m robots.prr_mixed.run``: the options of ``python -m app.track``; see
:meth:`robots.shipped.ShippedRobot.track`.
"""

from robots.prr_mixed.urdf_gen import SHIPPED

if __name__ == "__main__":
    raise SystemExit(SHIPPED.track(__doc__.splitlines()[0]))
