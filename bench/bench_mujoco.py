"""One 1 ms hold interval of the leg: the MuJoCo plant against the Pinocchio plant, one run.

Run ``python bench/bench_mujoco.py`` (one BLAS thread is set here). From the states and
commands of the nominal leg run (Table 2's PD-SDRE + SMC on the belt, 0.3 s), each plant
advances one 1 ms hold interval from every recorded state under its command, in turns, in
one process, through :class:`rbc.hold.HoldIntegrator` (as the simulator and the simulated
device call it):

* the Pinocchio plant with simulate's RK45 (rtol 1e-7, atol 1e-9, one step per tick unless
  the error asks more), and with the simulated device's fixed RK4 (one step per tick)
  behind the OSL-class actuators (first-order lag);
* the MuJoCo plant (:class:`rbc.mujoco_plant.MujocoPlant`, RK4 at 1e-4 s: ten steps) with
  the belt as a force and as MuJoCo's own contact, the held command MuJoCo's own (its lag
  motors, one ``mj_step(nstep)``, the friction and the spring a compiled callback), also
  behind the OSL actuators; and the same interval with τ(t, x) as a Python control
  callback at every RK4 stage (any other effort profile);
* for the engine's own share, ten bare ``mj_step`` calls (no callbacks, no contact).

Prints the median and p90 time per interval and the ratio of the medians to the
Pinocchio plant's RK45 hold.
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

from rbc.device import OSL  # noqa: E402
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

    def advance(t0: float, t1: float, x: np.ndarray, u: np.ndarray) -> None:
        plant.set_state(x)
        plant.data.ctrl[: plant.n] = u
        for _ in range(steps):
            mujoco.mj_step(plant.model, plant.data)

    return advance


def held(plant, method: str = "RK4", actuator=None):
    """The plant's interval as the simulator or the device steps it (HoldIntegrator)."""
    hold = HoldIntegrator(plant, method, max_step=PERIOD, rtol=1e-7, atol=1e-9)
    return lambda t0, t1, x, u: hold.advance(t0, t1, x, u, actuator)


def called_back(plant: MujocoPlant):
    """The interval with τ(t, x) a Python control callback at every stage."""
    return lambda t0, t1, x, u: plant.hold_interval(t0, t1, x, lambda t, x: u)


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
    own = MujocoPlant(robot, contact, mode="mujoco", belt_speed=BELT_SPEED)
    lag = OSL.actuator(robot)
    base = "pinocchio, simulate's RK45"
    plants = {
        base: held(pinocchio, "RK45"),
        "pinocchio, device's RK4 + OSL lag": held(pinocchio, "RK4", OSL.actuator(robot)),
        "mujoco, belt as force": held(MujocoPlant(robot, contact, mode="force")),
        "mujoco, MuJoCo contact": held(own),
        "mujoco, MuJoCo contact + OSL lag": held(own, "RK4", lag),
        "mujoco, MuJoCo contact, Python tau(t, x)": called_back(own),
        "mujoco engine only (10 mj_step)": bare_steps(MujocoPlant(robot)),
    }
    times: dict[str, list[float]] = {name: [] for name in plants}
    for _ in range(args.repeats):
        for x, u in zip(states, run.u, strict=True):
            for name, advance in plants.items():
                start = time.perf_counter()
                advance(0.0, PERIOD, x, u)
                times[name].append(time.perf_counter() - start)
    median_base = float(np.median(times[base]))
    print(f"{len(states)} states x {args.repeats} passes, one 1 ms hold interval each")
    for name, values in times.items():
        median, p90 = np.median(values), np.percentile(values, 90)
        print(
            f"  {name:42s} median {median * 1e6:8.1f} us  p90 {p90 * 1e6:8.1f} us  "
            f"ratio {median / median_base:5.2f}"
        )


if __name__ == "__main__":
    main()
