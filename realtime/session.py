"""One real-time run from start to safe stop: device, supervisor, flight log, loop, summary.

:func:`run_session` takes an opened device (a :class:`realtime.link.DeviceLink` to the
simulated device or the SDK bridge), runs :func:`realtime.loop.run_loop` and, whatever
happens (a fault, Ctrl-C, an exception), leaves the device disabled and closed and the
flight log closed with the run's trips and :class:`Summary` in its footer.

The summary's timing is over the ticks in which the law's command was passed on (state
``run``): the loop period (wake-up to wake-up) and the tick compute time (sample in hand to
command sent) as p50 / p99 / max, late ticks, missed deadlines (the command left after
the device's tick: counted by the loop, and by the device, which held the previous command
— ``COMMAND_LATE``) and skipped ticks. The tracking error is the true state of a simulated
device against the reference at the sample's own tick.
"""

from __future__ import annotations

import json
import os
from dataclasses import asdict, dataclass

import numpy as np

from rbc.control import ControlLaw, StateEstimator
from rbc.device import DeviceModel
from rbc.model import RobotModel
from realtime.causes import cause_counts
from realtime.flight_log import FlightLog
from realtime.interface import DeviceInterface
from realtime.loop import LoopConfig, LoopResult, run_loop
from realtime.safety import STOPS, SafetyConfig, SafetySupervisor
from realtime.tap import StateTap


def _percentiles(values: np.ndarray) -> dict[str, float]:
    if values.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max())}


@dataclass(frozen=True)
class Summary:
    """Timing, tracking and safety of one run (JSON-ready with :meth:`as_dict`).

    Attributes:
        ticks: Ticks the law's command was passed on (state ``run``).
        period_us: Loop period p50 / p99 / max [µs].
        compute_us: Tick compute time p50 / p99 / max [µs].
        late: Late ticks (held the last command).
        missed: Ticks whose command left after the deadline (the loop's clock).
        device_late: Samples in which the device held the previous command.
        skipped: Ticks the loop skipped.
        missed_fraction: (missed + skipped) / (ticks + skipped).
        causes: Late or missed ticks (state ``run``) per cause, and the skipped ticks
            (:func:`realtime.causes.cause_counts`).
        rmse: Tracking RMSE of the true state per joint [m or rad] (NaN without truth).
        joint_names: The joints, in order.
        trips: The rules that fired, as dicts (tick, t, rule, detail).
        faults: Rules other than ``signal`` and ``end`` that fired.
        state: The supervisor's final state.
        disabled: The device confirmed it was disabled at the end.
        error: What ended the run early (the device lost), or None.
        shed: Ticks that were behind and shed the law's deferred gain solve.
        cpu_per_tick_us: The loop's process CPU time per tick executed (enable to the end;
            the estimator, the law and all the loop does; sleeps left out, busy waits — the
            spin before a release, a polled read — counted) [µs].
    """

    ticks: int
    period_us: dict
    compute_us: dict
    late: int
    missed: int
    device_late: int
    skipped: int
    missed_fraction: float
    causes: dict
    rmse: list
    joint_names: list
    trips: list
    faults: list
    state: str
    disabled: bool
    error: str | None
    cpu_per_tick_us: float = float("nan")
    shed: int = 0

    def as_dict(self) -> dict:
        """The summary as a JSON-ready dict."""
        return asdict(self)


