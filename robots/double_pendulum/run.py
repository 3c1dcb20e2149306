"""Track the double pendulum's shipped reference with ILC + PD-SDRE + SMC; print metrics."""

from robots.double_pendulum.urdf_gen import SHIPPED

main = SHIPPED.track_main(__doc__)  # python -m app.track with the shipped files as defaults

if __name__ == "__main__":
    raise SystemExit(main())
