"""Time estimator + controller ticks against the ideal-state controller tick on the leg.

Run ``OMP_NUM_THREADS=1 OPENBLAS_NUM_THREADS=1 MKL_NUM_THREADS=1 python bench/bench_estimator.py``.
The states, commands and device samples are those of one nominal trial on the OSL-class
device (device-aware gains, EKF in the loop). Every variant replays them in order, side by
side in one process, interleaved over the repeats: one tick = the estimator's ``step``
(none for the ideal-state tick) plus the law's ``command`` and ``update`` on its output.
Also printed: the estimator's step alone (median, same ticks), the deadline's path (the
estimator's step and the law's ``command``: what a real-time loop runs before it writes the
command) and the ``update`` after it, and the law's Newton–Kleinman steps per tick (the law
costs more on estimated states: its warm start predicts them less well). The EKF and SDRE
filter variants run with the law's gain solved in the command, and with it deferred to
``update`` for the next tick (``defer_gain``, the real-time command's default); the SDRE
filter also with scipy's ``solve_discrete_are`` for its own Riccati equation (``solver=
"scipy"``) instead of the compiled doubling; the EKF and the SDRE filter also with their
work for the next tick prepared after the update, given the command written, as the
real-time loop runs it (:meth:`estimators.kalman.ModelFilter.prepare`: the next prediction
and the linearised carry; :meth:`estimators.SdreFilter.prepare`: the next solve). The deadline's
path is shown as its median, its 99th percentile and its maximum: the SDRE filter solves
its equation every tenth tick, so its cost is in the tail, not the median. Every number is
per tick the least over the repeats (the replays do the same work), so a host that preempts
some ticks in one replay does not make the tail; ``--repeats 5`` on a shared machine.
``--against TREE`` then prints the loop's deadline path beside another tree's
(:mod:`deadline_path`).
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
import time
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from app.registry import build_controller  # noqa: E402
from estimators import SdreFilter, make_estimator  # noqa: E402
from rbc.control import Measurement  # noqa: E402
from rbc.device import OSL  # noqa: E402
from rbc.trajectory import ReferenceSample  # noqa: E402
from robots.prosthesis.device_table import osl_trial  # noqa: E402
from robots.prosthesis.experiment import belt, leg_model, pd_sdre_name  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3, help="replays per variant")
    parser.add_argument(
        "--against",
        metavar="TREE",
        help="then the deadline path side by side with another tree's code "
        "(bench/deadline_path.py), e.g. a checkout of main",
    )
    args = parser.parse_args()
    robot = leg_model()
    run, reference, setup = osl_trial("designed")
    law = build_controller(pd_sdre_name(True), setup)
    deferred = build_controller(pd_sdre_name(True), dataclasses.replace(setup, defer_gain=True))
    count = run.t.size
    r, rd, rdd = reference.evaluate(run.t)
    refs = [ReferenceSample(r[k], rd[k], rdd[k]) for k in range(count)]
    sensor = OSL.device(robot)
    samples = [sensor.sample(run.t[k], np.concatenate([run.q[k], run.v[k]])) for k in range(count)]
    variants = {"ideal state (law only)": (None, law, False)}
    for name in ("difference", "ekf", "sdre"):
        variants[f"{name} + law"] = (name, law, False)
    variants["sdre(scipy) + law"] = ("sdre-scipy", law, False)
    variants["ekf + law, gain deferred"] = ("ekf", deferred, False)
    variants["sdre + law, gain deferred"] = ("sdre", deferred, False)
    variants["sdre(scipy) + law, deferred"] = ("sdre-scipy", deferred, False)
    variants["ekf prepared + law deferred"] = ("ekf", deferred, True)
    variants["sdre prepared + law deferred"] = ("sdre", deferred, True)
    best: dict[str, np.ndarray] = {}  # (3, ticks): whole, estimator, deadline's path
    newton: dict[str, float] = {}
    for _ in range(args.repeats):
        for label, (name, ctrl, prepare) in variants.items():
            ctrl.reset()
            est = _estimator(name, robot)
            if est is not None:
                est.reset(0.0, run.q[0], run.v[0])
            times = np.zeros((3, count))
            for k in range(count):
                m: Measurement = samples[k]
                start = time.perf_counter()
                if est is None:
                    q, v = run.q[k], run.v[k]
                else:
                    e = est.step(m, run.u[k - 1] if k else np.zeros(3))
                    q, v = e.q, e.v
                    times[1, k] = time.perf_counter() - start
                out = ctrl.command(run.t[k], q, v, refs[k])
                times[2, k] = time.perf_counter() - start
                ctrl.update(run.t[k], q, v, refs[k], out)
                if prepare:  # as the real-time loop: after the write, given the command
                    est.prepare(run.u[k])
                times[0, k] = time.perf_counter() - start
            times *= 1e6
            newton[label] = ctrl.gain.newton_steps / count
            # per tick, the least over the repeats: a tick preempted by the host in one
            # replay is timed by another (the same work each time)
            best[label] = times if label not in best else np.minimum(best[label], times)
    base = float(np.median(best["ideal state (law only)"][0]))
    print(f"One tick on the OSL-class device, device-aware gains, {count} ticks at 1 kHz")
    print(
        f"{'variant':28s} {'median µs':>10s} {'p90 µs':>8s} {'this/ideal':>11s}"
        f" {'estimator µs':>13s} {'deadline path µs p50/p99/max':>29s} {'update µs':>10s}"
        f" {'Newton/tick':>12s}"
    )
    for label, times in best.items():
        med = float(np.median(times[0]))
        path = (
            f"{np.median(times[2]):.1f} / {np.percentile(times[2], 99):.1f} / {times[2].max():.1f}"
        )
        after = float(np.median(times[0] - times[2]))
        print(
            f"{label:28s} {med:10.1f} {np.percentile(times[0], 90):8.1f} {med / base:11.2f}"
            f" {np.median(times[1]):13.1f} {path:>29s} {after:10.1f} {newton[label]:12.2f}"
        )
    if args.against:  # the loop's deadline path, this tree against another (A B A B)
        import deadline_path

        print()
        print(deadline_path.report(deadline_path.side_by_side(args.against, args.repeats)))


def _estimator(name: str | None, robot):
    """The variant's estimator: None, a named one, or ``"sdre-scipy"`` (scipy's solver)."""
    if name is None:
        return None
    if name == "sdre-scipy":
        return SdreFilter(robot, OSL, belt(robot), solver="scipy")
    return make_estimator(name, robot, OSL, belt(robot))


if __name__ == "__main__":
    main()
