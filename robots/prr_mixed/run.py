"""Track the lift-turn-pitch-extend arm's reference with ILC + PD-SDRE + SMC; print metrics."""

from robots.prr_mixed.urdf_gen import SHIPPED

main = SHIPPED.track_main(__doc__)  # python -m app.track with the shipped files as defaults

if __name__ == "__main__":
    raise SystemExit(main())
