"""Compiled kernels of the model-based filters: the small dense algebra of one tick.

A tick of :class:`estimators.ekf.RigidBodyEkf` on the leg (z of 9 states) is about fifty
small array operations; each costs a microsecond of numpy's call overhead, far more than
its arithmetic. These kernels do the same algebra in one call each, compiled by Numba
(``cache=True``: compiled once per machine, then loaded from ``__pycache__``). They are
the only implementation: :func:`estimators.model.process_noise` and the filters call them.

Each kernel has an explicit signature (:mod:`rbc.jit`: compiled or loaded from the cache
when this module is imported, any array layout, numpy division semantics).

Shapes: n joints, z = (q, q̇, d) of 3n states. The functions that end in ``_into`` write
their result into the first argument.
"""

from __future__ import annotations

import numba
import numpy as np

from rbc.dense import add_symmetrised_into
from rbc.jit import F8, IN_INDEX, IN_MATRIX, IN_VECTOR, MATRIX, STACK, VECTOR, jit


@jit(numba.void(MATRIX, IN_MATRIX, F8, IN_VECTOR, IN_VECTOR))
def process_noise_into(
    Q: np.ndarray, M_inv: np.ndarray, T: float, white: np.ndarray, bias_var: np.ndarray
) -> None:
    """Q (3n, 3n) of one tick (rules of :mod:`estimators.model`), written into ``Q``.

    With G = M⁻¹ diag(σ_w) and S = G Gᵀ: Q_qq = S T⁴/4, Q_qv = Q_vq = S T³/2, Q_vv = S T²,
    Q_dd = diag(``bias_var``) (σ_d² T / bias_time), zero elsewhere.

    Args:
        Q: Output, (3n, 3n).
        M_inv: M⁻¹ at the state, (n, n).
        T: Tick [s].
        white: σ_w per joint [N or N m], (n,).
        bias_var: Variance of d's random walk per tick, (n,).
    """
    n = M_inv.shape[0]
    c_qq, c_qv, c_vv = T**4 / 4.0, T**3 / 2.0, T**2
    Q[:, :] = 0.0
    for i in range(n):
        for j in range(n):
            s = 0.0
            for k in range(n):
                s += (M_inv[i, k] * white[k]) * (M_inv[j, k] * white[k])
            Q[i, j] = c_qq * s
            Q[i, n + j] = c_qv * s
            Q[n + i, j] = c_qv * s
            Q[n + i, n + j] = c_vv * s
        Q[2 * n + i, 2 * n + i] = bias_var[i]


@jit(numba.void(MATRIX, IN_MATRIX, F8, IN_VECTOR, IN_VECTOR, STACK))
def propagate_into(
    P: np.ndarray,
    F: np.ndarray,
    T: float,
    white: np.ndarray,
    bias_var: np.ndarray,
    work: np.ndarray,
) -> None:
    """P ← Φ P Φᵀ + Q, symmetrised, with Φ = I + F T + (F T)²/2, in place.

    Q is :func:`process_noise_into`'s with M⁻¹ = F[n:2n, 2n:] (the ∂q̈/∂d block).

    Args:
        P: Covariance (3n, 3n), overwritten.
        F: ∂ż/∂z (3n, 3n).
        T: Tick [s].
        white: σ_w per joint, (n,).
        bias_var: Variance of d's random walk per tick, (n,).
        work: Scratch, (3, 3n, 3n).
    """
    m = P.shape[0]
    n = m // 3
    phi, tmp, q = work[0], work[1], work[2]
    for i in range(m):  # Φ = I + FT + (FT)²/2
        for j in range(m):
            s = 0.0
            for k in range(m):
                s += F[i, k] * F[k, j]
            phi[i, j] = F[i, j] * T + 0.5 * (s * T * T)
        phi[i, i] += 1.0
    for i in range(m):  # tmp = Φ P
        for j in range(m):
            s = 0.0
            for k in range(m):
                s += phi[i, k] * P[k, j]
            tmp[i, j] = s
    process_noise_into(q, F[n : 2 * n, 2 * n :], T, white, bias_var)
    add_symmetrised_into(P, q, tmp, phi.T, 1.0)  # P = Q + sym(Φ P Φᵀ)