def summarize(result: LoopResult, joint_names: list[str], period: float) -> Summary:
    """The :class:`Summary` of a finished loop."""
    rec = result.record
    run = rec.running
    timed = run & (rec.tick > 0)  # tick 0 is computed before the start, off the clock
    wake = rec.wake_ns[timed]
    periods = np.diff(wake)[np.diff(rec.tick[timed]) == 1] * 1e-3  # µs, consecutive ticks
    compute = (rec.sent_ns - rec.sample_ns)[timed] * 1e-3
    ticks = int(run.sum())  # with tick 0
    missed, late = int((rec.missed & run).sum()), int(rec.late.sum())
    device_late = int((rec.device_late & rec.fresh & run & (rec.meas_seq >= 1)).sum())
    steps = result.reference.shape[0]
    use = rec.fresh & run & (rec.meas_seq >= 0) & (rec.meas_seq < steps)
    truth = rec.truth_q[use]
    if truth.size and np.all(np.isfinite(truth)):
        error = truth - result.reference[rec.meas_seq[use]]
        rmse = np.sqrt(np.mean(error**2, axis=0)).tolist()
    else:
        rmse = [float("nan")] * len(joint_names)
    trips = [t._asdict() for t in result.trips]
    return Summary(
        ticks=ticks,
        period_us=_percentiles(periods),
        compute_us=_percentiles(compute),
        late=late,
        missed=missed,
        device_late=device_late,
        skipped=int(rec.skipped),
        missed_fraction=(missed + rec.skipped) / max(ticks + rec.skipped, 1),
        causes=cause_counts(np.where(run, rec.cause, 0), np.array([rec.skipped])),
        rmse=rmse,
        joint_names=list(joint_names),
        trips=trips,
        faults=[t for t in trips if t["rule"] not in STOPS],
        state=result.state.name.lower(),
        disabled=bool(result.disabled),
        error=result.error,
        cpu_per_tick_us=result.cpu_ns * 1e-3 / max(rec.count, 1),
        shed=int(rec.shed.sum()),
    )


@dataclass(frozen=True)
class SessionResult:
    """A finished run: its summary, the loop's record and where the log is.

    Attributes:
        summary: Timing, tracking, trips.
        loop: The loop's result (per-tick record, reference grid).
        log_path: The flight log, or None.
        log_rows: Rows the writer wrote (None without a log).
    """

    summary: Summary
    loop: LoopResult
    log_path: str | None
    log_rows: int | None


def run_session(
    device: DeviceInterface,
    law: ControlLaw,
    reference,
    robot: RobotModel,
    device_model: DeviceModel,
    config: LoopConfig,
    *,
    estimator: StateEstimator | None = None,
    safety: SafetyConfig | None = None,
    initial_state: np.ndarray | None = None,
    log_path: str | os.PathLike | None = None,
    tap: StateTap | None = None,
    metadata: dict | None = None,
    close_device: bool = True,
) -> SessionResult:
    """Run the loop on ``device`` and clean up (module docstring).

    Args:
        device: The opened device.
        law: The control law.
        reference: The trajectory.
        robot: The controller's robot model (limits, joint names).
        device_model: The device's model (period, encoder steps).
        config: The loop's timing.
        estimator: The state estimator, or None for the true state.
        safety: The supervisor's numbers.
        initial_state: (q₀, q̇₀) the estimator starts from (see :func:`run_loop`).
        log_path: Parquet file for the flight log, or None.
        tap: The viewer's slot, or None.
        metadata: Extra footer entries of the log (the command line, the setting).
        close_device: Close the device at the end (False: it stays open, disabled, for
            another session).
    """
    supervisor = SafetySupervisor(robot, device_model, safety)
    log = None
    try:
        if log_path is not None:
            log = FlightLog(log_path, robot.joint_names, metadata)
        result = run_loop(
            device,
            law,
            reference,
            supervisor,
            config,
            estimator=estimator,
            initial_state=initial_state,
            log=log,
            tap=tap,
        )
    finally:
        if close_device:
            device.close()
        rows = None
        if log is not None:
            summary_now = None
            if "result" in locals():
                summary_now = summarize(result, robot.joint_names, config.period)
            footer = {"trips": json.dumps([t._asdict() for t in supervisor.trips])}
            if summary_now is not None:
                footer["summary"] = json.dumps(summary_now.as_dict())
            rows = log.close(footer)["rows"]
    summary = summarize(result, robot.joint_names, config.period)
    return SessionResult(summary, result, None if log_path is None else os.fspath(log_path), rows)
