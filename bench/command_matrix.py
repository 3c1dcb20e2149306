"""Every leg command on every input: gait × device and estimator → completed or refused.

``python bench/command_matrix.py [--out docs/_data/command_matrix.md] [--jobs 2]`` runs each
command of the leg (:data:`COMMANDS`, small settings so the whole matrix takes minutes) on
each reference (:data:`REFERENCES`: the designed gait, the human gait, OpenSim's source CSV
as shipped, and the converted human stride as a user's CSV) and each device setting
(:data:`DEVICES`: the ideal device with the true state; the OSL-class device with the EKF,
the filtered difference and the SDRE filter, all with device-aware gains), each as a
subprocess per command and reference (the four device rows in it, one after the other)
with one BLAS thread. A cell is ``completed`` with the command's headline
number (knee RMSE of ILC + PD-SDRE + SMC's last trial, or what the command reports), or
``refused`` / ``stopped`` with the command's own one-line message; a traceback anywhere is
reported as ``TRACEBACK`` (none is expected). It prints one Markdown table and the machine,
BLAS threads and date.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]

#: Reference column → the options that give it.
REFERENCES = {
    "designed": ["--reference", "designed"],
    "human": ["--reference", "human"],
    "CSV (OpenSim source)": ["--reference", "robots/prosthesis/data/opensim_subject01_walk1.csv"],
    "CSV (human stride)": ["--reference", "robots/prosthesis/data/human_gait.csv", "--periodic"],
}

#: Device row → the options that give it.
DEVICES = {
    "ideal": ["--device", "ideal", "--estimator", "ideal", "--gains", "nominal"],
    "OSL + EKF": ["--device", "osl", "--estimator", "ekf", "--gains", "device"],
    "OSL + difference": ["--device", "osl", "--estimator", "difference", "--gains", "device"],
    "OSL + SDRE filter": ["--device", "osl", "--estimator", "sdre", "--gains", "device"],
}


def _knee(rmse) -> str:
    knee = rmse[2]
    return "knee RMSE n/a (no tick tracked)" if knee is None else f"knee RMSE {knee:.3g} rad"


def _run(out: Path, stdout: str) -> str:
    m = json.loads((out / "metrics.json").read_text())
    return f"{_knee(m['rmse'])} (trial {len(m['iterations'])})"


def _table3(out: Path, stdout: str) -> str:
    rows = json.loads((out / "table3.json").read_text())["rows"]
    cells = []
    for r in rows:
        knee = r["metrics"]["rmse3"]
        cells.append(f"{r['name']} " + ("diverged" if knee is None else f"knee {knee:.3g}"))
    return "; ".join(cells)


def _walking(out: Path, stdout: str) -> str:
    data = json.loads((out / "walking.json").read_text())
    cells = []
    for name, m in data["laws"].items():
        last = m["strides"][-1]
        cells.append(f"{name} stride {len(m['strides'])} knee {last['rmse'][2]:.3g}")
    cells += [f"{name} diverged" for name in data.get("stopped", {})]
    return "; ".join(cells)


def _robustness(out: Path, stdout: str) -> str:
    rows = json.loads((out / "robustness.json").read_text())["rows"]
    return "; ".join(f"{r['label']} knee {r['final']['rmse3']:.3g}" for r in rows[:2])


def _sweep(out: Path, stdout: str) -> str:
    rows = json.loads((out / "sweep.json").read_text())["rows"]
    done = [r for r in rows if not r["refused"]]
    worst = max(r["metrics"]["rmse3"] for r in done) if done else float("nan")
    return f"{len(done)}/{len(rows)} plants, worst knee {worst:.3g}"


def _faults(out: Path, stdout: str) -> str:
    outcomes = json.loads((out / "faults.json").read_text())["outcomes"]
    ran = [o for o in outcomes if not o["skipped"]]
    done = [o for o in ran if o["completed"]]
    return f"{len(done)}/{len(ran)} faults completed, fault-free knee {outcomes[0]['rmse'][2]:.3g}"


def _device_table(out: Path, stdout: str) -> str:
    rows = json.loads((out / "rows.json").read_text())
    done = [r for r in rows if r["completed"]]
    first = done[0]["rmse"][2] if done else float("nan")
    return f"{len(done)}/{len(rows)} rows completed, first row knee {first:.3g}"


def _realtime(out: Path, stdout: str) -> str:
    s = json.loads((out / "summary.json").read_text())
    trips = s["trips"]
    end = "no trip" if not trips or trips[0]["rule"] == "end" else f"trip {trips[0]['rule']}"
    return (
        f"{_knee(s['rmse'])}; {s['missed']} missed / {s['late']} late of {s['ticks']} ticks; " + end
    )


#: Command → (module, small settings, headline of its --out folder and stdout).
COMMANDS = {
    "run": ("robots.prosthesis.run", ["--iterations", "2", "--duration", "0.6", "--quiet"], _run),
    "table3": (
        "robots.prosthesis.table3",
        [
            "--iterations",
            "2",
            "--duration",
            "1.2",
            "--quiet",
            "--controllers",
            "ilc-pd-sdre-smc,computed-torque",
        ],
        _table3,
    ),
    "walking": (
        "robots.prosthesis.walking",
        ["--strides", "2", "--laws", "paper,computed-torque", "--quiet"],
        _walking,
    ),
    "robustness": (
        "robots.prosthesis.robustness",
        [
            "--duration",
            "1.2",
            "--iterations",
            "1",
            "--single-iterations",
            "1",
            "--parameters",
            "P1",
            "--serial",
            "--quiet",
        ],
        _robustness,
    ),
    "sweep": (
        "robots.prosthesis.sweep",
        ["--samples", "2", "--duration", "0.6", "--iterations", "1", "--serial", "--quiet"],
        _sweep,
    ),
    "fault_campaign": (
        "robots.prosthesis.fault_campaign",
        ["--duration", "0.3", "--iterations", "1"],
        _faults,
    ),
    "device_table": (
        "robots.prosthesis.device_table",
        ["--iterations", "1", "--fault-iterations", "1", "--workers", "1"],
        _device_table,
    ),
    "realtime": ("robots.prosthesis.realtime", ["--duration", "2"], _realtime),
}


#: (command, device row) → (the trip its cells are expected to show, why: a property of the
#: setting, not a fault of the command). Such a cell says "expected" and the table is
#: followed by the reason.
EXPECTED_TRIPS = {
    ("realtime", "ideal"): (
        "velocity_limit",
        "Table 2's gains have no margin for the real-time loop's one tick of delay (the "
        "command computed from the sample of tick k − 1 acts at tick k; a late tick holds "
        "it one more): on the virtual clock, every tick on time, the designed gait trips "
        "velocity_limit at 0.185 s; offline, `python -m robots.prosthesis.run --device ideal "
        "--gains nominal --iterations 1 --duration 1.2 --delay 1` tracks the knee to 0.044 rad "
        "RMSE against 9.2e-05 rad with `--delay 0`, and `--delay 3` diverges. The OSL rows' "
        "device-aware gains are designed for their delay.",
    ),
}


def device_options(command: str, device: str) -> list[str]:
    """The device row's options for ``command`` (the device table filters its rows by them)."""
    return list(DEVICES[device])


