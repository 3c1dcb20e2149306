"""What every real-time command shares: its options, the device it starts, the run, the report.

``python -m robots.prosthesis.realtime`` and ``python -m app.realtime`` build their robot,
plant, law, reference and estimator (a :class:`RunParts`) and hand them to :func:`run` with
the parsed options of :func:`add_options`. :func:`run` starts the device (``--device sim``:
the simulated device process; ``--device osl``: the Open Source Leg SDK bridge), the viewer
(``--viz``, through the callable the command passes: the viewer lives above this package),
runs the session (:func:`session`, which ``bench/bench_realtime.py`` calls too) and prints
the timing, tracking and safety summary (``--json``: that summary as JSON only).

Exit status: 0 when the run reached its duration, 130 after SIGINT/SIGTERM, 1 when a fault
tripped the supervisor (the first trip is printed).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from collections.abc import Callable

import numpy as np

from estimators import NAMES as ESTIMATORS
from rbc.device import PRESETS, DeviceModel, preset
from rbc.exceptions import RbcError
from rbc.model import RobotModel
from rbc.simulation import Plant
from realtime.bridge import start_osl_bridge
from realtime.loop import LoopConfig
from realtime.session import SessionResult, run_session
from realtime.sim_device import DeviceStall, SimulatedDeviceSpec, start_simulated_device
from realtime.tap import StateTap

#: Devices ``--device`` can start.
DEVICES = ("sim", "osl")

#: Longest run a command accepts [s].
MAX_DURATION = 3600.0


@dataclasses.dataclass(frozen=True)
class RunParts:
    """What a command builds for its run and hands to :func:`session` / :func:`run`.

    Attributes:
        robot: The controller's model.
        plant: The simulated plant (``--device sim``).
        plant_robot: The plant's robot model.
        law: The control law.
        reference: The trajectory (at least ``--duration`` long).
        x0: Initial state of the plant and the estimator, (2n,).
        estimator: The estimator, or None for the true state.
        model: The device model (its period is the loop's, s).
    """

    robot: RobotModel
    plant: Plant
    plant_robot: RobotModel
    law: object
    reference: object
    x0: np.ndarray
    estimator: object
    model: DeviceModel


def _stall(text: str) -> DeviceStall:
    parts = text.split(",")
    try:
        return DeviceStall(float(parts[0]), float(parts[1]) if len(parts) > 1 else 0.2)
    except (ValueError, IndexError, RbcError) as exc:
        raise argparse.ArgumentTypeError(
            f"expected T[,DUR] in seconds, got {text!r}: {exc}"
        ) from None


def _gain_hold(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        value = 0
    if value < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number of ticks >= 1, got {text!r}")
    return value


def add_options(parser: argparse.ArgumentParser, *, default_estimator: str = "ekf") -> None:
    """Add the real-time options to ``parser``."""
    g = parser.add_argument_group("real-time loop")
    g.add_argument(
        "--device",
        choices=DEVICES,
        default="sim",
        help="sim: the plant in another process; osl: the Open Source Leg SDK "
        "bridge (default: %(default)s)",
    )
    g.add_argument(
        "--duration",
        type=float,
        default=10.0,
        metavar="S",
        help="length of the run [s] (default: %(default)s)",
    )
    g.add_argument(
        "--estimator",
        choices=ESTIMATORS,
        default=default_estimator,
        help="state estimator; 'ideal': the simulated device's true state (default: %(default)s)",
    )
    g.add_argument(
        "--device-model",
        choices=sorted(PRESETS),
        default="osl",
        help="encoders, delay and actuators of the device (default: %(default)s)",
    )
    g.add_argument(
        "--period",
        type=float,
        default=None,
        metavar="S",
        help="loop period [s] (default: the device model's, 1 ms)",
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
        "--gain-in-tick",
        action="store_true",
        help="solve the Riccati gain inside each tick's command (the offline law's timing); "
        "default: after the command is written, for the next tick",
    )
    g.add_argument(
        "--gain-hold",
        type=_gain_hold,
        default=1,
        metavar="K",
        help="ticks between the law's Riccati solves, the gain held in between (default: "
        "%(default)s, every tick)",
    )
    g.add_argument("--cpu", type=int, default=None, help="pin the loop to this CPU")
    g.add_argument("--device-cpu", type=int, default=None, help="pin the device to this CPU")
    g.add_argument(
        "--priority",
        type=int,
        default=None,
        metavar="P",
        help="SCHED_FIFO priority 1-99 of the loop and the device (needs the "
        "privilege; default: the normal scheduler)",
    )
    g.add_argument(
        "--stall",
        type=_stall,
        default=None,
        metavar="T[,DUR]",
        help="the simulated device hangs at time T for DUR seconds (default 0.2)",
    )
    o = parser.add_argument_group("Open Source Leg bridge (--device osl)")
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
    v = parser.add_argument_group("viewer")
    v.add_argument(
        "--viz",
        action="store_true",
        help="a live Meshcat view on 127.0.0.1, fed from the loop at ~30 fps",
    )
    v.add_argument("--port", type=int, default=None, help="port of the Meshcat server")


def check_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line errors for options that make no sense."""
    if not (math.isfinite(args.duration) and 0 < args.duration <= MAX_DURATION):
        parser.error(f"--duration must be in (0, {MAX_DURATION:g}] s, got {args.duration}")
    if args.period is not None and not (math.isfinite(args.period) and 1e-4 <= args.period <= 0.1):
        parser.error(f"--period must be in [0.0001, 0.1] s, got {args.period}")
    if args.priority is not None and not 1 <= args.priority <= 99:
        parser.error(f"--priority must be in 1..99, got {args.priority}")
    if args.port is not None and not 0 < args.port < 65536:
        parser.error(f"--port must be in 1..65535, got {args.port}")
    if args.stall is not None and args.device != "sim":
        parser.error("--stall needs --device sim")
    if args.device != "osl" and (args.osl_port or args.osl_gear or args.osl_offline):
        parser.error("--osl-port, --osl-gear and --osl-offline need --device osl")
    if args.device == "osl" and args.estimator == "ideal":
        parser.error("--estimator ideal needs the true state: only --device sim has it")
    if args.estimator == "measured":
        parser.error("--estimator measured needs velocity sensing; the devices send positions")


def device_model(args: argparse.Namespace) -> DeviceModel:
    """The device model ``--device-model`` names (at ``--period`` if given)."""
    model = preset(args.device_model)
    return model if args.period is None else model.with_(period=args.period)


def _start_device(args, parts: RunParts):
    if args.device == "osl":
        return start_osl_bridge(
            parts.robot,
            parts.model,
            args.osl_port,
            args.osl_gear or [1.0] * len(args.osl_port),
            offline=args.osl_offline,
            python=args.osl_python,
            cpu=args.device_cpu,
            priority=args.priority,
        )
    spec = SimulatedDeviceSpec(
        parts.plant,
        parts.plant_robot,
        parts.model,
        parts.x0,
        stall=args.stall,
        cpu=args.device_cpu,
        priority=args.priority,
    )
    return start_simulated_device(spec)


def session(
    args: argparse.Namespace,
    parts: RunParts,
    *,
    log_path: str | None = None,
    tap: StateTap | None = None,
    metadata: dict | None = None,
    on_start: Callable[[object], None] | None = None,
) -> SessionResult:
    """Start the device of ``args``, run the loop on it for ``--duration``, close it.

    Args:
        args: Parsed options of :func:`add_options` (``--device``, ``--duration``,
            ``--cpu``, ``--device-cpu``, ``--priority``, ``--stall``, ``--osl-*``).
        parts: The robot, plant, law, reference, initial state, estimator and device model.
        log_path: The flight log (Parquet), or None for none.
        tap: The viewer's state tap, or None.
        metadata: Footer entries of the flight log.
        on_start: Called with the started device before the loop runs.

    Returns:
        The session's result (summary, log path and rows).
    """
    config = LoopConfig(
        period=parts.model.period, duration=args.duration, cpu=args.cpu, priority=args.priority
    )
    device = _start_device(args, parts)
    try:
        if on_start is not None:
            on_start(device)
        return run_session(
            device,
            parts.law,
            parts.reference,
            parts.robot,
            parts.model,
            config,
            estimator=parts.estimator,
            initial_state=parts.x0,
            log_path=log_path,
            tap=tap,
            metadata=metadata,
        )
    finally:
        device.close()


def _finite(value):
    """``value`` with every NaN or Inf float replaced by None (strict JSON)."""
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def report(result: SessionResult) -> str:
    """The human-readable summary of a run."""
    s = result.summary
    lines = [
        f"ticks run: {s.ticks}; late (held the last command): {s.late}; missed deadlines: "
        f"{s.missed} (device held {s.device_late}); skipped: {s.skipped} "
        f"({100 * s.missed_fraction:.3f} % missed or skipped)",
        "loop period [us]: p50 {p50:.1f}, p99 {p99:.1f}, max {max:.1f}".format(**s.period_us),
        "tick compute [us]: p50 {p50:.1f}, p99 {p99:.1f}, max {max:.1f}".format(**s.compute_us),
        "tracking RMSE (true state): "
        + ", ".join(
            f"{name} {value:.4g}" for name, value in zip(s.joint_names, s.rmse, strict=True)
        ),
        f"supervisor: {s.state}; device disabled: {'yes' if s.disabled else 'not confirmed'}",
    ]
    for trip in s.trips:
        lines.append(
            f"trip at tick {trip['tick']} (t = {trip['t']:.3f} s): {trip['rule']}: {trip['detail']}"
        )
    if result.log_path is not None:
        lines.append(f"flight log: {result.log_path} ({result.log_rows} rows)")
    return "\n".join(lines)


def run(
    args: argparse.Namespace,
    parts: RunParts,
    *,
    viewer: Callable[[str], tuple[object, str]] | None = None,
    metadata: dict | None = None,
) -> int:
    """Start the device (and viewer), run the session, print the summary; the exit status.

    Args:
        args: Parsed options of :func:`add_options`.
        parts: The robot, plant, law, reference, initial state, estimator and device model.
        viewer: Starts the viewer on a tap file; returns (process, URL line).
        metadata: Extra footer entries of the flight log.
    """
    say = (lambda *a: None) if args.json else print
    tap = viewer_process = None
    try:
        if args.viz and viewer is not None:
            tap = StateTap(parts.robot.n)
            viewer_process, url = viewer(tap.path)

        def ready(device) -> None:
            if tap is not None:
                print(url, file=sys.stderr if args.json else sys.stdout, flush=True)
            say(
                f"{args.device} device ready (pid {device.pid}); running {args.duration:g} s at "
                f"{1 / parts.model.period:g} Hz ..."
            )

        result = session(
            args,
            parts,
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
    if args.json:
        out = result.summary.as_dict()
        out["log"] = result.log_path
        out["log_rows"] = result.log_rows
        print(json.dumps(_finite(out), indent=2, allow_nan=False))
    else:
        print(report(result))
    first = result.summary.trips[0]["rule"] if result.summary.trips else "end"
    return {"end": 0, "signal": 130}.get(first, 1)
