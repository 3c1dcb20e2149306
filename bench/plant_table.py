"""The leg's results on the Pinocchio plant and on MuJoCo's own contact, side by side.

Run ``python bench/plant_table.py`` (one BLAS thread per process is set here; ``--jobs``
worker processes). Each row runs twice, on the controller's own Pinocchio plant and on the
MuJoCo plant compiled from the same URDF with MuJoCo's own contact (``PlantSpec("mujoco")``,
:mod:`rbc.mujoco_plant`); the controller and the estimator keep the Pinocchio model:

* Table 3's rows (:func:`robots.prosthesis.table3.run_table`, one controller a row; the
  proposed ILC + PD-SDRE + SMC row is the nominal experiment of section 4.1): ``--iterations``
  trials of a learning law, ``--strides`` strides of the designed gait blended from x_initial.
* The OSL-class device with the EKF and the device-aware gains (the device table's row,
  :func:`robots.prosthesis.device_table.case_spec`), ``--iterations`` trials of one stride;
  twice: the law and the EKF with the model's contact force (the spring), and with the
  device's foot load cell's reading (``contact_force="measured"``,
  :class:`rbc.contact.MeasuredContact`).
* Error-driven learning while walking ``--walk-strides`` strides
  (:func:`robots.prosthesis.walking.walk_spec`, law ``error``): first and last stride.
* All P +30 % under ILC + PD-SDRE + SMC: on Pinocchio equation (2) with the scaled P
  (:class:`robots.prosthesis.plant.PerturbedLegPlant`); on MuJoCo the URDF generated from
  Table 1 with every mass, inertia, the damping and the friction × 1.3 (which scales P1 … P8
  by exactly 1.3 at the same lengths: :func:`perturbed_urdf`), the controller keeping the
  nominal URDF.

Prints one markdown table: per row and plant the RMSE of hip [m], thigh and knee [rad],
the largest saturated fraction, the peak ground reaction force and the wall time, and the
MuJoCo / Pinocchio ratio of each RMSE (``**`` marks a ratio beyond 2×); then the command's
wall time. ``--out FILE`` writes the rows as JSON too; ``--only TEXT`` runs the rows whose
label contains TEXT.
"""

from __future__ import annotations

import os

for _var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import json  # noqa: E402
import tempfile  # noqa: E402
import time  # noqa: E402
from concurrent.futures import ProcessPoolExecutor  # noqa: E402
from dataclasses import replace  # noqa: E402
from pathlib import Path  # noqa: E402

from repo_path import REPO  # noqa: E402

from app.build import build  # noqa: E402
from app.spec import PINOCCHIO, PlantSpec  # noqa: E402
from robots.prosthesis.device_table import Case, case_spec  # noqa: E402
from robots.prosthesis.experiment import LEG_CONTROLLERS, leg_spec  # noqa: E402
from robots.prosthesis.gains import GAINS, TABLE2_ITERATIONS  # noqa: E402
from robots.prosthesis.parameters import HIP_NORMALISATION, NOMINAL, P_NAMES  # noqa: E402
from robots.prosthesis.reference import blended_reference  # noqa: E402
from robots.prosthesis.table3 import PROPOSED, run_table  # noqa: E402
from robots.prosthesis.urdf_gen import urdf_text  # noqa: E402
from robots.prosthesis.walking import leg_walk  # noqa: E402

#: The MuJoCo plant of the table: MuJoCo's own contact (the honest model mismatch).
MUJOCO = PlantSpec("mujoco", contact="mujoco")

#: The two plants, by column label.
PLANTS = {"pinocchio": PINOCCHIO, "mujoco": MUJOCO}

#: The factor of every P of the perturbed rows.
SCALE = 1.3

#: Table 1's parameters that P1 … P8 are linear in at fixed lengths (masses, inertias, b, f).
SCALED_FIELDS = ("m1", "m2", "m3", "I2z", "I3z", "b", "f")


def perturbed_urdf(scale: float, directory: str | os.PathLike) -> Path:
    """The leg's URDF with every P × ``scale``: Table 1's masses, inertias, b and f scaled.

    P1 … P6 are sums of a mass or an inertia times lengths, P7 = b and P8 = f, so scaling
    those fields at the same lengths scales each P by ``scale``; the belt is unchanged.
    """
    params = replace(NOMINAL, **{name: getattr(NOMINAL, name) * scale for name in SCALED_FIELDS})
    path = Path(directory) / f"prosthesis_p{scale:g}.urdf"
    path.write_text(urdf_text(params))
    return path


def _outcome(metrics, started: float, **extra) -> dict:
    return {
        "rmse": [float(x) for x in metrics.rmse],
        "saturation": float(max(metrics.saturation_fraction)),
        "peak_grf": float(metrics.peak_grf),
        "wall": time.perf_counter() - started,
        **extra,
    }


def table3_row(name: str, plant: str, iterations: int, strides: int) -> dict:
    """One controller of Table 3 on ``plant``."""
    started = time.perf_counter()
    (row,) = run_table([name], iterations=iterations, strides=strides, plant=PLANTS[plant])
    m = row.metrics
    return {
        "rmse": [m["rmse1_normalized"] * HIP_NORMALISATION, m["rmse2"], m["rmse3"]],
        "saturation": row.saturation,
        "peak_grf": m["peak_grf"],
        "wall": time.perf_counter() - started,
        "trials": row.trials,
    }


