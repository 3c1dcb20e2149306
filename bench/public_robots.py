"""The public robot descriptions through ``app.track --reference auto``: the docs' tables.

Run ``python bench/public_robots.py [--only NAME ...] [--package] [--markdown] [--jobs N]``.
Each robot of ``tests/fixtures/urdf`` runs as ``python -m app.track --urdf FILE --reference auto
--json --quiet`` (plus the options of :data:`ROBOTS`) in a subprocess, BLAS pinned to one
thread; with ``--package``, every description of ``example-robot-data`` runs too, as
``--robot NAME --iterations 2`` (fixed to the world: a floating-base robot is simulated on a
stand, and its row says so). A row says either how it tracked (worst joint RMSE of the last
trial, largest fraction of time saturated, worst share of an effort limit in the reference)
or the one line it was refused with, and the wall time. A run that prints a traceback, more
than one line on stderr when refused, or runs longer than :data:`TIMEOUT`, is reported as
such.

Each row is kept as a JSON file in the ``--cache`` folder (default ``bench/out/public_robots``),
named by the run's options and the description file's content, with the fingerprint of the
project's code (:func:`code_fingerprint`) it ran with; a rerun runs only the rows that are
missing, ``--jobs N`` of them at once (each a process; the longest cached ones first).
``--stale`` also runs the rows that ran with other code, ``--rerun NAME ...`` the rows
named, ``--fresh`` every row; the summary says how many rows ran with code other than this.
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

from repo_path import REPO

from rbc.exceptions import RbcError

FIXTURES = REPO / "tests" / "fixtures" / "urdf"

#: Default folder of the per-row JSON files.
CACHE = REPO / "bench" / "out" / "public_robots"

#: The packages whose Python files make up :func:`code_fingerprint`.
CODE = ("app", "rbc", "controllers", "estimators", "realtime", "robots", "urdf")

#: Tracking verdict: the worst joint's RMSE of the last trial must be below this [rad or m].
RMSE_TARGET = 0.01

#: A run longer than this is stopped and reported as a hang [s].
TIMEOUT = 900.0

#: Options of the ``example-robot-data`` rows (``--package``).
PACKAGE_OPTIONS = ["--iterations", "2"]

#: Notes of ``example-robot-data`` rows: what is true of the file behind a refusal or a stop.
PACKAGE_NOTES = {
    "icub": "head a point mass on a 3-axis neck",
    "human": "rule's ω unstable at 1 kHz near a shoulder gimbal",
}

#: Further ``example-robot-data`` rows, after the plain ones: (name, options, note) with
#: the option that fixes what :data:`PACKAGE_NOTES` says.
PACKAGE_FIXES = (
    ("icub", ["--armature", "1e-4"], "rotor inertia"),
    ("human", ["--tuning", str(FIXTURES / "human.toml")], "ω = 100 rad/s"),
)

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


def code_fingerprint() -> str:
    """SHA-256 (16 hex digits) of the project's Python files that a run imports."""
    digest = hashlib.sha256()
    for package in CODE:
        for path in sorted((REPO / package).rglob("*.py")):
            digest.update(str(path.relative_to(REPO)).encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:16]


def _description(source: list[str]) -> Path:
    """The description file of a run's ``--urdf FILE`` or ``--robot NAME``."""
    if source[0] == "--urdf":
        return Path(source[1])
    from app.public_robots import public_robot

    return public_robot(source[1]).urdf


def cache_path(cache: Path, label: str, source: list[str], extra: list[str]) -> Path:
    """The JSON file of a row: its label and a hash of its options and description file."""
    options = [source[0], shorten(source[1]), *map(shorten, extra)]
    digest = hashlib.sha256(json.dumps(options).encode())
    digest.update(_description(source).read_bytes())
    for option in extra:
        if option.endswith(".toml"):
            digest.update(Path(option).read_bytes())
    return cache / f"{label.removesuffix('.urdf')}-{digest.hexdigest()[:12]}.json"


def cached_rows(
    runs: list[tuple[str, str, list[str], list[str]]],
    cache: Path,
    jobs: int,
    rerun: str | list[str] = (),
) -> tuple[list[tuple[str, str, list[str], dict]], int]:
    """Each run's row, from ``cache`` or run (``jobs`` at once); and how many were run.

    Args:
        runs: :func:`plan`'s runs.
        cache: Folder of the rows' JSON files (created).
        jobs: Rows run at once, ≥ 1.
        rerun: Labels of the rows to run even when cached, ``"stale"`` for those that ran
            with other code (:func:`code_fingerprint`), or ``"all"``.

    Each row has a ``"code"`` field: the fingerprint of the code it ran with.
    """
    cache.mkdir(parents=True, exist_ok=True)
    code = code_fingerprint()
    paths = [cache_path(cache, label, source, extra) for label, _, source, extra in runs]
    rows: list[dict | None] = [None] * len(runs)
    before = [0.0] * len(runs)  # the cached wall time: the longest rows start first
    for i, path in enumerate(paths):
        if not path.is_file():
            continue
        entry = json.loads(path.read_text())
        before[i] = entry["row"]["wall"]
        if rerun == "all" or runs[i][0] in rerun:
            continue
        if rerun != "stale" or entry["code"] == code:
            rows[i] = {**entry["row"], "code": entry["code"]}
    todo = sorted((i for i, row in enumerate(rows) if row is None), key=lambda i: -before[i])

    def one(i: int) -> None:
        label, _, source, extra = runs[i]
        row = run_one(source, extra)
        entry = {"robot": label, "code": code, "row": row, "load": os.getloadavg()[0]}
        paths[i].write_text(json.dumps(entry, indent=1) + "\n")
        rows[i] = {**row, "code": code}
        print(json.dumps({"robot": label, **row}), file=sys.stderr, flush=True)

    with ThreadPoolExecutor(max_workers=max(1, jobs)) as pool:
        list(pool.map(one, todo))
    table = [(r[0], r[1], r[3], row) for r, row in zip(runs, rows, strict=True)]
    return table, len(todo)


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