@jit(numba.void(IN_MATRIX, VECTOR, IN_INDEX, IN_VECTOR, IN_VECTOR, MATRIX, MATRIX))
def kalman_update(
    P: np.ndarray,
    z: np.ndarray,
    index: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    K: np.ndarray,
    work: np.ndarray,
) -> None:
    """The Kalman update on the measured components ``index`` of z: the gain and the state.

    H selects ``index`` (m,); with ν = y − z[index], S = P[index][:, index] + diag(r),
    K = P Hᵀ S⁻¹ (``K``, (3n, m)) and z ← z + K ν. P must be symmetric (every filter keeps
    it exactly so): K Sᵀ = P Hᵀ is solved as S Kᵀ = P[index, :]. A non-finite P[index, :]
    gives a non-finite K and z (as LAPACK would).

    Args:
        P: Prior covariance (3n, 3n) (read only).
        z: State (3n,), updated.
        index: Measured state components (m,).
        y: Their measured values (m,).
        r: Their variances (m,).
        K: Output gain, (3n, m).
        work: Scratch, at least (m, m).

    Raises:
        numpy.linalg.LinAlgError: S is singular.
    """
    m = index.shape[0]
    nz = z.shape[0]
    rows = np.empty((m, nz))
    finite = True
    for a in range(m):
        for j in range(nz):
            rows[a, j] = P[index[a], j]
            if not np.isfinite(rows[a, j]):
                finite = False
    if not finite:
        K[:, :] = np.nan
        z[:] = np.nan
        return
    S = work[:m, :m]
    for a in range(m):
        for b in range(m):
            S[a, b] = rows[a, index[b]]
        S[a, a] += r[a]
    Kt = np.linalg.solve(S, rows)  # (m, 3n)
    nu = np.empty(m)
    for a in range(m):
        nu[a] = y[a] - z[index[a]]
    for i in range(nz):
        s = 0.0
        for a in range(m):
            K[i, a] = Kt[a, i]
            s += Kt[a, i] * nu[a]
        z[i] += s


@jit(numba.boolean(IN_MATRIX, VECTOR, IN_INDEX, IN_VECTOR, IN_VECTOR, F8, MATRIX, MATRIX))
def position_update(
    P: np.ndarray,
    z: np.ndarray,
    joints: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    gate2: float,
    K: np.ndarray,
    work: np.ndarray,
) -> bool:
    """:func:`kalman_update` on a sample of every position, if every innovation passes the gate.

    With H = [I 0 0] (``joints`` = 0 … n−1): accepted when ν_j² ≤ gate2 (P_jj + r_j) for
    every j. Nothing is written when some innovation fails the gate or P[:n, :] is not
    finite (the caller's general path decides).

    Args:
        P: Prior covariance (3n, 3n) (read only).
        z: State (3n,), updated.
        joints: 0 … n−1, (n,).
        y: Measured positions (n,).
        r: Their variances (n,).
        gate2: The gate in standard deviations, squared.
        K: Output gain, (3n, n).
        work: Scratch, (n, n).

    Returns:
        Whether the sample was accepted.
    """
    n = y.shape[0]
    m = z.shape[0]
    for j in range(n):
        nu = y[j] - z[j]
        if not nu * nu <= gate2 * (P[j, j] + r[j]):
            return False
    for i in range(n):
        for j in range(m):
            if not np.isfinite(P[i, j]):  # the general path decides
                return False
    kalman_update(P, z, joints, y, r, K, work)
    return True


@jit(numba.void(MATRIX, IN_MATRIX, IN_INDEX))
def subtract_gain_into(P: np.ndarray, K: np.ndarray, index: np.ndarray) -> None:
    """P ← P − K P[index, :] (H selects ``index``), symmetrised, in place; K is (3n, m)."""
    old = P.copy()
    rows = np.empty((index.shape[0], P.shape[1]))
    for a in range(index.shape[0]):
        rows[a] = old[index[a]]
    add_symmetrised_into(P, old, K, rows, -1.0)


