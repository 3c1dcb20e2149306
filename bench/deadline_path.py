"""The real-time loop's deadline path, replayed off line: this tree against another, A B A B.

Run ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python bench/deadline_path.py --against
OTHER_TREE`` (``bench/bench_estimator.py --against`` prints the same table after its own).
One nominal trial of the leg on the OSL-class device (device-aware gains, the EKF in the
loop) is recorded once; one worker process per tree (that tree's code first on its path,
one BLAS thread) replays its ticks in the loop's order: the EKF's ``step`` and the law's
``command`` with the gain deferred — the deadline path, what the loop runs between the
sample in hand and the write — then what the loop runs after the write: the law's
``update`` and the estimator's ``prepare`` where it has one. The workers take turns, one
replay each (A B A B …), so that both see the same load. Printed per tree: the median over
its replays of each replay's p50 / p99 [µs] of the estimator, the law's command, the
deadline path and the work after the write; the same of each tick's least time over the
replays (the code's own cost, with most preemption by other work filtered out); and whether
the two trees' commands and estimates are the same numbers (bit for bit).
"""

from __future__ import annotations

import argparse
import hashlib
import inspect
import json
import os
import sys
import tempfile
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

#: The stages of a replayed tick, in order.
STAGES = ("estimator", "law", "path", "after")


def record_trial(path: str) -> None:
    """Run the nominal trial with this tree's code; save its (t, q, v, u) to ``path`` (npz)."""
    from robots.prosthesis.device_table import osl_trial

    run = osl_trial("designed")[0]
    np.savez(path, t=run.t, q=run.q, v=run.v, u=run.u)


class Replay:
    """The recorded ticks through the tree's EKF and deferred-gain law (the loop's order).

    Args:
        path: The recorded trial (:func:`record_trial`).
    """

    def __init__(self, path: str) -> None:
        import dataclasses

        from app.device_tuning import device_tuning
        from app.registry import build_controller
        from estimators import make_estimator
        from rbc.device import OSL
        from rbc.trajectory import ReferenceSample
        from robots.prosthesis.device_table import reference_of
        from robots.prosthesis.experiment import belt, leg_model, leg_setup, pd_sdre_name

        data = np.load(path)
        self.t, self.q, self.v, self.u = data["t"], data["q"], data["v"], data["u"]
        robot = leg_model()
        reference = reference_of("designed", 1)
        tuning = device_tuning(robot, reference(0.0)[0], OSL)
        setup = leg_setup(robot, reference, reference.base.duration, tuning=tuning)
        self.law = build_controller(pd_sdre_name(True), dataclasses.replace(setup, defer_gain=True))
        self.estimator = make_estimator("ekf", robot, OSL, belt(robot))
        r, rd, rdd = reference.evaluate(self.t)
        self.refs = [ReferenceSample(r[k], rd[k], rdd[k]) for k in range(self.t.size)]
        sensor = OSL.device(robot)
        self.samples = [
            sensor.sample(self.t[k], np.concatenate([self.q[k], self.v[k]]))
            for k in range(self.t.size)
        ]

    def run(self) -> dict:
        """One replay: per stage p50 / p99 [µs] and a digest of the commands and estimates."""
        law, est, t, refs = self.law, self.estimator, self.t, self.refs
        prepare = getattr(est, "prepare", None)
        # the command just written, for a prepare that takes it (the next step's u_applied)
        takes_u = prepare is not None and "u_next" in inspect.signature(prepare).parameters
        law.reset()
        est.reset(0.0, self.q[0], self.v[0])
        count = t.size
        times = np.zeros((4, count))
        digest = hashlib.sha256()
        clock = time.perf_counter_ns
        zero = np.zeros(self.q.shape[1])
        for k in range(count):
            start = clock()
            e = est.step(self.samples[k], self.u[k - 1] if k else zero)
            estimated = clock()
            out = law.command(t[k], e.q, e.v, refs[k])
            commanded = clock()
            law.update(t[k], e.q, e.v, refs[k], out)
            if takes_u:
                prepare(self.u[k])
            elif prepare is not None:
                prepare()
            done = clock()
            times[:, k] = (estimated - start, commanded - estimated, commanded - start,
                           done - commanded)  # fmt: skip
            for a in (e.q, e.v, *out):
                digest.update(np.ascontiguousarray(a).tobytes())
        times *= 1e-3
        return {"stats": _stats(times), "times": times.tolist(), "digest": digest.hexdigest()}


def _stats(times: np.ndarray) -> dict:
    """{stage: [p50, p99]} of per-tick times (4, N) [µs]."""
    return {
        s: [float(np.percentile(times[i], 50)), float(np.percentile(times[i], 99))]
        for i, s in enumerate(STAGES)
    }


def worker(tree: str, states: str) -> None:
    """Answer ``run`` lines on stdin with one replay's JSON line each, until EOF."""
    sys.path.insert(0, tree)
    replay = Replay(states)
    replay.run()  # warm-up
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        print(json.dumps(replay.run()), flush=True)


def side_by_side(against: str, pairs: int = 3) -> dict:
    """Replay in this tree (A) and in ``against`` (B), A B A B …, ``pairs`` replays each.

    Returns:
        {"trees": [A, B], "A"/"B": {stage: [median p50, median p99]}, "same_numbers": bool,
        "pairs": pairs, "load_average": before/after}.
    """
    load = [os.getloadavg()]
    with tempfile.TemporaryDirectory() as folder:
        states = os.path.join(folder, "trial.npz")
        sys.path.insert(0, str(HERE))
        record_trial(states)
        trees = {"A": str(HERE), "B": str(Path(against).resolve())}
        runs = take_turns(__file__, trees, ["--states", states], pairs, timeout=30)
    load.append(os.getloadavg())
    out = {"trees": list(trees.values()), "pairs": pairs, "load_average": load}
    for name, results in runs.items():
        out[name] = {
            s: np.median([r["stats"][s] for r in results], axis=0).tolist() for s in STAGES
        }
        out[f"{name}_least"] = _stats(np.min([r["times"] for r in results], axis=0))
    digests = {r["digest"] for results in runs.values() for r in results}
    out["same_numbers"] = len(digests) == 1
    return out


def report(out: dict) -> str:
    """The table of :func:`side_by_side`'s result."""
    title = (
        f"Deadline path replayed off line, EKF + PD-SDRE with the gain deferred, one BLAS "
        f"thread, {out['pairs']} replays each alternating"
    )
    lines = [
        *report_head(out, title),
        f"{'stage [us]':34s} {'A p50':>8s} {'A p99':>8s} {'B p50':>8s} {'B p99':>8s}",
    ]
    names = {
        "estimator": "estimator step",
        "law": "law command (gain deferred)",
        "path": "deadline path (step + command)",
        "after": "after the write (update, prepare)",
    }
    lines += percentile_sections(out, {s: names[s] for s in STAGES}, 34, "replays")
    lines.append(
        "commands and estimates: "
        + ("the same numbers, bit for bit" if out["same_numbers"] else "DIFFERENT")
    )
    return "\n".join(lines)


def main() -> None:
    parser = ab_parser(__doc__, "pairs", 3, "replays")
    parser.add_argument("--states", metavar="FILE", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.worker:
        worker(args.worker, args.states)
        return
    problems = against_problems(args.against)
    if args.pairs < 1:
        problems.append(f"--pairs must be >= 1, got {args.pairs}")
    if problems:
        parser.error("; ".join(problems))
    out = side_by_side(args.against, args.pairs)
    print(json.dumps(out, indent=2) if args.json else report(out))


if __name__ == "__main__":
    main()
