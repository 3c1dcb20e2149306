"""The leg at 1 kHz in real time against its offline run: timing, tracking, log size.

Run ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 python
bench/bench_realtime.py`` (``--priority 50 --cpu 1 --device-cpu 0`` for SCHED_FIFO on pinned
CPUs). It runs ``python -m robots.prosthesis.realtime --backend sim --duration 60 --estimator
ekf --log F`` — the simulated device in its own process, the loop in this one, the flight
log written by its writer process — then the offline run of the same device model,
estimator, gains, reference, duration and gain timing (``python -m robots.prosthesis.run
--iterations 1 --device osl --estimator ekf --gains device --gain-timing deferred``), and prints
side by side: loop period p50 / p99 / max, missed deadlines and skipped ticks, tick compute time
p50 / p99, the tracking RMSE of both and their ratio, the flight log's size per minute and
that pandas reads it back, and the machine's load average before and after (other work on
the machine changes every timing). First (``--probe S``, default 20 s) the platform's floor:
a periodic sleeper that does no work, on the loop's CPU and priority
(:func:`realtime.clock.wake_latency`) — the deadlines that no loop could have kept on this
machine.

Every late or missed tick has its cause in the flight log (``cause``, :mod:`realtime.causes`:
the loop was still busy with its previous tick at the release, it woke late, the sample
was sent in time but taken late, the device's step overran
or it sent late, no sample came, the compute overran, the write left late); the benchmark
prints their counts beside the floor of the same run, the deadline path (sample in hand →
estimate → command → written) p50 / p99, and the simulated device's step time p50 / p99
(its own stamps: the end of its step over a tick minus the send of the tick's sample).
The loop's own CPU: its process's CPU time over the timed ticks per tick (the estimator, the
law and all the rest the loop does), and — first, on the virtual clock (``--split-ticks N``,
default 2000; ``--split-only`` prints just that) — the per-tick cost of the loop's own parts
besides the estimator and the law: the supervisor's checks, the glue around the estimate and
the command, the law's update and the estimator's prepare after the write (their own work
left out), the cause bookkeeping, the record's and the flight log's rows, the ring append,
the tap, the scheduler, and the link's socket read (receive, decode) and write (encode, send).
``--device-integrator`` (the real-time command's) chooses the simulated device's
integrator. ``--against TREE`` runs the benchmark (without the offline run) with this
tree's code and another's in turn, A B A B, and prints their deadline paths side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

import pandas as pd  # noqa: E402

from app.cli import realtime as command  # noqa: E402
from app.cli.spec import plant_spec  # noqa: E402
from app.device_tuning import device_tuning  # noqa: E402
from app.realtime import parts, session  # noqa: E402
from estimators import make_estimator  # noqa: E402
from rbc.device import OSL  # noqa: E402
from realtime import clock  # noqa: E402
from robots.prosthesis import realtime as leg_realtime  # noqa: E402
from robots.prosthesis.experiment import (  # noqa: E402
    belt,
    leg_model,
    nominal_experiment,
)
from robots.prosthesis.playback import STRIDE  # noqa: E402
from robots.prosthesis.reference import blended_reference  # noqa: E402


def platform_floor(args) -> clock.WakeLatency:
    """The do-nothing sleeper of :func:`realtime.clock.wake_latency` with the loop's settings.

    CPU affinity and priority are restored after; the timer slack stays at the loop's 1 µs.
    """
    cpus = clock.pin_to_cpu(args.cpu)
    fifo = clock.set_fifo_priority(args.priority)
    clock.set_timer_slack()
    try:
        spin_ns = round(args.spin * 1e9) if args.spin is not None else 0
        return clock.wake_latency(args.probe, args.period, spin_ns)
    finally:
        if fifo:
            clock.set_normal_priority()
        clock.restore_cpus(cpus)


def _pcts(values: np.ndarray) -> dict:
    values = np.asarray(values, dtype=float)
    values = values[np.isfinite(values)]
    if values.size == 0:
        return {"p50": float("nan"), "p99": float("nan"), "max": float("nan")}
    p50, p99 = np.percentile(values, [50, 99])
    return {"p50": float(p50), "p99": float(p99), "max": float(values.max())}


def log_timing(frame: pd.DataFrame) -> dict:
    """From the flight log: causes, the deadline path's stages and the device's step [µs].

    Over the timed ticks (tick > 0) the supervisor let run: late or missed ticks per cause
    (skipped ones apart); on the ticks that computed a command (not late), sample → sent and
    its stages; the device's step over tick j → j + 1 from its stamps in consecutive rows.
    """
    run = (frame["tick"] > 0) & (frame["state"].astype(str) == "run")
    timed = frame[run]
    bad = timed["late"] | timed["missed"]
    causes = timed.loc[bad, "cause"].astype(str).value_counts().to_dict()
    causes["skipped"] = int(timed["skipped"].sum())
    path = timed[~timed["late"]]
    stage = lambda a, b: _pcts((path[b] - path[a]).to_numpy() * 1e-3)  # noqa: E731
    consecutive = np.diff(frame["tick"].to_numpy()) == 1
    step = frame["dev_stepped_ns"].to_numpy()[1:] - frame["dev_sent_ns"].to_numpy()[:-1]
    return {
        "late_or_missed": int(bad.sum()),
        "late_missed_percent": 100.0
        * (int(bad.sum()) + causes["skipped"])
        / max(len(timed) + causes["skipped"], 1),
        "causes": {k: int(v) for k, v in causes.items()},
        "path_us": stage("sample_ns", "sent_ns"),
        "estimate_us": stage("sample_ns", "estimate_ns"),
        "law_us": stage("estimate_ns", "command_ns"),
        "write_us": stage("command_ns", "sent_ns"),
        "after_write_us": stage("sent_ns", "end_ns"),
        "device_step_us": _pcts(step[consecutive & run.to_numpy()[1:]] * 1e-3),
    }


# ------------------------------------------------------------ the loop's own parts
#: What the loop does per tick besides the estimator and the law, by part: the methods
#: whose own time (their callees' measured apart) makes each part.
SPLIT_PARTS = {
    "supervisor checks": (
        ("safety", "SafetySupervisor", "check_reading"),
        ("safety", "SafetySupervisor", "check_estimate"),
        ("safety", "SafetySupervisor", "filter_command"),
        ("loop", "TickScheduler", "rules"),
    ),
    "estimate/command glue": (
        ("stages", "LoopTick", "estimate"),
        ("stages", "LoopTick", "command"),
    ),
    "after-write glue": (
        ("stages", "LoopTick", "update"),
        ("stages", "LoopTick", "prepare"),
    ),
    "cause bookkeeping": (
        ("loop", "TickScheduler", "flags"),
        ("causes", "SilentTicks", "resolve"),
    ),
    "record row": (("loop", "TickRecord", "add"),),
    "log row": (("stages", "TickOutputs", "log_row"),),
    "ring append": (("flight_log", "FlightLog", "append"),),
    "tap": (("tap", "StateTap", "publish"),),
    "read/write glue": (
        ("loop", "TickScheduler", "read"),
        ("loop", "TickScheduler", "write"),
    ),
    "scheduler": (
        ("loop", "TickScheduler", "step"),
        ("loop", "TickScheduler", "wake"),
        ("stages", "TickOutputs", "tick"),
    ),
}

#: Timed apart and left out of the loop's own parts (``~``: not the loop's).
SPLIT_EXCLUDED = {
    "~estimator step": ("rbc.tick", "ControlTick", "estimate"),
    "~law command": ("rbc.tick", "ControlTick", "command"),
    "~law update": ("rbc.tick", "ControlTick", "update"),
    "~virtual device read": ("realtime.inprocess", "VirtualDevice", "read"),
    "~virtual device write": ("realtime.inprocess", "VirtualDevice", "write"),
}


class _SelfTimer:
    """Own time of each wrapped method per call [ns].

    Its wrapped callees' time, and the timer's own cost around each of them
    (:meth:`calibrate`), taken out.
    """

    def __init__(self) -> None:
        self.calls: dict[str, list[int]] = {}
        self.callees: dict[str, list[int]] = {}
        self.stack: list[list[int]] = []
        self.undo: list[tuple] = []
        self.overhead = 0.0

    def wrap(self, owner, name: str, label: str) -> None:
        inner = getattr(owner, name)
        calls, stack, now = self.calls.setdefault(label, []), self.stack, time.perf_counter_ns
        callees = self.callees.setdefault(label, [])

        def timed(*args, **kwargs):
            frame = [0, 0]  # the wrapped callees' time and their number
            stack.append(frame)
            start = now()
            try:
                return inner(*args, **kwargs)
            finally:
                spent = now() - start
                stack.pop()
                if stack:
                    stack[-1][0] += spent
                    stack[-1][1] += 1
                calls.append(spent - frame[0])
                callees.append(frame[1])

        self.undo.append((owner, name, inner))
        setattr(owner, name, timed)

    def calibrate(self, reps: int = 20000) -> float:
        """The timer's own cost per wrapped callee, in its caller's own time [ns] (median)."""

        class Probe:
            def child(self) -> None:
                return None

            def parent(self) -> None:
                self.child()

            def bare(self) -> None:
                return None

        probe = Probe()
        self.wrap(Probe, "child", "~probe child")
        self.wrap(Probe, "parent", "~probe parent")
        self.wrap(Probe, "bare", "~probe bare")
        for _ in range(reps):
            probe.parent()
            probe.bare()
        parent, bare = self.calls.pop("~probe parent"), self.calls.pop("~probe bare")
        for label in ("~probe child", "~probe parent", "~probe bare"):
            self.calls.pop(label, None)
            self.callees.pop(label, None)
        self.overhead = max(float(np.median(parent)) - float(np.median(bare)), 0.0)
        return self.overhead

    def own(self, label: str) -> np.ndarray:
        """The own time of each call of ``label``, the timer's cost around callees out [ns]."""
        calls = np.asarray(self.calls[label], dtype=float)
        return calls - self.overhead * np.asarray(self.callees[label], dtype=float)

    def restore(self) -> None:
        for owner, name, inner in reversed(self.undo):
            setattr(owner, name, inner)


