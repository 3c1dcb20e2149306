"""The options every experiment command shares, each defined once, with one meaning.

* ``--reference {designed,human,auto}|CSV`` and ``--periodic`` (:func:`add_reference_options`):
  a gait the robot names, a motion built from the robot, or a CSV file (``--out`` of any
  command writes the reference it used as ``reference.csv``, which every command reads).
* ``--device ideal|osl``: the device *model* between plant and law (encoders, delay,
  actuators; :data:`rbc.device.PRESETS`), in every command. The real-time commands start a
  device *process* too: that is ``--backend sim|osl`` (:mod:`app.cli.realtime`).
* ``--estimator NAME``: the state estimator (:data:`estimators.NAMES`).
* ``--gains nominal|device``: ``nominal`` is the robot's own tuning (Table 2 for the leg,
  the tuning rule of :mod:`app.tuning` for any other robot); ``device`` caps the rule's
  bandwidths by the device's delay, actuator bandwidth and resolution.
* ``--gain-timing tick|deferred`` and ``--gain-hold K``: the Riccati gain solved inside
  each tick's command, or after it for the next tick; and every K-th tick.
* ``--plant pinocchio|mujoco`` and ``--mujoco-contact force|mujoco`` (offline commands):
  the engine of the simulated robot (:class:`app.spec.PlantSpec`).

The defaults are per kind of command (:data:`OFFLINE`, :data:`REALTIME`) and are stated in
``--help``; the timing knobs go in one group listed last (:func:`advanced_group`).
:mod:`app.cli.spec` turns the parsed values into an :class:`app.spec.ExperimentSpec`; the
spec checks them (:func:`app.spec.validate`).
"""

from __future__ import annotations

import argparse
from collections.abc import Mapping, Sequence
from typing import NamedTuple

from app.cli.common import (
    ADVANCED,
    add_cluster_options,
    add_noise_options,
    add_output_options,
)
from app.learning import LEARNING_KINDS, STARTS, STRIKES
from app.spec import AUTO_REFERENCE, CONTACT_FORCES, ENGINES, GAIN_TIMINGS, GAINS, MUJOCO_CONTACTS
from estimators import NAMES as ESTIMATORS
from rbc.device import PRESETS, Spike, StuckEncoder
from rbc.exceptions import ParameterError
from rbc.model import BASE_CHOICES, JOINT_LIMIT_CHOICES


class Defaults(NamedTuple):
    """The defaults of the shared options for one kind of command.

    Attributes:
        kind: "offline" or "real-time", for ``--help``.
        device: ``--device``.
        estimator: ``--estimator``.
        gains: ``--gains``.
        gain_timing: ``--gain-timing``.
    """

    kind: str
    device: str
    estimator: str
    gains: str
    gain_timing: str


#: The simulations (``run``, ``track``, the robots' ``run``): the true state, the
#: robot's own gains, the gain inside the tick (the golden numbers).
OFFLINE = Defaults("offline", "ideal", "ideal", "nominal", "tick")

#: The real-time loop: the OSL-class device, the EKF, device-aware gains, the gain solved
#: after the write (the command on the deadline's path holds no Riccati solve).
REALTIME = Defaults("real-time", "osl", "ekf", "device", "deferred")


def _triple(text: str, make, fields: str, what: str):
    """``JOINT,A,B`` → ``make(int(JOINT), float(A), float(B))`` (argparse's error otherwise)."""
    parts = text.split(",")
    if len(parts) != 3:
        raise argparse.ArgumentTypeError(f"expected {fields}, got {text!r}")
    try:
        return make(int(parts[0]), float(parts[1]), float(parts[2]))
    except (ValueError, ParameterError) as exc:
        raise argparse.ArgumentTypeError(
            f"bad {what} {text!r}: JOINT is an index, the others numbers ({exc})"
        ) from None


