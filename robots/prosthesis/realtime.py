"""The leg at 1 kHz in real time: the simulated (or Open Source Leg) device in its own process.

``python -m robots.prosthesis.realtime [--backend sim|osl] [--duration S] [--estimator NAME]
[--log FILE] [--viz]`` runs the paper's law (ILC + PD-SDRE + SMC; one trial, so the ILC
feedforward is still zero) on the OSL-class device model (``--device osl``) with
device-aware gains (``--gains device``; Table 2's with ``--gains nominal``) on the blended
gait from x_initial, through the soft real-time loop of :mod:`realtime.loop`, with the belt
in the simulated plant. ``--json`` prints the timing and tracking summary. The law solves
its Riccati gain after each command is written, for the next tick (``--gain-timing
deferred``, the real-time default: the command on the deadline's path holds no Riccati
solve; ``--gain-timing tick`` for the offline law's timing). The options are the same
:class:`app.spec.ExperimentSpec` as offline; the same setting offline is
``python -m robots.prosthesis.run --iterations 1 --device osl --estimator ekf --gains
device --gain-timing deferred --duration S``.
"""

from __future__ import annotations

import argparse
import math
import sys
from dataclasses import replace

import urdf
from app.cli import common as cli
from app.cli import realtime as command
from app.cli.options import add_reference_options
from app.live_view import start_viewer
from app.spec import ExperimentSpec, RobotSpec
from robots.prosthesis.definition import LEG
from robots.prosthesis.experiment import CSV_COLUMNS, GAITS
from robots.prosthesis.parameters import NOMINAL, X_INITIAL
from robots.prosthesis.playback import BELT_SPEED, STRIDE
from robots.prosthesis.reference import BLEND_TIME

#: ``--help``'s examples: (options, what they do).
EXAMPLES = (
    ("--duration 10", "10 s of the designed gait: OSL-class device, EKF, device-aware gains"),
    ("--reference human --duration 30 --estimator sdre", "the human gait with the SDRE filter"),
    ("--reference auto --duration 5 --out out/rt", "an automatic motion; writes reference.csv"),
)


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = cli.command_parser("robots.prosthesis.realtime", __doc__.splitlines()[0], EXAMPLES)
    add_reference_options(p, GAITS, columns=CSV_COLUMNS, blend=BLEND_TIME)
    command.add_options(p, "Table 2")
    return p


def spec_from_args(args: argparse.Namespace) -> ExperimentSpec:
    """The leg's experiment of ``args``: the blended gait of ≥ ``--duration``, x_initial."""
    strides = max(math.ceil(args.duration / STRIDE), 1)
    spec = command.spec_from_args(args, RobotSpec(definition=LEG), strides=strides)
    return replace(spec, reference=replace(spec.reference, duration=args.duration))


#: Printed before a real-time run with Table 2's gains (``--gains nominal``).
TABLE2_NOTICE = (
    "notice: Table 2's gains have no margin for the loop's one tick of delay (offline, "
    "--delay 1 takes the knee from 9e-5 to 0.044 rad RMSE); expect a velocity_limit trip. "
    "--gains device designs the gains for the delay"
)


def run(args: argparse.Namespace) -> int:
    """Run the leg of ``args`` in the real-time loop."""
    if args.gains == "nominal":
        print(TABLE2_NOTICE, file=sys.stderr)
    return command.run(
        args,
        spec_from_args(args),
        viewer=lambda tap, run_parts: start_viewer(
            str(urdf.path("prosthesis")),
            tap,
            X_INITIAL[:3],
            port=args.port,
            plane_height=-NOMINAL.S_z,
            belt_speed=BELT_SPEED,
        ),
        metadata={"robot": "prosthesis", "gains": args.gains, "estimator": args.estimator},
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, run, and turn framework errors into one line on stderr."""
    return cli.command_main(build_parser(), run, argv, check=command.check_args)


if __name__ == "__main__":
    raise SystemExit(main())