@jit(numba.void(MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX))
def transition_into(
    F: np.ndarray,
    M_inv: np.ndarray,
    ddq_dq: np.ndarray,
    ddq_dv_rigid: np.ndarray,
    friction_slope: np.ndarray,
) -> None:
    """F = ∂ż/∂z (3n, 3n) from the forward-dynamics derivatives, written into ``F``.

    Rows [0, n): [0 I 0]; rows [n, 2n): [∂q̈/∂q, ∂q̈/∂q̇|_R − M⁻¹ ∂R/∂q̇, M⁻¹]; rows
    [2n, 3n): 0 (:class:`rbc.dynamics.ForwardDerivatives`' fields). ``friction_slope`` is
    ∂R/∂q̇ (n, n), or its diagonal as one row (1, n). M_inv may hold only its upper
    triangle (as Pinocchio fills it); it is used symmetric.
    """
    n = ddq_dq.shape[0]
    diagonal = friction_slope.shape[0] == 1 and n > 1
    F[:, :] = 0.0
    for i in range(n):
        F[i, n + i] = 1.0
        for j in range(n):
            a = M_inv[i, j] if j >= i else M_inv[j, i]
            F[n + i, 2 * n + j] = a
            if diagonal:
                s = a * friction_slope[0, j]
            else:
                s = 0.0
                for k in range(n):
                    s += (M_inv[i, k] if k >= i else M_inv[k, i]) * friction_slope[k, j]
            F[n + i, j] = ddq_dq[i, j]
            F[n + i, n + j] = ddq_dv_rigid[i, j] - s


@jit(numba.void(MATRIX, IN_MATRIX, IN_VECTOR, F8))
def add_contact_stiffness_into(
    F: np.ndarray, J: np.ndarray, direction: np.ndarray, neg_stiffness: float
) -> None:
    """F[n:2n, :n] += M⁻¹ (−k Jᵀ e J_z) in place, with M⁻¹ = F[n:2n, 2n:].

    Args:
        F: ∂ż/∂z (3n, 3n).
        J: The contact frame's linear Jacobian, world axes, (3, n).
        direction: e, the contact force per unit normal force, (3,).
        neg_stiffness: −k [N/m].
    """
    n = J.shape[1]
    for c in range(n):  # column c of Jᵀ e J_z is (Jᵀ e) J_z[c]
        col = np.zeros(n)
        for k in range(n):
            je = J[0, k] * direction[0] + J[1, k] * direction[1] + J[2, k] * direction[2]
            col[k] = neg_stiffness * je * J[2, c]
        for i in range(n):
            s = 0.0
            for k in range(n):
                s += F[n + i, 2 * n + k] * col[k]
            F[n + i, c] += s


@jit(numba.boolean(IN_MATRIX, IN_VECTOR, MATRIX, MATRIX))
def position_gain(P: np.ndarray, r: np.ndarray, K: np.ndarray, work: np.ndarray) -> bool:
    """The gain of :func:`position_update` from the prior alone, before the sample comes.

    K = P Hᵀ S⁻¹ with H = [I 0 0] and S = P[:n, :n] + diag(r), solved exactly as
    :func:`kalman_update` solves it (the same operations on the same operands: the same
    numbers), so that :func:`prepared_position_update` then gives its state, bit for bit.

    Args:
        P: Prior covariance (3n, 3n) (read only).
        r: The positions' variances (n,).
        K: Output gain, (3n, n).
        work: Scratch, (n, n).

    Returns:
        False (nothing written) when P[:n, :] is not finite (the general path decides).

    Raises:
        numpy.linalg.LinAlgError: S is singular.
    """
    n = r.shape[0]
    m = P.shape[0]
    rows = np.empty((n, m))
    for a in range(n):
        for j in range(m):
            rows[a, j] = P[a, j]
            if not np.isfinite(rows[a, j]):
                return False
    S = work[:n, :n]
    for a in range(n):
        for b in range(n):
            S[a, b] = rows[a, b]
        S[a, a] += r[a]
    Kt = np.linalg.solve(S, rows)  # (n, 3n)
    for i in range(m):
        for a in range(n):
            K[i, a] = Kt[a, i]
    return True