def cell_argv(command: str, reference: str, device: str, out: Path) -> list[str]:
    """The command's options in one cell."""
    small = COMMANDS[command][1]
    return [*small, *REFERENCES[reference], *device_options(command, device), "--out", str(out)]


def run_in_process(command: str, reference: str, device: str) -> dict:
    """One cell in this process: the command's ``main``, its output captured."""
    import contextlib
    import importlib
    import io
    import traceback

    module, _, headline = COMMANDS[command]
    if module == "robots.prosthesis.sweep":
        module = "robots.prosthesis.sweep.cli"
    main = importlib.import_module(module).main
    with tempfile.TemporaryDirectory(prefix="matrix-") as tmp:
        out = Path(tmp) / "out"
        stdout, stderr = io.StringIO(), io.StringIO()
        start = time.perf_counter()
        try:
            with contextlib.redirect_stdout(stdout), contextlib.redirect_stderr(stderr):
                status = main(cell_argv(command, reference, device, out))
        except SystemExit as exc:  # the parser's one-line error
            status = exc.code if isinstance(exc.code, int) else 2
        except Exception:  # a traceback is what the matrix reports
            last = traceback.format_exc().strip().splitlines()[-1]
            return {"outcome": "TRACEBACK", "text": last, "seconds": time.perf_counter() - start}
        seconds = time.perf_counter() - start
        err = stderr.getvalue()
        lines = [ln for ln in err.strip().splitlines() if ln.startswith(("error:", "python -m"))]
        if status == 2 or (status != 0 and not out.exists()):
            reason = lines[-1] if lines else (err.strip().splitlines() or ["(no message)"])[-1]
            return {"outcome": "refused", "text": reason, "seconds": seconds}
        text = headline(out, stdout.getvalue())
        outcome = "completed" if status == 0 else f"stopped (exit {status})"
        return {"outcome": outcome, "text": text, "seconds": seconds}


def run_batch(command: str, reference: str, timeout: float) -> dict[str, dict]:
    """Every device row of one command and reference, in one subprocess (one import)."""
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1"}
    env["MPLBACKEND"] = "Agg"
    env["PYTHONPATH"] = os.pathsep.join(filter(None, [str(REPO), env.get("PYTHONPATH")]))
    argv = [sys.executable, str(Path(__file__).resolve()), "--batch", command, reference]
    try:
        done = subprocess.run(
            argv, cwd=REPO, env=env, capture_output=True, text=True, timeout=timeout
        )
    except subprocess.TimeoutExpired:
        return {
            d: {"outcome": "timeout", "text": f"over {timeout:g} s", "seconds": 0} for d in DEVICES
        }
    if done.returncode != 0:
        last = (done.stderr.strip().splitlines() or ["(no output)"])[-1]
        return {d: {"outcome": "TRACEBACK", "text": last, "seconds": 0} for d in DEVICES}
    return json.loads(done.stdout.strip().splitlines()[-1])


