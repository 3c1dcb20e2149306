"""What an experiment is, as plain data: the specification objects, validated once.

An :class:`ExperimentSpec` gathers the robot (:class:`RobotSpec`), the reference
(:class:`ReferenceSpec`), the controller setup (:class:`ControllerSpec`), the device model
(:class:`DeviceSpec`), the state estimator (:class:`EstimatorSpec`), the learning
(:class:`LearningSpec`), the timing (:class:`TimingSpec`), the simulated plant
(:class:`PlantSpec`: the Pinocchio plant or MuJoCo) and the outputs (:class:`OutputSpec`).
Every field has the default the commands use; :func:`validate`
checks them all at once and raises one :class:`~rbc.exceptions.ParameterError` naming
every bad field and its valid choices. :func:`app.build.build` and :func:`app.build.run`
take a spec; the command line converts its arguments into one (:mod:`app.cli.spec`).

The vocabulary is the commands': ``gains`` is ``"nominal"`` (the robot's own tuning: Table 2
for the leg, the tuning rule of :mod:`app.tuning` for any other robot) or ``"device"``
(:func:`app.device_tuning.device_tuning`); ``gain_timing`` is ``"tick"`` (the Riccati gain
solved inside the command, the offline default) or ``"deferred"`` (after the command, for
the next tick: the real-time default); ``device`` is the device *model* (``ideal``,
``osl``: :data:`rbc.device.PRESETS`), never the real-time process (``backend``).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from typing import TYPE_CHECKING

from app.learning import LEARNING_DEFAULTS, LEARNING_KINDS, LearningOptions
from app.trials import CONTROL_PERIOD
from estimators import NAMES as ESTIMATORS
from rbc.contact import PlaneContact
from rbc.device import PRESETS, Spike, StuckEncoder
from rbc.exceptions import ParameterError, RbcError
from rbc.faults import Push
from rbc.model import BASE_CHOICES, JOINT_LIMIT_CHOICES, RobotModel
from rbc.simulation import INTEGRATORS, MAX_STEP
from rbc.trajectory import Trajectory

if TYPE_CHECKING:
    from app.definition import RobotDefinition
    from app.registry import ComparisonGains
    from app.tuning import Tuning

#: ``ControllerSpec.gains``: the robot's own tuning, or device-aware gains.
GAINS = ("nominal", "device")

#: ``ControllerSpec.gain_timing``: inside the command (offline default) or after it.
GAIN_TIMINGS = ("tick", "deferred")

#: ``ControllerSpec.contact_force``: the contact force of the law's u_add (T_e) and the
#: estimator's prediction, from the contact model (the belt spring) or from the device's foot
#: load cell (``rbc.contact.MeasuredContact``).
CONTACT_FORCES = ("model", "measured")

#: ``ReferenceSpec.source`` that builds a reference from the robot (rbc.auto_reference).
AUTO_REFERENCE = "auto"

#: Longest continuous walk [strides or periods].
MAX_STRIDES = 3000

#: ``PlantSpec.engine``: the controller's own rigid-body equations (Pinocchio, or the
#: definition's analytic plant under ``robot.perturbation``) or MuJoCo (rbc.mujoco_plant).
ENGINES = ("pinocchio", "mujoco")

#: ``PlantSpec.contact`` of the MuJoCo plant (:data:`rbc.mujoco_plant.CONTACT_MODES`):
#: the framework's contact spring as an external force, or MuJoCo's own contact.
MUJOCO_CONTACTS = ("force", "mujoco")


@dataclass(frozen=True)
class ContactSpec:
    """A plane contact to simulate and to model in u_add.

    Attributes:
        frame: Name of the contact frame of the URDF.
        height: World z of the plane [m].
        stiffness: Spring constant [N/m].
        friction: Ratio of tangential to normal force β [-].
    """

    frame: str
    height: float = 0.0
    stiffness: float = 1e4
    friction: float = 0.0

    def build(self, robot: RobotModel) -> PlaneContact:
        """The :class:`~rbc.contact.PlaneContact` on ``robot``."""
        return PlaneContact(robot, self.frame, self.height, self.stiffness, self.friction)


@dataclass(frozen=True)
class RobotSpec:
    """The robot: a URDF file, or a robot's own definition (e.g. ``robots.prosthesis.LEG``).

    Attributes:
        urdf: A fixed-base URDF (see :mod:`rbc.model` for its joints); with a
            ``definition``, that robot's description from this file (its joints as the
            definition's: e.g. the leg with other masses); None: the definition's own.
        definition: A :class:`app.definition.RobotDefinition` (its model, contact,
            nominal tuning, default reference and initial state); None: the generic
            definition of ``urdf``.
        contact: A plane contact under one frame (URDF robots; a definition has its own).
        base: ``"fixed"`` welds a floating base to the world (a notice says so), ``"auto"``
            refuses it (:data:`rbc.model.BASE_CHOICES`).
        armature: Rotor inertia added to M's diagonal [kg m² or kg], one value or n.
        name: A public robot by name instead of ``urdf`` (:mod:`app.public_robots`).
        joint_limits: ``"urdf"`` or ``"bullet"`` (lower > upper, or none: unlimited),
            :data:`rbc.model.JOINT_LIMIT_CHOICES`.
        controller_urdf: The controller's model from another URDF (a wrong model).
        pushes: Force impulses on the plant's frames.
        perturbation: Factors of the plant's parameters that the definition knows (the
            leg: ``{"P1": 1.3}``); the controller keeps the nominal model.
    """

    urdf: str | os.PathLike | None = None
    definition: RobotDefinition | None = None
    contact: ContactSpec | None = None
    base: str = "fixed"
    armature: float | tuple[float, ...] | None = None
    controller_urdf: str | os.PathLike | None = None
    pushes: tuple[Push, ...] = ()
    perturbation: Mapping[str, float] = field(default_factory=dict)
    name: str | None = None
    joint_limits: str = "urdf"


@dataclass(frozen=True)
class ReferenceSpec:
    """The trajectory to track.

    Attributes:
        source: None (the robot's default), ``"auto"`` (built from the robot), a gait
            name the definition knows (the leg: ``designed``, ``human``), a CSV path
            (column ``t`` [s] and one column per driving joint, SI units) or a
            :class:`~rbc.trajectory.Trajectory`.
        periodic: The CSV holds one period (last row = first row).
        duration: Trial length [s]; None: the reference's.
        strides: Strides of a definition's default gait.
        blend: Join the reference to the initial state over this many seconds (the
            definitions that start off the reference: the leg); None: the robot's default.
        q0: Initial positions (n) or positions and velocities (2n) [m, rad, m/s, rad/s];
            None: the robot's default (the reference's first sample, the leg's x_initial).
        stride_variation: Stride times varying by ± this fraction, a fixed sequence
            (the leg: ``robots.prosthesis.reference.stride_times``); 0: every stride alike.
    """

    source: str | os.PathLike | Trajectory | None = None
    periodic: bool = False
    duration: float | None = None
    strides: int = 4
    blend: float | None = None
    q0: tuple[float, ...] | None = None
    stride_variation: float = 0.0


@dataclass(frozen=True)
class ControllerSpec:
    """The control law and its gains.

    Attributes:
        name: Registry name (:data:`app.registry.CONTROLLERS`, the definition's subset);
            None: the robot's default (ILC + PD-SDRE + SMC).
        gains: One of :data:`GAINS`.
        tuning: A TOML override file or a :class:`~app.tuning.Tuning` of the nominal
            gains (URDF robots), or None.
        gain_timing: One of :data:`GAIN_TIMINGS`.
        gain_hold: Ticks between the Riccati solves (1: every tick).
        law_gains: The comparison laws' gains (PD + gravity, computed torque, the
            adaptive and integral laws, LQR); None: the robot's tuned ones (the leg's
            ``robots.prosthesis.gains.GAINS``; a URDF robot's from the tuning rule).
        contact_force: One of :data:`CONTACT_FORCES`: the contact force the law
            compensates (T_e in u_add) and the estimator predicts with, the model's or the
            device's load cell's (a PD-SDRE or SDRE law, a device with a load cell, a
            sampled controller).
    """

    name: str | None = None
    gains: str = "nominal"
    tuning: str | os.PathLike | Tuning | None = None
    gain_timing: str = "tick"
    gain_hold: int = 1
    law_gains: ComparisonGains | None = None
    contact_force: str = "model"


@dataclass(frozen=True)
class DeviceSpec:
    """The device model between plant and law (sensing and actuation).

    With ``model="ideal"`` the law reads the true state, or the sensor of ``noise_q``,
    ``noise_v``, ``quantization``, ``delay`` and ``seed``; with another model those
    change the device's own values.

    Attributes:
        model: A device model name, one of :data:`rbc.device.PRESETS`.
        delay: Delay in controller ticks (None: the model's).
        encoder_bits: Revolute encoders of B bits per revolution.
        linear_step: Prismatic encoders' step [m].
        velocity_sensor: The device also measures velocities.
        actuator_bandwidth: First-order torque bandwidth [Hz] (0: ideal actuators).
        drop_rate: Probability that a joint's sample is lost at a tick.
        spikes: Encoder spikes.
        stuck: Stuck encoders.
        noise_q: Gaussian noise on the positions [m or rad].
        noise_v: Gaussian noise on the velocities [m/s or rad/s].
        quantization: Encoder resolution of the positions [m or rad].
        seed: Seed of the noise.
    """

    model: str = "ideal"
    delay: int | None = None
    encoder_bits: int | None = None
    linear_step: float | None = None
    velocity_sensor: bool = False
    actuator_bandwidth: float | None = None
    drop_rate: float | None = None
    spikes: tuple[Spike, ...] = ()
    stuck: tuple[StuckEncoder, ...] = ()
    noise_q: float = 0.0
    noise_v: float = 0.0
    quantization: float = 0.0
    seed: int = 0

    def knobs(self) -> list[str]:
        """The fields given that only a non-ideal device model has."""
        given = {
            "encoder_bits": self.encoder_bits is not None,
            "linear_step": self.linear_step is not None,
            "velocity_sensor": self.velocity_sensor,
            "actuator_bandwidth": self.actuator_bandwidth is not None,
            "drop_rate": self.drop_rate is not None,
            "spikes": bool(self.spikes),
            "stuck": bool(self.stuck),
        }
        return [name for name, on in given.items() if on]


@dataclass(frozen=True)
class EstimatorSpec:
    """The state estimator between the device and the law.

    Attributes:
        name: One of :data:`estimators.NAMES`; ``"ideal"``: the law gets the true state
            (offline default), ``"measured"``: the device's reading (needs velocity sensing).
    """

    name: str = "ideal"


@dataclass(frozen=True)
class LearningSpec:
    """Trials and learning.

    Attributes:
        iterations: ILC trials (None: the robot's default: 10 for the leg, Table 2; 3
            otherwise).
        kind: One of :data:`app.learning.LEARNING_KINDS`: ``"paper"`` (rule (27)) or
            ``"error"`` (error-driven ILC across strides).
        walk: Continuous walking: one run of this many periods of a periodic reference,
            no reset, learning at every heel strike; None: ``iterations`` trials.
        options: The stride clock and the error-driven design's settings.
    """

    iterations: int | None = None
    kind: str = "paper"
    walk: int | None = None
    options: LearningOptions = LEARNING_DEFAULTS


@dataclass(frozen=True)
class TimingSpec:
    """The controller's and the integrator's time steps.

    Attributes:
        control_period: Controller period [s], command held between ticks; None: the
            controller inside the integrator.
        max_step: Largest integrator step [s].
        integrator: One of :data:`rbc.simulation.INTEGRATORS` (``"auto"``: Radau for a
            stiff plant).
    """

    control_period: float | None = CONTROL_PERIOD
    max_step: float = MAX_STEP
    integrator: str = "auto"


@dataclass(frozen=True)
class PlantSpec:
    """The simulated robot: which engine integrates it (the controller keeps its own model).

    The MuJoCo plant (:class:`rbc.mujoco_plant.MujocoPlant`) is compiled by MuJoCo from
    the plant's URDF; its fields other than ``engine`` are MuJoCo's and are refused with
    the Pinocchio plant.

    Attributes:
        engine: One of :data:`ENGINES`; ``"pinocchio"`` (default) integrates the
            controller's equations (:class:`rbc.plant.RigidBodyPlant`, or the
            definition's perturbed plant under ``robot.perturbation``).
        contact: How the robot's contact acts in MuJoCo, one of :data:`MUJOCO_CONTACTS`;
            None: MuJoCo's own contact (``"mujoco"``), the honest model mismatch. Robots
            without a contact have nothing to choose.
        integrator: MuJoCo's integrator (:data:`rbc.mujoco_plant.INTEGRATORS`).
        timestep: MuJoCo's step [s], > 0.
        friction: MuJoCo's joint friction law (:data:`rbc.mujoco_plant.FRICTION_LAWS`).
        damping_ratio: ζ of MuJoCo's own contact (b = 2 ζ √(k m_eff)), >= 0.
        impedance: solimp d of MuJoCo's own contact, in
            :data:`rbc.mujoco_plant.IMPEDANCE_RANGE`: the default 1e-4 makes its normal
            force the contact's spring k r + b ṙ, 0.9999 a stiff constraint.
    """

    engine: str = "pinocchio"
    contact: str | None = None
    integrator: str = "RK4"
    timestep: float = 1e-4
    friction: str = "smooth"
    damping_ratio: float = 1.0
    impedance: float = 1e-4

    @property
    def contact_mode(self) -> str:
        """The MuJoCo contact mode: ``contact`` or MuJoCo's own."""
        return self.contact or "mujoco"

    def describe(self) -> str:
        """One line for reports: ``pinocchio``, or MuJoCo's contact, integrator and step."""
        if self.engine != "mujoco":
            return self.engine
        return (
            f"mujoco ({self.contact_mode} contact, {self.integrator} at {self.timestep:g} s, "
            f"{self.friction} friction)"
        )

    def mujoco_fields(self) -> list[str]:
        """The MuJoCo fields given away from their defaults."""
        base = PlantSpec()
        return [
            f.name
            for f in fields(self)
            if f.name != "engine" and getattr(self, f.name) != getattr(base, f.name)
        ]


#: The default plant: the controller's own equations (Pinocchio).
PINOCCHIO = PlantSpec()


@dataclass(frozen=True)
class OutputSpec:
    """What a run reports.

    Attributes:
        normalisation: Divisor of RMSE_1 in the metrics [m or rad]; None: the robot's
            (0.02 m for the leg, 1 otherwise).
        progress: Progress bars on stderr.
    """

    normalisation: float | None = None
    progress: bool = False


@dataclass(frozen=True)
class ExperimentSpec:
    """One experiment, every part at the commands' defaults.

    Attributes:
        robot: The robot.
        reference: The trajectory.
        controller: The law and its gains.
        device: The device model.
        estimator: The state estimator.
        learning: Trials and learning.
        timing: Time steps.
        output: What the run reports.
        plant: The simulated robot's engine.
    """

    robot: RobotSpec
    reference: ReferenceSpec = ReferenceSpec()
    controller: ControllerSpec = ControllerSpec()
    device: DeviceSpec = DeviceSpec()
    estimator: EstimatorSpec = EstimatorSpec()
    learning: LearningSpec = LearningSpec()
    timing: TimingSpec = TimingSpec()
    output: OutputSpec = OutputSpec()
    plant: PlantSpec = PINOCCHIO

    def as_dict(self) -> dict:
        """The spec as JSON-ready data (objects by their ``repr``)."""
        return {f.name: _plain(getattr(self, f.name)) for f in fields(self)}


def _plain(value):
    if hasattr(value, "__dataclass_fields__") and not isinstance(value, type):
        return {f.name: _plain(getattr(value, f.name)) for f in fields(value)}
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    if isinstance(value, os.PathLike):
        return os.fspath(value)
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return repr(value)


def _finite(value: float | None, low: float | None = None, strict: bool = False) -> bool:
    if value is None:
        return True
    if not isinstance(value, int | float) or not math.isfinite(value):
        return False
    if low is None:
        return True
    return value > low if strict else value >= low


def _choice(problems: list[str], where: str, value, valid) -> None:
    if value not in valid:
        problems.append(f"{where} {value!r} is not one of {', '.join(map(repr, valid))}")


def _robot_problems(r: RobotSpec) -> list[str]:
    problems = []
    if r.urdf is None and r.definition is None and r.name is None:
        problems.append(
            "robot: give a urdf, a name, a definition, or both (the definition's robot from "
            "the urdf)"
        )
    problems += _name_problems(r)
    _choice(problems, "robot.base", r.base, BASE_CHOICES)
    _choice(problems, "robot.joint_limits", r.joint_limits, JOINT_LIMIT_CHOICES)
    arm = r.armature
    values = () if arm is None else (arm,) if isinstance(arm, int | float) else tuple(arm)
    if not all(_finite(x, 0.0) for x in values):
        problems.append(f"robot.armature must be finite and >= 0, got {arm}")
    c = r.contact
    if c is not None:
        if r.definition is not None:
            problems.append("robot.contact is for URDF robots (a definition has its own)")
        for name in ("height", "stiffness", "friction"):
            if not _finite(getattr(c, name), None if name == "height" else 0.0):
                problems.append(
                    f"robot.contact.{name} must be a finite number"
                    + ("" if name == "height" else " >= 0")
                    + f", got {getattr(c, name)}"
                )
    return problems


def _name_problems(r: RobotSpec) -> list[str]:
    if r.name is None:
        return []
    if r.urdf is not None or r.definition is not None:
        return ["robot.name is instead of robot.urdf and robot.definition: give one"]
    from app.public_robots import public_robot  # the package is looked up only when named

    try:
        public_robot(r.name)
    except RbcError as exc:
        return [f"robot.name: {exc}"]
    return []


def _reference_problems(ref: ReferenceSpec, learning: LearningSpec) -> list[str]:
    problems = []
    if not _finite(ref.duration, 0.0, strict=True):
        problems.append(f"reference.duration must be a finite number > 0 s, got {ref.duration}")
    if int(ref.strides) != ref.strides or ref.strides < 1:
        problems.append(f"reference.strides must be a whole number >= 1, got {ref.strides}")
    if not _finite(ref.blend, 0.0):
        problems.append(f"reference.blend must be a finite number >= 0 s, got {ref.blend}")
    if not (_finite(ref.stride_variation, 0.0) and ref.stride_variation < 0.5):
        problems.append(
            f"reference.stride_variation must be in [0, 0.5), got {ref.stride_variation}"
        )
    if ref.q0 is not None and not all(_finite(x) for x in ref.q0):
        problems.append(f"reference.q0 values must be finite numbers, got {ref.q0}")
    if ref.periodic and (isinstance(ref.source, Trajectory) or ref.source == AUTO_REFERENCE):
        problems.append(
            "reference.periodic is for a CSV file (a trajectory or 'auto' says it itself)"
        )
    if learning.walk is not None and ref.duration is not None:
        problems.append("reference.duration: a walk sets the run's length (N periods)")
    return problems


def _controller_problems(c: ControllerSpec, timing: TimingSpec, learning: LearningSpec):
    problems = []
    _choice(problems, "controller.gains", c.gains, GAINS)
    _choice(problems, "controller.gain_timing", c.gain_timing, GAIN_TIMINGS)
    _choice(problems, "controller.contact_force", c.contact_force, CONTACT_FORCES)
    if c.contact_force == "measured" and timing.control_period is None:
        problems.append(
            "controller.contact_force 'measured' needs a sampled controller (a "
            "timing.control_period)"
        )
    if int(c.gain_hold) != c.gain_hold or c.gain_hold < 1:
        problems.append(f"controller.gain_hold must be a whole number >= 1, got {c.gain_hold}")
    if c.gains == "device" and c.tuning is not None:
        problems.append("controller.tuning: give either a tuning or device-aware gains")
    timed = c.gain_timing != "tick" or c.gain_hold != 1
    if timed and timing.control_period is None:
        problems.append(
            "controller.gain_timing and controller.gain_hold need a sampled controller "
            "(a timing.control_period)"
        )
    if timed and learning.walk is not None:
        problems.append(
            "controller.gain_timing and controller.gain_hold are for trials, not a learning.walk"
        )
    return problems


def _device_problems(
    d: DeviceSpec, estimator: EstimatorSpec, timing: TimingSpec, contact_force: str = "model"
):
    problems = []
    _choice(problems, "device.model", d.model, sorted(PRESETS))
    _choice(problems, "estimator.name", estimator.name, ESTIMATORS)
    if d.delay is not None and (int(d.delay) != d.delay or d.delay < 0):
        problems.append(f"device.delay must be a whole number >= 0 ticks, got {d.delay}")
    if d.encoder_bits is not None and not 1 <= d.encoder_bits <= 32:
        problems.append(f"device.encoder_bits must be in 1..32, got {d.encoder_bits}")
    for name, unit in (("linear_step", "m"), ("actuator_bandwidth", "Hz")):
        if not _finite(getattr(d, name), 0.0):
            problems.append(f"device.{name} must be a finite number >= 0 {unit}")
    if d.drop_rate is not None and not 0 <= d.drop_rate < 1:
        problems.append(f"device.drop_rate must be in [0, 1), got {d.drop_rate}")
    for name in ("noise_q", "noise_v", "quantization"):
        if not _finite(getattr(d, name), 0.0):
            problems.append(f"device.{name} must be a finite number >= 0, got {getattr(d, name)}")
    if d.knobs() and d.model == "ideal":
        knobs = ", ".join(f"device.{k}" for k in d.knobs())
        problems.append(f"{knobs} change a device: give device.model 'osl'")
    if contact_force == "measured" and d.model in PRESETS and not PRESETS[d.model].load_cell:
        problems.append(
            f"controller.contact_force 'measured' needs a device with a load cell: device.model "
            f"{d.model!r} has none (with one: "
            f"{', '.join(k for k, v in sorted(PRESETS.items()) if v.load_cell)})"
        )
    if estimator.name == "measured" and d.model != "ideal" and not d.velocity_sensor:
        problems.append("estimator.name 'measured' needs device.velocity_sensor")
    sensing = d.noise_q or d.noise_v or d.quantization or d.delay
    if timing.control_period is None and (
        d.model != "ideal" or estimator.name != "ideal" or sensing
    ):
        problems.append("device and estimator (and sensor faults) need a sampled controller")
    return problems


def _learning_problems(le: LearningSpec, timing: TimingSpec) -> list[str]:
    problems = []
    _choice(problems, "learning.kind", le.kind, LEARNING_KINDS)
    if le.iterations is not None and (int(le.iterations) != le.iterations or le.iterations < 1):
        problems.append(f"learning.iterations must be a whole number >= 1, got {le.iterations}")
    if le.walk is not None:
        if int(le.walk) != le.walk or not 1 <= le.walk <= MAX_STRIDES:
            problems.append(f"learning.walk must be in 1..{MAX_STRIDES} strides, got {le.walk}")
        if timing.control_period is None:
            problems.append("learning.walk needs the sampled controller (a control period)")
    o = le.options
    if o.gain is not None and not _finite(o.gain, 0.0, strict=True):
        problems.append(f"learning.options.gain must be a finite number > 0, got {o.gain}")
    if not 0 < o.forgetting <= 1:
        problems.append(f"learning.options.forgetting must be in (0, 1], got {o.forgetting}")
    return problems


def _timing_problems(t: TimingSpec, output: OutputSpec) -> list[str]:
    problems = []
    if not _finite(t.control_period, 0.0, strict=True):
        problems.append(f"timing.control_period must be a finite number > 0 s, got "
                        f"{t.control_period}")  # fmt: skip
    if not _finite(t.max_step, 0.0, strict=True):
        problems.append(f"timing.max_step must be a finite number > 0 s, got {t.max_step}")
    _choice(problems, "timing.integrator", t.integrator, list(INTEGRATORS))
    if not _finite(output.normalisation, 0.0, strict=True):
        problems.append(f"output.normalisation must be a finite number > 0, got "
                        f"{output.normalisation}")  # fmt: skip
    return problems


def _plant_problems(p: PlantSpec, robot: RobotSpec) -> list[str]:
    problems = []
    _choice(problems, "plant.engine", p.engine, ENGINES)
    if p.engine != "mujoco":
        given = p.mujoco_fields()
        if given and p.engine in ENGINES:
            names = ", ".join(f"plant.{name}" for name in given)
            problems.append(f"{names} are options of the MuJoCo plant: give plant.engine 'mujoco'")
        return problems
    from rbc import mujoco_plant  # MuJoCo is imported only for a MuJoCo plant

    if p.contact is not None:
        _choice(problems, "plant.contact", p.contact, MUJOCO_CONTACTS)
    _choice(problems, "plant.integrator", p.integrator, list(mujoco_plant.INTEGRATORS))
    _choice(problems, "plant.friction", p.friction, mujoco_plant.FRICTION_LAWS)
    if not _finite(p.timestep, 0.0, strict=True):
        problems.append(f"plant.timestep must be a finite number > 0 s, got {p.timestep}")
    if not _finite(p.damping_ratio, 0.0):
        problems.append(f"plant.damping_ratio must be a finite number >= 0, got {p.damping_ratio}")
    low, high = mujoco_plant.IMPEDANCE_RANGE
    if not (isinstance(p.impedance, (int, float)) and low <= p.impedance <= high):
        problems.append(f"plant.impedance must be in [{low:g}, {high:g}], got {p.impedance}")
    if robot.perturbation:
        problems.append(
            "robot.perturbation changes the definition's own plant equations; MuJoCo "
            "compiles the URDF: give plant.engine 'pinocchio', or a perturbed URDF as "
            "robot.urdf"
        )
    return problems


def problems(spec: ExperimentSpec) -> list[str]:
    """Every problem of ``spec`` that needs no file or model, one line each (empty: valid)."""
    return [
        *_robot_problems(spec.robot),
        *_reference_problems(spec.reference, spec.learning),
        *_controller_problems(spec.controller, spec.timing, spec.learning),
        *_device_problems(spec.device, spec.estimator, spec.timing, spec.controller.contact_force),
        *_learning_problems(spec.learning, spec.timing),
        *_timing_problems(spec.timing, spec.output),
        *_plant_problems(spec.plant, spec.robot),
    ]


def validate(spec: ExperimentSpec) -> ExperimentSpec:
    """``spec`` if it is valid.

    Raises:
        ParameterError: One message listing every problem (field, value, valid choices).
    """
    from app.definition import definition_of  # the definitions build on this module's specs

    found = problems(spec)
    found += definition_of(spec).problems(spec)
    if found:
        raise ParameterError("invalid experiment: " + "; ".join(found))
    return spec
