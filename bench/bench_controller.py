"""Time one controller tick (command + update) of ILC + PD-SDRE + SMC (Table 2) on the leg.

Run ``python bench/bench_controller.py``. The states are those of a nominal 1 kHz trial;
every variant replays them in order (so warm starts see the real tick-to-tick changes),
side by side in one process: the fast default (gain_hold=1), gain_hold=5, and the slow
reference path (cold scaled-scipy CARE, numpy inverse and SVD norms at every tick).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import repo_path  # noqa: F401  (this tree first on sys.path)

from app.registry import SdreFamily
from controllers.base import ReferenceSample
from controllers.pd_sdre import PdSdre
from controllers.sdre import inverse_spd
from robots.prosthesis.experiment import leg_model, leg_setup, nominal_experiment
from robots.prosthesis.reference import blended_reference
from tests.oracles import SlowPdSdre


def _controller(robot, reference, duration, cls=PdSdre, **kwargs):
    ctrl = SdreFamily(cls, True, True, kwargs)(leg_setup(robot, reference, duration))
    ctrl.learning.H = ctrl.learning.desired.copy()  # a trained feedforward, as in late trials
    return ctrl


def _per_tick(fn, count: int) -> np.ndarray:
    """Wall time [µs] of fn(k) for k in range(count), in order."""
    times = np.empty(count)
    for k in range(count):
        start = time.perf_counter()
        fn(k)
        times[k] = time.perf_counter() - start
    return times * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=1.2, help="trial length [s]")
    parser.add_argument("--repeats", type=int, default=3, help="replays per variant")
    args = parser.parse_args()
    reference = blended_reference()
    run = nominal_experiment(reference, args.duration, 1, progress=False).final.result
    r, rd, rdd = reference.evaluate(run.t)
    refs = [ReferenceSample(r[k], rd[k], rdd[k]) for k in range(run.t.size)]
    count = run.t.size
    robot = leg_model()
    variants = {
        "fast, gain_hold=1": _controller(robot, reference, args.duration),
        "fast, gain_hold=5": _controller(robot, reference, args.duration, gain_hold=5),
        "slow (cold scipy)": _controller(robot, reference, args.duration, SlowPdSdre),
    }
    best: dict[str, np.ndarray] = {}
    for _ in range(args.repeats):  # interleaved, so load changes hit every variant
        for name, ctrl in variants.items():
            ctrl.reset()

            def step(k, ctrl=ctrl):  # one tick of the contract: pure command, then update
                t, q, v, ref = run.t[k], run.q[k], run.v[k], refs[k]
                ctrl.update(t, q, v, ref, ctrl.command(t, q, v, ref))

            times = _per_tick(step, count)
            if name not in best or np.median(times) < np.median(best[name]):
                best[name] = times
    print(f"Controller step, ILC + PD-SDRE + SMC + u_add (Table 2), {count} ticks at 1 kHz")
    slow_med = float(np.median(best["slow (cold scipy)"]))
    print(f"{'variant':20s} {'median µs':>10s} {'p90 µs':>8s} {'slow/this':>10s}")
    for name, times in best.items():
        med = float(np.median(times))
        print(f"{name:20s} {med:10.1f} {np.percentile(times, 90):8.1f} {slow_med / med:10.1f}")

    # per-part breakdown of the fast path, each part replayed alone on the same states
    ctrl = variants["fast, gain_hold=1"]
    terms = [robot.terms(q, v) for q, v in zip(run.q, run.v, strict=True)]
    M_inv = [inverse_spd(tm.M) for tm in terms]
    ctrl.gain.reset()
    K = [ctrl.gain.solve(M_inv[k], terms[k].C) for k in range(count)]
    steps = ctrl.gain.newton_steps / max(ctrl.gain.solves - 1, 1)
    ctrl.gain.reset()
    e = run.q - r
    e_dot = run.v - rd
    parts = {
        "terms (crba+C+G+R)": lambda k: robot.terms(run.q[k], run.v[k]),
        "M⁻¹ (Cholesky)": lambda k: inverse_spd(terms[k].M),
        "Riccati (warm NK)": lambda k: ctrl.gain.solve(M_inv[k], terms[k].C),
        "PD gains (17)-(18)": lambda k: ctrl.gains(M_inv[k], K[k]),
        "SMC (20)-(22)": lambda k: ctrl.sliding_mode.term(e[k], e_dot[k]),
        "ILC H(t)": lambda k: ctrl.learning.feedforward(run.t[k], run.q[k], run.v[k], refs[k]),
        "u_add (G+R+T_e)": lambda k: ctrl.compensation(run.q[k], terms[k]),
    }
    print(f"fast path parts (median µs; Riccati: {steps:.2f} Newton steps per warm solve):")
    total = 0.0
    for name, fn in parts.items():
        med = float(np.median(_per_tick(fn, count)))
        total += med
        print(f"  {name:22s} {med:7.1f}")
    full = float(np.median(best["fast, gain_hold=1"]))
    print(f"  {'sum of parts':22s} {total:7.1f}  (glue and overhead: {full - total:.1f})")


if __name__ == "__main__":
    main()
