"""The real-time commands' options, their conversion into specs, the run and its report.

``python -m robots.prosthesis.realtime`` and ``python -m app.realtime`` (any URDF robot)
share :func:`add_options`: the experiment's options of every command (``--device`` the
device *model*, ``--estimator``, ``--gains``, ``--gain-timing``: :mod:`app.cli.options`,
with the real-time defaults :data:`app.cli.options.REALTIME`) and the loop's own:
``--backend sim|osl`` (the device *process*: the simulated device in another process, or
the Open Source Leg SDK bridge), ``--duration``, ``--period``, ``--log``, ``--cpu``,
``--priority``, ``--stall``, ``--osl-*``, ``--viz``. :func:`run` builds the loop's parts
from the spec (:func:`app.realtime.parts`), runs :func:`app.realtime.session` and prints
the timing, tracking and safety summary (``--json``: that summary as JSON only).

Exit status: 0 when the run reached its duration, 130 after SIGINT/SIGTERM, 1 when a fault
tripped the supervisor (the first trip is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
from collections.abc import Callable
from dataclasses import replace

from app.cli import common as cli
from app.cli.common import OneLineParser
from app.cli.experiment import flag_names, reference_files, reference_note
from app.cli.options import (
    REALTIME,
    add_experiment_options,
    add_reference_options,
    add_viewer_options,
    advanced_group,
)
from app.cli.spec import experiment_spec
from app.cli.track import add_contact_options, add_law_options, check_contact_args, contact_spec
from app.live_view import start_viewer
from app.output import check_output_dir, json_safe, write_json, write_results
from app.realtime import (
    BACKENDS,
    RealtimeSpec,
    RunParts,
    exit_status,
    parts,
    report,
    session,
)
from app.spec import ExperimentSpec, RobotSpec
from rbc.device import preset
from rbc.exceptions import ParameterError, RbcError
from realtime.clock import keep_off_cpu
from realtime.loop import LoopConfig
from realtime.sim_device import DEVICE_METHODS, DeviceStall
from realtime.tap import StateTap


def _stall(text: str) -> DeviceStall:
    parts_ = text.split(",")
    try:
        return DeviceStall(float(parts_[0]), float(parts_[1]) if len(parts_) > 1 else 0.2)
    except (ValueError, IndexError, RbcError) as exc:
        raise argparse.ArgumentTypeError(
            f"expected T[,DUR] in seconds, got {text!r}: {exc}"
        ) from None


def _shed_after(text: str) -> float | None:
    """``--shed-after``: a fraction of the period, or ``off``."""
    if text.strip().lower() == "off":
        return None
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a number or 'off', got {text!r}") from None


def add_scheduling_options(a) -> None:
    """The loop's period, CPUs, priority and waiting, into the argument group ``a``."""
    a.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help="loop period [s] (default: the device model's, 1 ms)",
    )
    a.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU")
    a.add_argument("--device-cpu", type=int, default=None, help="pin the device to this CPU")
    a.add_argument(
        "--priority",
        type=int,
        default=None,
        metavar="P",
        help="SCHED_FIFO priority 1-99 of the loop and the device (needs the "
        "privilege; default: the normal scheduler)",
    )
    a.add_argument(
        "--spin",
        type=float,
        default=None,
        metavar="S",
        help="busy-wait the last S seconds before each release and poll for the device's "
        "sample instead of sleeping, so the loop's CPU never idles (costs that CPU; "
        "default: sleep, 100 us spin on the normal scheduler)",
    )
    a.add_argument(
        "--poll",
        action=argparse.BooleanOptionalAction,
        default=LoopConfig.poll,
        help="after each release, poll the socket for the device's sample instead of "
        "sleeping in it (the sample in hand as it arrives; the loop's CPU busy until then; "
        "default: %(default)s)",
    )
    a.add_argument(
        "--shed-after",
        type=_shed_after,
        default=LoopConfig.shed_after,
        metavar="F",
        help="a tick that woke more than F periods after its release holds the law's "
        "deferred gain one more tick instead of solving it, so a behind loop catches up; "
        "'off': never (default: %(default)s)",
    )


