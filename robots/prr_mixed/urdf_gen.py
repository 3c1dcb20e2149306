"""Generate ``urdf/prr_mixed.urdf`` and its reference with yourdfpy.

Run ``python -m robots.prr_mixed.urdf_gen`` to rewrite both shipped files; the tests check
that the committed files equal ``SHIPPED.urdf_text()`` and ``SHIPPED.reference_text()``.

Joints, base to tip (world z up): ``lift``, prismatic along +z (a carriage on a vertical
column); ``turn``, revolute about +z (a turret on the carriage); ``pitch``, revolute about
+y at the top of the turret, 0.2 m above the carriage (q = 0: the boom is horizontal along
+x, q > 0 pitches it down); ``extend``, prismatic along the boom's +x (a telescopic stage
starting 0.3 m from the pitch axis). The frame ``tip`` is 0.15 m beyond the stage's origin.
Each body is a uniform box.
"""

from __future__ import annotations

import numpy as np
from yourdfpy import Box, Geometry, Inertial, Link, Robot, Visual

from app.urdf_tools import (
    box_inertia,
    fixed_frame,
    moving_joint,
    transform,
)
from robots.shipped import ShippedRobot

#: Joint names, types and axes (in the parent link's frame).
JOINTS = ("lift", "turn", "pitch", "extend")
TYPES = ("prismatic", "revolute", "revolute", "prismatic")
AXES = ((0.0, 0.0, 1.0), (0.0, 0.0, 1.0), (0.0, 1.0, 0.0), (1.0, 0.0, 0.0))

#: Body masses [kg]: carriage, turret, boom, telescopic stage.
MASSES = (5.0, 3.0, 2.0, 1.0)
#: Box sizes (x, y, z) [m] and their centres in the body frame [m].
SIZES = ((0.2, 0.2, 0.1), (0.1, 0.1, 0.2), (0.4, 0.06, 0.06), (0.3, 0.04, 0.04))
CENTRES = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.1), (0.2, 0.0, 0.0), (0.0, 0.0, 0.0))
#: Joint origins in the parent frame [m].
ORIGINS = ((0.0, 0.0, 0.2), (0.0, 0.0, 0.05), (0.0, 0.0, 0.2), (0.3, 0.0, 0.0))

#: Effort limits [N, N m, N m, N], velocity limits, position limits [m or rad].
EFFORT_LIMITS = (300.0, 50.0, 40.0, 50.0)
VELOCITY_LIMITS = (1.0, 3.0, 3.0, 1.0)
POSITION_LIMITS = ((0.0, 0.6), (-np.pi, np.pi), (-1.2, 1.2), (0.0, 0.3))
#: Viscous damping [N s/m or N m s/rad] and Coulomb-like friction [N or N m].
DAMPING = (5.0, 0.1, 0.1, 2.0)
FRICTION = (2.0, 0.0, 0.0, 1.0)

#: The shipped reference: a 3 s period of two harmonics per joint.
REFERENCE_PERIOD = 3.0
REFERENCE_DT = 0.01
#: Rows [a0, a1, a2, b1, b2] [m or rad] of the Fourier series per joint.
REFERENCE_COEFFICIENTS = np.array(
    [
        [0.3, 0.0, 0.02, 0.1, 0.0],
        [0.0, 0.0, 0.0, 0.8, 0.1],
        [0.2, 0.3, 0.0, 0.0, 0.05],
        [0.15, -0.05, 0.0, 0.05, 0.02],
    ]
)


def build_robot() -> Robot:
    """The mixed prismatic/revolute arm as a yourdfpy ``Robot``."""
    bodies = ("carriage", "turret", "boom", "stage")
    links = [Link(name="world")]
    joints = []
    parent = "world"
    for i, body in enumerate(bodies):
        centre = transform(CENTRES[i])
        links.append(
            Link(
                name=body,
                inertial=Inertial(
                    origin=centre, mass=MASSES[i], inertia=box_inertia(MASSES[i], SIZES[i])
                ),
                visuals=[
                    Visual(
                        name=body,
                        origin=centre,
                        geometry=Geometry(box=Box(size=np.array(SIZES[i]))),
                    )
                ],
            )
        )
        limit = (EFFORT_LIMITS[i], VELOCITY_LIMITS[i], *POSITION_LIMITS[i])
        dynamics = (DAMPING[i], FRICTION[i])
        origin, kind = transform(ORIGINS[i]), TYPES[i]
        joints.append(moving_joint(JOINTS[i], kind, parent, body, origin, AXES[i], limit, dynamics))
        parent = body
    tip, weld = fixed_frame("tip", "stage", transform((0.15, 0.0, 0.0)))
    return Robot(name="prr_mixed", links=[*links, tip], joints=[*joints, weld])


#: The prr_mixed's shipped files and their commands.
SHIPPED = ShippedRobot(
    "prr_mixed", build_robot, JOINTS, REFERENCE_PERIOD, REFERENCE_DT, REFERENCE_COEFFICIENTS
)


if __name__ == "__main__":
    raise SystemExit(SHIPPED.generate(__doc__.splitlines()[0]))
