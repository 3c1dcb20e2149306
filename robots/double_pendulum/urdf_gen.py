"""Generate ``urdf/double_pendulum.urdf`` and its reference with yourdfpy.

Run ``python -m robots.double_pendulum.urdf_gen`` to rewrite both shipped files; the tests
check that the committed files equal ``SHIPPED.urdf_text()`` and ``SHIPPED.reference_text()``.

Frames (world z up): both joints rotate about +y; at q = 0 the links hang straight down
(−z). Link 1 (the upper rod) has its joint at the world origin, link 2's joint is at
z = −L1 in link 1's frame and the frame ``tip`` at z = −L2 in link 2's frame. Each rod is
a uniform slender cylinder with its centre of mass at half its length.
"""

from __future__ import annotations

import numpy as np
from yourdfpy import Cylinder, Geometry, Inertial, Link, Robot, Visual

from app.urdf_tools import (
    cylinder_inertia,
    fixed_frame,
    moving_joint,
    transform,
)
from robots.shipped import ShippedRobot

#: Rod lengths [m], masses [kg] and radii [m] (upper, lower).
LENGTHS = (0.5, 0.5)
MASSES = (1.0, 0.8)
RADII = (0.02, 0.015)

#: Effort limits [N m], velocity limits [rad/s] and joint damping [N m s/rad].
EFFORT_LIMITS = (20.0, 10.0)
VELOCITY_LIMITS = (10.0, 10.0)
DAMPING = (0.05, 0.05)

#: Joint names.
JOINTS = ("shoulder", "elbow")

#: The shipped reference: a 3 s period of two harmonics per joint, sampled every 10 ms.
REFERENCE_PERIOD = 3.0
REFERENCE_DT = 0.01
#: Rows [a0, a1, a2, b1, b2] [rad] of the Fourier series per joint.
REFERENCE_COEFFICIENTS = np.array(
    [
        [0.3, 0.0, 0.05, 0.5, 0.0],
        [0.4, 0.3, 0.0, 0.2, 0.1],
    ]
)


def build_robot() -> Robot:
    """The double pendulum as a yourdfpy ``Robot``."""
    links = [Link(name="world")]
    joints = []
    parent = "world"
    offset = 0.0
    for i, name in enumerate(JOINTS):
        length, mass, radius = LENGTHS[i], MASSES[i], RADII[i]
        centre = transform((0.0, 0.0, -length / 2))
        link = f"link{i + 1}"
        links.append(
            Link(
                name=link,
                inertial=Inertial(
                    origin=centre, mass=mass, inertia=cylinder_inertia(mass, radius, length)
                ),
                visuals=[
                    Visual(
                        name=link,
                        origin=centre,
                        geometry=Geometry(cylinder=Cylinder(radius=radius, length=length)),
                    )
                ],
            )
        )
        limit = (EFFORT_LIMITS[i], VELOCITY_LIMITS[i], -np.pi, np.pi)
        origin = transform((0.0, 0.0, offset))
        joints.append(
            moving_joint(name, "revolute", parent, link, origin, (0, 1, 0), limit, (DAMPING[i], 0))
        )
        parent, offset = link, -length
    tip, weld = fixed_frame("tip", parent, transform((0.0, 0.0, offset)))
    return Robot(name="double_pendulum", links=[*links, tip], joints=[*joints, weld])


#: The double_pendulum's shipped files and their commands.
SHIPPED = ShippedRobot(
    "double_pendulum", build_robot, JOINTS, REFERENCE_PERIOD, REFERENCE_DT, REFERENCE_COEFFICIENTS
)


if __name__ == "__main__":
    raise SystemExit(SHIPPED.generate(__doc__.splitlines()[0]))
