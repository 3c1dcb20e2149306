"""The leg of equation (2) as a simulation plant with a perturbed P vector (section 4.2).

The controller keeps the nominal URDF model; only the plant's lumped parameters
P1 … P8 change. The belt (S_z, k_b, β), the lengths l2, l3 and gravity stay at Table 1.
A P vector whose mass matrix M_P(q) is not positive definite at some reachable
configuration (a grid over the URDF's thigh and knee limits; M_P does not depend on q1),
or whose friction P8 or damping P7 is negative, is refused.
"""

from __future__ import annotations

from collections.abc import Mapping

import numpy as np

from rbc.contact import ContactForce
from rbc.exceptions import ChoiceError, ParameterError
from robots.prosthesis.analytic import (
    external_torque,
    foot_depth,
    foot_position,
    forward_dynamics,
    ground_forces,
    mass_matrix,
    trig,
)
from robots.prosthesis.parameters import NOMINAL, P_NAMES, ProsthesisParameters, p_vector

#: Thigh (q2) and knee (q3) ranges of the definiteness check [rad]: the URDF's limits.
THIGH_RANGE = (0.0, np.pi)
KNEE_RANGE = (-0.35, 2.2)

#: Grid points per joint of the definiteness check.
CHECK_POINTS = 41

#: Why a command that changes P1 … P8 runs on this plant only (``--plant mujoco`` refused).
PLANT_REFUSAL = (
    "the changed P1…P8 are equation (2)'s analytic plant, which MuJoCo (compiled from the "
    "URDF) does not have"
)


def scaled_p(scales: Mapping[str, float], params: ProsthesisParameters = NOMINAL) -> np.ndarray:
    """The nominal P vector with some entries multiplied by factors, shape (8,).

    Args:
        scales: Parameter name ("P1" … "P8") → factor (1.3 for +30 %).
        params: Table 1 values for the nominal P.

    Raises:
        ChoiceError: A name that is not one of P1 … P8 (the message lists them).
        ParameterError: A factor that is not finite.
    """
    P = p_vector(params)
    for name, factor in scales.items():
        if name not in P_NAMES:
            raise ChoiceError("parameter", name, P_NAMES)
        if not np.isfinite(factor):
            raise ParameterError(f"factor of {name} must be finite, got {factor}")
        P[P_NAMES.index(name)] *= float(factor)
    return P


def min_mass_eigenvalue(P: np.ndarray, points: int = CHECK_POINTS) -> tuple[float, np.ndarray]:
    """Smallest eigenvalue of M_P(q) over the (q2, q3) grid and where it occurs.

    Returns:
        (λ_min [kg, kg m, kg m² mixed], q (3,) at which it occurs).
    """
    worst, where = np.inf, np.zeros(3)
    for q2 in np.linspace(*THIGH_RANGE, points):
        for q3 in np.linspace(*KNEE_RANGE, points):
            q = np.array([0.0, q2, q3])
            lam = float(np.linalg.eigvalsh(mass_matrix(q, P))[0])
            if lam < worst:
                worst, where = lam, q
    return worst, where


def _describe(P: np.ndarray) -> str:
    nominal = p_vector(NOMINAL)
    return ", ".join(
        f"{name}={value:.6g} ({value / ref:.3g}x nominal)" if ref else f"{name}={value:.6g}"
        for name, value, ref in zip(P_NAMES, P, nominal, strict=True)
    )


def check_p(P: np.ndarray) -> np.ndarray:
    """Validate a plant P vector; returns it as a float array of shape (8,).

    Raises:
        ParameterError: Wrong shape, non-finite entries, negative P7/P8, or M_P not
            positive definite on the check grid; the message gives every P value.
    """
    P = np.asarray(P, dtype=float)
    if P.shape != (8,) or not np.all(np.isfinite(P)):
        raise ParameterError(f"P must be 8 finite values (P1 … P8), got {P!r}")
    if P[6] < 0 or P[7] < 0:
        raise ParameterError(f"damping P7 and friction P8 must be >= 0: {_describe(P)}")
    lam, q = min_mass_eigenvalue(P)
    if not lam > 1e-9 * max(abs(P[0]), abs(P[3])):
        raise ParameterError(
            f"perturbed plant refused: mass matrix M_P is not positive definite "
            f"(smallest eigenvalue {lam:.4g} at q2={q[1]:.3f} rad, q3={q[2]:.3f} rad) "
            f"with {_describe(P)}"
        )
    return P


class PerturbedLegPlant:
    """Equation (2) with plant parameters P (the :class:`rbc.simulation.Plant` protocol).

    Args:
        P: Lumped parameters P1 … P8 of the plant, shape (8,); checked by :func:`check_p`.
        params: Table 1 values for the lengths, gravity and the belt.

    Attributes:
        n: 3 joints (hip slide, thigh, knee).
        P: The plant's P vector (8,).
    """

    n = 3

    def __init__(self, P: np.ndarray, params: ProsthesisParameters = NOMINAL) -> None:
        self.P = check_p(P)
        self.params = params

    @classmethod
    def scaled(cls, scales: Mapping[str, float], params: ProsthesisParameters = NOMINAL):
        """The plant with P_i multiplied by ``scales[name]`` (see :func:`scaled_p`)."""
        return cls(scaled_p(scales, params), params)

    def acceleration(self, q: np.ndarray, v: np.ndarray, tau: np.ndarray) -> np.ndarray:
        """q̈ = M_P⁻¹(u − T_e − C_P q̇ − G_P − R_P), shape (3,)."""
        return forward_dynamics(q, v, tau, self.P, self.params)

    def contact_force(self, q: np.ndarray) -> ContactForce:
        """The belt's force on the foot in world axes (z up, x forward), and −T_e."""
        p = self.params
        t = trig(q)
        F_Z, F_X = ground_forces(q, p, t)
        return ContactForce(
            penetration=max(float(foot_depth(q, p, t)) - p.S_z, 0.0),
            normal=float(F_Z),
            tangential=float(F_X),
            force_world=np.array([-F_X, 0.0, F_Z]),
            generalized=-external_torque(q, p, t),
            position=foot_position(q, p, t),
        )
