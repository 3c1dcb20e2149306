"""Equation (2) vectorised over a batch of legs, for :mod:`rbc.batch`.

The same formulas as :mod:`robots.prosthesis.analytic` with a leading batch axis: states
q, q̇ of shape (B, 3) and lumped parameters P of shape (B, 8) (one leg each, e.g. a Monte
Carlo draw) or (8,) (shared). Coordinates are the paper's (q1 down [m], q2 from the
horizontal [rad], q3 the knee [rad]); the world has z up, as in the URDF.
"""

from __future__ import annotations

import numpy as np

from rbc.batch import BatchTerms
from rbc.exceptions import StateShapeError
from robots.prosthesis.parameters import NOMINAL, ProsthesisParameters, p_vector


class BatchLeg:
    """B legs of equation (1): M q̈ + C q̇ + G + R + T_e = u, vectorised.

    Satisfies :class:`rbc.batch.BatchDynamics` (τ_ext = −T_e).

    Args:
        P: Lumped parameters P1 … P8, shape (B, 8) or (8,) for all members.
        params: Table 1 values for the lengths, gravity and the belt.
    """

    n = 3

    def __init__(self, P: np.ndarray, params: ProsthesisParameters = NOMINAL) -> None:
        P = np.asarray(P, dtype=float)
        if P.shape[-1:] != (8,) or P.ndim > 2:
            raise StateShapeError("P", ("B", 8), P.shape)
        self.P = P
        self.params = params

    @classmethod
    def nominal(cls) -> BatchLeg:
        """Table 1's leg (corrected P4), shared by every member."""
        return cls(p_vector(NOMINAL), NOMINAL)

    def _p(self, j: int) -> np.ndarray | float:
        """Column j of P, shape (B,) or a scalar."""
        return self.P[..., j]

    def mass_matrix(self, q: np.ndarray) -> np.ndarray:
        """M_P(q), shape (B, 3, 3)."""
        q2, q3 = q[:, 1], q[:, 2]
        P1, P2, P3, P4, P5, P6 = (self._p(j) for j in range(6))
        c23 = np.cos(q2 + q3)
        c3 = np.cos(q3)
        m_p = P3 * c23 + P2 * np.cos(q2)
        M = np.empty((q.shape[0], 3, 3))
        M[:, 0, 0] = P1
        M[:, 0, 1] = M[:, 1, 0] = m_p
        M[:, 0, 2] = M[:, 2, 0] = P3 * c23
        M[:, 1, 1] = P4 + 2 * P5 * c3
        M[:, 1, 2] = M[:, 2, 1] = P6 + P5 * c3
        M[:, 2, 2] = P6
        return M

    def coriolis_matrix(self, q: np.ndarray, v: np.ndarray) -> np.ndarray:
        """C_P(q, q̇) as printed, shape (B, 3, 3)."""
        q2, q3 = q[:, 1], q[:, 2]
        dq2, dq3 = v[:, 1], v[:, 2]
        P2, P3, P5 = self._p(1), self._p(2), self._p(4)
        s23 = np.sin(q2 + q3)
        s3 = np.sin(q3)
        cp1 = -dq2 * P3 * s23 - dq3 * P3 * s23
        cp2 = -dq2 * P5 * s3 - dq3 * P5 * s3
        C = np.zeros((q.shape[0], 3, 3))
        C[:, 0, 1] = cp1 - dq2 * P2 * np.sin(q2)
        C[:, 0, 2] = cp1
        C[:, 1, 1] = -dq3 * P5 * s3
        C[:, 1, 2] = cp2
        C[:, 2, 1] = dq2 * P5 * s3
        return C

    def gravity(self, q: np.ndarray) -> np.ndarray:
        """G_P(q) = −g [P1, m_P, P3 cos(q2 + q3)], shape (B, 3)."""
        q2, q3 = q[:, 1], q[:, 2]
        P1, P2, P3 = self._p(0), self._p(1), self._p(2)
        c23 = np.cos(q2 + q3)
        g = self.params.g
        G = np.empty((q.shape[0], 3))
        G[:, 0] = -g * P1
        G[:, 1] = -g * (P3 * c23 + P2 * np.cos(q2))
        G[:, 2] = -g * (P3 * c23)
        return G

    def damping(self, v: np.ndarray) -> np.ndarray:
        """R_P(q̇) = (P8 tanh q̇1, P7 q̇2, 0), shape (B, 3)."""
        R = np.zeros((v.shape[0], 3))
        R[:, 0] = self._p(7) * np.tanh(v[:, 0])
        R[:, 1] = self._p(6) * v[:, 1]
        return R

    def foot_depth(self, q: np.ndarray) -> np.ndarray:
        """L_z = q1 + l2 sin q2 + l3 sin(q2 + q3), shape (B,) [m]."""
        p = self.params
        return q[:, 0] + p.l2 * np.sin(q[:, 1]) + p.l3 * np.sin(q[:, 1] + q[:, 2])

    def ground_forces(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(F_Z, F_X), each shape (B,) [N]."""
        p = self.params
        L_z = self.foot_depth(q)
        F_Z = np.where(L_z > p.S_z, p.k_b * np.abs(p.S_z - L_z), 0.0)
        return F_Z, p.beta * F_Z

    def external_torque(self, q: np.ndarray) -> np.ndarray:
        """T_e(q), shape (B, 3) [N, N m, N m]."""
        q2, q3 = q[:, 1], q[:, 2]
        F_Z, F_X = self.ground_forces(q)
        c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
        l2, l3 = self.params.l2, self.params.l3
        T = np.empty((q.shape[0], 3))
        T[:, 0] = F_Z
        T[:, 1] = F_Z * (l2 * np.cos(q2) + l3 * c23) - F_X * (l2 * np.sin(q2) + l3 * s23)
        T[:, 2] = F_Z * (l3 * c23) - F_X * (l3 * s23)
        return T

    # ------------------------------------------------------------- BatchDynamics
    def terms(self, q: np.ndarray, v: np.ndarray) -> BatchTerms:
        """M, C, G, R of every member, shapes (B, 3, 3), (B, 3, 3), (B, 3), (B, 3)."""
        return BatchTerms(
            self.mass_matrix(q), self.coriolis_matrix(q, v), self.gravity(q), self.damping(v)
        )

    def external(self, q: np.ndarray) -> np.ndarray:
        """τ_ext = −T_e, shape (B, 3)."""
        return -self.external_torque(q)

    def contact(self, q: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """World force on the foot (−F_X, 0, F_Z) and foot point, each (B, 3).

        The point is (l2 cos q2 + l3 cos(q2 + q3), 0, −L_z) [m], the URDF's world axes.
        """
        p = self.params
        F_Z, F_X = self.ground_forces(q)
        force = np.zeros((q.shape[0], 3))
        force[:, 0] = -F_X
        force[:, 2] = F_Z
        point = np.zeros((q.shape[0], 3))
        point[:, 0] = p.l2 * np.cos(q[:, 1]) + p.l3 * np.cos(q[:, 1] + q[:, 2])
        point[:, 2] = -self.foot_depth(q)
        return force, point

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """q̈ = M⁻¹(u − T_e − C q̇ − G − R), shape (B, 3)."""
        rhs = (
            u
            - self.external_torque(q)
            - np.einsum("bij,bj->bi", self.coriolis_matrix(q, v), v)
            - self.gravity(q)
            - self.damping(v)
        )
        return np.linalg.solve(self.mass_matrix(q), rhs[..., None])[..., 0]
