"""CARE solver for the SDRE: accuracy, stability, warm start and fallbacks."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import scipy.linalg

from controllers.riccati import KRONECKER_MAX_STATES, CareSolution, care_residual, solve_care
from rbc.exceptions import NonFiniteError, ParameterError, RiccatiError, StateShapeError
from rbc.model import RobotModel
from tests.utils import leg

#: Table 2's SDRE weights.
Q_LEG = np.diag([1e13, 1e11, 1e11, 1e6, 1e5, 5e5])
R_LEG = 0.1 * np.eye(3)
FIXTURE = Path(__file__).parent / "fixtures" / "care_states.npz"
RESIDUAL_TOL = 1e-9
RTOL = 1e-9
FALLBACK_METHODS = ("scipy", "schur-scaled", "eigen-scaled", "sign-scaled")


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
        assert sol.method in FALLBACK_METHODS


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


def test_fixture_states_where_scipy_raised_recover(fixture_states: dict[str, np.ndarray]) -> None:
    """Where scipy raises, a fallback solves the state and ``recovered`` says so."""
    Q, R = fixture_states["Q"], fixture_states["R"]
    raised = fixture_states["scipy_raised"]
    for A, B in zip(fixture_states["A"][raised], fixture_states["B"][raised], strict=True):
        try:
            scipy.linalg.solve_continuous_are(A, B, Q, R)
        except (np.linalg.LinAlgError, ValueError):
            sol = solve_care(A, B, Q, R)
            assert sol.recovered
            assert sol.method in FALLBACK_METHODS[1:]
            assert_stabilising(A, B, Q, R, sol)
            # and a warm start near the solution needs no fallback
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
    assert sol.method in FALLBACK_METHODS
    assert_stabilising(A, B, Q_LEG, R_LEG, sol)
    assert relative_frobenius(sol.X, cold.X) <= RTOL


def test_fallback_chain_when_scipy_raises(
    robot: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Each scaled fallback alone solves the leg's CARE when the methods before it raise."""
    A, B = robot.sdc_pair(np.array([0.03, 1.5, 0.4]), np.array([0.2, -2.0, 6.0]))
    reference = solve_care(A, B, Q_LEG, R_LEG).X

    def raise_linalg(*args: object, **kwargs: object) -> None:
        raise np.linalg.LinAlgError("forced failure")

    monkeypatch.setattr(scipy.linalg, "solve_continuous_are", raise_linalg)
    sol = solve_care(A, B, Q_LEG, R_LEG)
    assert (sol.method, sol.recovered) == ("eigen-scaled", True)
    assert_stabilising(A, B, Q_LEG, R_LEG, sol)
    assert relative_frobenius(sol.X, reference) <= RTOL

    monkeypatch.setattr(np.linalg, "eig", raise_linalg)
    sol = solve_care(A, B, Q_LEG, R_LEG)
    assert (sol.method, sol.recovered) == ("sign-scaled", True)
    assert_stabilising(A, B, Q_LEG, R_LEG, sol)
    assert relative_frobenius(sol.X, reference) <= RTOL


def test_unstabilisable_system_raises_riccati_error() -> None:
    """With no stabilising solution every method fails and the error lists what was tried."""
    A = np.eye(2)  # unstable modes that B cannot reach
    B = np.array([[0.0], [0.0]])
    with pytest.raises(RiccatiError) as info:
        solve_care(A, B, np.eye(2), np.eye(1), X0=np.eye(2))
    for method in ("newton-kleinman", *FALLBACK_METHODS):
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