#: Refusals that say a description is not valid by the format or has no effort limits (or
#: nothing to move): left out of :func:`package_share`'s count.
NOT_COUNTED = ("malformed URDF", "effort limit 0", "no moving joint", "so it cannot move")


def package_share(rows: list[tuple[str, str, list[str], dict]]) -> tuple[int, int]:
    """(track, counted) over the plain example-robot-data rows (no option but theirs).

    A row counts unless it was refused for a reason of :data:`NOT_COUNTED`: a file that is
    malformed, has an effort limit of 0, no moving joint or a joint whose limits lock it.
    """
    plain = [row for label, _, extra, row in rows if extra == PACKAGE_OPTIONS]
    counted = [
        row
        for row in plain
        if row["verdict"] != "refused" or not any(k in row["detail"] for k in NOT_COUNTED)
    ]
    return sum(row["verdict"] == "tracks" for row in counted), len(counted)


def summary(rows: list[tuple[str, str, list[str], dict]]) -> str:
    """Counts of the verdicts, tracebacks and hangs, and the sum of the rows' wall times."""
    verdicts = [row["verdict"] for *_, row in rows]
    tracks = verdicts.count("tracks")
    bad = sum(v in ("TRACEBACK", "HANG") or v.startswith("refused (") for v in verdicts)
    wall = sum(row["wall"] for *_, row in rows)
    text = (
        f"{len(rows)} runs: {tracks} track, {verdicts.count('does NOT track')} do not, "
        f"{sum(v == 'refused' for v in verdicts)} refused in one line, {bad} tracebacks, hangs "
        f"or multi-line refusals; the rows' wall times add up to {wall / 60:.1f} min"
    )
    track, counted = package_share(rows)
    if counted:
        text += (
            f". example-robot-data: {track} of the {counted} descriptions valid by the format "
            f"with effort limits track with the defaults ({100 * track / counted:.0f} %)"
        )
    return text


def plan(only: list[str] | None, package: bool) -> list[tuple[str, str, list[str], list[str]]]:
    """(label, note, source options, extra options) of each run, in table order."""
    runs = [(urdf, note, ["--urdf", str(FIXTURES / urdf)], extra) for urdf, extra, note in ROBOTS]
    if package:
        from app.public_robots import robot_names

        names = robot_names()
        runs += [
            (name, PACKAGE_NOTES.get(name, ""), ["--robot", name], PACKAGE_OPTIONS)
            for name in names
        ]
        runs += [
            (name, note, ["--robot", name], [*PACKAGE_OPTIONS, *extra])
            for name, extra, note in PACKAGE_FIXES
            if name in names
        ]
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
    parser.add_argument(
        "--jobs", type=int, default=1, metavar="N", help="rows run at once (default 1)"
    )
    parser.add_argument(
        "--cache",
        type=Path,
        default=CACHE,
        metavar="DIR",
        help=f"folder of the per-row JSON files (default {CACHE.relative_to(REPO)})",
    )
    again = parser.add_mutually_exclusive_group()
    again.add_argument("--fresh", action="store_true", help="run every row, cached or not")
    again.add_argument(
        "--stale", action="store_true", help="also run the rows cached with other code"
    )
    again.add_argument(
        "--rerun", nargs="+", default=(), metavar="NAME", help="run these rows, cached or not"
    )
    args = parser.parse_args()
    if args.jobs < 1:
        parser.error(f"--jobs must be >= 1, not {args.jobs}")
    start, load = time.perf_counter(), os.getloadavg()[0]
    rerun = "all" if args.fresh else "stale" if args.stale else args.rerun
    rows, ran = cached_rows(plan(args.only, args.package), args.cache, args.jobs, rerun)
    other = sum(row["code"] != code_fingerprint() for *_, row in rows)
    elapsed = time.perf_counter() - start
    if args.markdown:
        fixtures = [r for r in rows if r[0].endswith(".urdf")]
        package = [r for r in rows if not r[0].endswith(".urdf")]
        for title, part in (("The fixtures:", fixtures), ("example-robot-data:", package)):
            if part:
                print(f"{title}\n\n{markdown(part)}\n")
        print(summary(rows))
        print(
            f"This command: {elapsed / 60:.1f} min with --jobs {args.jobs}, {ran} rows run, "
            f"{len(rows) - ran} from the cache ({other} of them ran with other code); load "
            f"average {load:.1f} at the start, {os.getloadavg()[0]:.1f} at the end, "
            f"{os.cpu_count()} cores."
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
