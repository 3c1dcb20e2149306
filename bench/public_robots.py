"""The public robot descriptions through ``app.track --reference auto``: the README table.

Run ``python bench/public_robots.py [--only NAME ...] [--markdown]``. Each robot of
``tests/fixtures/urdf`` runs as ``python -m app.track --urdf FILE --reference auto
--json --quiet`` (plus the options of :data:`ROBOTS`) in a subprocess, BLAS pinned to one
thread. A row says either how it tracked (worst joint RMSE of the last trial, largest
fraction of time saturated, worst share of an effort limit in the reference) or the one
line it was refused with, and the wall time. A run that prints a traceback, or more than
one line on stderr when refused, is reported as such.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
FIXTURES = REPO / "tests" / "fixtures" / "urdf"

#: Tracking verdict: the worst joint's RMSE of the last trial must be below this [rad or m].
RMSE_TARGET = 0.01

#: (file, extra options, note) per row, in table order.
ROBOTS = (
    ("ur3.urdf", [], "6 R"),
    ("ur5.urdf", [], "6 R"),
    ("ur10.urdf", [], "6 R"),
    ("panda.urdf", [], "7 R + finger, 1 mimic"),
    ("kinova_j2s6s200.urdf", [], "3 continuous + 3 R"),
    ("pr2_right_arm.urdf", [], "2 continuous + 6 R, 5 mimic"),
    ("talos_left_arm.urdf", [], "7 R, `<joint>` in `<gazebo>`"),
    ("baxter.urdf", [], "15 R + 2 P, 2 mimic"),
    ("xarm7.urdf", [], "7 R, damping"),
    ("so101.urdf", [], "6 R, light"),
    ("finger_edu.urdf", [], "3 R"),
    ("twodofs.urdf", [], "2 R"),
    (
        "double_pendulum_continuous.urdf",
        ["--tuning", str(FIXTURES / "double_pendulum_continuous.toml")],
        "2 continuous, effort 0 in URDF",
    ),
    ("allegro_right_hand.urdf", ["--iterations", "2"], "16 R, stiff (2 trials)"),
    ("romeo_left_arm.urdf", [], "massless hand"),
    (
        "romeo_left_arm.urdf",
        ["--armature", "1e-4", "--tuning", str(FIXTURES / "romeo_left_arm.toml")],
        "massless hand, armature",
    ),
    ("solo12.urdf", [], "floating base"),
    ("quadrotor_base.urdf", [], "no moving joint"),
)


def run_one(urdf: str, extra: list[str]) -> dict:
    """Run one robot; returns the row's fields."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    command = [
        sys.executable,
        "-m",
        "app.track",
        "--urdf",
        str(FIXTURES / urdf),
        "--reference",
        "auto",
        "--json",
        "--quiet",
        *extra,
    ]
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=REPO)
    wall = time.perf_counter() - start
    err = [line for line in done.stderr.splitlines() if line.strip()]
    row = {"urdf": urdf, "wall": wall, "code": done.returncode}
    if "Traceback" in done.stderr:
        row["verdict"] = "TRACEBACK"
        row["detail"] = err[-1] if err else ""
    elif done.returncode != 0:
        row["verdict"] = "refused" if len(err) == 1 else f"refused ({len(err)} lines)"
        row["detail"] = err[-1].removeprefix("error: ").replace(f"{REPO}/", "") if err else ""
    else:
        metrics = json.loads(done.stdout)
        rmse = max(metrics["rmse"])
        saturated = max(metrics["saturation_fraction"])
        feasibility = metrics["feasibility"]
        row.update(
            rmse=rmse,
            worst=metrics["joint_names"][metrics["rmse"].index(rmse)],
            saturated=saturated,
            used=feasibility["worst_percent_of_limit"],
            used_joint=feasibility["worst_joint"],
            n=len(metrics["joint_names"]),
        )
        ok = rmse < RMSE_TARGET and saturated == 0.0
        row["verdict"] = "tracks" if ok else "does NOT track"
    return row


def markdown(rows: list[tuple[str, list[str], str, dict]]) -> str:
    """The README table."""
    lines = [
        "| robot | joints | options | result | max RMSE, last trial | saturated | reference "
        "effort (worst joint) | wall time |",
        "| --- | --- | --- | --- | ---: | ---: | --- | ---: |",
    ]
    for urdf, extra, note, row in rows:
        options = " ".join(x if not x.endswith(".toml") else Path(x).name for x in extra)
        if "rmse" in row:
            lines.append(
                f"| `{urdf}` | {note} | {options} | {row['verdict']} | {row['rmse']:.2e} "
                f"({row['worst']}) | {100 * row['saturated']:.1f} % | {row['used']:.0f} % "
                f"({row['used_joint']}) | {row['wall']:.0f} s |"
            )
        else:
            detail = row["detail"].replace("<", "&lt;").replace(">", "&gt;")
            lines.append(
                f"| `{urdf}` | {note} | {options} | {row['verdict']}: {detail} | | | "
                f"| {row['wall']:.1f} s |"
            )
    return "\n".join(lines)


def main() -> int:
    """Run the table (or the robots named with --only) and print it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="FILE",
        help="run only these fixtures (file names)",
    )
    parser.add_argument("--markdown", action="store_true", help="print the README table")
    args = parser.parse_args()
    rows = []
    for urdf, extra, note in ROBOTS:
        if args.only and urdf not in args.only:
            continue
        row = run_one(urdf, extra)
        rows.append((urdf, extra, note, row))
        print(json.dumps(row), file=sys.stderr, flush=True)
    if args.markdown:
        print(markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
