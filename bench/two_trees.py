"""Two trees side by side: one worker process per tree, taking turns (A B A B …).

A benchmark that compares this tree with another (``--against TREE``) runs its own script
as a worker in each tree: ``python SCRIPT --worker TREE OPTIONS``, with that tree first on
``PYTHONPATH``, one BLAS thread and the tree as its working folder. The worker prints one
JSON line ``{"ready": true}`` when it is set up, then answers every ``run`` line on its
stdin with one JSON line, until its stdin closes. :func:`take_turns` asks each worker in
turn, so that both trees see the same load.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path


def ab_parser(doc: str, turns: str, default: int, what: str) -> argparse.ArgumentParser:
    """The parser every such benchmark starts from: ``--against``, the turns, ``--json``.

    Args:
        doc: The benchmark's module docstring (its first line is the description).
        turns: The option giving the turns per tree (``"pairs"``, ``"turns"``).
        default: Its default.
        what: What a turn is, for the help (``"runs"``, ``"replays"``).

    ``--worker TREE`` (hidden) makes the script a worker of that tree.
    """
    parser = argparse.ArgumentParser(description=doc.splitlines()[0])
    parser.add_argument(
        "--against", metavar="TREE", help="the other tree (B), e.g. a checkout of main"
    )
    parser.add_argument(
        f"--{turns}", type=int, default=default, help=f"{what} per tree (default: {default})"
    )
    parser.add_argument("--json", action="store_true", help="print the numbers as JSON")
    parser.add_argument("--worker", metavar="TREE", help=argparse.SUPPRESS)
    return parser


def against_problems(tree: str | None) -> list[str]:
    """What is wrong with ``--against TREE`` (nothing given, or not a tree of this project)."""
    if not tree:
        return ["--against TREE is required (the tree to compare this one with)"]
    if not Path(tree, "realtime", "sim_device.py").is_file():
        return [f"--against {tree}: not a tree of this project"]
    return []


#: One BLAS / OpenMP thread in every worker.
ONE_THREAD = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}


def start_worker(script: str | Path, tree: str, options: list[str]) -> subprocess.Popen:
    """Start ``script`` as the worker of ``tree`` with its own ``options`` (module docstring)."""
    env = {**os.environ, "PYTHONPATH": tree, **ONE_THREAD}
    argv = [sys.executable, str(Path(script).resolve()), "--worker", tree, *options]
    return subprocess.Popen(
        argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, env=env, cwd=tree
    )


def ask(process: subprocess.Popen, line: str | None) -> dict:
    """Send ``line`` (None: nothing, read the greeting) and return the worker's JSON answer.

    Raises:
        RuntimeError: The worker ended without answering.
    """
    if line is not None:
        process.stdin.write(line + "\n")
        process.stdin.flush()
    answer = process.stdout.readline()
    if not answer:
        raise RuntimeError(f"the worker for {process.args[3]} ended (exit {process.wait()})")
    return json.loads(answer)


def take_turns(
    script: str | Path, trees: dict[str, str], options: list[str], turns: int, timeout: float = 60.0
) -> dict[str, list[dict]]:
    """One worker per tree, ``turns`` runs each, A B A B …; {tree name: [answers]}.

    Args:
        script: The benchmark script the workers run.
        trees: {name: root folder}, e.g. {"A": this tree, "B": the other}.
        options: The worker's options after ``--worker TREE``.
        turns: Runs per tree.
        timeout: How long each worker may take to end once its stdin closes [s].
    """
    workers = {name: start_worker(script, tree, options) for name, tree in trees.items()}
    try:
        for process in workers.values():
            ask(process, None)  # ready
        runs: dict[str, list[dict]] = {name: [] for name in trees}
        for _ in range(turns):
            for name, process in workers.items():
                runs[name].append(ask(process, "run"))
    finally:
        for process in workers.values():
            process.stdin.close()
            process.wait(timeout=timeout)
    return runs


def report_head(out: dict, title: str) -> list[str]:
    """A side-by-side report's first lines: the title with the load average, then A and B.

    ``out`` has ``"trees"`` [A, B] and ``"load_average"`` [before, after] (``os.getloadavg``).
    """
    (before, *_), (after, *_) = out["load_average"]
    a, b = out["trees"]
    return [f"{title}; load average {before:.2f} -> {after:.2f}", f"A = {a}", f"B = {b}"]


def percentile_sections(
    out: dict, names: dict[str, str], width: int, runs: str, ratio: bool = False
) -> list[str]:
    """The two sections of a side-by-side p50 / p99 table, one line per part.

    Args:
        out: ``{"A"/"B": {part: [p50, p99]}, "A_least"/"B_least": the same of the per-tick
            least}`` [µs].
        names: {part: its label}, in the table's order.
        width: Width of the label column.
        runs: What one turn is called ("runs", "replays").
        ratio: Also print B / A of the p50.
    """
    lines = []
    for key, title in (
        ("", f"median over the {runs} of each one's p50 / p99"),
        ("_least", f"per tick the least of the {runs} (preemption mostly filtered out)"),
    ):
        lines.append(f"  {title}:")
        for part, label in names.items():
            (a50, a99), (b50, b99) = out["A" + key][part], out["B" + key][part]
            line = f"{label:{width}s} {a50:8.1f} {a99:8.1f} {b50:8.1f} {b99:8.1f}"
            lines.append(line + (f" {b50 / a50:8.2f}" if ratio else ""))
    return lines
