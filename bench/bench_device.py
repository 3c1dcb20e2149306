"""The simulated device's step on the leg, this tree against another, A B A B.

Run ``python bench/bench_device.py --against OTHER_TREE`` (one BLAS thread is set for the
workers). One worker process per tree and plant (that tree's code first on its path) builds
the simulated device of the leg on the OSL-class device (:class:`realtime.sim_device.
SimulatedBackend`: the plant integrated by the device's RK4 or MuJoCo's own stepper behind the
actuators' lag) and runs ``--ticks`` device ticks of the device's per-tick work: the sample
(:meth:`~realtime.sim_device.SimulatedBackend.sample`), its encoding
(:meth:`realtime.protocol.Codec.sample`) and the step over the tick
(:meth:`~realtime.sim_device.SimulatedBackend.actuate`), under a PD command on its own state
toward the designed gait. The workers take turns, one run each (A B A B …), so that both see
the same load. Plants (``--plant``): ``pinocchio`` (the leg's Pinocchio plant and belt),
``mujoco-force`` (MuJoCo with the belt as the framework's spring), ``mujoco`` (MuJoCo's own
soft contact).

Printed per plant and tree: the median over the runs of each run's p50 / p99 [µs] of the
sample with its encoding, of the step, and of the whole tick; the same of each tick's least
time over the runs (the code's own cost, most preemption filtered out); and whether the two
trees' states and samples are the same numbers (bit for bit).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from two_trees import percentile_sections, take_turns

#: This repository's root folder.
HERE = Path(__file__).resolve().parents[1]

#: The parts of a timed tick, in order.
PARTS = ("sample", "step", "tick")

#: The plants by ``--plant`` name: the MuJoCo contact mode, or None for Pinocchio.
PLANTS = {"pinocchio": None, "mujoco-force": "force", "mujoco": "mujoco"}

#: Proportional and derivative gains of the benchmark's command [N m/rad, N m s/rad].
GAINS = (200.0, 10.0)


class DeviceRun:
    """The leg's simulated device under a PD command (this tree's code).

    Args:
        plant: A key of :data:`PLANTS`.
        ticks: Device ticks per run.
    """

    def __init__(self, plant: str, ticks: int) -> None:
        from rbc.device import OSL
        from rbc.plant import RigidBodyPlant
        from realtime.protocol import Codec
        from realtime.sim_device import SimulatedBackend, SimulatedDeviceSpec
        from robots.prosthesis.experiment import belt, leg_model
        from robots.prosthesis.parameters import X_INITIAL
        from robots.prosthesis.reference import blended_reference

        robot = leg_model()
        mode = PLANTS[plant]
        if mode is None:
            simulated = RigidBodyPlant(robot, belt(robot))
        else:
            from rbc.mujoco_plant import MujocoPlant

            simulated = MujocoPlant(robot, belt(robot), mode=mode)
        self.backend = SimulatedBackend(SimulatedDeviceSpec(simulated, robot, OSL, X_INITIAL))
        self.codec = Codec(robot.n)
        self.period = OSL.period
        t = np.arange(ticks) * self.period
        r, rd, _ = blended_reference(strides=1).evaluate(t)
        self.r, self.rd = r, rd

    def run(self) -> dict:
        """One run: per tick times [µs] of the parts and a digest of states and messages."""
        b, codec, T = self.backend, self.codec, self.period
        n, (kp, kd) = b.n, GAINS
        b.reset()
        count = self.r.shape[0]
        times = np.zeros((3, count))
        digest = hashlib.sha256()
        clock = time.perf_counter_ns
        for k in range(count):
            x = b.x
            u = kp * (self.r[k] - x[:n]) + kd * (self.rd[k] - x[n:])
            t = k * T
            start = clock()
            stamp, counts, valid, tau, truth, _ = b.sample(k, t, False)
            message = codec.sample(k, round(stamp * 1e9), 1, valid, k, counts, tau, truth)
            sampled = clock()
            b.actuate(t, t + T, u, False)
            done = clock()
            times[:, k] = (sampled - start, done - sampled, done - start)
            digest.update(message)
            digest.update(b.x.tobytes())
        times *= 1e-3
        return {"times": times.tolist(), "digest": digest.hexdigest()}


def _stats(times: np.ndarray) -> dict:
    """{part: [p50, p99]} of per-tick times (3, N) [µs]."""
    return {
        p: [float(np.percentile(times[i], 50)), float(np.percentile(times[i], 99))]
        for i, p in enumerate(PARTS)
    }


def worker(tree: str, plant: str, ticks: int) -> None:
    """Answer ``run`` lines on stdin with one run's JSON line each, until EOF."""
    sys.path.insert(0, tree)
    device = DeviceRun(plant, ticks)
    device.run()  # warm-up
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        print(json.dumps(device.run()), flush=True)


