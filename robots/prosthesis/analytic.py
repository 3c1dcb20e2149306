"""Independent analytic implementation of the paper's equation (2).

This is the oracle the Pinocchio model is tested against, and a plant whose lumped
parameters P1 … P8 can be perturbed (section 4.2). Coordinates are the paper's:
q1 is the hip slide, positive downward [m]; q2 the thigh angle from the horizontal
[rad]; q3 the knee angle [rad]; z points down.

All functions take ``P``, shape (8,), from :func:`robots.prosthesis.parameters.p_vector`
(P4 corrected by default; see that function).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from robots.prosthesis.parameters import NOMINAL, ProsthesisParameters, p_vector


def mass_matrix(q: np.ndarray, P: np.ndarray) -> np.ndarray:
    """M_P(q) of equation (2), shape (3, 3)."""
    _, q2, q3 = q
    c23 = np.cos(q2 + q3)
    m_p = P[2] * c23 + P[1] * np.cos(q2)
    return np.array(
        [
            [P[0], m_p, P[2] * c23],
            [m_p, P[3] + 2 * P[4] * np.cos(q3), P[5] + P[4] * np.cos(q3)],
            [P[2] * c23, P[5] + P[4] * np.cos(q3), P[5]],
        ]
    )


def coriolis_matrix(q: np.ndarray, v: np.ndarray, P: np.ndarray) -> np.ndarray:
    """C_P(q, q̇) of equation (2) as printed, shape (3, 3)."""
    _, q2, q3 = q
    _, dq2, dq3 = v
    s23 = np.sin(q2 + q3)
    cp1 = -dq2 * P[2] * s23 - dq3 * P[2] * s23
    cp2 = -dq2 * P[4] * np.sin(q3) - dq3 * P[4] * np.sin(q3)
    return np.array(
        [
            [0.0, cp1 - dq2 * P[1] * np.sin(q2), cp1],
            [0.0, -dq3 * P[4] * np.sin(q3), cp2],
            [0.0, dq2 * P[4] * np.sin(q3), 0.0],
        ]
    )


def gravity(q: np.ndarray, P: np.ndarray, g: float = NOMINAL.g) -> np.ndarray:
    """G_P(q) = −g [P1, m_P, P3 cos(q2 + q3)], shape (3,) [N, N m, N m]."""
    _, q2, q3 = q
    c23 = np.cos(q2 + q3)
    m_p = P[2] * c23 + P[1] * np.cos(q2)
    return -g * np.array([P[0], m_p, P[2] * c23])


def damping(v: np.ndarray, P: np.ndarray) -> np.ndarray:
    """R_P(q̇) = (P8 tanh q̇1, P7 q̇2, 0), shape (3,)."""
    return np.array([P[7] * np.tanh(v[0]), P[6] * v[1], 0.0])


def foot_depth(q: np.ndarray, params: ProsthesisParameters = NOMINAL) -> float:
    """L_z = q1 + l2 sin q2 + l3 sin(q2 + q3): depth of the shoe below the origin [m]."""
    return float(q[0] + params.l2 * np.sin(q[1]) + params.l3 * np.sin(q[1] + q[2]))


def ground_forces(q: np.ndarray, params: ProsthesisParameters = NOMINAL) -> tuple[float, float]:
    """(F_Z, F_X) of equation (2): belt spring force and its horizontal part [N]."""
    L_z = foot_depth(q, params)
    F_Z = params.k_b * abs(params.S_z - L_z) if L_z > params.S_z else 0.0
    return F_Z, params.beta * F_Z


def external_torque(q: np.ndarray, params: ProsthesisParameters = NOMINAL) -> np.ndarray:
    """T_e(q) of equation (2), shape (3,) [N, N m, N m]."""
    _, q2, q3 = q
    F_Z, F_X = ground_forces(q, params)
    c23, s23 = np.cos(q2 + q3), np.sin(q2 + q3)
    l2, l3 = params.l2, params.l3
    return np.array(
        [
            F_Z,
            F_Z * (l2 * np.cos(q2) + l3 * c23) - F_X * (l2 * np.sin(q2) + l3 * s23),
            F_Z * (l3 * c23) - F_X * (l3 * s23),
        ]
    )


@dataclass
class AnalyticLeg:
    """The leg of equation (1) as a plant: q̈ = M⁻¹(u − T_e − C q̇ − G − R).

    Attributes:
        P: Lumped parameters P1 … P8, shape (8,) (perturb them for section 4.2).
        params: Table 1 values for the lengths, gravity and the belt.
    """

    P: np.ndarray
    params: ProsthesisParameters = NOMINAL

    @classmethod
    def nominal(cls, printed: bool = False) -> AnalyticLeg:
        """The leg with Table 1's parameters (``printed`` selects the misprinted P4)."""
        return cls(p_vector(NOMINAL, printed=printed), NOMINAL)

    def forward_dynamics(self, q: np.ndarray, v: np.ndarray, u: np.ndarray) -> np.ndarray:
        """Joint accelerations of equation (4), shape (3,)."""
        rhs = (
            u
            - external_torque(q, self.params)
            - coriolis_matrix(q, v, self.P) @ v
            - gravity(q, self.P, self.params.g)
            - damping(v, self.P)
        )
        return np.linalg.solve(mass_matrix(q, self.P), rhs)