def add_options(parser: argparse.ArgumentParser, nominal: str = "the robot's own tuning") -> None:
    """Add the experiment's options (real-time defaults) and the loop's to ``parser``."""
    add_experiment_options(parser, REALTIME, nominal, plant=True)
    g = parser.add_argument_group("real-time loop")
    g.add_argument(
        "--backend",
        choices=BACKENDS,
        default="sim",
        help="the device process: 'sim' = the plant in another process; 'osl' = the Open "
        "Source Leg SDK bridge (default: %(default)s)",
    )
    g.add_argument(
        "--duration",
        type=float,
        default=10.0,
        metavar="S",
        help="length of the run [s] (default: %(default)s)",
    )
    g.add_argument(
        "--log",
        metavar="FILE",
        default=None,
        help="write the flight log (Parquet, one row per tick) here",
    )
    g.add_argument(
        "--json",
        action="store_true",
        help="print the timing and tracking summary as JSON and nothing else",
    )
    g.add_argument(
        "--out",
        metavar="DIR",
        default=None,
        help="write summary.json and reference.csv (the reference used) here",
    )
    add_scheduling_options(advanced_group(parser))
    a = advanced_group(parser)
    a.add_argument(
        "--stall",
        type=_stall,
        default=None,
        metavar="T[,DUR]",
        help="the simulated device hangs at time T for DUR seconds (default 0.2)",
    )
    g.add_argument(
        "--device-integrator",
        choices=DEVICE_METHODS,
        default="fixed",
        help="the simulated device's plant integrator over each tick: 'fixed' = RK4 "
        "(Radau for a stiff plant), 'auto' = the offline simulator's choice, or a scipy "
        "method (default: %(default)s)",
    )
    o = parser.add_argument_group("Open Source Leg bridge (--backend osl)")
    o.add_argument(
        "--osl-python",
        metavar="PATH",
        default=None,
        help="the SDK environment's python (default: $RBC_OSL_PYTHON or .venv-osl)",
    )
    o.add_argument(
        "--osl-port",
        action="append",
        default=[],
        metavar="DEV",
        help="serial port of each joint's Dephy actuator, in joint order",
    )
    o.add_argument(
        "--osl-gear",
        action="append",
        type=float,
        default=[],
        metavar="RATIO",
        help="gear ratio of each joint's actuator, in joint order",
    )
    o.add_argument(
        "--osl-offline", action="store_true", help="the SDK's offline mode (no hardware)"
    )
    add_viewer_options(
        parser, "a live Meshcat view on 127.0.0.1, fed from the loop at ~30 fps", playback=False
    )


#: RealtimeSpec field → option, for messages.
RT_FLAGS = {
    "backend": "--backend",
    "duration": "--duration",
    "priority": "--priority",
    "stall": "--stall",
    "spin": "--spin",
    "shed_after": "--shed-after",
    "device_integrator": "--device-integrator",
    "osl_ports, osl_gears and osl_offline": "--osl-port, --osl-gear and --osl-offline",
    "estimator": "--estimator",
}


def realtime_spec(args: argparse.Namespace) -> RealtimeSpec:
    """The device process and scheduling of the parsed options."""
    return RealtimeSpec(
        backend=args.backend,
        duration=args.duration,
        cpu=args.cpu,
        device_cpu=args.device_cpu,
        priority=args.priority,
        stall=args.stall,
        osl_python=args.osl_python,
        osl_ports=tuple(args.osl_port),
        osl_gears=tuple(args.osl_gear),
        osl_offline=args.osl_offline,
        device_integrator=args.device_integrator,
        spin=args.spin,
        poll=args.poll,
        shed_after=args.shed_after,
    )


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line errors for the loop's options (the loop period, the port, the backend)."""
    if args.period is not None and not 1e-4 <= args.period <= 0.1:
        parser.error(f"--period must be in [0.0001, 0.1] s, got {args.period}")
    if args.port is not None and not 0 < args.port < 65536:
        parser.error(f"--port must be in 1..65535, got {args.port}")
    found = realtime_spec(args).problems(args.estimator)
    if args.backend != "sim" and getattr(args, "plant", "pinocchio") != "pinocchio":
        found.append(f"--plant {args.plant} is the simulated device's engine: give --backend sim")
    for name, flag in RT_FLAGS.items():
        found = [re.sub(rf"\b{name}\b", flag, f) for f in found]
    if found:
        parser.error("; ".join(found))


def loop_period(args: argparse.Namespace) -> float:
    """``--period``, or the device model's [s]."""
    return args.period if args.period is not None else preset(args.device).period


def spec_from_args(args: argparse.Namespace, robot: RobotSpec, **fixed) -> ExperimentSpec:
    """The experiment of a real-time command: its options at the loop period."""
    spec = experiment_spec(args, robot, **fixed)
    return replace(spec, timing=replace(spec.timing, control_period=loop_period(args)))


