"""Track the double pendulum's shipped reference with ILC + PD-SDRE + SMC; print metrics.

``python -m robots.double_pendulum.run``: the options of ``python -m app.track``; see
:meth:`robots.shipped.ShippedRobot.track`.
"""

from robots.double_pendulum.urdf_gen import SHIPPED

if __name__ == "__main__":
    raise SystemExit(SHIPPED.track(__doc__.splitlines()[0]))
