"""Any fixed-base URDF robot in the soft real-time loop, its plant in another process.

``python -m app.realtime --urdf PATH --reference CSV [--periodic]`` tracks the CSV
(column ``t`` and one column per joint, as ``python -m app.track``) with a law of
:data:`app.registry.TRACK_CONTROLLERS` (default the paper's final law) and device-aware gains,
through :mod:`realtime.loop` against the simulated device (``--device sim``, with the
optional plane contact of ``--contact-frame``) or the Open Source Leg bridge
(``--device osl``). The options of the real-time loop are those of
``python -m robots.prosthesis.realtime``.
"""

from __future__ import annotations

import argparse
import os

from app import track
from app.cli import common as cli
from app.cli import realtime as command
from app.cli.common import OneLineParser
from app.device_tuning import device_tuning
from app.live_view import start_viewer
from app.registry import TRACK_CONTROLLERS, ControllerSetup, build_controller
from app.track import check_effort_limits, initial_state
from estimators import make_estimator
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant
from rbc.trajectory import check_duration, load_csv


def build_parser() -> argparse.ArgumentParser:
    """The command's options."""
    p = OneLineParser(prog="python -m app.realtime", description=__doc__.splitlines()[0])
    p.add_argument("--urdf", required=True, metavar="PATH", help="fixed-base URDF")
    p.add_argument(
        "--reference",
        required=True,
        metavar="CSV",
        help="reference CSV: column t [s] and one column per URDF joint",
    )
    p.add_argument(
        "--periodic",
        action="store_true",
        help="the CSV holds one period to repeat (last row = first row)",
    )
    track.add_law_options(p)
    track.add_contact_options(p)
    command.add_options(p)
    return p


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line errors for the robot's options and the real-time loop's."""
    track.check_law_args(parser, args)
    command.check_args(parser, args)


def run(args: argparse.Namespace) -> int:
    """Build the robot's run from ``args`` and hand it to the real-time package."""
    model = command.device_model(args)
    robot = RobotModel.from_urdf(args.urdf)
    check_effort_limits(robot)
    plant_robot = RobotModel.from_urdf(args.urdf)
    reference = load_csv(args.reference, robot.joint_names, periodic=args.periodic)
    check_duration(reference, args.duration, os.fspath(args.reference))
    spec = track.contact_spec(args)
    contact = None if spec is None else spec.build(robot)
    x0 = initial_state(reference, robot.n, args.q0)
    tuning = device_tuning(robot, reference(0.0)[0], model)
    setup = ControllerSetup(
        robot,
        reference,
        args.duration,
        tuning,
        contact=contact,
        ilc_dt=model.period,
        defer_gain=not args.gain_in_tick,
        gain_hold=args.gain_hold,
    )
    law = build_controller(args.controller, setup, TRACK_CONTROLLERS)
    plant = RigidBodyPlant(plant_robot, None if spec is None else spec.build(plant_robot))
    parts = command.RunParts(
        robot=robot,
        plant=plant,
        plant_robot=plant_robot,
        law=law,
        reference=reference,
        x0=x0,
        estimator=make_estimator(args.estimator, robot, model, contact),
        model=model,
    )
    return command.run(
        args,
        parts,
        viewer=lambda tap: start_viewer(
            args.urdf,
            tap,
            x0[: robot.n],
            port=args.port,
            plane_height=None if spec is None else spec.height,
        ),
        metadata={"urdf": os.fspath(args.urdf), "controller": args.controller},
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, run, and turn framework errors into one line on stderr."""
    return cli.command_main(build_parser(), run, argv, check=check_args)


if __name__ == "__main__":
    raise SystemExit(main())
