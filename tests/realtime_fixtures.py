"""Shared pieces of the real-time tests: a small robot, its device, laws and a runner."""

from __future__ import annotations

import dataclasses
import os

import numpy as np
import pandas as pd

import urdf
from app.device_tuning import device_tuning
from app.registry import build_controller
from controllers.pd_gravity import PdGravity
from estimators import make_estimator
from rbc.control import ControlOutput, assemble
from rbc.device import OSL
from rbc.model import RobotModel
from rbc.simulation import RigidBodyPlant
from rbc.trajectory import load_csv
from realtime.flight_log import FlightLog
from realtime.loop import LoopConfig, run_loop
from realtime.safety import SafetyConfig, SafetySupervisor
from realtime.session import run_session
from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec, start_simulated_device
from robots.double_pendulum.urdf_gen import SHIPPED
from robots.prosthesis.experiment import belt, leg_model, leg_setup, pd_sdre_name
from robots.prosthesis.parameters import X_INITIAL
from robots.prosthesis.reference import blended_reference

REFERENCE_PATH = SHIPPED.reference_path

#: Test loop period [s]: 200 Hz keeps the tests' timing far from the deadlines on a busy
#: 2-core machine (the 1 kHz numbers are the benchmark's, bench/bench_realtime.py).
PERIOD = 0.005

#: The device model of the tests: the OSL preset at the test period.
DEVICE = OSL.with_(period=PERIOD)

#: SCHED_FIFO priority of the tests' loop and device (ignored where not permitted).
PRIORITY = 10


def pendulum_urdf(tmp_path, shoulder=(-np.pi, np.pi)) -> str:
    """The double pendulum's URDF, with the shoulder's position limits replaced."""
    text = open(urdf.path("double_pendulum"), encoding="utf-8").read()
    old = 'lower="-3.141592653589793" upper="3.141592653589793"'
    text = text.replace(old, f'lower="{shoulder[0]!r}" upper="{shoulder[1]!r}"', 1)
    path = os.path.join(tmp_path, "pendulum.urdf")
    with open(path, "w", encoding="utf-8") as file:
        file.write(text)
    return path


def reference(robot: RobotModel):
    """The double pendulum's shipped stride, repeated."""
    return load_csv(REFERENCE_PATH, robot.joint_names, periodic=True)


def pd_law(robot: RobotModel) -> PdGravity:
    """A cheap PD + gravity law (kp 100, kd 10), for the true state."""
    return PdGravity(robot, 100.0, 10.0)


def estimated_pd_law(robot: RobotModel) -> PdGravity:
    """A PD + gravity law (kp 10, kd 1) that stays stable on a filtered-difference estimate.

    Through the OSL device model at 200 Hz the filtered difference's lag makes
    :func:`pd_law` (and kp 20, kd 5) oscillate with a growing amplitude — offline too
    (``simulate`` with the same device and estimator: elbow velocities of 300 rad/s in
    2 s) —, so a test using them raced the velocity limit; kp 10, kd 1 tracks as offline
    (elbow |q̇| ≤ 1.2 rad/s, RMSE 0.09 / 0.02 rad).
    """
    return PdGravity(robot, 10.0, 1.0)


class PushedLaw(PdGravity):
    """A soft PD + gravity law with a constant extra effort on joint 0 (kp 20, kd 5).

    The extra effort drives joint 0 away from the reference by ``push`` / 20 rad at rest:
    past a limit that is nearer than that.
    """

    def __init__(self, robot: RobotModel, push: float) -> None:
        super().__init__(robot, 20.0, 5.0)
        self.push = np.zeros(robot.n)
        self.push[0] = push

    def command(self, t, q, v, ref) -> ControlOutput:
        """The PD + gravity command with the push added to the feedback (pure)."""
        out = super().command(t, q, v, ref)
        return assemble(
            out.feedback + self.push, out.robust, out.learning, out.compensation, self.effort_limit
        )


