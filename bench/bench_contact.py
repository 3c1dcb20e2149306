"""The belt contact's cost per call: this tree against another, A B A B, in worker processes.

Run ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 python bench/bench_contact.py --against
OTHER_TREE``. One worker process per tree (that tree's code first on its path) times the
leg's belt contact (:class:`rbc.contact.PlaneContact`, the paper's spring and friction at
the foot) and the load cell's (:class:`rbc.contact.MeasuredContact` with the belt model, a
stance force held): ``force(q)`` and ``generalized_force(q)`` with the foot 5 cm above the
belt and 1 cm in it — what the plant calls at every Runge–Kutta stage, the EKF at every
prediction, the law's compensation at every command. The workers take turns (A B A B …) so
that both see the same load; each turn is, per case, the least over ``--repeats`` batches of
``--number`` calls (the code's own cost, most preemption filtered out). Printed per case:
the least over the turns of each tree [µs per call], B / A, and whether the two trees'
results are the same numbers, bit for bit.
"""

from __future__ import annotations

import hashlib
import json
import os
import sys
import time
from pathlib import Path

import numpy as np
from two_trees import ab_parser, against_problems, report_head, take_turns

#: This repository's root folder.
HERE = Path(__file__).resolve().parents[1]

#: Foot heights relative to the belt for the cases [m]: above it, and in it.
CLEARANCES = {"out of contact": 0.05, "in contact": -0.01}


def cases() -> dict:
    """{name: (call, q)} of the timed calls, built with the importing tree's code."""
    from rbc.contact import MeasuredContact
    from robots.prosthesis.experiment import belt, leg_model
    from robots.prosthesis.parameters import X_INITIAL

    robot = leg_model()
    spring = belt(robot)
    cell = MeasuredContact(robot, spring.frame, model=spring)
    cell.hold(np.array([-120.0, 0.0, 600.0]))  # a stance reading [N]
    base = np.array(X_INITIAL[: robot.n], dtype=float)
    foot = spring.force(base).position[2]
    lifted = base.copy()
    lifted[0] += 1.0
    rate = spring.force(lifted).position[2] - foot  # the foot's height per metre of hip slide
    out = {}
    for where, clearance in CLEARANCES.items():
        q = base.copy()
        q[0] += (spring.height + clearance - foot) / rate
        assert (spring.force(q).normal > 0.0) == (clearance < 0.0), where
        out[f"PlaneContact.force, {where}"] = (spring.force, q)
        out[f"PlaneContact.generalized_force, {where}"] = (spring.generalized_force, q)
        out[f"MeasuredContact.force (belt model), {where}"] = (cell.force, q)
    return out


def _digest(result) -> str:
    """A hash of a call's result (a ContactForce or an array), bit for bit."""
    digest = hashlib.sha256()
    for part in result if isinstance(result, tuple) else (result,):
        digest.update(b"none" if part is None else np.asarray(part, dtype=float).tobytes())
    return digest.hexdigest()


def measure(table: dict, number: int, repeats: int) -> dict:
    """{case: [least µs per call, digest]} over ``repeats`` batches of ``number`` calls."""
    clock = time.perf_counter_ns
    out = {}
    for name, (call, q) in table.items():
        best = np.inf
        for _ in range(repeats):
            start = clock()
            for _ in range(number):
                call(q)
            best = min(best, (clock() - start) / number * 1e-3)
        out[name] = [best, _digest(call(q))]
    return out


def worker(tree: str, number: int, repeats: int) -> None:
    """Answer ``run`` lines on stdin with one turn's JSON line each, until EOF."""
    sys.path.insert(0, tree)
    table = cases()
    measure(table, number, 1)  # warm-up
    print(json.dumps({"ready": True}), flush=True)
    for line in sys.stdin:
        if line.strip() != "run":
            break
        print(json.dumps(measure(table, number, repeats)), flush=True)


def side_by_side(against: str, turns: int, number: int, repeats: int) -> dict:
    """Time this tree (A) and ``against`` (B) in turns; the least per case of each tree.

    Returns:
        {"trees": [A, B], "cases": {case: {"A": µs, "B": µs, "same": bool}}, "turns": …,
        "load_average": before/after}.
    """
    load = [os.getloadavg()]
    trees = {"A": str(HERE), "B": str(Path(against).resolve())}
    options = ["--number", str(number), "--repeats", str(repeats)]
    runs = take_turns(__file__, trees, options, turns, timeout=30)
    load.append(os.getloadavg())
    table = {}
    for case in runs["A"][0]:
        row = {name: min(r[case][0] for r in results) for name, results in runs.items()}
        row["same"] = len({r[case][1] for results in runs.values() for r in results}) == 1
        table[case] = row
    return {"trees": list(trees.values()), "cases": table, "turns": turns, "load_average": load}


def report(out: dict) -> str:
    """The table of :func:`side_by_side`'s result."""
    lines = [
        *report_head(
            out, f"Belt contact per call, least over {out['turns']} alternating turns [us]"
        ),
        f"{'case':54s} {'A':>7s} {'B':>7s} {'B / A':>6s}  numbers",
    ]
    for case, row in out["cases"].items():
        same = "same bits" if row["same"] else "DIFFERENT"
        lines.append(
            f"{case:54s} {row['A']:7.2f} {row['B']:7.2f} {row['B'] / row['A']:6.2f}  {same}"
        )
    return "\n".join(lines)


def main() -> None:
    parser = ab_parser(__doc__, "turns", 5, "turns")
    parser.add_argument("--number", type=int, default=200, help="calls per batch (default: 200)")
    parser.add_argument("--repeats", type=int, default=25, help="batches per turn (default: 25)")
    args = parser.parse_args()
    problems = [
        f"--{name} must be >= 1, got {getattr(args, name)}"
        for name in ("turns", "number", "repeats")
        if getattr(args, name) < 1
    ]
    if args.worker and not problems:
        worker(args.worker, args.number, args.repeats)
        return
    problems = against_problems(args.against) + problems
    if problems:
        parser.error("; ".join(problems))
    out = side_by_side(args.against, args.turns, args.number, args.repeats)
    print(json.dumps(out, indent=2) if args.json else report(out))


if __name__ == "__main__":
    main()