def parse_spike(text: str) -> Spike:
    """``JOINT,T,STEPS`` → :class:`rbc.device.Spike` (argparse ``type``)."""
    return _triple(text, Spike, "JOINT,T,STEPS", "spike")


def parse_stuck(text: str) -> StuckEncoder:
    """``JOINT,T,DUR`` → :class:`rbc.device.StuckEncoder` (argparse ``type``)."""
    return _triple(text, StuckEncoder, "JOINT,T,DUR", "stuck encoder")


def add_description_options(parser) -> None:
    """``--robot NAME``, ``--base fixed|auto`` and ``--joint-limits urdf|bullet``.

    Read by :func:`app.cli.track.robot_spec` into :class:`app.spec.RobotSpec` (``name``,
    ``base``, ``joint_limits``).
    """
    parser.add_argument(
        "--robot",
        default=None,
        metavar="NAME",
        help="a public robot by name instead of --urdf (e.g. ur5, panda, talos_arm; needs "
        "the 'robots' extra: example-robot-data); its meshes are found for --html/--viz",
    )
    parser.add_argument(
        "--base",
        default="fixed",
        choices=BASE_CHOICES,
        help="'fixed' welds the root link (or a floating joint) to the world, with a notice "
        "when the robot looks meant to float; 'auto' refuses such a robot (default: "
        "%(default)s)",
    )
    parser.add_argument(
        "--joint-limits",
        default="urdf",
        choices=JOINT_LIMIT_CHOICES,
        help="how <limit lower upper> is read: 'urdf' (lower >= upper: the joint cannot "
        "move) or 'bullet' (lower > upper, or none: unlimited, as pybullet) (default: "
        "%(default)s)",
    )


def add_gain_options(
    parser, defaults: Defaults, nominal: str = "the robot's own tuning", advanced=None
) -> None:
    """``--gains``, ``--gain-timing``, ``--gain-hold`` and (offline) ``--contact-force``.

    Args:
        parser: A parser or option group.
        defaults: The command's kind.
        nominal: What ``nominal`` is for this command's robot(s).
        advanced: Where the timing knobs go (:func:`advanced_group`); None: ``parser``.
    """
    advanced = parser if advanced is None else advanced
    parser.add_argument(
        "--gains",
        default=defaults.gains,
        choices=GAINS,
        help=f"controller gains: 'nominal' = {nominal}; 'device' caps the tuning rule's "
        "bandwidths by the device's delay, actuator bandwidth and resolution (default for "
        f"{defaults.kind} commands: %(default)s)",
    )
    advanced.add_argument(
        "--gain-timing",
        default=defaults.gain_timing,
        choices=GAIN_TIMINGS,
        help="when the PD-SDRE / SDRE laws solve their Riccati gain: 'tick' inside each "
        "command, 'deferred' after the command, for the next tick (default for "
        f"{defaults.kind} commands: %(default)s)",
    )
    advanced.add_argument(
        "--gain-hold",
        type=int,
        default=1,
        metavar="K",
        help="ticks between the Riccati solves, the gain held in between (default: "
        "%(default)s, every tick)",
    )
    if defaults is REALTIME:  # the real-time device sends no load-cell reading
        return
    advanced.add_argument(
        "--contact-force",
        default="model",
        choices=CONTACT_FORCES,
        help="the contact force the PD-SDRE / SDRE laws compensate and the estimator "
        "predicts with: 'model' the belt spring at the estimated state, 'measured' the "
        "device's foot load cell (--device osl) (default: %(default)s)",
    )


def add_estimator_option(parser, defaults: Defaults) -> None:
    """``--estimator NAME``."""
    parser.add_argument(
        "--estimator",
        default=defaults.estimator,
        choices=ESTIMATORS,
        help="state estimator; 'ideal' gives the law the true state, 'measured' the "
        f"device's reading (needs --velocity-sensor) (default for {defaults.kind} "
        "commands: %(default)s)",
    )


