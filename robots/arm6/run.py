"""Track the UR5-like arm's shipped reference with ILC + PD-SDRE + SMC; print the metrics.

``python -m robots.arm6.run``: the options of ``python -m app.track``; see
:meth:`robots.shipped.ShippedRobot.track`.
"""

from robots.arm6.urdf_gen import SHIPPED

if __name__ == "__main__":
    raise SystemExit(SHIPPED.track(__doc__.splitlines()[0]))
