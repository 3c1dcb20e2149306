"""An experiment in the soft real-time loop: the device process, the session, the report.

The same :class:`app.spec.ExperimentSpec` as offline gives the loop its parts
(:func:`parts`: the robot, plant, law, reference, initial state, estimator and device model,
through :func:`app.build.build`); a :class:`RealtimeSpec` says which device process runs
(``backend``: ``"sim"``, the simulated device in another process, or ``"osl"``, the Open
Source Leg SDK bridge) and how the loop is scheduled. :func:`session` starts the device,
runs the loop for the duration (:func:`realtime.session.run_session`) and closes it::

    from app import ExperimentSpec, RobotSpec
    from app.realtime import RealtimeSpec, parts, session

    result = session(parts(spec), RealtimeSpec(duration=2.0))
    print(report(result))

``python -m app.realtime --urdf PATH --reference CSV`` is the command (:mod:`app.cli.realtime`).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable

import numpy as np

from app.build import build
from app.spec import ExperimentSpec
from rbc.device import IDEAL, DeviceModel
from rbc.exceptions import ParameterError
from rbc.model import RobotModel
from rbc.simulation import Plant
from realtime.bridge import start_osl_bridge
from realtime.loop import LoopConfig
from realtime.session import SessionResult, run_session
from realtime.sim_device import (
    DEVICE_METHODS,
    DeviceStall,
    SimulatedDeviceSpec,
    start_simulated_device,
)
from realtime.tap import StateTap

#: Device processes ``RealtimeSpec.backend`` can start.
BACKENDS = ("sim", "osl")

#: Longest run [s].
MAX_DURATION = 3600.0


@dataclasses.dataclass(frozen=True)
class RealtimeSpec:
    """The device process and the loop's scheduling.

    Attributes:
        backend: One of :data:`BACKENDS`.
        duration: Length of the run [s].
        cpu: CPU the loop is pinned to, or None.
        device_cpu: CPU the device process is pinned to, or None.
        priority: ``SCHED_FIFO`` priority 1–99 of the loop and the device, or None.
        stall: The simulated device hangs (``backend="sim"``), or None.
        osl_python: The SDK environment's python (``backend="osl"``).
        osl_ports: Serial port of each joint's Dephy actuator, in joint order.
        osl_gears: Gear ratio of each joint's actuator (default 1 each).
        osl_offline: The SDK's offline mode (no hardware).
        device_integrator: The simulated device's integrator, one of
            :data:`realtime.sim_device.DEVICE_METHODS` (``backend="sim"``).
        spin: The loop busy-waits this long before each release [s] and polls for the
            device's sample instead of sleeping in the socket, so its CPU stays awake
            from one tick to the next (costs that CPU); None: the loop's default wait
            (:class:`realtime.loop.LoopConfig`).
        poll: The loop polls the socket for the device's sample after each release
            instead of sleeping in it (always with ``spin``; see
            :class:`realtime.loop.LoopConfig`).
        shed_after: A tick that woke more than this after its release, × the period,
            sheds the law's deferred gain solve (holds the gain one more tick), in [0, 1);
            None: never (:class:`realtime.loop.LoopConfig`).
    """

    backend: str = "sim"
    duration: float = 10.0
    cpu: int | None = None
    device_cpu: int | None = None
    priority: int | None = None
    stall: DeviceStall | None = None
    osl_python: str | None = None
    osl_ports: tuple[str, ...] = ()
    osl_gears: tuple[float, ...] = ()
    osl_offline: bool = False
    device_integrator: str = "fixed"
    spin: float | None = None
    poll: bool = LoopConfig.poll
    shed_after: float | None = LoopConfig.shed_after

    def problems(self, estimator: str | None = None) -> list[str]:
        """Every problem of the spec (and of the estimator named, if given), one line each."""
        found = []
        if self.backend not in BACKENDS:
            found.append(f"backend {self.backend!r} is not one of {', '.join(map(repr, BACKENDS))}")
        if not (math.isfinite(self.duration) and 0 < self.duration <= MAX_DURATION):
            found.append(f"duration must be in (0, {MAX_DURATION:g}] s, got {self.duration}")
        if self.priority is not None and not 1 <= self.priority <= 99:
            found.append(f"priority must be in 1..99, got {self.priority}")
        if self.spin is not None and not (math.isfinite(self.spin) and self.spin >= 0):
            found.append(f"spin must be >= 0 s, got {self.spin}")
        if self.shed_after is not None and not 0.0 <= self.shed_after < 1.0:
            found.append(f"shed_after must be in [0, 1) (x the period), got {self.shed_after}")
        if self.stall is not None and self.backend != "sim":
            found.append("stall needs backend 'sim'")
        if self.device_integrator not in DEVICE_METHODS:
            found.append(
                f"device_integrator {self.device_integrator!r} is not one of "
                + ", ".join(map(repr, DEVICE_METHODS))
            )
        elif self.device_integrator != "fixed" and self.backend != "sim":
            found.append("device_integrator needs backend 'sim'")
        osl = self.osl_ports or self.osl_gears or self.osl_offline
        if self.backend != "osl" and osl:
            found.append("osl_ports, osl_gears and osl_offline need backend 'osl'")
        if self.backend == "osl" and estimator == "ideal":
            found.append("estimator 'ideal' needs the true state: only backend 'sim' has it")
        if estimator == "measured":
            found.append("estimator 'measured' needs velocity sensing; the devices send positions")
        return found


@dataclasses.dataclass(frozen=True)
class RunParts:
    """What the loop runs: the experiment's parts.

    Attributes:
        robot: The controller's model.
        plant: The simulated plant (``backend="sim"``).
        plant_robot: The plant's robot model.
        law: The control law.
        reference: The trajectory (at least the run's duration long).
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


def parts(spec: ExperimentSpec) -> RunParts:
    """The loop's parts of ``spec``, built as offline (:func:`app.build.build`).

    The loop period is ``spec.timing.control_period``; ``spec.device.model="ideal"`` is the
    ideal device model at that period.

    Raises:
        ParameterError: An invalid spec, or sensor faults on the ideal device model (the
            device process takes them from a device model).
    """
    d = spec.device
    if d.model == "ideal" and (d.noise_q or d.noise_v or d.quantization or d.delay):
        raise ParameterError(
            "device.noise_q, device.noise_v, device.quantization and device.delay with "
            "device.model 'ideal' make an offline sensor; in real time give device.model 'osl'"
        )
    e = build(spec)
    model = e.device if e.device is not None else IDEAL.with_(period=e.period)
    return RunParts(e.robot, e.plant, e.plant_robot, e.law, e.reference, e.x0, e.estimator, model)


def start_device(rt: RealtimeSpec, run: RunParts):
    """Start the device process of ``rt.backend`` for ``run``; the caller closes it."""
    if rt.backend == "osl":
        return start_osl_bridge(
            run.robot,
            run.model,
            list(rt.osl_ports),
            list(rt.osl_gears) or [1.0] * len(rt.osl_ports),
            offline=rt.osl_offline,
            python=rt.osl_python,
            cpu=rt.device_cpu,
            priority=rt.priority,
        )
    spec = SimulatedDeviceSpec(
        run.plant,
        run.plant_robot,
        run.model,
        run.x0,
        stall=rt.stall,
        cpu=rt.device_cpu,
        priority=rt.priority,
        method=rt.device_integrator,
    )
    return start_simulated_device(spec)


def session(
    run: RunParts,
    rt: RealtimeSpec,
    *,
    log_path: str | None = None,
    tap: StateTap | None = None,
    metadata: dict | None = None,
    on_start: Callable[[object], None] | None = None,
) -> SessionResult:
    """Start the device of ``rt``, run the loop on it for ``rt.duration``, close it.

    Args:
        run: The robot, plant, law, reference, initial state, estimator and device model.
        rt: The device process and the loop's scheduling.
        log_path: The flight log (Parquet), or None for none.
        tap: The viewer's state tap, or None.
        metadata: Footer entries of the flight log.
        on_start: Called with the started device before the loop runs.

    Raises:
        ParameterError: A bad ``rt`` (every problem in one message).
    """
    found = rt.problems("ideal" if run.estimator is None else None)
    if found:
        raise ParameterError("invalid real-time run: " + "; ".join(found))
    if rt.spin is not None and rt.spin >= run.model.period:
        raise ParameterError(
            f"invalid real-time run: spin {rt.spin:g} s must be shorter than the loop "
            f"period {run.model.period:g} s"
        )
    config = LoopConfig(
        period=run.model.period,
        duration=rt.duration,
        cpu=rt.cpu,
        priority=rt.priority,
        spin=rt.spin,
        poll=rt.poll or (rt.spin is not None and rt.spin > 0.0),
        shed_after=rt.shed_after,
    )
    device = start_device(rt, run)
    try:
        if on_start is not None:
            on_start(device)
        return run_session(
            device,
            run.law,
            run.reference,
            run.robot,
            run.model,
            config,
            estimator=run.estimator,
            initial_state=run.x0,
            log_path=log_path,
            tap=tap,
            metadata=metadata,
        )
    finally:
        device.close()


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


def exit_status(result: SessionResult) -> int:
    """0 when the run reached its duration, 130 after SIGINT/SIGTERM, 1 after a fault trip."""
    first = result.summary.trips[0]["rule"] if result.summary.trips else "end"
    return {"end": 0, "signal": 130}.get(first, 1)


def main(argv: list[str] | None = None) -> int:
    """``python -m app.realtime``: :func:`app.cli.realtime.main` (the command's options)."""
    from app.cli.realtime import main as command_main  # the command is built on this module

    return command_main(argv)


if __name__ == "__main__":
    raise SystemExit(main())
