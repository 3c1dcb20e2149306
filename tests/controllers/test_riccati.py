"""CARE solver for the SDRE: accuracy, stability, warm start, fallbacks and the CAREX set."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from controllers.riccati import (
    KRONECKER_MAX_STATES,
    CareSolution,
    CareSolver,
    care_residual,
    solve_care,
    solve_care_batch,
)
from rbc.exceptions import NonFiniteError, ParameterError, RiccatiError, StateShapeError
from rbc.model import RobotModel
from tests.utils import independent_residual, leg, load_carex

#: Table 2's SDRE weights.
Q_LEG = np.diag([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_LEG = 0.1 * np.eye(3)
FIXTURE = Path(__file__).resolve().parents[1] / "fixtures" / "care_states.npz"
RESIDUAL_TOL = 1e-9
RTOL = 1e-9
#: The direct methods in the order solve_care tries them.
DIRECT_METHODS = ("hamiltonian-schur", "schur-scaled", "scipy", "eigen-scaled", "sign-scaled")
#: Relative entry-wise perturbation of the CAREX warm starts.
CAREX_PERTURBATION = 1e-3


@pytest.fixture(scope="module")
def robot() -> RobotModel:
    return leg()


@pytest.fixture(scope="module")
def fixture_states() -> dict[str, np.ndarray]:
    with np.load(FIXTURE) as data:
        return {key: data[key] for key in data.files}


def typical_states(rng: np.random.Generator, count: int) -> np.ndarray:
    """Random leg states x = (q, q̇), shape (count, 6), in the gait ranges [m, rad, m/s, rad/s]."""
    low = np.array([-0.02, 1.1, 0.0, -0.5, -4.0, -8.0])
    high = np.array([0.06, 1.9, 1.2, 0.5, 4.0, 8.0])
    return rng.uniform(low, high, (count, 6))


def relative_frobenius(actual: np.ndarray, expected: np.ndarray) -> float:
    return float(np.linalg.norm(actual - expected) / np.linalg.norm(expected))


def closed_loop_abscissa(A: np.ndarray, B: np.ndarray, R: np.ndarray, X: np.ndarray) -> float:
    """Largest Re λ(A − B R⁻¹ Bᵀ X) [1/s], computed independently of the solver's certificate."""
    return float(np.max(np.linalg.eigvals(A - B @ np.linalg.solve(R, B.T @ X)).real))


def assert_stabilising(A: np.ndarray, B: np.ndarray, Q, R, sol: CareSolution) -> None:
    X = sol.X
    assert sol.residual <= RESIDUAL_TOL, f"{sol.method}: residual {sol.residual:.2e}"
    assert care_residual(A, B, Q, R, X) <= RESIDUAL_TOL
    np.testing.assert_array_equal(X, X.T)
    eig = np.linalg.eigvalsh(X)
    assert eig[0] >= -1e-12 * eig[-1], f"X not PSD: eigenvalues {eig}"
    assert closed_loop_abscissa(A, B, R, X) < 0.0


def test_random_leg_states_are_solved_to_tolerance(robot: RobotModel) -> None:
    """At random gait states X is symmetric PSD, the residual ≤ 1e-9 and the loop Hurwitz."""
    rng = np.random.default_rng(20240601)
    for x in typical_states(rng, 40):
        A, B = robot.sdc_pair(x[:3], x[3:])
        sol = solve_care(A, B, Q_LEG, R_LEG)
        assert_stabilising(A, B, Q_LEG, R_LEG, sol)
        assert sol.method in DIRECT_METHODS


def test_warm_start_agrees_with_cold_solve(robot: RobotModel) -> None:
    """Newton–Kleinman from the previous tick (0.2 ms back) matches a cold solve to 1e-9."""
    rng = np.random.default_rng(7)
    dt = 2e-4  # [s]
    for x in typical_states(rng, 5):
        q, v = x[:3], x[3:]
        X = solve_care(*robot.sdc_pair(q, v), Q_LEG, R_LEG).X
        accel = rng.normal(0.0, [5.0, 50.0, 100.0])  # [m/s², rad/s²]
        for _ in range(20):
            v = v + dt * accel
            q = q + dt * v
            A, B = robot.sdc_pair(q, v)
            warm = solve_care(A, B, Q_LEG, R_LEG, X)
            cold = solve_care(A, B, Q_LEG, R_LEG)
            assert warm.method == "newton-kleinman"
            assert not warm.recovered
            assert 1 <= warm.iterations <= 3
            assert_stabilising(A, B, Q_LEG, R_LEG, warm)
            assert relative_frobenius(warm.X, cold.X) <= RTOL
            X = warm.X


