"""The SDRE filter's compiled Riccati solve: scipy's solution, at a fraction of its time."""

from __future__ import annotations

import time

import numpy as np
import pytest
from scipy.linalg import solve_discrete_are

from estimators import SdreFilter
from estimators.riccati import MAX_ITERATIONS, TOLERANCE, solve_dare_into
from rbc.contact import PlaneContact
from rbc.device import OSL
from rbc.model import RobotModel
from robots.prosthesis.parameters import X_INITIAL
from tests.utils import LEG_URDF


@pytest.fixture(scope="module")
def sdre() -> SdreFilter:
    leg = RobotModel.from_urdf(LEG_URDF)
    return SdreFilter(leg, OSL, PlaneContact(leg, "foot", -0.905, 37000.0, 0.2))


def _random_problem(rng, m: int, p: int):
    """A stabilizable, detectable DARE: (A, G = B Bᵀ, Q, B)."""
    A = rng.normal(size=(m, m)) / np.sqrt(m) * 1.2  # some eigenvalues outside the unit disc
    B = rng.normal(size=(m, p))
    C = rng.normal(size=(m, m))
    return A, B @ B.T, C @ C.T / m, B


@pytest.mark.parametrize("seed", range(5))
def test_doubling_solves_the_dare_as_scipy_does(seed):
    """Random problems with unstable A: the doubling's X equals scipy's to 1e-10 relative."""
    rng = np.random.default_rng(seed)
    A, G, Q, B = _random_problem(rng, 9, 3)
    X = np.empty((9, 9))
    steps = solve_dare_into(X, A, G, Q, TOLERANCE, MAX_ITERATIONS)
    ref = solve_discrete_are(A, B, Q, np.eye(3))
    assert 0 < steps <= 30
    np.testing.assert_allclose(X, ref, rtol=0, atol=1e-10 * np.abs(ref).max())
    np.testing.assert_array_equal(X, X.T)


def test_doubling_reports_an_unsolvable_problem():
    """An unstable mode no input reaches has no stabilizing solution: −1, not a number."""
    A = np.diag([1.5, 0.5])
    G = np.diag([0.0, 1.0])  # the unstable state is not actuated
    X = np.empty((2, 2))
    assert solve_dare_into(X, A, G, np.eye(2), TOLERANCE, MAX_ITERATIONS) == -1


def _scipy_prior(f: SdreFilter) -> np.ndarray:
    """The filter's a-priori P by scipy's solver on the same scaled problem."""
    from estimators.model import process_noise

    n, T = f.n, f.T
    A, M_inv = f.sdc_matrix()
    Phi = np.eye(3 * n) + A * T
    Q = process_noise(M_inv, T, f.white, f.bias, f.uncertainty.bias_time)
    sq = np.sqrt(f.R_q)
    D = np.concatenate([sq, sq / T, f.bias])
    H = np.zeros((n, 3 * n))
    H[np.arange(n), np.arange(n)] = D[:n] / sq
    P = solve_discrete_are((Phi * (D[None, :] / D[:, None])).T, H.T, Q / np.outer(D, D), np.eye(n))
    P = P * np.outer(D, D)
    return 0.5 * (P + P.T)


@pytest.mark.parametrize("speed", [0.0, 1.0, -3.0])
def test_sdre_filter_prior_is_scipys_solution_and_fast(sdre, speed):
    """At states along the gait the filter's P is scipy's to 1e-10, without a fallback.

    And the solve is cheap enough for a 1 kHz tick: the median of 20 below 400 µs (scipy's
    own solver takes about 1 ms here; the doubling about 50 µs on a quiet core).
    """
    q0 = X_INITIAL[:3]
    sdre.reset(0.0, q0, np.full(3, speed))
    P = sdre.solve()
    ref = _scipy_prior(sdre)
    D = np.sqrt(np.diag(ref))
    np.testing.assert_allclose(P / np.outer(D, D), ref / np.outer(D, D), rtol=0, atol=1e-10)
    assert sdre.fallbacks == 0
    times = []
    for _ in range(20):
        start = time.perf_counter()
        sdre.solve()
        times.append(time.perf_counter() - start)
    assert np.median(times) < 400e-6, np.median(times)


def test_scipy_solver_gives_the_same_prior_and_a_bad_name_is_refused(sdre):
    """``solver="scipy"``: the same P to rounding; an unknown solver lists the choices."""
    from rbc.exceptions import ChoiceError

    other = SdreFilter(sdre.robot, sdre.device, sdre.dynamics.contact, solver="scipy")
    for f in (sdre, other):
        f.reset(0.0, X_INITIAL[:3], X_INITIAL[3:])
    P, ref = sdre.solve(), other.solve()
    D = np.sqrt(np.diag(ref))
    np.testing.assert_allclose(P / np.outer(D, D), ref / np.outer(D, D), rtol=0, atol=1e-10)
    with pytest.raises(ChoiceError, match="doubling"):
        SdreFilter(sdre.robot, sdre.device, solver="schur")
