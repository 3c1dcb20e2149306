"""The simulated device's tick on the leg, this tree against another, A B A B.

Run ``python bench/bench_device.py --against OTHER_TREE`` (one BLAS thread is set for the
workers). One worker process per tree and plant (that tree's code first on its path) builds
the simulated device of the leg on the OSL-class device (:class:`realtime.sim_device.
SimulatedBackend`: the plant integrated by the device's RK4 or MuJoCo's own stepper behind the
actuators' lag) inside a :class:`realtime.device_server.DeviceServer` on a local socket, and
runs ``--ticks`` device ticks of the server's per-tick work, under a PD command on the
plant's own state toward the designed gait that a stand-in loop socket sends before each
tick (handled in the idle time, as the server's wait does): at the deadline the drain of the
socket (empty: the command came before), :meth:`~realtime.device_server.
DeviceServer.command_for`, the sample (:meth:`~realtime.sim_device.SimulatedBackend.sample`:
taken at the deadline, or the one prepared after the step where the tree's backend has
``prepare_sample``), its encoding (:meth:`realtime.protocol.Codec.sample`) and the send, as
the server does them; then the step over the tick
(:meth:`~realtime.sim_device.SimulatedBackend.actuate`) and, where the tree has it, the
next tick's sample prepared in the idle time. The workers take turns, one run each (A B A B
…), so that both see the same load. Plants (``--plant``): ``pinocchio`` (the leg's Pinocchio
plant and belt), ``mujoco-force`` (MuJoCo with the belt as the framework's spring),
``mujoco`` (MuJoCo's own soft contact).

Printed per plant and tree: the median over the runs of each run's p50 / p99 [µs] of the
sample with its encoding, of all the work at the deadline, of the step, of the preparing
(0 in a tree without it) and of the whole tick; the same of each tick's least time over
the runs (the code's own cost, most preemption filtered out); and whether the two trees'
states and samples are the same numbers (bit for bit; the sample's device stamps left out).
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from two_trees import (
    ab_parser,
    against_problems,
    percentile_sections,
    report_head,
    take_turns,
)

#: This repository's root folder.
HERE = Path(__file__).resolve().parents[1]

#: The parts of a timed tick: the sample with its encoding (within the deadline's work), the
#: deadline's work (drain, command, sample, encoding, send), the step, the preparing of the
#: next sample, the whole tick.
PARTS = ("sample", "deadline", "step", "prepare", "tick")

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
        from realtime.device_server import DeviceServer
        from realtime.protocol import Codec, local_socket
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
        self.loop = local_socket()  # the loop's end
        self.server = DeviceServer(
            self.backend, self.loop.getsockname()[1], round(self.period * 1e9), watch_stdin=False
        )
        self.address = self.server.sock.getsockname()
        t = np.arange(ticks) * self.period
        r, rd, _ = blended_reference(strides=1).evaluate(t)
        self.r, self.rd = r, rd

    def run(self) -> dict:
        """One run: per tick times [µs] of the parts and a digest of states and messages."""
        from realtime.clock import now_ns
        from realtime.device_server import sample_status
        from realtime.protocol import Mode

        b, codec, server, loop, T = self.backend, self.codec, self.server, self.loop, self.period
        prepare = getattr(b, "prepare_sample", None)
        n, (kp, kd) = b.n, GAINS
        loop.sendto(codec.enable(now_ns(), round(T * 1e9)), self.address)
        server.drain()  # ENABLE: the backend reset
        count = self.r.shape[0]
        times = np.zeros((len(PARTS), count))
        digest = hashlib.sha256()
        clock = time.perf_counter_ns
        for k in range(count):
            x = b.x
            u = kp * (self.r[k] - x[:n]) + kd * (self.rd[k] - x[n:])
            loop.sendto(codec.command(k, Mode.TORQUE, u), self.address)
            server.drain()  # in the idle time, as the server's wait handles it
            t = k * T
            start = clock()
            server.drain()
            u, command_status = server.command_for(k)
            sampling = clock()
            stamp, counts, valid, tau, truth, fault = b.sample(k, t, False)
            status = command_status | server.sticky | sample_status(server.enabled, False, fault)
            data = codec.sample(
                k, round(stamp * 1e9), status, valid, server.command_seq, counts, tau, truth,
                server.stepped_ns, now_ns(),
            )  # fmt: skip
            encoded = clock()
            server.sock.send(data)
            sent = clock()
            b.actuate(t, t + T, u, False)
            server.stepped_ns = now_ns()
            stepped = clock()
            if prepare is not None:
                prepare(k + 1, (k + 1) * T, False)
            done = clock()
            times[:, k] = (
                encoded - sampling,
                sent - start,
                stepped - sent,
                done - stepped,
                done - start,
            )
            digest.update(loop.recv(8192)[:-16])  # (not the device's stamps)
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
    title = (
        f"Simulated device of the leg ({out['plant']}), OSL-class device, {out['ticks']} ticks, "
        f"one BLAS thread, {out['pairs']} runs each alternating"
    )
    lines = [
        *report_head(out, title),
        f"{'part [us]':32s} {'A p50':>8s} {'A p99':>8s} {'B p50':>8s} {'B p99':>8s} "
        f"{'B/A p50':>8s}",
    ]
    names = {
        "sample": "sample + encode",
        "deadline": "at the deadline (+ drain, send)",
        "step": "step (actuate)",
        "prepare": "next sample prepared",
        "tick": "whole tick",
    }
    lines += percentile_sections(out, {p: names[p] for p in PARTS}, 32, "runs", ratio=True)
    lines.append(
        "states and samples: "
        + ("the same numbers, bit for bit" if out["same_numbers"] else "DIFFERENT")
    )
    return "\n".join(lines)


def main() -> None:
    parser = ab_parser(__doc__, "pairs", 5, "runs")
    parser.add_argument(
        "--plant",
        choices=list(PLANTS),
        action="append",
        help="the plant (repeatable; default: all three)",
    )
    parser.add_argument("--ticks", type=int, default=2000, help="ticks per run (default: 2000)")
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.plant[0], args.ticks)
        return
    problems = against_problems(args.against)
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