def test_fixture_states_never_fail(fixture_states: dict[str, np.ndarray]) -> None:
    """Every fixture state is solved, including those where scipy's solver raised."""
    Q, R = fixture_states["Q"], fixture_states["R"]
    raised = fixture_states["scipy_raised"]
    assert raised.any(), "the fixture should hold states where scipy raised"
    for A, B, scipy_raised in zip(fixture_states["A"], fixture_states["B"], raised, strict=True):
        sol = solve_care(A, B, Q, R)
        assert_stabilising(A, B, Q, R, sol)
        if scipy_raised:
            continue
        X_scipy = scipy.linalg.solve_continuous_are(A, B, Q, R)
        assert relative_frobenius(sol.X, X_scipy) <= RTOL


def test_fixture_states_where_scipy_raised_are_solved(
    fixture_states: dict[str, np.ndarray],
) -> None:
    """Where scipy raises, a direct method solves the state; a warm start needs no fallback."""
    Q, R = fixture_states["Q"], fixture_states["R"]
    raised = fixture_states["scipy_raised"]
    for A, B in zip(fixture_states["A"][raised], fixture_states["B"][raised], strict=True):
        try:
            scipy.linalg.solve_continuous_are(A, B, Q, R)
        except (np.linalg.LinAlgError, ValueError):
            sol = solve_care(A, B, Q, R)
            assert sol.method in DIRECT_METHODS
            assert_stabilising(A, B, Q, R, sol)
            warm = solve_care(A, B, Q, R, X0=1.001 * sol.X)
            assert warm.method == "newton-kleinman" and not warm.recovered
            assert relative_frobenius(warm.X, sol.X) <= RTOL


@pytest.mark.parametrize(
    ("X0", "why"),
    [
        ("negated", "anti-stabilising start"),
        ("zero", "A has zero eigenvalues: singular Lyapunov operator"),
        ("huge", "diverging start"),
    ],
)
def test_bad_warm_start_is_recovered(robot: RobotModel, X0: str, why: str) -> None:
    """A destabilising X0 makes Newton fail; a fallback solves and sets ``recovered``."""
    A, B = robot.sdc_pair(np.array([0.019, 1.13, 0.09]), np.array([0.09, 0.0, 1.6]))
    cold = solve_care(A, B, Q_LEG, R_LEG)
    start = {"negated": -cold.X, "zero": np.zeros((6, 6)), "huge": -1e6 * cold.X}[X0]
    sol = solve_care(A, B, Q_LEG, R_LEG, start)
    assert sol.recovered, why
    assert sol.method in DIRECT_METHODS
    assert_stabilising(A, B, Q_LEG, R_LEG, sol)
    assert relative_frobenius(sol.X, cold.X) <= RTOL


