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
the loop woke late, the sample was sent in time but taken late, the device's step overran
or it sent late, no sample came, the compute overran, the write left late); the benchmark
prints their counts beside the floor of the same run, the deadline path (sample in hand →
estimate → command → written) p50 / p99, and the simulated device's step time p50 / p99
(its own stamps: the end of its step over a tick minus the send of the tick's sample).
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
        "device_step_us": _pcts(step[consecutive & run.to_numpy()[1:]] * 1e-3),
    }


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


def main() -> None:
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
    args, loop_options = parser.parse_known_args()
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
    }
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
        f"{'device p99':>10s}  [us]  end"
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
                f"{out['device_step_us']['p99']:10.1f}  {_end(out)}",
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
        f"{out['late_missed_percent']:.3f} % late + missed + skipped"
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
        f"flight log: {len(frame)} rows x {frame.shape[1]} columns read back with pandas, "
        f"{out['log_mb_per_minute']:.2f} MB per minute"
    )


if __name__ == "__main__":
    main()
