"""Time the CARE solver against scipy: along the leg's gait at the loop's rate, and on CAREX.

Run ``python bench/bench_riccati.py`` for the gait table: the states of one default nominal
trial (ILC + PD-SDRE + SMC, Table 2, the blended reference, 1 kHz), so consecutive states
are 1 ms apart as the controller sees them. Every solver replays the states in order (warm
starts see the real tick-to-tick change), interleaved and repeated, side by side in one
process with BLAS pinned to one thread (set below, before numpy loads). Errors are against
an independent reference (scipy on the diagonally scaled problem, two Newton steps with
scipy's Bartels–Stewart Lyapunov solver).

``--carex`` prints the CAREX table instead (cases 1–20 of Abels & Benner's collection, from
``tests/fixtures/carex``): scipy, ``solve_care`` cold and warm from a 1e-3 perturbation,
with the residual computed here. ``--make-fixture`` regenerates
``tests/fixtures/care_states.npz`` (states where scipy's CARE solver raises).
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"  # one BLAS thread for every solver (before numpy loads)

import argparse  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Callable  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402
import scipy.linalg  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from controllers.riccati import care_residual, solve_care  # noqa: E402
from controllers.sdre import RiccatiGain, inverse_spd  # noqa: E402
from rbc.exceptions import RiccatiError  # noqa: E402
from rbc.model import RobotModel, sdc_from_terms  # noqa: E402
from tests.utils import independent_residual, load_carex  # noqa: E402

#: Table 2's SDRE weights.
Q_LEG = np.diag([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_LEG = 0.1 * np.eye(3)
FIXTURE = REPO / "tests" / "fixtures" / "care_states.npz"
#: Relative perturbation of the warm starts in the CAREX table.
CAREX_PERTURBATION = 1e-3


def gait_states(duration: float | None) -> tuple[np.ndarray, np.ndarray, float]:
    """(q, q̇) of one default nominal trial, shapes (N, 3), and the tick [s]."""
    from robots.prosthesis.experiment import CONTROL_PERIOD, nominal_experiment
    from robots.prosthesis.reference import blended_reference

    reference = blended_reference()
    length = reference.duration if duration is None else duration
    run = nominal_experiment(reference, length, 1, progress=False).final.result
    return run.q, run.v, CONTROL_PERIOD


def reference_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Reference X independent of controllers.riccati's Newton code.

    scipy's solver on the problem scaled by T = diag(Q)^(-1/2) (Q_s = I), then two
    Newton–Kleinman steps with scipy's Bartels–Stewart Lyapunov solver.
    """
    t = 1.0 / np.sqrt(np.diag(Q))
    X_s = scipy.linalg.solve_continuous_are(
        A * t[None, :] / t[:, None], B / t[:, None], Q * t[:, None] * t[None, :], R
    )
    X = X_s / t[:, None] / t[None, :]
    X = 0.5 * (X + X.T)
    for _ in range(2):
        K = np.linalg.solve(R, B.T @ X)
        a_cl = A - B @ K
        X = scipy.linalg.solve_continuous_lyapunov(a_cl.T, -(Q + K.T @ R @ K))
        X = 0.5 * (X + X.T)
    return X


def closed_loop_abscissa(A, B, R, X) -> float:
    """Largest Re λ(A − BR⁻¹BᵀX) [1/s]."""
    return float(np.max(np.linalg.eigvals(A - B @ np.linalg.solve(R, B.T @ X)).real))