def test_fallback_chain_when_earlier_methods_raise(
    robot: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each later direct method alone solves the leg's CARE when the methods before it raise."""
    A, B = robot.sdc_pair(np.array([0.03, 1.5, 0.4]), np.array([0.2, -2.0, 6.0]))
    reference = solve_care(A, B, Q_LEG, R_LEG)
    assert (reference.method, reference.recovered) == ("hamiltonian-schur", False)

    def raise_linalg(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("forced failure")

    for patched, expected in (
        ((scipy.linalg, "schur"), "schur-scaled"),
        ((scipy.linalg, "solve_continuous_are"), "eigen-scaled"),
        ((np.linalg, "eig"), "sign-scaled"),
    ):
        monkeypatch.setattr(*patched, raise_linalg)
        sol = solve_care(A, B, Q_LEG, R_LEG)
        assert (sol.method, sol.recovered) == (expected, True)
        assert_stabilising(A, B, Q_LEG, R_LEG, sol)
        assert relative_frobenius(sol.X, reference.X) <= RTOL


def test_unstabilisable_system_raises_riccati_error() -> None:
    """With no stabilising solution every method fails and the error lists what was tried."""
    A = np.eye(2)  # unstable modes that B cannot reach
    B = np.array([[0.0], [0.0]])
    with pytest.raises(RiccatiError) as info:
        solve_care(A, B, np.eye(2), np.eye(1), X0=np.eye(2))
    for method in ("newton-kleinman", *DIRECT_METHODS):
        assert method in str(info.value)


@pytest.mark.parametrize(
    ("which", "bad"),
    [
        ("A", np.zeros((6, 5))),
        ("B", np.zeros((5, 3))),
        ("Q", np.eye(5)),
        ("R", np.eye(2)),
        ("X0", np.eye(7)),
    ],
)
def test_wrong_shape_raises_state_shape_error(robot: RobotModel, which: str, bad) -> None:
    """A matrix whose shape does not match A's raises StateShapeError naming it."""
    A, B = robot.sdc_pair(np.array([0.019, 1.13, 0.09]), np.zeros(3))
    args = {"A": A, "B": B, "Q": Q_LEG, "R": R_LEG, "X0": np.eye(6)}
    args[which] = bad
    with pytest.raises(StateShapeError, match=which):
        solve_care(args["A"], args["B"], args["Q"], args["R"], args["X0"])


def test_invalid_values_raise() -> None:
    """NaN inputs, an indefinite R and a non-positive tol raise before any solve."""
    A, B, Q, R = -np.eye(2), np.eye(2), np.eye(2), np.eye(2)
    with pytest.raises(NonFiniteError):
        solve_care(np.full((2, 2), np.nan), B, Q, R)
    with pytest.raises(ParameterError, match="positive definite"):
        solve_care(A, B, Q, -R)
    with pytest.raises(ParameterError, match="tol"):
        solve_care(A, B, Q, R, tol=0.0)


@pytest.mark.parametrize(("m", "k"), [(2, 1), (4, 2), (KRONECKER_MAX_STATES + 2, 3)])
def test_random_systems_match_scipy(m: int, k: int) -> None:
    """On random controllable systems, cold and warm solves match scipy's to 1e-9."""
    rng = np.random.default_rng(m * 100 + k)
    for _ in range(5):
        A = rng.normal(size=(m, m))
        B = rng.normal(size=(m, k))
        L = rng.normal(size=(m, m))
        Q = L @ L.T + 0.1 * np.eye(m)
        R = np.diag(rng.uniform(0.5, 2.0, k))
        X_scipy = scipy.linalg.solve_continuous_are(A, B, Q, R)
        cold = solve_care(A, B, Q, R)
        warm = solve_care(A, B, Q, R, X0=X_scipy * (1.0 + 1e-3))
        for sol in (cold, warm):
            assert_stabilising(A, B, Q, R, sol)
            assert relative_frobenius(sol.X, X_scipy) <= RTOL
        assert warm.method == "newton-kleinman"


def test_solution_rejects_non_square_X() -> None:
    """CareSolution checks the shape of X."""
    with pytest.raises(StateShapeError):
        CareSolution(np.zeros((2, 3)), "scipy", 0, 0.0, False)


# --------------------------------------------------------------------------- CAREX
def assert_carex_answer(k: int, A, B, Q, R, sol: CareSolution) -> None:
    """Symmetric, stabilising (eigenvalues computed here) and residual ≤ 1e-9 computed here."""
    X = sol.X
    np.testing.assert_array_equal(X, X.T)
    res = independent_residual(A, B, Q, R, X)
    assert res <= RESIDUAL_TOL, f"carex {k} ({sol.method}): residual {res:.2e}"
    assert closed_loop_abscissa(A, B, R, X) < 0.0, f"carex {k} ({sol.method}): not stabilising"


def perturbed(X: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """X with every entry scaled by 1 + 1e-3·u, u ~ U(−1, 1) symmetric."""
    u = rng.uniform(-1.0, 1.0, X.shape)
    return X * (1.0 + CAREX_PERTURBATION * 0.5 * (u + u.T))


def test_carex_fixture_matches_the_collection() -> None:
    """The shipped CAREX files have the collection's sizes (n states, m inputs) for 1–20."""
    sizes = {
        1: (2, 1),
        2: (2, 1),
        3: (4, 2),
        4: (8, 2),
        5: (9, 3),
        6: (30, 3),
        7: (2, 1),
        8: (2, 2),
        9: (2, 1),
        10: (2, 2),
        11: (2, 1),
        12: (3, 3),
        13: (4, 1),
        14: (4, 1),
        15: (39, 20),
        16: (64, 64),
        17: (21, 1),
        18: (100, 1),
        19: (60, 2),
        20: (421, 211),
    }
    for k, (n, m) in sizes.items():
        A, B, Q, R = load_carex(k)
        assert (A.shape, B.shape, Q.shape, R.shape) == ((n, n), (n, m), (n, n), (m, m)), k


@pytest.mark.parametrize("k", range(1, 20))
def test_carex_cold_and_warm_solves(k: int) -> None:
    """CAREX k cold, and warm from a 1e-3 perturbation: symmetric, stabilising, residual ≤ 1e-9."""
    A, B, Q, R = load_carex(k)
    cold = solve_care(A, B, Q, R)
    assert_carex_answer(k, A, B, Q, R, cold)
    warm = solve_care(A, B, Q, R, X0=perturbed(cold.X, np.random.default_rng(k)))
    assert_carex_answer(k, A, B, Q, R, warm)
    assert cold.residual <= 1e-10 and warm.residual <= 1e-10  # the solver's own tol


def test_badly_scaled_carex_cases_converge_by_the_relative_residual() -> None:
    """CAREX 12 and 17 (‖XSX‖ ≫ ‖Q‖) are accepted, not refused, with a residual ≤ 1e-10."""
    for k in (12, 17):
        A, B, Q, R = load_carex(k)
        sol = solve_care(A, B, Q, R)
        S = B @ np.linalg.solve(R, B.T)
        assert np.linalg.norm(sol.X @ S @ sol.X) > 1e3 * np.linalg.norm(Q)
        assert sol.residual <= 1e-10


def test_unreachable_tolerance_is_refused_with_the_rounding_floor() -> None:
    """A CARE whose residual cannot be evaluated to tol in double precision raises and says so."""
    A, B, Q, R = load_carex(12)
    with pytest.raises(RiccatiError, match="rounding error"):
        solve_care(A, B, Q, R, tol=1e-19)


def test_batch_agrees_with_serial_solves_member_by_member(robot: RobotModel) -> None:
    """solve_care_batch equals solve_care warm from the same starts to 1e-9, same acceptance."""
    rng = np.random.default_rng(11)
    q, v = typical_states(rng, 16)[:, :3], typical_states(rng, 16)[:, 3:]
    pairs = [robot.sdc_pair(qi, vi) for qi, vi in zip(q, v, strict=True)]
    A = np.array([a for a, _ in pairs])
    B = np.array([b for _, b in pairs])
    cold = [solve_care(a, b, Q_LEG, R_LEG).X for a, b in pairs]
    X0 = np.array([perturbed(X, rng) for X in cold])
    X0[3] = 40.0 * cold[3]  # far but stabilising: needs the line search
    batch = solve_care_batch(A, B, Q_LEG, R_LEG, X0)
    for i, (a, b) in enumerate(pairs):
        serial = solve_care(a, b, Q_LEG, R_LEG, X0[i])
        assert not batch.fallback[i] and serial.method == "newton-kleinman", i
        assert relative_frobenius(batch.X[i], serial.X) <= RTOL, i
        assert batch.residual[i] <= 1e-10
    np.testing.assert_array_equal(batch.X, batch.X.transpose(0, 2, 1))


def smooth_path(robot: RobotModel, count: int, dt: float = 1e-3) -> list[tuple]:
    """SDC pairs (A, B) along a smooth joint path sampled ``dt`` [s] apart (the loop's rate)."""
    t = dt * np.arange(count)
    q = np.column_stack([0.02 + 0.03 * np.sin(6 * t), 1.4 + 0.3 * np.sin(5 * t), 0.5 + 0.4 * t])
    v = np.column_stack([0.18 * np.cos(6 * t), 1.5 * np.cos(5 * t), 0.4 + 0 * t])
    return [robot.sdc_pair(qi, vi) for qi, vi in zip(q, v, strict=True)]


def test_carried_factors_make_the_first_step_a_chord_step_with_the_same_acceptance(
    robot: RobotModel,
) -> None:
    """newton_run with the previous tick's LU factors: same answers, mostly no factorisation."""
    solver = CareSolver(Q_LEG, R_LEG)
    pairs = smooth_path(robot, 60)
    history = [solve_care(*pair, Q_LEG, R_LEG).X for pair in pairs[:5]]
    factors, reused = None, 0
    for k, (A, B) in enumerate(pairs[5:]):
        h = history[::-1]  # newest first; quartic extrapolation
        start = 5.0 * (h[0] - h[3]) - 10.0 * (h[1] - h[2]) + h[4]
        run = solver.newton_run(A, B, start, factors)
        sol = run.solution
        assert sol is not None and sol.method == "newton-kleinman", k
        assert_stabilising(A, B, Q_LEG, R_LEG, sol)
        assert relative_frobenius(sol.X, solve_care(A, B, Q_LEG, R_LEG).X) <= RTOL, k
        if factors is not None and run.factors is factors:  # no new factorisation
            reused += 1
            assert sol.iterations <= 1, k  # the start or one chord step reached tol
        factors = run.factors
        history = [*history[1:], sol.X]
    assert factors is not None
    assert reused >= 0.8 * (len(pairs) - 6), reused


def test_noisy_warm_start_takes_one_factorisation_with_carried_factors(
    robot: RobotModel, monkeypatch
) -> None:
    """A start of relative residual 1e-5…1e-2 (the law on a filtered estimate): chord first.

    Along a path whose states jitter by 1e-4 (as an estimate does), the previous tick's
    solution starts each solve: with the previous tick's factors the run factorises once
    (a chord step, then one Newton step) where without them it factorises twice, and the
    answer is the stabilising solution either way.
    """
    import controllers.care.lyapunov as lyapunov

    calls = {"dgesv": 0}
    real = lyapunov.lapack

    class Counting:
        def __getattr__(self, name):
            return getattr(real, name)

        def dgesv(self, *args):
            calls["dgesv"] += 1
            return real.dgesv(*args)

    monkeypatch.setattr(lyapunov, "lapack", Counting())
    solver = CareSolver(Q_LEG, R_LEG)
    rng = np.random.default_rng(11)
    t = 1e-3 * np.arange(30)
    q = np.column_stack([0.02 + 0.03 * np.sin(6 * t), 1.4 + 0.3 * np.sin(5 * t), 0.5 + 0.4 * t])
    v = np.column_stack([0.18 * np.cos(6 * t), 1.5 * np.cos(5 * t), 0.4 + 0 * t])
    q, v = q + rng.normal(scale=1e-4, size=q.shape), v + rng.normal(scale=1e-2, size=v.shape)
    pairs = [robot.sdc_pair(qi, vi) for qi, vi in zip(q, v, strict=True)]
    X = solve_care(*pairs[0], Q_LEG, R_LEG).X
    factors = solver.newton_run(*pairs[0], X * (1 + 1e-6)).factors
    noisy = 0
    for k, (A, B) in enumerate(pairs[1:]):
        start_rel = care_residual(A, B, Q_LEG, R_LEG, X)
        per_run = {}
        for given in (factors, None):
            calls["dgesv"] = 0
            run = solver.newton_run(A, B, X, given)
            assert run.solution is not None, k
            assert_stabilising(A, B, Q_LEG, R_LEG, run.solution)
            assert relative_frobenius(run.solution.X, solve_care(A, B, Q_LEG, R_LEG).X) <= RTOL
            per_run[given is None] = (calls["dgesv"], run)
        if 1e-5 < start_rel <= 1e-2:
            noisy += 1
            assert per_run[False][0] == 1 and per_run[True][0] == 2, (k, per_run)
        factors, X = per_run[False][1].factors, per_run[False][1].solution.X
    assert noisy >= 20


def test_foreign_factors_never_give_a_wrong_answer(robot: RobotModel) -> None:
    """Factors of a far state only cost steps: the answer is still the stabilising solution."""
    solver = CareSolver(Q_LEG, R_LEG)
    rng = np.random.default_rng(5)
    far, near = typical_states(rng, 2)
    A_far, B_far = robot.sdc_pair(far[:3], far[3:])
    X_far = solve_care(A_far, B_far, Q_LEG, R_LEG).X
    foreign = solver.newton_run(A_far, B_far, perturbed(X_far, rng)).factors
    assert foreign is not None
    A, B = robot.sdc_pair(near[:3], near[3:])
    X = solve_care(A, B, Q_LEG, R_LEG).X
    start = X * (1.0 + 1e-9)  # within the chord threshold: the foreign chord step is taken
    run = solver.newton_run(A, B, start, foreign)
    assert run.solution is not None
    assert_stabilising(A, B, Q_LEG, R_LEG, run.solution)
    assert relative_frobenius(run.solution.X, X) <= RTOL


def test_care_solver_batch_is_solve_care_batch(robot: RobotModel) -> None:
    """CareSolver.solve_batch and solve_care_batch give the same numbers, bit for bit."""
    rng = np.random.default_rng(13)
    x = typical_states(rng, 4)
    pairs = [robot.sdc_pair(xi[:3], xi[3:]) for xi in x]
    A = np.array([a for a, _ in pairs])
    B = np.array([b for _, b in pairs])
    X0 = np.array([perturbed(solve_care(a, b, Q_LEG, R_LEG).X, rng) for a, b in pairs])
    one = CareSolver(Q_LEG, R_LEG, tol=1e-11).solve_batch(A, B, X0)
    two = solve_care_batch(A, B, Q_LEG, R_LEG, X0, tol=1e-11)
    for field in ("X", "iterations", "residual", "fallback"):
        np.testing.assert_array_equal(getattr(one, field), getattr(two, field))
    with pytest.raises(StateShapeError):
        CareSolver(Q_LEG, R_LEG).solve_batch(A[:, :5, :5], B, X0)
