"""The direct (cold) CARE methods, each a start for the Newton polish.

All on the problem scaled by T = diag(Q)^(-1/2): the ordered real Schur form of the
Hamiltonian after a symplectic balancing, scipy's QZ method scaled and unscaled, the
Hamiltonian's eigenvectors and its matrix sign function, tried in the order of
:data:`DIRECT_METHODS` (see :mod:`controllers.riccati`).
"""

from __future__ import annotations

import warnings

import numpy as np
import scipy.linalg

from controllers.care.weights import symmetrised


def scaled_problem(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, t: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Problem in coordinates x = T z, T = diag(t): A_s = T⁻¹AT, B_s = T⁻¹B, Q_s = TQT."""
    return A * t[None, :] / t[:, None], B / t[:, None], Q * t[:, None] * t[None, :]


def unscale(X_s: np.ndarray, t: np.ndarray) -> np.ndarray:
    """X = T⁻¹ X_s T⁻¹, symmetrised."""
    return symmetrised(X_s / t[:, None] / t[None, :])


def scipy_care(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Scipy's balanced QZ solve, its conditioning warnings silenced, (m, m).

    Every candidate is judged by its residual in the Newton polish, which says why a
    method failed; scipy's RuntimeWarning would only add lines to a one-line error.
    """
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)
        return scipy.linalg.solve_continuous_are(A, B, Q, R, balanced=True)


# Each start takes (A, B, Q, R, S, t): the problem, S = B R⁻¹ Bᵀ and the scaling t, and
# returns a symmetric candidate X (m, m) or raises LinAlgError / ValueError.
def start_scipy(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """Scipy's ``solve_continuous_are`` (balanced QZ) on the unscaled problem, (m, m)."""
    return symmetrised(scipy_care(A, B, Q, R))


def start_schur_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """Scipy's ``solve_continuous_are`` (balanced QZ) on the scaled problem, unscaled, (m, m)."""
    As, Bs, Qs = scaled_problem(A, B, Q, t)
    return unscale(scipy_care(As, Bs, Qs, R), t)


def hamiltonian(A: np.ndarray, S: np.ndarray, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Hamiltonian [[A_s, −S_s], [−Q_s, −A_sᵀ]] of the scaled problem, shape (2m, 2m)."""
    As = A * t[None, :] / t[:, None]
    Ss = S / t[:, None] / t[None, :]
    Qs = Q * t[:, None] * t[None, :]
    return np.block([[As, -Ss], [-Qs, -As.T]])


def balanced_scaling(A: np.ndarray, S: np.ndarray, Q: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The scaling t refined by a symplectic balancing of the scaled Hamiltonian, shape (m,).

    LAPACK's balancing (``scipy.linalg.matrix_balance``, no permutation) of |H| without its
    diagonal gives D = diag(d₁, d₂); the Hamiltonian structure allows only
    diag(T', T'⁻¹) (a change of state coordinates), so T' = (d₁ / d₂)^(1/2) rounded to
    powers of 2.
    """
    m = A.shape[0]
    H = np.abs(hamiltonian(A, S, Q, t))
    np.fill_diagonal(H, 0.0)
    _, (sca, _) = scipy.linalg.matrix_balance(H, permute=False, separate=True)
    log = np.log2(sca)
    return t * np.exp2(np.round(0.5 * (log[:m] - log[m:])))


def start_hamiltonian_schur(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """U₂ U₁⁻¹ of the stable ordered real Schur vectors of the balanced scaled Hamiltonian."""
    m = A.shape[0]
    tb = balanced_scaling(A, S, Q, t)
    _, Z, sdim = scipy.linalg.schur(hamiltonian(A, S, Q, tb), output="real", sort="lhp")
    if sdim != m:
        raise np.linalg.LinAlgError(f"Hamiltonian has {sdim} eigenvalues with Re < 0, expected {m}")
    X_s = np.linalg.solve(Z[:m, :m].T, Z[m:, :m].T).T  # U2 U1⁻¹ of the stable Schur vectors
    return unscale(X_s, tb)


def start_eigen_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """U₂ U₁⁻¹ of the stable eigenvectors of the scaled Hamiltonian, (m, m)."""
    m = A.shape[0]
    w, V = np.linalg.eig(hamiltonian(A, S, Q, t))
    stable = w.real < 0.0
    if int(np.count_nonzero(stable)) != m:
        raise np.linalg.LinAlgError(
            f"Hamiltonian has {int(np.count_nonzero(stable))} stable eigenvalues, expected {m}"
        )
    U = V[:, stable]
    X_s = np.linalg.solve(U[:m].T, U[m:].T).T  # U2 U1⁻¹
    return unscale(np.real(X_s), t)


def start_sign_scaled(
    A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray, S: np.ndarray, t: np.ndarray
) -> np.ndarray:
    """From the matrix sign function of the scaled Hamiltonian (Newton, determinant scaling)."""
    m = A.shape[0]
    Z = hamiltonian(A, S, Q, t)
    two_m = 2 * m
    for _ in range(100):
        Z_inv = np.linalg.inv(Z)
        _, logdet = np.linalg.slogdet(Z)
        c = np.exp(-logdet / two_m)  # determinant scaling
        Z_next = 0.5 * (c * Z + Z_inv / c)
        done = np.linalg.norm(Z_next - Z, 1) <= 1e-13 * np.linalg.norm(Z_next, 1)
        Z = Z_next
        if done:
            break
    else:
        raise np.linalg.LinAlgError("matrix sign iteration did not converge in 100 steps")
    eye = np.eye(m)
    lhs = np.vstack([Z[:m, m:], Z[m:, m:] + eye])
    rhs = -np.vstack([Z[:m, :m] + eye, Z[m:, :m]])
    X_s = np.linalg.lstsq(lhs, rhs, rcond=None)[0]
    return unscale(X_s, t)


#: The cold chain, in order: the first is the first choice without a warm start.
DIRECT_METHODS = (
    ("hamiltonian-schur", start_hamiltonian_schur),
    ("schur-scaled", start_schur_scaled),
    ("scipy", start_scipy),
    ("eigen-scaled", start_eigen_scaled),
    ("sign-scaled", start_sign_scaled),
)