def link_costs(n: int, reps: int = 2000) -> dict[str, float]:
    """The link's read of one SAMPLE and write of one COMMAND over a local socket [µs].

    Medians per call: :meth:`realtime.link.DeviceLink.read` (receive, decode, the reading,
    the stamps) of a datagram already queued, and :meth:`~realtime.link.DeviceLink.write`
    (encode, send) — what the virtual device of :func:`loop_split` leaves out — and of
    the decode and the encode alone (:class:`realtime.protocol.Codec`).
    """
    from realtime.link import DeviceLink
    from realtime.protocol import Codec, Hello, Mode, Status, local_socket

    device, loop = local_socket(), local_socket()
    device.connect(loop.getsockname())
    loop.connect(device.getsockname())
    link = DeviceLink(loop, Hello(n, 1_000_000, np.full(n, 1e-6), 0), 1e-3)
    codec = Codec(n)
    status = Status.ENABLED
    valid, zeros = np.ones(n, dtype=bool), np.zeros(n)
    times: dict[str, list[int]] = {"read": [], "write": [], "decode": [], "encode": []}
    now = time.perf_counter_ns
    try:
        for j in range(reps):
            data = codec.sample(j, j * 1_000_000, status, valid, j - 1, np.arange(n), zeros,
                                np.zeros(2 * n), 1, 2)  # fmt: skip
            start = now()
            codec.decode(data)
            times["decode"].append(now() - start)
            start = now()
            codec.command(j, Mode.TORQUE, zeros)
            times["encode"].append(now() - start)
            device.send(data)
            start = now()
            link.read()
            times["read"].append(now() - start)
            start = now()
            link.write(j, zeros)
            times["write"].append(now() - start)
            device.recv(8192)
    finally:
        device.close()
        loop.close()
    return {name: float(np.median(values)) * 1e-3 for name, values in times.items()}