def run(
    args: argparse.Namespace,
    spec: ExperimentSpec,
    *,
    viewer: Callable[[str, RunParts], tuple[object, str]] | None = None,
    metadata: dict | None = None,
) -> int:
    """Build the parts, start the device (and viewer), run, print the summary; the exit status.

    Args:
        args: Parsed options of :func:`add_options`.
        spec: The experiment (:func:`spec_from_args`).
        viewer: Starts the viewer on a tap file for the parts; returns (process, URL line).
        metadata: Extra footer entries of the flight log.
    """
    if args.out is not None:  # before the run
        check_output_dir(args.out)
    try:
        run_parts = parts(spec)
    except ParameterError as exc:
        raise ParameterError(flag_names(str(exc))) from None
    rt = realtime_spec(args)
    say = (lambda *a: None) if args.json else print
    tap = viewer_process = None
    try:
        if args.viz and viewer is not None:
            tap = StateTap(run_parts.robot.n)
            viewer_process, url = viewer(tap.path, run_parts)

        def ready(device) -> None:
            if tap is not None:
                keep_off_cpu(viewer_process.pid, rt.cpu)  # the viewer and its Meshcat server
                print(url, file=sys.stderr if args.json else sys.stdout, flush=True)
            say(
                f"{args.backend} device ready (pid {device.pid}); running {args.duration:g} s "
                f"at {1 / run_parts.model.period:g} Hz ..."
            )

        result = session(
            run_parts,
            rt,
            log_path=args.log,
            tap=tap,
            metadata={"command": " ".join(sys.argv), **(metadata or {})},
            on_start=ready,
        )
    finally:
        if viewer_process is not None:
            viewer_process.stdin.close()
            viewer_process.wait(timeout=10)
        if tap is not None:
            tap.close()
    out = result.summary.as_dict()
    out["log"] = result.log_path
    out["log_rows"] = result.log_rows
    if args.json:
        print(json.dumps(json_safe(out), indent=2, allow_nan=False))
    else:
        print(report(result))
    if args.out is not None:
        files = {"summary.json": lambda p: write_json(p, out)}
        write_results(args.out, {**files, **reference_files(run_parts.reference)})
        say(f"results written to {args.out}/")
        say(reference_note(run_parts.reference, args.out))
    return exit_status(result)


# ------------------------------------------------------------ python -m app.realtime
#: ``--help``'s examples of ``python -m app.realtime``: (options, what they do).
EXAMPLES = (
    (
        "--urdf urdf/arm6.urdf --reference auto --duration 5",
        "the shipped arm, an automatic reference, 5 s at 1 kHz",
    ),
    (
        "--urdf urdf/double_pendulum.urdf --reference auto --estimator ekf --json",
        "the double pendulum with the EKF; the summary as JSON",
    ),
)


def build_parser() -> argparse.ArgumentParser:
    """The options of ``python -m app.realtime``: any URDF robot in the real-time loop."""
    p = OneLineParser(
        prog="python -m app.realtime",
        description="Any fixed-base URDF robot in the soft real-time loop, its plant in "
        "another process.",
        epilog=cli.examples_epilog("app.realtime", EXAMPLES),
    )
    p.add_argument("--urdf", required=True, metavar="PATH", help="fixed-base URDF")
    add_reference_options(p, required=True)
    add_law_options(p)
    add_contact_options(p)
    add_options(p, "the tuning rule of app/tuning.py")
    return p


def check_urdf_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line errors for the robot's options and the real-time loop's."""
    check_contact_args(parser, args)
    check_args(parser, args)


def run_urdf(args: argparse.Namespace) -> int:
    """Run the URDF robot of ``args`` in the real-time loop."""
    contact = contact_spec(args)
    spec = spec_from_args(args, RobotSpec(urdf=args.urdf, contact=contact))
    return run(
        args,
        spec,
        viewer=lambda tap, run_parts: start_viewer(
            args.urdf,
            tap,
            run_parts.x0[: run_parts.robot.n],
            port=args.port,
            plane_height=None if contact is None else contact.height,
        ),
        metadata={"urdf": os.fspath(args.urdf), "controller": args.controller},
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: parse, run, and turn framework errors into one line on stderr."""
    return cli.command_main(build_parser(), run_urdf, argv, check=check_urdf_args)
