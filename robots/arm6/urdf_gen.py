"""Generate ``urdf/arm6.urdf`` and its reference with yourdfpy, from UR5 DH parameters.

Run ``python -m robots.arm6.urdf_gen`` to rewrite both shipped files; the tests check that
the committed files equal ``SHIPPED.urdf_text()`` and ``SHIPPED.reference_text()``.

Kinematics are the public standard Denavit–Hartenberg parameters of the UR5 (d1 = 0.089159,
a2 = −0.425, a3 = −0.39225, d4 = 0.10915, d5 = 0.09465, d6 = 0.0823 m; α = (π/2, 0, 0, π/2,
−π/2, 0)); link masses are the UR5's (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879 kg) with its
published centres of mass in the DH frames. The rotational inertias are NOT the UR5's: each
link is a uniform solid cylinder (radius :data:`RADII`) spanning its DH offsets, a stand-in
good for control studies, not for identification.

DH frame i is T_{i−1} Rz(θ_i) Tz(d_i) Tx(a_i) Rx(α_i). URDF link i is placed at
T_{i−1} Tz(d_i) Rz(θ_i), so joint i's origin in link i−1 is Tx(a_{i−1}) Rx(α_{i−1}) Tz(d_i),
its axis z, and the DH frame i is Tx(a_i) Rx(α_i) in link i (inertials are expressed there).
The world z is up; the frame ``tool0`` is DH frame 6.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation
from yourdfpy import Cylinder, Geometry, Inertial, Link, Robot, Visual

from app.urdf_tools import (
    cylinder_inertia,
    fixed_frame,
    moving_joint,
    transform,
)
from robots.shipped import ShippedRobot

#: Standard DH parameters of the UR5: d [m], a [m], α [rad].
DH_D = (0.089159, 0.0, 0.0, 0.10915, 0.09465, 0.0823)
DH_A = (0.0, -0.425, -0.39225, 0.0, 0.0, 0.0)
DH_ALPHA = (np.pi / 2, 0.0, 0.0, np.pi / 2, -np.pi / 2, 0.0)

#: Link masses [kg] and centres of mass in the DH frames [m] (UR5's published values).
MASSES = (3.7, 8.393, 2.275, 1.219, 1.219, 0.1879)
CENTRES = (
    (0.0, -0.02561, 0.00193),
    (0.2125, 0.0, 0.11336),
    (0.15, 0.0, 0.0265),
    (0.0, -0.0018, 0.01634),
    (0.0, 0.0018, 0.01634),
    (0.0, 0.0, -0.001159),
)
#: Radii of the cylinders standing in for the link inertias [m].
RADII = (0.06, 0.05, 0.04, 0.04, 0.04, 0.03)

#: Effort limits [N m] and velocity limits [rad/s].
EFFORT_LIMITS = (150.0, 150.0, 150.0, 28.0, 28.0, 28.0)
VELOCITY_LIMITS = (3.15,) * 6

#: Joint names.
JOINTS = (
    "shoulder_pan",
    "shoulder_lift",
    "elbow",
    "wrist_1",
    "wrist_2",
    "wrist_3",
)

#: The shipped reference: a 4 s period around a bent, singularity-free posture.
REFERENCE_PERIOD = 4.0
REFERENCE_DT = 0.01
#: Rows [a0, a1, a2, b1, b2] [rad] of the Fourier series per joint.
REFERENCE_COEFFICIENTS = np.array(
    [
        [0.0, 0.0, 0.0, 0.6, 0.1],
        [-1.2, 0.2, 0.0, 0.0, 0.1],
        [1.5, -0.2, 0.05, 0.2, 0.0],
        [-1.8, 0.0, 0.0, 0.4, 0.0],
        [-1.5708, 0.3, 0.0, 0.0, 0.1],
        [0.0, 0.0, 0.1, 0.8, 0.0],
    ]
)


def _rx(angle: float) -> np.ndarray:
    return Rotation.from_euler("x", angle).as_matrix()


def _dh_tail(i: int) -> np.ndarray:
    """Tx(a_i) Rx(α_i): from URDF link i to DH frame i, shape (4, 4)."""
    return transform((DH_A[i], 0.0, 0.0), rotation=_rx(DH_ALPHA[i]))


def _link_extent(i: int) -> float:
    """Length of the stand-in cylinder of link i [m]: its DH offsets, at least 0.1 m."""
    return max(abs(DH_A[i]), abs(DH_D[i + 1]) if i + 1 < 6 else 0.0, 0.1)


def build_robot() -> Robot:
    """The arm as a yourdfpy ``Robot``."""
    links = [Link(name="base_link")]
    joints = []
    parent = "base_link"
    previous_tail = np.eye(4)
    for i, name in enumerate(JOINTS):
        length = _link_extent(i)
        tail = _dh_tail(i)
        # along the link's longer DH offset: x for a_i ≠ 0 (upper arm, forearm), else DH z
        axis = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]]) if DH_A[i] else np.eye(3)
        com = tail @ transform(CENTRES[i])
        inertial_rotation = tail[:3, :3] @ (
            Rotation.from_euler("y", np.pi / 2).as_matrix() if DH_A[i] else np.eye(3)
        )
        inertial_origin = transform(com[:3, 3], rotation=inertial_rotation)
        visual_origin = tail @ transform(
            (-DH_A[i] / 2, 0.0, 0.0), rotation=axis if DH_A[i] else None
        )
        link = f"link{i + 1}"
        links.append(
            Link(
                name=link,
                inertial=Inertial(
                    origin=inertial_origin,
                    mass=MASSES[i],
                    inertia=cylinder_inertia(MASSES[i], RADII[i], length),
                ),
                visuals=[
                    Visual(
                        name=link,
                        origin=visual_origin,
                        geometry=Geometry(cylinder=Cylinder(radius=RADII[i], length=length)),
                    )
                ],
            )
        )
        limit = (EFFORT_LIMITS[i], VELOCITY_LIMITS[i], -2 * np.pi, 2 * np.pi)
        origin = previous_tail @ transform((0.0, 0.0, DH_D[i]))
        joints.append(moving_joint(name, "revolute", parent, link, origin, (0, 0, 1), limit))
        parent, previous_tail = link, tail
    tool, weld = fixed_frame("tool0", parent, previous_tail)
    return Robot(name="arm6", links=[*links, tool], joints=[*joints, weld])


def dh_forward(q: np.ndarray) -> np.ndarray:
    """Tool pose by the DH chain (independent of the URDF), shape (4, 4) [m]."""
    T = np.eye(4)
    for i in range(6):
        c, s = np.cos(q[i]), np.sin(q[i])
        Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        joint = transform((0.0, 0.0, 0.0), rotation=Rz) @ transform((0.0, 0.0, DH_D[i]))
        T = T @ joint @ _dh_tail(i)
    return T


#: The arm6's shipped files and their commands.
SHIPPED = ShippedRobot(
    "arm6", build_robot, JOINTS, REFERENCE_PERIOD, REFERENCE_DT, REFERENCE_COEFFICIENTS
)


if __name__ == "__main__":
    raise SystemExit(SHIPPED.generate(__doc__.splitlines()[0]))