def add_device_options(
    parser: argparse.ArgumentParser,
    defaults: Defaults = OFFLINE,
    seed: str = "seed of the sensor noise",
):
    """``--device`` (the device model), its knobs and the sensor faults; returns the group.

    Args:
        parser: The command's parser.
        defaults: The command's kind.
        seed: What ``--seed`` seeds, for its help.
    """
    g = parser.add_argument_group("device model and sensor faults")
    g.add_argument(
        "--device",
        default=defaults.device,
        choices=sorted(PRESETS),
        help="device model between plant and controller: 'ideal' = the true state and "
        f"ideal actuators (default for {defaults.kind} commands: %(default)s)",
    )
    g.add_argument(
        "--delay",
        type=int,
        default=None,
        metavar="K",
        help="measurement delay in controller ticks (with a device model: its delay)",
    )
    add_noise_options(g, seed)
    g.add_argument(
        "--quantization",
        type=float,
        default=0.0,
        metavar="STEP",
        help="encoder resolution of the positions [m or rad]",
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
        type=parse_spike,
        metavar="JOINT,T,STEPS",
        help="add STEPS encoder steps to joint JOINT's sample at time T [s]; repeatable",
    )
    g.add_argument(
        "--stuck",
        action="append",
        default=[],
        type=parse_stuck,
        metavar="JOINT,T,DUR",
        help="freeze joint JOINT's encoder from T for DUR seconds; repeatable",
    )
    return g


def add_viewer_options(
    parser: argparse.ArgumentParser,
    viz: str = "serve a Meshcat view on 127.0.0.1 and play the run",
    playback: bool = True,
) -> None:
    """The viewer: ``--viz`` and ``--port``; with ``playback`` ``--html``, ``--viz-iteration``, ...

    Args:
        parser: The command's parser.
        viz: What ``--viz`` shows, for its help.
        playback: The options of a finished run's playback too (offline commands).
    """
    v = parser.add_argument_group("viewer")
    v.add_argument("--viz", action="store_true", help=viz)
    v.add_argument("--port", type=int, default=None, help="port of the Meshcat server")
    if not playback:
        return
    v.add_argument(
        "--html",
        metavar="FILE",
        default=None,
        help="write a self-contained animated HTML page of the run",
    )
    v.add_argument(
        "--viz-iteration",
        type=int,
        default=None,
        metavar="K",
        help="which ILC iteration to show, 1-based (default: the last)",
    )
    v.add_argument("--loop", action="store_true", help="loop the live playback")
    v.add_argument(
        "--package-dir",
        action="append",
        default=None,
        metavar="DIR",
        help="folder searched for package:// meshes (repeatable; default: the "
        "URDF's folder, its parent and ROS_PACKAGE_PATH); missing meshes are drawn "
        "as capsules",
    )


def advanced_group(parser: argparse.ArgumentParser):
    """The parser's one group of timing knobs (controller period, gain timing, scheduling).

    Created on first use; every later call returns the same group, so each command lists
    its timing knobs together, after the options a user sets first.
    """
    group = getattr(parser, "advanced_options", None)
    if group is None:
        group = parser.add_argument_group(
            ADVANCED, "when things run: the defaults suit almost every use"
        )
        parser.advanced_options = group
    return group


def reference_metavar(gaits: Sequence[str] = ()) -> str:
    """``{designed,human,auto}|CSV``: the named references a ``--reference`` takes, or a file."""
    return "{" + ",".join((*gaits, AUTO_REFERENCE)) + "}|CSV"