def loop_split(rt_args, ticks: int) -> dict:
    """Per-tick cost of the loop's own parts, on the virtual clock [µs].

    The real-time command's parts (:func:`app.realtime.parts`) run through
    :func:`realtime.loop.run_loop` for ``ticks`` ticks on a :class:`realtime.inprocess.
    VirtualClock` against an in-process :class:`~realtime.inprocess.VirtualDevice`, with the
    flight log and the viewer's tap; each part of :data:`SPLIT_PARTS` is the median own
    time per call of its methods × their calls per tick (the first tenth of the ticks left
    out), and the link's socket read and write (:func:`link_costs`) are added. Medians keep
    the other work of a loaded machine mostly out; the timer's own cost around each timed
    callee (:meth:`_SelfTimer.calibrate`) is taken out of its caller's time.

    Returns:
        ``parts`` (µs per tick by part), ``excluded`` (the estimator, the law and the
        virtual device, by :data:`SPLIT_EXCLUDED`), ``total`` (the parts' sum), ``ticks``,
        ``timer_ns`` (the timer's own cost taken out per timed callee).
    """
    import importlib

    from realtime.flight_log import FlightLog
    from realtime.inprocess import VirtualClock, VirtualDevice
    from realtime.loop import LoopConfig, run_loop
    from realtime.safety import SafetySupervisor
    from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
    from realtime.tap import StateTap

    run = parts(leg_realtime.spec_from_args(rt_args))
    clock_ = VirtualClock()
    spec = SimulatedDeviceSpec(
        run.plant, run.plant_robot, run.model, run.x0, method=rt_args.device_integrator
    )
    device = VirtualDevice(SimulatedBackend(spec), run.model.period, clock_)
    timer = _SelfTimer()
    where = {}
    for part, methods in SPLIT_PARTS.items():
        for module, owner, name in methods:
            label = f"{owner}.{name}"
            where[label] = part
            timer.wrap(getattr(importlib.import_module(f"realtime.{module}"), owner), name, label)
    for label, (module, owner, name) in SPLIT_EXCLUDED.items():
        timer.wrap(getattr(importlib.import_module(module), owner), name, label)
    if getattr(run.estimator, "prepare", None) is not None:
        timer.wrap(type(run.estimator), "prepare", "~estimator prepare")
    period = run.model.period
    try:
        with tempfile.TemporaryDirectory() as folder:
            log = FlightLog(os.path.join(folder, "split.parquet"), run.robot.joint_names)
            tap = StateTap(run.robot.n)
            try:
                result = run_loop(
                    device, run.law, run.reference, SafetySupervisor(run.robot, run.model),
                    LoopConfig(period=period, duration=ticks * period, cpu_latency=False),
                    estimator=run.estimator, initial_state=run.x0, log=log, tap=tap,
                    clock=clock_,
                )  # fmt: skip
            finally:
                log.close()
                tap.close()
    finally:
        timer.restore()
    count = result.record.count
    skip = count // 10

    def per_tick(label: str) -> float:
        calls = timer.own(label)
        kept = calls[calls.size * skip // max(count, 1) :]  # after the warm-up's ticks
        return float(np.median(kept)) * 1e-3 * calls.size / count if kept.size else 0.0

    timer.calibrate()
    split = dict.fromkeys(SPLIT_PARTS, 0.0)
    excluded = {}
    for label in timer.calls:
        if label.startswith("~"):
            excluded[label[1:]] = per_tick(label)
        else:
            split[where[label]] += per_tick(label)
    link = link_costs(run.robot.n)
    split["decode"] = link["decode"]
    split["link read but decode (socket, reading)"] = max(link["read"] - link["decode"], 0.0)
    split["encode"] = link["encode"]
    split["link write but encode (socket)"] = max(link["write"] - link["encode"], 0.0)
    return {
        "parts": split,
        "excluded": excluded,
        "total": sum(split.values()),
        "ticks": count,
        "timer_ns": timer.overhead,
    }


def print_split(split: dict) -> None:
    """The loop's own parts per tick (:func:`loop_split`), largest first."""
    print(
        f"loop's own parts per tick on the virtual clock ({split['ticks']} ticks; median "
        f"own time per call x calls per tick; timer's own {split['timer_ns']:.0f} ns per "
        f"timed call taken out): {split['total']:.1f} us"
    )
    for name, us in sorted(split["parts"].items(), key=lambda item: -item[1]):
        print(f"  {name:40s} {us:7.1f} us")
    print(
        "  left out: "
        + ", ".join(f"{name} {us:.1f}" for name, us in split["excluded"].items())
        + " us"
    )


def realtime_run(rt_args, log_path):
    spec = leg_realtime.spec_from_args(rt_args)
    return session(parts(spec), command.realtime_spec(rt_args), log_path=log_path)


def offline_run(args, reference):
    robot = leg_model()
    model = OSL.with_(period=args.period)
    tuning = device_tuning(robot, reference(0.0)[0], model)
    run = nominal_experiment(
        reference,
        args.duration,
        1,
        progress=False,
        simulator={
            "device": model.device(leg_model()),
            "estimator": make_estimator(args.estimator, robot, model, belt(robot)),
            "output_dt": args.period,
        },
        tuning=tuning,
        control_period=args.period,
        gain_timing="deferred" if args.defer_gain else "tick",
        gain_hold=args.gain_hold,
        plant=args.plant,  # --plant / --mujoco-contact: the same engine as the device's
    )
    return run.final.result


def build_parser() -> argparse.ArgumentParser:
    """The benchmark's own options (the rest are the real-time command's)."""
    parser = argparse.ArgumentParser(
        description=__doc__.splitlines()[0],
        epilog="Every other option (--estimator, default ekf; --period; --priority, --cpu, "
        "--device-cpu; --device ...) is the real-time command's: see "
        "python -m robots.prosthesis.realtime --help.",
    )
    parser.add_argument("--duration", type=float, default=60.0, help="run length [s]")
    parser.add_argument("--no-offline", action="store_true", help="skip the offline run")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    parser.add_argument(
        "--probe",
        type=float,
        default=20.0,
        metavar="S",
        help="seconds of the do-nothing sleeper on the loop's CPU and priority first (0: none)",
    )
    parser.add_argument(
        "--against",
        metavar="TREE",
        help="run this benchmark with this tree's code and TREE's in turn (A B A B, "
        "without the offline run) and print the deadline path side by side",
    )
    parser.add_argument(
        "--pairs", type=int, default=2, help="runs per tree with --against (default: 2)"
    )
    parser.add_argument(
        "--split-ticks",
        type=int,
        default=2000,
        metavar="N",
        help="ticks of the virtual-clock run that splits the loop's own per-tick cost by "
        "part, first (default: 2000; 0: none)",
    )
    parser.add_argument(
        "--split-only",
        action="store_true",
        help="print only that split (no real-time or offline run)",
    )
    return parser


def main() -> None:
    args, loop_options = build_parser().parse_known_args()
    if args.against:
        compare_trees(args, loop_options)
        return
    rt_args = leg_realtime.build_parser().parse_args(
        ["--backend", "sim", "--duration", str(args.duration), *loop_options]
    )
    args.period = command.loop_period(rt_args)
    args.estimator, args.priority = rt_args.estimator, rt_args.priority
    args.cpu, args.device_cpu = rt_args.cpu, rt_args.device_cpu
    args.device_integrator, args.spin = rt_args.device_integrator, rt_args.spin
    args.defer_gain = rt_args.gain_timing == "deferred"  # the offline run times it as the loop
    args.gain_hold = rt_args.gain_hold
    args.plant = plant_spec(rt_args)  # the simulated device's engine (--plant), offline too
    split = None
    if args.split_ticks > 0 or args.split_only:
        split = loop_split(rt_args, max(args.split_ticks, 100))
        if args.split_only:
            if args.json:
                print(json.dumps(split, indent=2))
            else:
                print_split(split)
            return
    reference = blended_reference(strides=max(int(np.ceil(args.duration / STRIDE)), 1))
    load_before = os.getloadavg()
    floor = platform_floor(args) if args.probe > 0 else None
    with tempfile.TemporaryDirectory() as folder:
        log_path = os.path.join(folder, "flight.parquet")
        started, cpu = time.monotonic(), time.process_time()
        result = realtime_run(rt_args, log_path)
        wall, cpu = time.monotonic() - started, time.process_time() - cpu
        size = os.path.getsize(log_path)
        frame = pd.read_parquet(log_path)
        timing = log_timing(frame)
    load_after = os.getloadavg()
    s = result.summary
    minutes = len(frame) * args.period / 60.0
    out = {
        "duration_s": args.duration,
        "period_s": args.period,
        "estimator": args.estimator,
        "plant": args.plant.describe(),
        "priority": args.priority,
        "cpus": [args.cpu, args.device_cpu],
        "device_integrator": args.device_integrator,
        "load_average_before": load_before,
        "load_average_after": load_after,
        "ticks_run": s.ticks,
        "period_us": s.period_us,
        "compute_us": s.compute_us,
        "late": s.late,
        "missed": s.missed,
        "device_late": s.device_late,
        "skipped": s.skipped,
        "shed": s.shed,
        "missed_percent": 100.0 * s.missed_fraction,
        **timing,
        "causes_resolved": s.causes,
        "trips": s.trips,
        "rmse_realtime": s.rmse,
        "log_rows": len(frame),
        "log_columns": frame.shape[1],
        "log_mb_per_minute": size / 1e6 / minutes if minutes else float("nan"),
        "wall_s": wall,
        "loop_process_cpu_s": cpu,
        "loop_cpu_per_tick_us": s.cpu_per_tick_us,
    }
    if split is not None:
        out["loop_split_us"] = split
    if floor is not None:
        out["platform_floor"] = dataclasses.asdict(floor)
        out["platform_floor"]["over_period_percent"] = 100.0 * floor.over_period_fraction
        out["platform_floor"]["over_window_percent"] = 100.0 * floor.over_window_fraction
    if not args.no_offline:
        offline = offline_run(args, reference)
        # over the same span as the real-time run's (a trip ends it early)
        span = offline.t <= (s.ticks + s.skipped - 1) * args.period + 1e-9
        rmse = np.sqrt(np.mean((offline.q[span] - offline.r[span]) ** 2, axis=0))
        out["offline_span_s"] = float(offline.t[span][-1])
        out["rmse_offline"] = rmse.tolist()
        out["rmse_ratio"] = (np.asarray(s.rmse) / rmse).tolist()
    if args.json:
        print(json.dumps(out, indent=2, default=float))
        return
    report(out, s, floor, args, load_before, load_after, cpu, wall, frame)


def tree_run(tree: str, args, loop_options: list[str]) -> dict:
    """This benchmark's JSON with ``tree``'s code (its own copy of this script)."""
    env = {**os.environ, "PYTHONPATH": tree, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    argv = [
        sys.executable, os.path.join(tree, "bench", "bench_realtime.py"), "--json",
        "--no-offline", "--duration", str(args.duration), "--probe", str(args.probe),
        *loop_options,
    ]  # fmt: skip
    done = subprocess.run(argv, env=env, cwd=tree, capture_output=True, text=True, check=False)
    if done.returncode != 0:
        raise SystemExit(f"error: the run with {tree} failed: {done.stderr.strip()[-400:]}")
    return json.loads(done.stdout)


def _end(out: dict) -> str:
    """How a run ended: its first trip's rule and time."""
    trips = out.get("trips") or [{"rule": "?", "t": float("nan")}]
    return f"{trips[0]['rule']} at {trips[0]['t']:.2f} s"


def compare_trees(args, loop_options: list[str]) -> None:
    """``--against``: the runs of both trees in turn, their deadline paths side by side."""
    trees = (str(REPO), str(Path(args.against).resolve()))
    print(f"A = {trees[0]}\nB = {trees[1]}")
    print(
        f"{'run':4s} {'load':>5s} {'floor %':>8s} {'late+missed %':>14s} "
        f"{'path p50/p99':>14s} {'estimate':>13s} {'law':>13s} {'write':>13s} "
        f"{'device p99':>10s} {'cpu/tick':>8s}  [us]  end"
    )
    paths: dict[str, list] = {"A": [], "B": []}
    for pair in range(args.pairs):
        for name, tree in zip("AB", trees, strict=True):
            out = tree_run(tree, args, loop_options)
            paths[name].append([out["path_us"]["p50"], out["path_us"]["p99"]])
            floor = out.get("platform_floor", {}).get("over_period_percent", float("nan"))
            cells = " ".join(
                "{p50:6.1f}/{p99:6.1f}".format(**out[k])
                for k in ("path_us", "estimate_us", "law_us", "write_us")
            )
            print(
                f"{name}{pair + 1:<3d} {out['load_average_before'][0]:5.2f} {floor:8.3f} "
                f"{out['late_missed_percent']:14.3f} {cells} "
                f"{out['device_step_us']['p99']:10.1f} "
                f"{out.get('loop_cpu_per_tick_us', float('nan')):8.1f}  {_end(out)}",
                flush=True,
            )
    for name in "AB":
        p50, p99 = np.median(paths[name], axis=0)
        print(
            f"{name}: deadline path (sample in hand -> written) median p50 {p50:.1f}, "
            f"p99 {p99:.1f} us"
        )


def report(out, s, floor, args, load_before, load_after, cpu, wall, frame) -> None:
    """Print the run's numbers (``out``) beside the floor's."""
    print(
        f"load average before {load_before}, after {load_after} on {os.cpu_count()} CPUs; "
        f"SCHED_FIFO {args.priority}; CPUs loop/device {args.cpu}/{args.device_cpu}; "
        f"device integrator {args.device_integrator}"
    )
    print(
        f"{s.ticks} ticks run of {round(args.duration / args.period)}; trips: "
        + "; ".join(f"{t['rule']} at {t['t']:.3f} s ({t['detail']})" for t in s.trips)
    )
    print("loop period [us]  p50 {p50:8.1f}  p99 {p99:8.1f}  max {max:8.1f}".format(**s.period_us))
    print("tick compute [us] p50 {p50:8.1f}  p99 {p99:8.1f}  max {max:8.1f}".format(**s.compute_us))
    for name, key in (
        ("  sample->estimate", "estimate_us"),
        ("  estimate->command", "law_us"),
        ("  command->written", "write_us"),
        ("device step [us]", "device_step_us"),
    ):
        p = out[key]
        print(f"{name:18s} p50 {p['p50']:8.1f}  p99 {p['p99']:8.1f}  max {p['max']:8.1f}")
    print(
        f"missed deadlines {s.missed} (device held {s.device_late}), late {s.late}, skipped "
        f"{s.skipped}: {100 * s.missed_fraction:.3f} % of ticks missed or skipped, "
        f"{out['late_missed_percent']:.3f} % late + missed + skipped; {s.shed} behind "
        "shed work (the law's gain solve, the EKF's carry)"
    )
    print("causes (log): " + ", ".join(f"{k} {v}" for k, v in sorted(out["causes"].items())))
    resolved = {k: v for k, v in s.causes.items() if v}
    print(
        "causes (silent ticks resolved by the samples that came later): "
        + ", ".join(f"{k} {v}" for k, v in sorted(resolved.items()))
    )
    if floor is not None:
        print(
            f"platform floor ({args.probe:g} s of a do-nothing sleeper, same CPU and priority, "
            f"just before): late p50 {floor.p50_us:.1f}  p99 {floor.p99_us:.1f}  p99.9 "
            f"{floor.p999_us:.1f}  max {floor.max_us:.1f} us; {floor.over_period} wake-ups "
            f"more than a period late ({100 * floor.over_period_fraction:.3f} %) in "
            f"{floor.stalls} stalls; the loop's target: late + missed + skipped <= 2 x that "
            f"+ 0.02 % = {2 * 100 * floor.over_period_fraction + 0.02:.3f} %; "
            f"{floor.over_window} wake-ups ({100 * floor.over_window_fraction:.3f} %) later "
            f"than the loop's late window ({floor.window_us:.0f} us after release): the "
            "ticks a loop doing no work would have had late"
        )
    print("RMSE real time     " + "  ".join(f"{x:.4g}" for x in s.rmse))
    if "rmse_offline" in out:
        print(
            "RMSE offline       "
            + "  ".join(f"{x:.4g}" for x in out["rmse_offline"])
            + f"   (over its first {out['offline_span_s']:.3f} s)"
        )
        print("ratio              " + "  ".join(f"{x:.3f}" for x in out["rmse_ratio"]))
    print(f"loop process CPU {cpu:.1f} s over {wall:.1f} s of wall time (start-up included)")
    print(
        f"loop CPU per tick {s.cpu_per_tick_us:.1f} us (the loop's process over its timed "
        f"ticks: {100 * s.cpu_per_tick_us * 1e-6 / args.period:.1f} % of a period), of "
        f"which the deadline path p50 {out['path_us']['p50']:.1f} us and after the write "
        f"p50 {out['after_write_us']['p50']:.1f} us (written -> row stamped)"
    )
    if "loop_split_us" in out:
        print_split(out["loop_split_us"])
    print(
        f"flight log: {len(frame)} rows x {frame.shape[1]} columns read back with pandas, "
        f"{out['log_mb_per_minute']:.2f} MB per minute"
    )


if __name__ == "__main__":
    main()
