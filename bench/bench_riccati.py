"""Time CARE solvers for the leg's SDRE along a gait-like trajectory sampled every 0.2 ms.

Run ``python bench/bench_riccati.py`` for the timing table, or
``python bench/bench_riccati.py --make-fixture`` to regenerate
``tests/fixtures/care_states.npz`` (states where scipy's CARE solver raises).
"""

from __future__ import annotations

import argparse
import sys
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import scipy.linalg

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:
    sys.path.insert(0, str(REPO))

from controllers.riccati import CareSolver, care_residual, solve_care  # noqa: E402
from rbc.model import RobotModel  # noqa: E402

#: Table 2's SDRE weights.
Q_LEG = np.diag([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_LEG = 0.1 * np.eye(3)
DT = 2e-4  # control tick [s]
FIXTURE = REPO / "tests" / "fixtures" / "care_states.npz"


def gait_trajectory(count: int = 500, t0: float = 0.55, dt: float = DT) -> np.ndarray:
    """Gait-like states x = (q, q̇), shape (count, 6), from sinusoids (stride 1.1 s).

    q1 ∈ [−0.02, 0.06] m, q2 ∈ [1.1, 1.9] rad, q3 ∈ [0, 1.2] rad; q̇ is the exact derivative.
    ``t0`` [s] puts the window in the swing phase, where the knee moves fastest.
    """
    w = 2.0 * np.pi / 1.1  # stride frequency [rad/s]
    t = t0 + dt * np.arange(count)
    q1 = 0.02 + 0.04 * np.sin(w * t)
    q2 = 1.5 + 0.3 * np.sin(w * t + 0.4) + 0.05 * np.sin(2 * w * t)
    q3 = 0.6 + 0.45 * np.sin(w * t - 1.0) + 0.12 * np.sin(3 * w * t)
    v1 = 0.04 * w * np.cos(w * t)
    v2 = 0.3 * w * np.cos(w * t + 0.4) + 0.1 * w * np.cos(2 * w * t)
    v3 = 0.45 * w * np.cos(w * t - 1.0) + 0.36 * w * np.cos(3 * w * t)
    return np.column_stack([q1, q2, q3, v1, v2, v3])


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


def _time_calls(
    solve: Callable[[int], np.ndarray | None], count: int
) -> tuple[np.ndarray, list[np.ndarray | None]]:
    """Per-call wall time [µs] of ``solve(i)`` for i in range(count), and the results."""
    times = np.empty(count)
    out: list[np.ndarray | None] = []
    for i in range(count):
        start = time.perf_counter()
        X = solve(i)
        times[i] = (time.perf_counter() - start) * 1e6
        out.append(X)
    return times, out


def run_benchmark(count: int = 500, repeats: int = 3) -> None:
    robot = RobotModel.from_urdf(str(REPO / "urdf" / "prosthesis.urdf"))
    states = gait_trajectory(count)
    pairs = [robot.sdc_pair(x[:3], x[3:]) for x in states]
    refs = [reference_care(A, B, Q_LEG, R_LEG) for A, B in pairs]

    def scipy_solve(i: int) -> np.ndarray | None:
        A, B = pairs[i]
        try:
            return scipy.linalg.solve_continuous_are(A, B, Q_LEG, R_LEG, balanced=True)
        except (np.linalg.LinAlgError, ValueError):
            return None

    def ours_cold(i: int) -> np.ndarray:
        A, B = pairs[i]
        return solve_care(A, B, Q_LEG, R_LEG).X

    warm_meta: list[tuple[str, int, bool]] = []
    warm_prev: list[np.ndarray] = [refs[0]]
    warm_last: list[tuple[str, int, bool]] = []

    def ours_warm(i: int) -> np.ndarray:
        A, B = pairs[i]
        prev = warm_prev[0]
        sol = solve_care(A, B, Q_LEG, R_LEG, prev)
        warm_prev[0] = sol.X
        warm_meta.append((sol.method, sol.iterations, sol.recovered))
        return sol.X

    solver = CareSolver(Q_LEG, R_LEG)
    history: list[np.ndarray] = []

    def ours_extrapolated(i: int) -> np.ndarray:
        """What RiccatiGain does: Newton from the quadratic extrapolation of 3 solutions."""
        A, B = pairs[i]
        if len(history) < 3:
            start = warm_prev[0]
        else:
            start = 3.0 * (history[0] - history[1]) + history[2]
        sol = solver.newton(A, B, start)
        if sol is None:  # never on this trajectory; the full chain otherwise
            sol = solver.solve(A, B, warm_prev[0])
        warm_prev[0] = sol.X
        history.insert(0, sol.X)
        del history[3:]
        extrap_meta.append(sol.iterations)
        return sol.X

    extrap_meta: list[int] = []
    extrap_last: list[int] = []
    solvers: dict[str, Callable[[int], np.ndarray | None]] = {
        "scipy": scipy_solve,
        "ours-warm": ours_warm,
        "ours-extrap": ours_extrapolated,
        "ours-cold": ours_cold,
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

    results: dict[str, tuple[np.ndarray, list[np.ndarray | None]]] = {}
    for name, solve in solvers.items():
        runs = []
        for _ in range(max(repeats, 1)):
            warm_prev[0] = solve_care(*pairs[0], Q_LEG, R_LEG).X  # tick −1: one cold solve
            warm_meta.clear()
            history.clear()
            extrap_meta.clear()
            runs.append(_time_calls(solve, count))
        results[name] = (np.min([times for times, _ in runs], axis=0), runs[-1][1])
        if name == "ours-warm":
            warm_last = list(warm_meta)
        if name == "ours-extrap":
            extrap_last = list(extrap_meta)

    print(f"CARE along a gait-like trajectory: {count} states, {DT * 1e3:.1f} ms apart")
    print("Q = diag(1e13, 1e11, 1e11, 1e6, 1e5, 5e5), R = 0.1 I; reference = scaled scipy + 2 NK")
    scipy_med = float(np.median(results["scipy"][0]))
    print(
        f"{'solver':16s} {'median µs':>10s} {'p90 µs':>8s} {'scipy/this':>10s} "
        f"{'max rel err':>12s} {'max resid':>10s} {'failures':>8s}"
    )
    for name, (times, out) in results.items():
        errs, resids, fails = [], [], 0
        for (A, B), X, ref in zip(pairs, out, refs, strict=True):
            if X is None:
                fails += 1
                continue
            errs.append(np.linalg.norm(X - ref) / np.linalg.norm(ref))
            resids.append(care_residual(A, B, Q_LEG, R_LEG, X))
        med = float(np.median(times))
        print(
            f"{name:16s} {med:10.1f} {np.percentile(times, 90):8.1f} {scipy_med / med:10.1f} "
            f"{max(errs, default=np.nan):12.2e} {max(resids, default=np.nan):10.2e} {fails:8d}"
        )
    methods = {m for m, _, _ in warm_last}
    values, counts = np.unique([it for _, it, _ in warm_last], return_counts=True)
    iters = {int(i): int(c) for i, c in zip(values, counts, strict=True)}
    print(
        f"ours-warm: methods {sorted(methods)}, Newton iterations "
        f"(iterations: ticks) {iters}, "
        f"recovered {sum(r for _, _, r in warm_last)}"
    )
    values, counts = np.unique(extrap_last, return_counts=True)
    print(
        "ours-extrap (CareSolver, RiccatiGain's quadratic warm start): Newton iterations "
        f"{ {int(i): int(c) for i, c in zip(values, counts, strict=True)} }"
    )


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
    parser.add_argument("--count", type=int, default=500, help="trajectory length [ticks]")
    args = parser.parse_args()
    if args.make_fixture:
        make_fixture()
    else:
        run_benchmark(args.count)


if __name__ == "__main__":
    main()
