"""Table 1 of the paper: nominal parameters of the prosthesis and the treadmill."""

from __future__ import annotations

from dataclasses import asdict, dataclass

import numpy as np

#: Names of the lumped parameters of equation (2), in order.
P_NAMES = ("P1", "P2", "P3", "P4", "P5", "P6", "P7", "P8")


@dataclass(frozen=True)
class ProsthesisParameters:
    """Physical parameters of Table 1 (SI units).

    Attributes:
        m1, m2, m3: Masses of the hip carriage, thigh and shank [kg].
        l2: Thigh length, hip axis to knee axis [m].
        l3: Knee axis to bottom of the shoe [m].
        c2: Thigh centre-of-mass offset; the centre of mass is at l2 + c2 from the hip
            axis, as P2 and P4 imply [m].
        c3: Shank centre of mass, distance from the knee axis [m].
        I2z, I3z: Rotary inertias of thigh and shank about their centres of mass [kg m²].
        f: Sliding friction of the hip slide, used as f · tanh(q̇1) [N].
        b: Rotary damping of the thigh joint [N m s].
        g: Gravity [m/s²].
        S_z: Depth of the belt below the hip carriage's origin [m].
        k_b: Belt stiffness [N/m].
        beta: Ratio of horizontal to vertical ground reaction force [-].
    """

    m1: float = 40.5969
    m2: float = 8.5731
    m3: float = 2.29
    l2: float = 0.425
    l3: float = 0.527
    c2: float = 0.09
    c3: float = 0.32
    I2z: float = 0.138
    I3z: float = 0.0618
    f: float = 83.33
    b: float = 9.75
    g: float = 9.81
    S_z: float = 0.905
    k_b: float = 37000.0
    beta: float = 0.2

    def as_dict(self) -> dict[str, float]:
        """The parameters as a plain dict, in Table 1's order."""
        return asdict(self)


#: Saturation limits of section 4: hip force [N], thigh and knee torques [N m].
EFFORT_LIMITS = (1200.0, 900.0, 400.0)

#: The paper's initial state x_initial = (q1, q2, q3, q̇1, q̇2, q̇3) [m, rad, m/s, rad/s].
X_INITIAL = np.array([0.019, 1.13, 0.09, 0.09, 0.0, 1.6])

#: Normalisation of RMSE_1 in Table 3 ("maximal hip displacement") [m].
HIP_NORMALISATION = 0.02

NOMINAL = ProsthesisParameters()


def p_vector(params: ProsthesisParameters = NOMINAL, printed: bool = False) -> np.ndarray:
    """The lumped parameters P1 … P8 of equation (2), shape (8,).

    Args:
        params: Physical parameters.
        printed: Use the paper's printed P4 (I2z + I3z + m2c2² + m3c2² + m2l2² + m3l2²
            + 2m2c2l2) instead of the rigid-body P4 (I2z + I3z + m2(l2 + c2)² + m3l2²
            + m3c3²). The two differ by m3(c3² − c2²); see the README's model section.
    """
    p = params
    if printed:
        P4 = (
            p.I2z
            + p.I3z
            + p.m2 * p.c2**2
            + p.m3 * p.c2**2
            + p.m2 * p.l2**2
            + p.m3 * p.l2**2
            + 2 * p.m2 * p.c2 * p.l2
        )
    else:
        P4 = p.I2z + p.I3z + p.m2 * (p.l2 + p.c2) ** 2 + p.m3 * p.l2**2 + p.m3 * p.c3**2
    return np.array(
        [
            p.m1 + p.m2 + p.m3,
            p.m3 * p.l2 + p.m2 * p.l2 + p.m2 * p.c2,
            p.m3 * p.c3,
            P4,
            p.m3 * p.c3 * p.l2,
            p.m3 * p.c3**2 + p.I3z,
            p.b,
            p.f,
        ]
    )


#: Treadmill belt speed [m/s] (typical walking speed): drawn by the viewer, and the belt
#: body's speed under MuJoCo's own contact.
BELT_SPEED = 1.1