@jit(numba.void(MATRIX, IN_MATRIX, IN_MATRIX, IN_MATRIX, F8))
def carry_gain_into(
    G: np.ndarray, F: np.ndarray, K: np.ndarray, turn: np.ndarray, T: float
) -> None:
    """G = J K (2n, n): how one tick's Euler step moves with the correction K ν, per unit ν.

    The semi-implicit Euler step v₁ = v + T q̈(z), q₁ = q + T v₁ has the Jacobian
    J = [[I + T² A_q, T I + T² A_v, T² M⁻¹], [T A_q, I + T A_v, T M⁻¹]] (2n, 3n), with
    [A_q, A_v, M⁻¹] = F[n:2n, :] the rows of ∂q̈/∂z of F = ∂ż/∂z; ``turn`` (n, n) adds to
    ∂q̈/∂q · K[:n] what F leaves out, as generalized forces per unit ν (the contact
    Jacobian's turn under the contact force, ∂Jᵀ/∂q · f; zero out of contact).

    Args:
        G: Output, (2n, n).
        F: ∂ż/∂z (3n, 3n).
        K: The correction's gain, (3n, n).
        turn: The generalized force per unit ν F leaves out, (n, n).
        T: Tick [s].
    """
    n = K.shape[1]
    m = K.shape[0]
    T2 = T * T
    for i in range(n):
        for a in range(n):
            s = 0.0
            for k in range(m):
                s += F[n + i, k] * K[k, a]
            for k in range(n):
                s += F[n + i, 2 * n + k] * turn[k, a]
            G[i, a] = K[i, a] + T * K[n + i, a] + T2 * s
            G[n + i, a] = K[n + i, a] + T * s


@jit(
    numba.intp(
        IN_MATRIX,
        VECTOR,
        IN_VECTOR,
        IN_VECTOR,
        F8,
        IN_MATRIX,
        IN_MATRIX,
        IN_VECTOR,
        VECTOR,
        F8,
        IN_VECTOR,
        F8,
    )
)
def prepared_position_update(
    P: np.ndarray,
    z: np.ndarray,
    y: np.ndarray,
    r: np.ndarray,
    gate2: float,
    K: np.ndarray,
    G: np.ndarray,
    base: np.ndarray,
    out: np.ndarray,
    depth: float,
    rate: np.ndarray,
    margin: float,
) -> int:
    """:func:`position_update` with the gain of :func:`position_gain`, and the carried state.

    The same gate on the prior P and the same state update z ← z + K ν as
    :func:`position_update` (bit for bit, K being the one it would solve); and the tick
    after, linearised about the prior: ``out`` = base + G ν, with ``base`` the tick after the
    prior (q₁, v₁) (2n,) and G how it moves per unit innovation
    (:meth:`estimators.model.PredictionModel.carry_gain`) — unless the correction takes the
    contact across its kink: the penetration depth + rate · ν (to first order) must stay on
    the side of ``depth`` by more than ``margin``.

    Args:
        P: Prior covariance (3n, 3n) (read only; its diagonal gates).
        z: State (3n,), updated.
        y: Measured positions (n,).
        r: Their variances (n,).
        gate2: The gate in standard deviations, squared.
        K: The gain (3n, n) of :func:`position_gain` at P.
        G: The tick's end per unit innovation, (2n, n).
        base: The tick after the prior, (q₁, v₁), (2n,).
        out: Output, the tick after the posterior to first order, (2n,).
        depth: The contact's penetration at the prior [m] (−inf without a contact).
        rate: Its change per unit innovation, (n,).
        margin: The distance from the kink the linearisation keeps [m].

    Returns:
        0: the sample is not accepted (nothing written); 1: accepted, ``out`` written;
        2: accepted, the correction crosses the contact's kink (``out`` not written).
    """
    n = y.shape[0]
    m = z.shape[0]
    for j in range(n):
        nu = y[j] - z[j]
        if not nu * nu <= gate2 * (P[j, j] + r[j]):
            return 0
    nu = np.empty(n)
    after = depth
    for a in range(n):
        nu[a] = y[a] - z[a]
        after += rate[a] * nu[a]
    for i in range(m):
        s = 0.0
        for a in range(n):
            s += K[i, a] * nu[a]
        z[i] += s
    if not ((depth > margin and after > margin) or (depth < -margin and after < -margin)):
        return 2
    for i in range(2 * n):
        s = 0.0
        for a in range(n):
            s += G[i, a] * nu[a]
        out[i] = base[i] + s
    return 1
