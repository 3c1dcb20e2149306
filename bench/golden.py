"""Golden numbers: a short, wide fingerprint of the tree's results, to compare two trees.

``PYTHONPATH=TREE python bench/golden.py OUT.json`` runs (≈ 25 s) the nominal experiment
(2 trials × 0.6 s, sampled and continuous), every leg controller of the registry on the
nominal plant and with all P × 1.3, and the CLI's OSL-device runs with the difference, EKF
and SDRE estimators, and writes their final states, commands and metrics.
``python bench/golden.py --compare A.json B.json`` prints the largest relative difference
per key and the worst. The device + estimator keys (``cli-*``) are rounding-sensitive: a
change of 2e-15 in a Riccati solution moves them by ~1e-5; the others should agree to 1e-9
across a refactoring.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

ESTIMATORS = ("difference", "ekf", "sdre")


def compare(path_a: str, path_b: str) -> float:
    """Print the largest relative difference per key of two golden files; return the worst."""
    with open(path_a) as fa, open(path_b) as fb:
        a, b = json.load(fa), json.load(fb)
    worst = 0.0
    for key in sorted(set(a) | set(b)):
        if key not in a or key not in b:
            print("MISSING", key)
            worst = np.inf
            continue
        x, y = np.asarray(a[key], float), np.asarray(b[key], float)
        if x.shape != y.shape:
            print("SHAPE", key, x.shape, y.shape)
            worst = np.inf
            continue
        r = float(np.max(np.abs(x - y) / np.maximum(np.abs(x), 1e-300))) if x.size else 0.0
        worst = max(worst, r)
        print(f"{key:40s} {r:.2e}")
    print("WORST", f"{worst:.2e}")
    return worst


def flat(data, prefix: str = "") -> dict[str, list[float]]:
    """The numbers of a JSON document by dotted path (lists of numbers kept whole)."""
    values: dict[str, list[float]] = {}
    if isinstance(data, dict):
        for k, v in data.items():
            values.update(flat(v, f"{prefix}.{k}"))
    elif isinstance(data, list):
        try:
            values[prefix] = np.asarray(data, float).ravel().tolist()
        except (TypeError, ValueError):
            for i, v in enumerate(data):
                values.update(flat(v, f"{prefix}[{i}]"))
    elif isinstance(data, (int, float)) and not isinstance(data, bool):
        values[prefix] = [float(data)]
    return values


def golden() -> dict[str, list[float]]:
    """Run everything the module docstring lists; the numbers by key."""
    from robots.prosthesis.experiment import LEG_CONTROLLERS, nominal_experiment, run_controller
    from robots.prosthesis.reference import blended_reference

    ref = blended_reference(1)
    out: dict[str, list[float]] = {}
    for cp in (1e-3, None):
        run = nominal_experiment(ref, 0.6, 2, progress=False, control_period=cp)
        r = run.final.result
        last = np.concatenate([r.q[-1], r.u[-1], r.parts["feedback"][-1]])
        out[f"nominal-cp{cp}"] = [*map(float, last), *map(float, run.final.metrics.rmse)]
    p13 = {f"P{i}": 1.3 for i in range(1, 9)}
    for name in LEG_CONTROLLERS:
        for tag, perturbation in (("nom", None), ("p13", p13)):
            run = run_controller(name, ref, 0.6, 2, perturbation=perturbation)
            rmse, u = run.final.metrics.rmse, run.final.result.u[-1]
            out[f"{name}-{tag}"] = [*map(float, rmse), *map(float, u)]
    for est in ESTIMATORS:
        cmd = [sys.executable, "-m", "robots.prosthesis.run", "--iterations", "2",
               "--duration", "0.6", "--device", "osl", "--estimator", est, "--gains", "device",
               "--json", "--quiet"]  # fmt: skip
        proc = subprocess.run(cmd, capture_output=True, text=True)
        if proc.returncode:
            raise SystemExit(f"{' '.join(cmd)}: {proc.stderr[-500:]}")
        for key, v in flat(json.loads(proc.stdout)).items():
            if not any(w in key.lower() for w in ("time", "wall", "seconds")):
                out[f"cli-{est}{key}"] = v
    return out


def main() -> None:
    if len(sys.argv) == 4 and sys.argv[1] == "--compare":
        compare(sys.argv[2], sys.argv[3])
        return
    if len(sys.argv) != 2:
        raise SystemExit(__doc__.splitlines()[2])
    out = golden()
    with open(sys.argv[1], "w") as fh:
        json.dump(out, fh)
    print(len(out), "keys")


if __name__ == "__main__":
    main()
