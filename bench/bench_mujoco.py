"""One 1 ms hold interval of the leg: the MuJoCo plant against the Pinocchio plant.

Run ``python bench/bench_mujoco.py`` (one BLAS thread is set here). From the states and
commands of the nominal leg run (Table 2's PD-SDRE + SMC on the belt, 0.3 s), each plant
advances one 1 ms hold interval from every recorded state under its command, in turns, in
one process: the Pinocchio plant through :class:`rbc.hold.HoldIntegrator` (scipy's RK45 at
simulate's rtol 1e-7, atol 1e-9, one step per tick unless the error asks more) and the
MuJoCo plant (:class:`rbc.mujoco_plant.MujocoPlant`, RK4 at 1e-4 s: ten steps, the forces
at each stage) with the belt as a force and as MuJoCo's own contact; and, for the engine's
own share, ten bare ``mj_step`` calls (RK4, no callbacks, no contact, ctrl = u). Prints
the median and p90 time per interval and the ratio of the medians to the Pinocchio plant.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from repo_path import REPO  # noqa: E402, F401

from rbc.hold import HoldIntegrator  # noqa: E402
from rbc.mujoco_plant import MujocoPlant  # noqa: E402
from rbc.plant import RigidBodyPlant  # noqa: E402
from rbc.simulation import simulate  # noqa: E402
from robots.prosthesis.experiment import belt, leg_controller, leg_model  # noqa: E402
from robots.prosthesis.parameters import X_INITIAL  # noqa: E402
from robots.prosthesis.playback import BELT_SPEED  # noqa: E402
from robots.prosthesis.reference import default_reference  # noqa: E402

PERIOD = 1e-3


def bare_steps(plant: MujocoPlant):
    """Ten ``mj_step`` calls from x under ctrl = u: MuJoCo's own cost of one interval."""
    steps = round(PERIOD / plant.options.timestep)

    def advance(t0: float, t1: float, x: np.ndarray, effort) -> None:
        plant.set_state(x)
        plant.data.ctrl[:] = effort(t0, x)
        for _ in range(steps):
            mujoco.mj_step(plant.model, plant.data)

    return advance


def main(argv: list[str] | None = None) -> None:
    """Time the hold interval of each plant; print medians, p90 and ratios."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=0.3, help="nominal run [s]")
    parser.add_argument("--repeats", type=int, default=3, help="passes over the states")
    args = parser.parse_args(argv)
    robot = leg_model()
    contact = belt(robot)
    reference = default_reference()
    controller = leg_controller(robot, reference, args.duration, learning=False)
    pinocchio = RigidBodyPlant(robot, contact)
    run = simulate(pinocchio, controller, reference, X_INITIAL, args.duration, output_dt=PERIOD)
    states = np.hstack([run.q, run.v])
    plants = {
        "pinocchio (HoldIntegrator RK45)": HoldIntegrator(
            pinocchio, "RK45", max_step=PERIOD, rtol=1e-7, atol=1e-9
        ).advance,
        "mujoco, belt as force": MujocoPlant(robot, contact, mode="force").hold_interval,
        "mujoco, MuJoCo contact": MujocoPlant(
            robot, contact, mode="mujoco", belt_speed=BELT_SPEED
        ).hold_interval,
        "mujoco engine only (10 mj_step)": bare_steps(MujocoPlant(robot)),
    }
    times: dict[str, list[float]] = {name: [] for name in plants}
    for _ in range(args.repeats):
        for x, u in zip(states, run.u, strict=True):
            for name, advance in plants.items():
                held = u if name.startswith("pinocchio") else (lambda t, x, u=u: u)
                start = time.perf_counter()
                advance(0.0, PERIOD, x, held)
                times[name].append(time.perf_counter() - start)
    base = float(np.median(times["pinocchio (HoldIntegrator RK45)"]))
    print(f"{len(states)} states x {args.repeats} passes, one 1 ms hold interval each")
    for name, values in times.items():
        median, p90 = np.median(values), np.percentile(values, 90)
        print(
            f"  {name:32s} median {median * 1e6:8.1f} us  p90 {p90 * 1e6:8.1f} us  "
            f"ratio {median / base:5.2f}"
        )


if __name__ == "__main__":
    main()
