"""The leg at 1 kHz in real time: the simulated (or Open Source Leg) device in its own process.

``python -m robots.prosthesis.realtime --device sim [--duration S] [--estimator NAME]
[--log FILE] [--viz]`` runs the paper's law (ILC + PD-SDRE + SMC; one trial, so the ILC
feedforward is still zero) with device-aware gains (``--gains device``, the default; Table
2's with ``--gains table2``) on the blended gait from x_initial, through the soft real-time
loop of :mod:`realtime.loop`, with the belt in the simulated plant. ``--json`` prints the
timing and tracking summary. The law solves its Riccati gain after each command is
written, for the next tick (``defer_gain``: the command on the deadline's path holds no
Riccati solve; ``--gain-in-tick`` for the offline law's timing). The same setting offline
is ``python -m robots.prosthesis.run --iterations 1 --device osl --estimator ekf --gains
device --defer-gain --duration S``.
"""

from __future__ import annotations

import argparse
import dataclasses
import math

import urdf
from app.cli import common as cli
from app.cli import realtime as command
from app.cli.common import OneLineParser
from app.device_tuning import device_tuning
from app.live_view import start_viewer
from app.registry import build_controller
from estimators import make_estimator
from rbc.simulation import RigidBodyPlant
from robots.prosthesis.experiment import belt, leg_model, leg_setup, pd_sdre_name
from robots.prosthesis.gains import TABLE2
from robots.prosthesis.parameters import NOMINAL, X_INITIAL
from robots.prosthesis.playback import BELT_SPEED, STRIDE
from robots.prosthesis.reference import blended_reference


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = OneLineParser(
        prog="python -m robots.prosthesis.realtime", description=__doc__.splitlines()[0]
    )
    command.add_options(p)
    p.add_argument(
        "--gains",
        choices=("device", "table2"),
        default="device",
        help="device-aware gains or Table 2's (default: %(default)s)",
    )
    return p


def parts(args: argparse.Namespace) -> command.RunParts:
    """The leg's run from ``args``, as the command and ``bench/bench_realtime.py`` use it.

    ILC + PD-SDRE + SMC (ILC at the loop period) on the blended gait (≥ ``--duration``)
    from x_initial, (6,), with the belt in the plant.
    """
    model = command.device_model(args)
    robot = leg_model()
    reference = blended_reference(strides=max(math.ceil(args.duration / STRIDE), 1))
    tuning = device_tuning(robot, reference(0.0)[0], model) if args.gains == "device" else TABLE2
    setup = leg_setup(robot, reference, args.duration, tuning=tuning)
    setup = dataclasses.replace(
        setup, ilc_dt=model.period, defer_gain=not args.gain_in_tick, gain_hold=args.gain_hold
    )
    law = build_controller(pd_sdre_name(True), setup)
    plant_robot = leg_model()
    return command.RunParts(
        robot=robot,
        plant=RigidBodyPlant(plant_robot, belt(plant_robot)),
        plant_robot=plant_robot,
        law=law,
        reference=reference,
        x0=X_INITIAL,
        estimator=make_estimator(args.estimator, robot, model, belt(robot)),
        model=model,
    )


def run(args: argparse.Namespace) -> int:
    """Build the leg's run from ``args`` and hand it to the real-time package."""
    return command.run(
        args,
        parts(args),
        viewer=lambda tap: start_viewer(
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