def _expected(command: str, device: str, result: dict) -> bool:
    """Whether the cell shows the trip :data:`EXPECTED_TRIPS` expects of its row."""
    rule = EXPECTED_TRIPS.get((command, device), (None,))[0]
    return rule is not None and f"trip {rule}" in result["text"]


def _cell(result: dict, expected: bool = False) -> str:
    text = result["text"].replace("|", "/").removeprefix("error: ")
    outcome = result["outcome"]
    if outcome == "refused" and "diverged" in text:  # the run started, and stopped
        outcome = "stopped"
    if expected:
        text += " (expected: see below)"
    return f"**{outcome}**: {text}" if text else f"**{outcome}**"


def markdown(results: dict, commands, references, devices) -> str:
    """One table per command: devices down, references across."""
    parts = []
    for command in commands:
        head = ["device ↓ reference →", *references]
        lines = [
            f"**{command}** (`python -m {COMMANDS[command][0]} "
            + " ".join(COMMANDS[command][1])
            + " ...`)",
            "",
            "| " + " | ".join(head) + " |",
            "| --- |" + " --- |" * len(references),
        ]
        notes = []
        for device in devices:
            row = [results[command, reference, device] for reference in references]
            expected = [_expected(command, device, r) for r in row]
            cells = [_cell(r, e) for r, e in zip(row, expected, strict=True)]
            lines.append(f"| {device} | " + " | ".join(cells) + " |")
            if any(expected):
                notes.append(f"Expected ({device}): {EXPECTED_TRIPS[command, device][1]}")
        parts.append("\n".join(lines + (["", *notes] if notes else [])))
    return "\n\n".join(parts)


def machine_line(seconds: float) -> str:
    """The machine, BLAS threads, date and wall time of the matrix."""
    today = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
    return (
        f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python "
        f"{platform.python_version()}, 1 BLAS thread per command; {today}; "
        f"{seconds / 60:.1f} min wall time."
    )


def main(argv: list[str] | None = None) -> int:
    """Run the matrix, print (and with ``--out`` write) its tables."""
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--out", default=None, help="also write the Markdown here")
    p.add_argument("--jobs", type=int, default=2, help="cells run side by side (default: 2)")
    p.add_argument(
        "--timeout", type=float, default=3600.0, help="seconds per command and reference"
    )
    p.add_argument("--commands", default=",".join(COMMANDS), help="comma-separated commands")
    p.add_argument(
        "--cache",
        default=None,
        help="folder keeping each finished cell (a rerun reuses them; default: none)",
    )
    p.add_argument(
        "--render",
        action="store_true",
        help="run nothing: the tables of the cells in --cache (others: 'not run')",
    )
    p.add_argument("--batch", nargs=2, metavar=("COMMAND", "REFERENCE"), help=argparse.SUPPRESS)
    args = p.parse_args(argv)
    if args.batch is not None:  # the subprocess of one command and reference
        command, reference = args.batch
        rows = {d: run_in_process(command, reference, d) for d in DEVICES}
        print(json.dumps(rows))
        return 0
    commands = [c for c in args.commands.split(",") if c]
    batches = [(c, r) for r in REFERENCES for c in commands]
    start = time.perf_counter()

    def batch_result(batch) -> dict:
        path = None
        if args.render:
            path = Path(args.cache) / (
                "_".join(batch).replace("/", "_").replace(" ", "_") + ".json"
            )
            if path.exists():
                return json.loads(path.read_text())
            return {d: {"outcome": "not run", "text": "", "seconds": 0} for d in DEVICES}
        if args.cache is not None:
            path = Path(args.cache) / (
                "_".join(batch).replace("/", "_").replace(" ", "_") + ".json"
            )
            if path.exists():
                return json.loads(path.read_text())
        rows = run_batch(*batch, args.timeout)
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_text(json.dumps(rows))
        return rows

    results = {}
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        for batch, rows in zip(batches, pool.map(batch_result, batches), strict=True):
            for device, result in rows.items():
                results[(*batch, device)] = result
                print(f"{' / '.join((*batch, device))}: {result['outcome']} "
                      f"({result['seconds']:.0f} s)", file=sys.stderr, flush=True)  # fmt: skip
    text = markdown(results, commands, list(REFERENCES), list(DEVICES))
    text += "\n\n" + machine_line(time.perf_counter() - start)
    print(text)
    if args.out is not None:
        Path(args.out).write_text(text + "\n", encoding="utf-8")
        Path(args.out).with_suffix(".json").write_text(
            json.dumps({" / ".join(k): v for k, v in results.items()}, indent=1)
        )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