def add_reference_options(
    parser: argparse.ArgumentParser,
    gaits: Mapping[str, str] | None = None,
    *,
    columns: str = "one column per driving URDF joint (m or rad)",
    default: str | None = None,
    required: bool = False,
    strides: int | None = None,
    strides_help: str = "strides of a gait by name",
    blend: float | None = None,
) -> None:
    """``--reference``, ``--periodic`` and (given their defaults) ``--strides``, ``--blend``.

    The one definition of the reference's options: a named gait of the robot (``gaits``),
    ``auto`` (a smooth motion built from the robot, :mod:`rbc.auto_reference`) or a CSV
    file (``--periodic``: it holds one period). :func:`app.cli.spec.experiment_spec` reads
    them into :class:`app.spec.ReferenceSpec`.

    Args:
        parser: The command's parser.
        gaits: Name → what it is, of the robot's gaits (the leg: designed, human).
        columns: The CSV's joint columns, for the help.
        default: The reference when none is given (None: the robot's default).
        required: ``--reference`` must be given.
        strides: Default of ``--strides`` (None: no such option).
        strides_help: What ``--strides`` counts for this command.
        blend: Default of ``--blend`` [s] (None: no such option).
    """
    gaits = dict(gaits or {})
    named = [f"'{name}' ({what})" for name, what in gaits.items()]
    named.append(f"'{AUTO_REFERENCE}' (a smooth motion around a pose the effort limits hold)")
    if default is None and not required:
        stated = " (default: " + (f"'{next(iter(gaits))}'" if gaits else "none") + ")"
    else:
        stated = "" if required else " (default: %(default)s)"
    parser.add_argument(
        "--reference",
        metavar=reference_metavar(tuple(gaits)),
        default=default,
        required=required,
        help="the trajectory to track: " + ", ".join(named) + f", or a CSV file: column t "
        f"[s] and {columns}; a command's --out writes the reference it used as "
        f"reference.csv, which every command reads back{stated}",
    )
    parser.add_argument(
        "--periodic",
        action="store_true",
        help="the CSV holds one period to repeat (last row = first row); needed to walk "
        "or run longer than the file",
    )
    if strides is not None:
        parser.add_argument(
            "--strides",
            type=int,
            default=strides,
            metavar="N",
            help=f"{strides_help} (default: %(default)s)",
        )
    if blend is not None:
        parser.add_argument(
            "--blend",
            type=float,
            default=blend,
            metavar="S",
            help="start the reference at the robot's initial state and join it over this "
            "many seconds (quintic blend of position and velocity; 0: no blend) "
            "(default: %(default)s)",
        )


def add_experiment_options(
    parser: argparse.ArgumentParser,
    defaults: Defaults = OFFLINE,
    nominal: str = "the robot's own tuning",
    plant: bool = False,
    seed: str = "seed of the sensor noise",
) -> None:
    """The device model, the estimator and the gains: every shared option of an experiment.

    Args:
        parser: The command's parser.
        defaults: The command's kind.
        nominal: What ``--gains nominal`` is for this command's robot(s).
        plant: Add ``--plant`` and ``--mujoco-contact`` (:func:`add_plant_options`).
        seed: What ``--seed`` seeds, for its help.
    """
    g = add_device_options(parser, defaults, seed)
    add_estimator_option(g, defaults)
    add_gain_options(g, defaults, nominal, advanced_group(parser))
    if plant:
        add_plant_options(parser)


def add_plant_options(parser, contact: bool = True, refused: str | None = None) -> None:
    """``--plant`` (the simulated robot's engine) and, with a contact, ``--mujoco-contact``.

    Args:
        parser: A parser or option group.
        contact: The command's robot(s) can have a contact (offer ``--mujoco-contact``).
        refused: Why this command refuses ``--plant mujoco`` (:func:`refuse_plant`), for
            ``--help``; None: it runs on either.
    """
    note = "" if refused is None else "; 'mujoco' is refused here: " + refused.replace("%", "%%")
    parser.add_argument(
        "--plant",
        default="pinocchio",
        choices=ENGINES,
        help="engine of the simulated robot: 'pinocchio' integrates the controller's own "
        "equations, 'mujoco' compiles the same URDF in MuJoCo (an independent plant; the "
        f"controller keeps its Pinocchio model){note} (default: %(default)s)",
    )
    if contact:
        parser.add_argument(
            "--mujoco-contact",
            default=None,
            choices=MUJOCO_CONTACTS,
            help="with --plant mujoco: 'mujoco' = MuJoCo's own contact (default: the honest "
            "model mismatch), 'force' = the controller's contact spring as an external force",
        )


