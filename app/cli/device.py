"""Command-line options for the device, the state estimator and device-aware gains.

Shared by ``python -m robots.prosthesis.run``, ``python -m app.track`` (and the robots'
``run`` commands) and the device comparison. ``--device ideal --estimator ideal`` is the
behaviour without these options: the law gets the true state (or today's ``--noise-q`` /
``--quantization`` / ``--delay`` sensor). With a non-ideal ``--device`` those sensor options
change the device instead (noise, resolution of every joint, delay in ticks, seed).
"""

from __future__ import annotations

import argparse
import math

import numpy as np

from app.trials import LearningRun
from estimators import NAMES as ESTIMATORS
from estimators import make_estimator
from rbc.contact import PlaneContact
from rbc.device import PRESETS, DeviceModel, Spike, StuckEncoder, preset
from rbc.exceptions import ParameterError
from rbc.model import RobotModel


def _spike(text: str) -> Spike:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected JOINT,T,STEPS, got {text!r}")
    try:
        return Spike(int(parts[0]), float(parts[1]), float(parts[2]))
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"bad spike {text!r}: JOINT is an index, T and STEPS numbers"
        ) from None


def _stuck(text: str) -> StuckEncoder:
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected JOINT,T,DUR, got {text!r}")
    try:
        return StuckEncoder(int(parts[0]), float(parts[1]), float(parts[2]))
    except (ValueError, ParameterError) as exc:
        raise argparse.ArgumentTypeError(f"bad stuck encoder {text!r}: {exc}") from None


def add_device_options(
    parser: argparse.ArgumentParser,
    gains: tuple[str, ...],
    gains_default: str,
    with_delay: bool = True,
) -> None:
    """Add --device, --estimator, --gains and the device knobs (and --delay) to ``parser``."""
    g = parser.add_argument_group("device and state estimation")
    if with_delay:
        g.add_argument(
            "--delay",
            type=int,
            default=None,
            metavar="K",
            help="the device's delay in controller ticks",
        )
    g.add_argument(
        "--device",
        default="ideal",
        choices=sorted(PRESETS),
        help="device between plant and controller (default: %(default)s: the true "
        "state, ideal actuators)",
    )
    g.add_argument(
        "--estimator",
        default="ideal",
        choices=ESTIMATORS,
        help="state estimator; 'ideal' gives the law the true state, 'measured' "
        "the device's reading (needs --velocity-sensor) (default: %(default)s)",
    )
    g.add_argument(
        "--gains",
        default=gains_default,
        choices=gains,
        help="controller gains; 'device' caps the tuning rule's bandwidths by the "
        "device's delay, actuator bandwidth and resolution (default: %(default)s)",
    )
    g.add_argument(
        "--encoder-bits",
        type=int,
        default=None,
        metavar="B",
        help="revolute encoders of B bits per revolution",
    )
    g.add_argument(
        "--linear-step", type=float, default=None, metavar="M", help="prismatic encoders' step [m]"
    )
    g.add_argument(
        "--velocity-sensor",
        action="store_true",
        help="the device also measures velocities (noise: --noise-v)",
    )
    g.add_argument(
        "--actuator-bandwidth",
        type=float,
        default=None,
        metavar="HZ",
        help="first-order torque bandwidth of the actuators [Hz] (0: ideal)",
    )
    g.add_argument(
        "--drop-rate",
        type=float,
        default=None,
        metavar="P",
        help="probability that a joint's sample is lost at a tick",
    )
    g.add_argument(
        "--spike",
        action="append",
        default=[],
        type=_spike,
        metavar="JOINT,T,STEPS",
        help="add STEPS encoder steps to joint JOINT's sample at time T [s]; repeatable",
    )
    g.add_argument(
        "--stuck",
        action="append",
        default=[],
        type=_stuck,
        metavar="JOINT,T,DUR",
        help="freeze joint JOINT's encoder from T for DUR seconds; repeatable",
    )


