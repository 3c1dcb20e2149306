"""The public robot descriptions through ``app.track --reference auto``: the docs' tables.

Run ``python bench/public_robots.py [--only NAME ...] [--package] [--markdown]``. Each robot
of ``tests/fixtures/urdf`` runs as ``python -m app.track --urdf FILE --reference auto
--json --quiet`` (plus the options of :data:`ROBOTS`) in a subprocess, BLAS pinned to one
thread; with ``--package``, every description of ``example-robot-data`` runs too, as
``--robot NAME --iterations 2`` (fixed to the world: a floating-base robot is simulated on a
stand, and its row says so). A row says either how it tracked (worst joint RMSE of the last
trial, largest fraction of time saturated, worst share of an effort limit in the reference)
or the one line it was refused with, and the wall time. A run that prints a traceback, more
than one line on stderr when refused, or runs longer than :data:`TIMEOUT`, is reported as
such.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

from repo_path import REPO

from rbc.exceptions import RbcError

FIXTURES = REPO / "tests" / "fixtures" / "urdf"

#: Tracking verdict: the worst joint's RMSE of the last trial must be below this [rad or m].
RMSE_TARGET = 0.01

#: A run longer than this is stopped and reported as a hang [s].
TIMEOUT = 900.0

#: Options of the ``example-robot-data`` rows (``--package``).
PACKAGE_OPTIONS = ["--iterations", "2"]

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
    ("solo12.urdf", [], "legs: on a stand"),
    ("quadrotor_base.urdf", [], "no moving joint"),
    ("g1_dual_arm_like.urdf", [], "G1 dual arm: no floating joint, arms from the root"),
    ("nao_hand_like.urdf", [], "NAO hand: mimic before its driver, ×0.999899"),
    ("mimic_order.urdf", [], "`a_follow` mimics `b_drive` ×2"),
    ("tiago_antenna_like.urdf", [], "TIAGo: 1 mg link, inertia ±3.5e-8, on the base"),
    ("bravo7_like.urdf", [], "Bravo 7: massless finger, effort 0"),
    ("bullet_limits.urdf", [], "lower > upper (Bullet: unlimited)"),
    ("bullet_limits.urdf", ["--joint-limits", "bullet"], "lower > upper (Bullet: unlimited)"),
)


def run_one(source: list[str], extra: list[str]) -> dict:
    """Run one robot (``source``: ``--urdf FILE`` or ``--robot NAME``); the row's fields."""
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    env.update(OMP_NUM_THREADS="1", OPENBLAS_NUM_THREADS="1", MKL_NUM_THREADS="1")
    command = [
        sys.executable,
        "-m",
        "app.track",
        *source,
        "--reference",
        "auto",
        "--json",
        "--quiet",
        *extra,
    ]
    start = time.perf_counter()
    try:
        done = subprocess.run(
            command, capture_output=True, text=True, env=env, cwd=REPO, timeout=TIMEOUT
        )
    except subprocess.TimeoutExpired:
        return {"wall": time.perf_counter() - start, "code": None, "verdict": "HANG", "detail": ""}
    wall = time.perf_counter() - start
    lines = [line for line in done.stderr.splitlines() if line.strip()]
    notices = [line for line in lines if line.startswith("notice: ")]
    err = [line for line in lines if not line.startswith("notice: ")]
    row = {"wall": wall, "code": done.returncode, "notices": notices}
    if "Traceback" in done.stderr:
        row["verdict"] = "TRACEBACK"
        row["detail"] = err[-1] if err else ""
    elif done.returncode != 0:
        row["verdict"] = "refused" if len(err) == 1 else f"refused ({len(err)} lines)"
        row["detail"] = err[-1].removeprefix("error: ") if err else ""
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


def shorten(text: str) -> str:
    """``text`` with the repository's and the package's folders left out."""
    text = text.replace(f"{REPO}/", "")
    try:
        from app.public_robots import robots_folder

        text = text.replace(f"{robots_folder()}/", "")
    except RbcError:
        pass
    return text


def _cells(row: dict) -> tuple[str, str]:
    """(result, worst RMSE) cells of a row."""
    stand = any("fixed to the world" in line for line in row.get("notices", []))
    where = " (on a stand)" if stand else ""
    if "rmse" in row:
        result = f"{row['verdict']}{where}, {100 * row['saturated']:.1f} % saturated"
        return result, f"{row['rmse']:.2e} ({row['worst']})"
    detail = shorten(row["detail"]).replace("<", "&lt;").replace(">", "&gt;").replace("|", "/")
    return f"{row['verdict']}{where}: {detail}", ""


def markdown(rows: list[tuple[str, str, list[str], dict]]) -> str:
    """The docs table: robot, joints, options, result (or the refusal), worst RMSE, wall."""
    lines = [
        "| robot | joints | options | result | worst RMSE, last trial | wall time |",
        "| --- | --- | --- | --- | ---: | ---: |",
    ]
    for label, note, extra, row in rows:
        options = " ".join(x if not x.endswith(".toml") else Path(x).name for x in extra)
        joints = f"{row['n']}" if "n" in row else ""
        joints = f"{joints}, {note}" if note and joints else note or joints
        result, rmse = _cells(row)
        lines.append(
            f"| `{label}` | {joints} | {options} | {result} | {rmse} | {row['wall']:.0f} s |"
        )
    return "\n".join(lines)


def summary(rows: list[tuple[str, str, list[str], dict]]) -> str:
    """Counts of the verdicts, tracebacks and hangs, and the total wall time."""
    verdicts = [row["verdict"] for *_, row in rows]
    tracks = verdicts.count("tracks")
    bad = sum(v in ("TRACEBACK", "HANG") or v.startswith("refused (") for v in verdicts)
    wall = sum(row["wall"] for *_, row in rows)
    return (
        f"{len(rows)} runs: {tracks} track, {verdicts.count('does NOT track')} do not, "
        f"{sum(v == 'refused' for v in verdicts)} refused in one line, {bad} tracebacks, hangs "
        f"or multi-line refusals; wall time {wall / 60:.1f} min"
    )


def plan(only: list[str] | None, package: bool) -> list[tuple[str, str, list[str], list[str]]]:
    """(label, note, source options, extra options) of each run, in table order."""
    runs = [(urdf, note, ["--urdf", str(FIXTURES / urdf)], extra) for urdf, extra, note in ROBOTS]
    if package:
        from app.public_robots import robot_names

        runs += [(name, "", ["--robot", name], PACKAGE_OPTIONS) for name in robot_names()]
    return [r for r in runs if not only or r[0] in only]


def main() -> int:
    """Run the table (or the robots named with --only) and print it."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--only",
        nargs="+",
        default=None,
        metavar="NAME",
        help="run only these fixtures (file names) or public robots (names)",
    )
    parser.add_argument(
        "--package", action="store_true", help="also every description of example-robot-data"
    )
    parser.add_argument("--markdown", action="store_true", help="print the docs table")
    args = parser.parse_args()
    rows = []
    for label, note, source, extra in plan(args.only, args.package):
        row = run_one(source, extra)
        rows.append((label, note, extra, row))
        print(json.dumps({"robot": label, **row}), file=sys.stderr, flush=True)
    if args.markdown:
        print(markdown(rows))
        print()
        print(summary(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