def side_by_side(against: str, plant: str, ticks: int = 2000, pairs: int = 5) -> dict:
    """Run the device of ``plant`` in this tree (A) and in ``against`` (B), A B A B ….

    Returns:
        {"trees": [A, B], "plant", "ticks", "pairs", "A"/"B": {part: [median p50, median
        p99]}, "A_least"/"B_least": the same of the per-tick least, "same_numbers": bool,
        "load_average": before/after}.
    """
    load = [os.getloadavg()]
    trees = {"A": str(HERE), "B": str(Path(against).resolve())}
    runs = take_turns(__file__, trees, ["--plant", plant, "--ticks", str(ticks)], pairs)
    load.append(os.getloadavg())
    out = {"trees": list(trees.values()), "plant": plant, "ticks": ticks, "pairs": pairs}
    out["load_average"] = load
    for name, results in runs.items():
        stats = [_stats(np.array(r["times"])) for r in results]
        out[name] = {p: np.median([s[p] for s in stats], axis=0).tolist() for p in PARTS}
        out[f"{name}_least"] = _stats(np.min([r["times"] for r in results], axis=0))
    out["same_numbers"] = len({r["digest"] for rs in runs.values() for r in rs}) == 1
    return out


def report(out: dict) -> str:
    """The table of :func:`side_by_side`'s result."""
    a, b = out["trees"]
    lines = [
        f"Simulated device of the leg ({out['plant']}), OSL-class device, {out['ticks']} ticks, "
        f"one BLAS thread, {out['pairs']} runs each alternating; load average "
        f"{out['load_average'][0][0]:.2f} -> {out['load_average'][1][0]:.2f}",
        f"A = {a}",
        f"B = {b}",
        f"{'part [us]':30s} {'A p50':>8s} {'A p99':>8s} {'B p50':>8s} {'B p99':>8s} "
        f"{'B/A p50':>8s}",
    ]
    names = {"sample": "sample + encode", "step": "step (actuate)", "tick": "whole tick"}
    lines += percentile_sections(out, {p: names[p] for p in PARTS}, 30, "runs", ratio=True)
    lines.append(
        "states and samples: "
        + ("the same numbers, bit for bit" if out["same_numbers"] else "DIFFERENT")
    )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--against", metavar="TREE", help="the other tree (B), e.g. a checkout of main"
    )
    parser.add_argument(
        "--plant",
        choices=list(PLANTS),
        action="append",
        help="the plant (repeatable; default: all three)",
    )
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per run (default: 2000)")
    parser.add_argument("--pairs", type=int, default=5, help="runs per tree (default: 5)")
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    parser.add_argument("--worker", metavar="TREE", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.plant[0], args.ticks)
        return
    problems = []
    if not args.against:
        problems.append("--against TREE is required (the tree to compare this one with)")
    elif not Path(args.against, "realtime", "sim_device.py").is_file():
        problems.append(f"--against {args.against}: not a tree of this project")
    if args.ticks < 100:
        problems.append(f"--ticks must be >= 100, got {args.ticks}")
    if args.pairs < 1:
        problems.append(f"--pairs must be >= 1, got {args.pairs}")
    if problems:
        parser.error("; ".join(problems))
    outs = [side_by_side(args.against, p, args.ticks, args.pairs) for p in args.plant or PLANTS]
    print(json.dumps(outs, indent=2) if args.json else "\n\n".join(map(report, outs)))


if __name__ == "__main__":
    main()