def check_device_args(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """One-line errors for device options that make no sense."""
    if getattr(args, "delay", None) is not None and args.delay < 0:
        parser.error(f"--delay must be >= 0 ticks, got {args.delay}")
    if args.encoder_bits is not None and not 1 <= args.encoder_bits <= 32:
        parser.error(f"--encoder-bits must be in 1..32, got {args.encoder_bits}")
    if args.linear_step is not None and not (
        math.isfinite(args.linear_step) and args.linear_step >= 0
    ):
        parser.error(f"--linear-step must be >= 0 m, got {args.linear_step}")
    if args.actuator_bandwidth is not None and not (
        math.isfinite(args.actuator_bandwidth) and args.actuator_bandwidth >= 0
    ):
        parser.error(f"--actuator-bandwidth must be >= 0 Hz, got {args.actuator_bandwidth}")
    if args.drop_rate is not None and not 0 <= args.drop_rate < 1:
        parser.error(f"--drop-rate must be in [0, 1), got {args.drop_rate}")
    knobs = [
        name
        for name, given in (
            ("--encoder-bits", args.encoder_bits is not None),
            ("--linear-step", args.linear_step is not None),
            ("--velocity-sensor", args.velocity_sensor),
            ("--actuator-bandwidth", args.actuator_bandwidth is not None),
            ("--drop-rate", args.drop_rate is not None),
            ("--spike", bool(args.spike)),
            ("--stuck", bool(args.stuck)),
        )
        if given
    ]
    if knobs and args.device == "ideal":
        parser.error(f"{', '.join(knobs)} change a device: give --device (e.g. osl)")
    if args.estimator == "measured" and not args.velocity_sensor and args.device != "ideal":
        parser.error("--estimator measured needs --velocity-sensor")
    if (args.estimator != "ideal" or args.device != "ideal") and getattr(args, "continuous", False):
        parser.error("a device or state estimator needs the sampled controller; drop --continuous")


def device_from_args(args: argparse.Namespace, period: float) -> DeviceModel | None:
    """The device the options describe, or None for the ideal one (today's loop).

    The sensor options ``--noise-q``, ``--noise-v``, ``--quantization``, ``--delay`` and
    ``--seed`` (where the command has them and they were given) modify a non-ideal device.
    """
    if args.device == "ideal":
        return None
    device = preset(args.device).with_(period=period)
    changes: dict = {}
    if args.encoder_bits is not None:
        changes["encoder_bits"] = args.encoder_bits
    if args.linear_step is not None:
        changes["linear_step"] = args.linear_step
    if args.velocity_sensor:
        changes["velocity_sensor"] = True
    if args.actuator_bandwidth is not None:
        changes["actuator_bandwidth"] = (
            None if args.actuator_bandwidth == 0 else 2.0 * math.pi * args.actuator_bandwidth
        )
    if args.drop_rate is not None:
        changes["drop_rate"] = args.drop_rate
    if args.spike:
        changes["spikes"] = tuple(args.spike)
    if args.stuck:
        changes["stuck"] = tuple(args.stuck)
    for option, field in (
        ("noise_q", "noise_q"),
        ("noise_v", "noise_v"),
        ("quantization", "resolution"),
        ("seed", "seed"),
    ):
        value = getattr(args, option, None)
        if value:
            changes[field] = value
    delay = getattr(args, "delay", None)
    if delay is not None:
        changes["delay_ticks"] = delay
    return device.with_(**changes) if changes else device


def build_estimator(
    name: str, robot: RobotModel, device: DeviceModel | None, contact: PlaneContact | None
):
    """The estimator ``name`` on ``device`` (the ideal device when None), or None."""
    return make_estimator(name, robot, device if device is not None else PRESETS["ideal"], contact)


def estimation_metrics(run: LearningRun, device: DeviceModel | None, estimator: str) -> dict:
    """JSON-ready estimator statistics of a run: RMS errors of what the law acted on.

    Keys: ``device`` (its numbers), ``estimator``, ``estimator_rmse_q`` and
    ``estimator_rmse_v`` (final trial, per joint [m or rad, m/s or rad/s]; zeros when the
    law got the true state), ``faults_flagged`` and ``faults_injected`` (all trials).
    """
    final = run.final.result
    n = final.q.shape[1]
    if final.estimate_q is None:
        rmse_q, rmse_v = np.zeros(n), np.zeros(n)
    else:
        rmse_q = np.sqrt(np.mean((final.estimate_q - final.q) ** 2, axis=0))
        rmse_v = np.sqrt(np.mean((final.estimate_v - final.v) ** 2, axis=0))
    return {
        "device": None if device is None else device.describe(),
        "estimator": estimator,
        "estimator_rmse_q": rmse_q.tolist(),
        "estimator_rmse_v": rmse_v.tolist(),
        "faults_flagged": int(sum(tr.result.flagged for tr in run.trials)),
        "faults_injected": int(sum(tr.result.faults for tr in run.trials)),
    }


def estimation_line(args: argparse.Namespace, metrics: dict) -> str:
    """The printed summary of the estimator: its RMS errors and the faults it flagged.

    Args:
        args: The parsed ``--estimator`` and ``--device``.
        metrics: The run's metrics with the keys of :func:`estimation_metrics`.
    """
    return (
        f"estimator {args.estimator} on device {args.device}: RMS error q = "
        + ", ".join(f"{x:.3g}" for x in metrics["estimator_rmse_q"])
        + "; q' = "
        + ", ".join(f"{x:.3g}" for x in metrics["estimator_rmse_v"])
        + f"; faults injected {metrics['faults_injected']}, flagged "
        f"{metrics['faults_flagged']}"
    )
