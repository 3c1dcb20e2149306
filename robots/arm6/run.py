"""Track the UR5-like arm's shipped reference with ILC + PD-SDRE + SMC; print the metrics."""

from robots.arm6.urdf_gen import SHIPPED

main = SHIPPED.track_main(__doc__)  # python -m app.track with the shipped files as defaults

if __name__ == "__main__":
    raise SystemExit(main())