def add_sweep_options(parser: argparse.ArgumentParser, files: str, refused: str) -> None:
    """A command running many changed plants: ``--plant``, the Dask options and the outputs.

    Args:
        parser: The command's parser.
        files: What ``--out`` writes, for its help.
        refused: Why it refuses ``--plant mujoco``.
    """
    add_plant_options(parser, contact=False, refused=refused)
    add_cluster_options(parser)
    add_output_options(parser, files)


def refuse_plant(args: argparse.Namespace, why: str) -> None:
    """Refuse ``--plant`` other than pinocchio in one line where it has no meaning.

    Raises:
        ParameterError: ``--plant X: why; use --plant pinocchio``.
    """
    engine = getattr(args, "plant", "pinocchio")
    if engine != "pinocchio":
        raise ParameterError(f"--plant {engine}: {why}; use --plant pinocchio")


def add_learning_options(parser: argparse.ArgumentParser, walk_help: str, strikes_help: str):
    """Add ``--learning``, ``--walk`` and the :class:`LearningOptions` to ``parser``.

    Args:
        parser: The command's parser.
        walk_help: What ``--walk STRIDES`` runs, for this command.
        strikes_help: Where ``--strikes contact`` takes heel strikes from, for this command.

    Returns:
        The argparse option group (a command may add its own walking options to it).
    """
    w = parser.add_argument_group("learning and continuous walking")
    w.add_argument("--learning", choices=LEARNING_KINDS, default="paper",
                   help="learning law: 'paper' = rule (27) (default; trial-wise, or per stride "
                   "with --walk), 'error' = error-driven ILC across strides "
                   "(controllers.error_ilc)")  # fmt: skip
    w.add_argument("--walk", type=int, default=None, metavar="STRIDES", help=walk_help)
    w.add_argument(
        "--ilc-gain",
        type=float,
        default=None,
        metavar="G",
        help="error-driven learning gain (default: chosen by the convergence condition)",
    )
    w.add_argument(
        "--forgetting",
        type=float,
        default=1.0,
        metavar="L",
        help="error-driven forgetting factor in (0, 1] (default: %(default)s, none)",
    )
    w.add_argument(
        "--ilc-start",
        choices=STARTS,
        default="zero",
        help="error-driven memory before the first stride: 'zero' (the feedback loop alone) "
        "or 'model' (the model's D_d by phase, what rule (27) converges to) "
        "(default: %(default)s)",
    )
    w.add_argument(
        "--strikes",
        choices=STRIKES,
        default="contact",
        help=f"the learning's stride clock: {strikes_help}, or the reference's own phase "
        "(default: %(default)s)",
    )
    w.add_argument(
        "--stride-variation",
        type=float,
        default=0.0,
        metavar="F",
        help="stride times vary by +-F (e.g. 0.03), a fixed sequence T_k = T (1 + F sin(2 pi k "
        "g)), g the golden ratio's conjugate (default: %(default)s, every stride alike)",
    )
    return w


def estimation_line(metrics: dict, device: str) -> str:
    """The printed summary of the estimator: its RMS errors and the faults it flagged.

    Args:
        metrics: The run's metrics (keys of :func:`app.result.estimation_metrics`).
        device: The device model's name.
    """
    return (
        f"estimator {metrics['estimator']} on device {device}: RMS error q = "
        + ", ".join(f"{x:.3g}" for x in metrics["estimator_rmse_q"])
        + "; q' = "
        + ", ".join(f"{x:.3g}" for x in metrics["estimator_rmse_v"])
        + f"; faults injected {metrics['faults_injected']}, flagged "
        f"{metrics['faults_flagged']}"
    )