class NanAfter:
    """An estimator wrapper that returns NaN velocities from tick ``tick`` on."""

    def __init__(self, inner, tick: int) -> None:
        self.inner, self.tick, self.k = inner, tick, 0

    def reset(self, t0, q0, v0) -> None:
        """Reset the wrapped estimator."""
        self.k = 0
        self.inner.reset(t0, q0, v0)

    def step(self, measurement, u_applied):
        """The wrapped estimate, NaN velocities from ``tick`` on."""
        estimate = self.inner.step(measurement, u_applied)
        self.k += 1
        if self.k > self.tick:
            return estimate._replace(v=np.full_like(estimate.v, np.nan))
        return estimate


def start_device(urdf_path: str, x0: np.ndarray, **spec):
    """The simulated device of the pendulum at ``urdf_path``, started."""
    robot = RobotModel.from_urdf(urdf_path)
    return start_simulated_device(
        SimulatedDeviceSpec(RigidBodyPlant(robot), robot, DEVICE, x0, priority=PRIORITY, **spec)
    )


def run(
    urdf_path, law, duration, *, estimator=None, log=None, x0=None, safety=None, loop=None, **spec
):
    """Start the device, run a session of ``duration`` seconds; returns its result.

    ``loop``: more :class:`realtime.loop.LoopConfig` fields; ``spec``: the device's.
    """
    robot = RobotModel.from_urdf(urdf_path)
    traj = reference(robot)
    if x0 is None:
        r, rd, _ = traj(0.0)
        x0 = np.concatenate([r, rd])
    device = start_device(urdf_path, x0, **spec)
    config = LoopConfig(period=PERIOD, duration=duration, priority=PRIORITY, **(loop or {}))
    return run_session(
        device,
        law,
        traj,
        robot,
        DEVICE,
        config,
        estimator=estimator,
        safety=safety or SafetyConfig(watchdog=0.1),
        initial_state=x0,
        log_path=log,
    ), device


def leg_virtual_run(
    log_path,
    make_device,
    clock,
    *,
    estimator: str = "ekf",
    duration: float = 0.3,
    device=OSL,
    plant=None,
    safety: SafetyConfig | None = None,
    adjust_law=None,
    loop_options: dict | None = None,
):
    """The leg at 1 kHz through the loop on a virtual clock, logged to ``log_path``.

    The paper's law with the gain deferred, device-aware gains and ``estimator`` designed for
    the OSL-class device; the simulated device's plant is ``plant`` (a plant class taking the
    leg's model and belt; None: :class:`rbc.simulation.RigidBodyPlant`) behind the device
    model ``device``, wrapped by ``make_device(backend)`` (e.g. a
    :class:`realtime.inprocess.VirtualDevice` on ``clock``). ``adjust_law(law)``, if given,
    is called on the law before the run (e.g. to make one tick's update take virtual time);
    ``loop_options``: more :class:`realtime.loop.LoopConfig` fields.

    Returns:
        (loop result, flight log frame, the log writer's report, the device).
    """
    period = 1e-3
    robot = leg_model()
    reference = blended_reference(strides=1)
    tuning = device_tuning(robot, reference(0.0)[0], OSL)
    setup = dataclasses.replace(
        leg_setup(robot, reference, duration, tuning=tuning), ilc_dt=period, defer_gain=True
    )
    plant_robot = leg_model()
    simulated = (plant or RigidBodyPlant)(plant_robot, belt(plant_robot))
    dev = make_device(
        SimulatedBackend(SimulatedDeviceSpec(simulated, plant_robot, device, X_INITIAL))
    )
    law = build_controller(pd_sdre_name(True), setup)
    if adjust_law is not None:
        adjust_law(law)
    log = FlightLog(log_path, robot.joint_names)
    try:
        result = run_loop(
            dev,
            law,
            reference,
            SafetySupervisor(robot, OSL, safety or SafetyConfig()),
            LoopConfig(
                period=period,
                duration=duration,
                freeze_gc=False,
                cpu_latency=False,
                **(loop_options or {}),
            ),
            estimator=make_estimator(estimator, robot, OSL, belt(robot)),
            initial_state=X_INITIAL,
            log=log,
            clock=clock,
        )
    finally:
        report = log.close()
    return result, pd.read_parquet(log_path), report, dev