def _time_calls(
    solve: Callable[[int], np.ndarray | None], count: int
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """Per-call wall time [µs] of ``solve(i)`` for i in range(count), in order, and results."""
    times = np.empty(count)
    out: list[np.ndarray | None] = []
    for i in range(count):
        start = time.perf_counter()
        X = solve(i)
        times[i] = (time.perf_counter() - start) * 1e6
        out.append(X)
    return times, out


def _print_gait_table(best, outputs, pairs, refs, dt: float, repeats: int) -> None:
    """The gait table's lines: time, speed-up, error against the reference, failures."""
    count = len(pairs)
    scipy_raised = [i for i, X in enumerate(outputs["scipy"]) if X is None]

    print(
        f"CARE along the gait: {count} states of a default nominal trial, {dt * 1e3:g} ms "
        f"apart; one BLAS thread; best of {repeats} interleaved replays"
    )
    print("Q = diag(1e13, 1e11, 1e11, 1e6, 1e5, 5e5), R = 0.1 I; reference = scaled scipy + 2 NK")
    print(f"scipy raised at {len(scipy_raised)} of {count} states")
    scipy_med = float(np.median(best["scipy"]))
    print(
        f"{'solver':22s} {'median µs':>10s} {'p90 µs':>8s} {'scipy/this':>10s} "
        f"{'max rel err':>12s} {'max resid':>10s} {'failures':>8s}"
    )
    for name, times in best.items():
        errs, resids, fails = [], [], 0
        for (A, B), X, ref in zip(pairs, outputs[name], refs, strict=True):
            if X is None:
                fails += 1
                continue
            errs.append(np.linalg.norm(X - ref) / np.linalg.norm(ref))
            resids.append(care_residual(A, B, Q_LEG, R_LEG, X))
        med = float(np.median(times))
        print(
            f"{name:22s} {med:10.1f} {np.percentile(times, 90):8.1f} {scipy_med / med:10.1f} "
            f"{max(errs, default=np.nan):12.2e} {max(resids, default=np.nan):10.2e} {fails:8d}"
        )


def run_gait(duration: float | None, repeats: int) -> None:
    """The gait table: every solver on the same states, interleaved, best of ``repeats``."""
    robot = RobotModel.from_urdf(str(REPO / "urdf" / "prosthesis.urdf"))
    q, v, dt = gait_states(duration)
    terms = [robot.terms(qi, vi) for qi, vi in zip(q, v, strict=True)]
    pairs = [sdc_from_terms(tm.M, tm.C) for tm in terms]
    M_inv = [inverse_spd(tm.M) for tm in terms]
    count = len(pairs)
    refs = [reference_care(A, B, Q_LEG, R_LEG) for A, B in pairs]
    first = solve_care(*pairs[0], Q_LEG, R_LEG).X  # tick 0 is a cold solve for everyone

    def scipy_solve(i: int) -> np.ndarray | None:
        A, B = pairs[i]
        try:
            return scipy.linalg.solve_continuous_are(A, B, Q_LEG, R_LEG)
        except (np.linalg.LinAlgError, ValueError):
            return None

    prev = [first]

    def ours_warm(i: int) -> np.ndarray | None:
        A, B = pairs[i]
        try:
            X = solve_care(A, B, Q_LEG, R_LEG, prev[0]).X
        except RiccatiError:
            return None
        prev[0] = X
        return X

    gain = RiccatiGain(3, np.diag(Q_LEG), np.diag(R_LEG))

    def ours_gain(i: int) -> np.ndarray:
        return gain.solve(M_inv[i], terms[i].C)

    def ours_cold(i: int) -> np.ndarray | None:
        A, B = pairs[i]
        try:
            return solve_care(A, B, Q_LEG, R_LEG).X
        except RiccatiError:
            return None

    solvers: dict[str, Callable[[int], np.ndarray | None]] = {
        "scipy": scipy_solve,
        "solve_care(X0=prev)": ours_warm,
        "RiccatiGain": ours_gain,
        "solve_care cold": ours_cold,
    }
    try:
        import control  # type: ignore[import-not-found]

        def control_care(i: int) -> np.ndarray | None:
            A, B = pairs[i]
            try:
                return np.asarray(control.care(A, B, Q_LEG, R_LEG)[0])
            except Exception:  # python-control raises its own types
                return None

        solvers["python-control"] = control_care
    except ImportError:
        pass

    best: dict[str, np.ndarray] = {}
    outputs: dict[str, list[np.ndarray | None]] = {}
    for _ in range(max(repeats, 1)):  # interleaved, so load changes hit every solver
        for name, solve in solvers.items():
            prev[0] = first
            gain.reset()
            times, out = _time_calls(solve, count)
            if name not in best or np.median(times) < np.median(best[name]):
                best[name] = times
            outputs[name] = out
    _print_gait_table(best, outputs, pairs, refs, dt, repeats)
    gain.reset()
    for i in range(count):
        gain.solve(M_inv[i], terms[i].C)
    warm = max(gain.solves - 1, 1)
    print(
        f"RiccatiGain: {gain.newton_steps / warm:.2f} Newton or chord steps per warm solve, "
        f"a new LU factorisation at {gain.factorisations / warm:.1%} of them, "
        f"{gain.recoveries} recoveries"
    )


def perturbed(X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """X with every entry scaled by 1 + 1e-3·u, u ~ U(−1, 1), symmetric."""
    u = rng.uniform(-1.0, 1.0, X.shape)
    return X * (1.0 + CAREX_PERTURBATION * 0.5 * (u + u.T))


def _timed(fn: Callable[[], np.ndarray], budget: float = 0.3) -> tuple[float, object]:
    """Median wall time [ms] of fn() over repeats filling about ``budget`` s, and its result."""
    times, result = [], None
    total = 0.0
    while not times or (total < budget and len(times) < 25):
        start = time.perf_counter()
        try:
            result = fn()
        except (RiccatiError, np.linalg.LinAlgError, ValueError) as exc:
            result = exc
        times.append(time.perf_counter() - start)
        total += times[-1]
    return float(np.median(times)) * 1e3, result


def run_carex(cases: list[int]) -> None:
    """The CAREX table: scipy, cold and warm solve_care, residuals computed here."""
    rng = np.random.default_rng(2024)
    print("CAREX (Abels & Benner), default parameters; one BLAS thread; residual")
    print("‖AᵀX + XA − XSX + Q‖_F / max(‖Q‖_F, ‖AᵀX + XA‖_F, ‖XSX‖_F) computed here")
    print(
        f"{'k':>3s} {'n':>4s} | {'scipy ms':>9s} {'resid':>8s} | {'cold ms':>9s} {'resid':>8s} "
        f"{'method':>14s} | {'warm ms':>9s} {'resid':>8s} {'method':>16s} | stable"
    )
    refusals: list[str] = []
    for k in cases:
        A, B, Q, R = load_carex(k)
        t_scipy, X_scipy = _timed(
            lambda A=A, B=B, Q=Q, R=R: scipy.linalg.solve_continuous_are(A, B, Q, R)
        )
        t_cold, cold = _timed(lambda A=A, B=B, Q=Q, R=R: solve_care(A, B, Q, R))
        row = f"{k:3d} {A.shape[0]:4d} | {t_scipy:9.2f} "
        row += f"{_describe(A, B, Q, R, X_scipy)[0]:>8s} | {t_cold:9.2f} "
        stable = []
        if isinstance(cold, Exception):
            row += f"{'refused':>8s} {'(reason below)':>14s} |"
            print(row)
            refusals.append(f"carex {k}: {cold}")
            continue
        res_cold, ok_cold = _describe(A, B, Q, R, cold.X)
        stable.append(ok_cold)
        row += f"{res_cold:>8s} {cold.method:>14s} | "
        X0 = perturbed(cold.X, rng)
        t_warm, warm = _timed(lambda A=A, B=B, Q=Q, R=R, X0=X0: solve_care(A, B, Q, R, X0))
        if isinstance(warm, Exception):
            row += f"{t_warm:9.2f} {'raised':>8s} {str(warm)[:80]}"
        else:
            res_warm, ok_warm = _describe(A, B, Q, R, warm.X)
            stable.append(ok_warm)
            method = warm.method + (" (fb)" if warm.recovered else "")
            row += f"{t_warm:9.2f} {res_warm:>8s} {method:>16s} | {all(stable)}"
        print(row)
    for line in refusals:
        print(line)


def _describe(A, B, Q, R, X) -> tuple[str, bool]:
    """Residual as text and whether X is symmetric and stabilising."""
    if isinstance(X, Exception):
        return "raised", False
    X = np.asarray(X)
    ok = bool(np.array_equal(X, X.T) and closed_loop_abscissa(A, B, R, X) < 0.0)
    return f"{independent_residual(A, B, Q, R, X):.1e}", ok


def make_fixture(
    seed: int = 7,
    trajectories: int = 60,
    steps: int = 400,
    max_raising: int = 40,
    hardest: int = 10,
) -> None:
    """Search smooth trajectories for states where scipy's CARE solver raises; save them."""
    robot = RobotModel.from_urdf(str(REPO / "urdf" / "prosthesis.urdf"))
    rng = np.random.default_rng(seed)
    centre = np.array([0.02, 1.5, 0.6])
    amp_q = np.array([0.06, 0.5, 0.8])  # reaches beyond the typical ranges
    raising: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    others: list[tuple[float, np.ndarray, np.ndarray, np.ndarray]] = []
    for _ in range(trajectories):
        w = rng.uniform(3.0, 12.0, 3)  # [rad/s]
        phase = rng.uniform(0.0, 2 * np.pi, 3)
        amp = amp_q * rng.uniform(0.3, 1.0, 3)
        t = rng.uniform(0.0, 2.0) + 5e-3 * np.arange(steps)  # 5 ms apart: wider coverage
        q = centre + amp * np.sin(np.outer(t, w) + phase)
        v = amp * w * np.cos(np.outer(t, w) + phase)
        for qi, vi in zip(q, v, strict=True):
            A, B = robot.sdc_pair(qi, vi)
            try:
                X = scipy.linalg.solve_continuous_are(A, B, Q_LEG, R_LEG, balanced=True)
            except (np.linalg.LinAlgError, ValueError):
                raising.append((np.concatenate([qi, vi]), A, B))
                continue
            others.append((care_residual(A, B, Q_LEG, R_LEG, X), np.concatenate([qi, vi]), A, B))
        if len(raising) >= max_raising:
            break
    raising = raising[:max_raising]
    others.sort(key=lambda item: -item[0])
    chosen = [(x, A, B, True) for x, A, B in raising]
    chosen += [(x, A, B, False) for _, x, A, B in others[:hardest]]
    FIXTURE.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(
        FIXTURE,
        A=np.array([c[1] for c in chosen]),
        B=np.array([c[2] for c in chosen]),
        Q=Q_LEG,
        R=R_LEG,
        scipy_raised=np.array([c[3] for c in chosen]),
        x=np.array([c[0] for c in chosen]),
    )
    searched = len(raising) + len(others)
    print(
        f"searched {searched} states: scipy raised at {len(raising)}; saved "
        f"{len(chosen)} ({len(raising)} raising + {len(chosen) - len(raising)} hardest, "
        f"max scipy residual {others[0][0]:.2e}) to {FIXTURE}"
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--make-fixture", action="store_true", help="regenerate the test fixture")
    parser.add_argument(
        "--carex", nargs="*", type=int, metavar="K", help="CAREX table for cases K (default 1-20)"
    )
    parser.add_argument(
        "--duration",
        type=float,
        default=None,
        help="trial length [s] (default: the reference's, 4.8 s)",
    )
    parser.add_argument("--repeats", type=int, default=3, help="replays per solver")
    args = parser.parse_args()
    if args.make_fixture:
        make_fixture()
    elif args.carex is not None:
        run_carex(args.carex or list(range(1, 21)))
    else:
        run_gait(args.duration, args.repeats)


if __name__ == "__main__":
    main()