def device_row(plant: str, iterations: int, contact_force: str = "model") -> dict:
    """The OSL-class device, the EKF and the device-aware gains on ``plant``.

    Args:
        plant: A key of :data:`PLANTS`.
        iterations: Trials of one stride.
        contact_force: What the law compensates, ``"model"`` or ``"measured"`` (the load cell).
    """
    started = time.perf_counter()
    spec = case_spec(Case("ekf", "device", iterations=iterations))
    controller = replace(spec.controller, contact_force=contact_force)
    spec = replace(spec, plant=PLANTS[plant], controller=controller)
    run = build(spec).run().run
    return _outcome(run.final.metrics, started, trials=len(run.trials))


def walking_row(plant: str, strides: int) -> dict:
    """Error-driven learning while walking ``strides`` strides on ``plant``: the last stride."""
    started = time.perf_counter()
    walk = leg_walk("error", strides, plant=PLANTS[plant])
    last, first = walk.strides[-1], walk.strides[0]
    return _outcome(last, started, first_rmse=[float(x) for x in first.rmse])


def perturbed_row(plant: str, iterations: int, strides: int, directory: str) -> dict:
    """ILC + PD-SDRE + SMC on the all-P +30 % plant (module docstring)."""
    started = time.perf_counter()
    reference = blended_reference(strides)
    if plant == "pinocchio":
        perturbation = {name: SCALE for name in P_NAMES}
        spec = leg_spec(
            PROPOSED, reference, None, iterations, gains=GAINS, perturbation=perturbation
        )
    else:
        spec = leg_spec(PROPOSED, reference, None, iterations, gains=GAINS, plant=MUJOCO)
        urdf = perturbed_urdf(SCALE, directory)
        robot = replace(
            spec.robot, urdf=str(urdf), controller_urdf=str(REPO / "urdf" / "prosthesis.urdf")
        )
        spec = replace(spec, robot=robot)
    run = build(spec).run().run
    return _outcome(run.final.metrics, started, trials=len(run.trials))


def tasks(args, directory: str) -> list[tuple[str, str, tuple]]:
    """(row label, plant, (function, arguments)) of every run, longest first."""
    out = []
    for plant in PLANTS:
        for name in LEG_CONTROLLERS.names:
            label = LEG_CONTROLLERS.entry(name).label
            if name == PROPOSED:
                label = f"{label} (nominal experiment)"
            out.append((label, plant, (table3_row, name, plant, args.iterations, args.strides)))
        out.append(("OSL device, EKF, device gains", plant, (device_row, plant, args.iterations)))
        out.append(("OSL device, EKF, device gains, measured GRF", plant,
                    (device_row, plant, args.iterations, "measured")))  # fmt: skip
        out.append((f"error-driven walk, stride {args.walk_strides}", plant,
                    (walking_row, plant, args.walk_strides)))  # fmt: skip
        out.append(("all P +30 %, ILC + PD-SDRE + SMC", plant,
                    (perturbed_row, plant, args.iterations, args.strides, directory)))  # fmt: skip
    if args.only:
        out = [task for task in out if args.only in task[0]]
    return out


def _call(job: tuple) -> dict:
    function, *arguments = job
    return function(*arguments)


def markdown(labels: list[str], results: dict) -> str:
    """The side-by-side table."""
    lines = [
        "| row | plant | RMSE hip [m] | RMSE thigh [rad] | RMSE knee [rad] | max saturated | "
        "peak GRF [N] | wall [s] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for label in labels:
        pin, mj = results[(label, "pinocchio")], results[(label, "mujoco")]
        for plant, r in (("pinocchio", pin), ("mujoco", mj)):
            cells = [f"{x:.3g}" for x in r["rmse"]]
            if plant == "mujoco":
                for k in range(3):
                    ratio = r["rmse"][k] / pin["rmse"][k] if pin["rmse"][k] > 0 else float("inf")
                    mark = "**" if ratio > 2.0 or ratio < 0.5 else ""
                    cells[k] += f" ({mark}{ratio:.2g}×{mark})"
            lines.append(
                f"| {label if plant == 'pinocchio' else ''} | {plant} | " + " | ".join(cells)
                + f" | {100 * r['saturation']:.2f} % | {r['peak_grf']:.0f} | {r['wall']:.0f} |"
            )  # fmt: skip
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Run every row on both plants; print the table and the wall time."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--iterations", type=int, default=TABLE2_ITERATIONS,
                        help="trials of a learning law (default: %(default)s)")  # fmt: skip
    parser.add_argument("--strides", type=int, default=4,
                        help="strides of Table 3's gait (default: %(default)s)")  # fmt: skip
    parser.add_argument("--walk-strides", type=int, default=20,
                        help="strides of the learning walk (default: %(default)s)")  # fmt: skip
    parser.add_argument(
        "--jobs", type=int, default=2, help="worker processes (default: %(default)s)"
    )
    parser.add_argument("--out", default=None, help="write the rows as JSON to this file")
    parser.add_argument("--only", default=None, metavar="TEXT",
                        help="run only the rows whose label contains TEXT")  # fmt: skip
    args = parser.parse_args(argv)
    started = time.perf_counter()
    with tempfile.TemporaryDirectory() as directory:
        jobs = tasks(args, directory)
        with ProcessPoolExecutor(max_workers=args.jobs) as pool:
            outcomes = list(pool.map(_call, [job for _, _, job in jobs]))
    results = {(label, plant): r for (label, plant, _), r in zip(jobs, outcomes, strict=True)}
    labels = list(dict.fromkeys(label for label, _, _ in jobs))
    print(markdown(labels, results))
    wall = time.perf_counter() - started
    print(f"\nwall time {wall:.0f} s ({args.jobs} processes)")
    if args.out:
        rows = [{"row": k[0], "plant": k[1], **v} for k, v in results.items()]
        Path(args.out).write_text(json.dumps({"rows": rows, "wall": wall}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
