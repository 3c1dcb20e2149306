"""Generate ``urdf/prosthesis.urdf`` from Table 1 with yourdfpy.

Run ``python -m robots.prosthesis.urdf_gen`` to rewrite the shipped file; the
tests check that the committed file equals :func:`urdf_text`.

Frames (world z up, x forward): the hip carriage slides along (0, 0, −1) so that
q1 is positive downward; the thigh and knee rotate about +y, so that a link's
x-axis at angle θ points along (cos θ, 0, −sin θ): q2 = π/2 is a vertical thigh.
The knee is at x = l2 in the thigh frame, the shoe's bottom (frame ``foot``) at
x = l3 in the shank frame. The thigh's centre of mass is at l2 + c2 (as P2 and P4
of equation (2) place it), the shank's at c3.
"""

from __future__ import annotations

import numpy as np
from yourdfpy import (
    Box,
    Color,
    Cylinder,
    Geometry,
    Inertial,
    Joint,
    Link,
    Material,
    Robot,
    Visual,
)

import urdf
from app.urdf_tools import generator_main, moving_joint, transform, urdf_document
from robots.prosthesis.parameters import EFFORT_LIMITS, NOMINAL, ProsthesisParameters

#: Joint position limits (q1 [m], q2 [rad], q3 [rad]) and velocity limits.
POSITION_LIMITS = ((-0.25, 0.30), (0.0, np.pi), (-0.35, 2.2))
VELOCITY_LIMITS = (3.0, 15.0, 15.0)

#: Colours of the visual geometry, RGBA (the browser test looks for them).
COLORS = {
    "carriage": (0.35, 0.35, 0.40, 1.0),
    "thigh": (0.90, 0.45, 0.10, 1.0),
    "shank": (0.10, 0.45, 0.90, 1.0),
    "shoe": (0.15, 0.15, 0.15, 1.0),
}


def _rod_inertia(mass: float, I_axis: float) -> np.ndarray:
    """Inertia tensor of a slender link along x, rotating about y with inertia I_axis.

    I_yy = I_zz = I_axis (the planar inertia of Table 1); I_xx small but keeping the
    triangle inequalities, so the tensor is physical.
    """
    del mass
    return np.diag([0.02 * I_axis, I_axis, I_axis])


def _rod(
    name: str,
    length: float,
    radius: float,
    centre: float,
    mass: float,
    inertia: float,
    material: Material,
) -> Link:
    """A link along its x-axis drawn as a cylinder from 0 to ``length`` [m].

    Args:
        name: Link (and visual) name.
        length: Drawn length [m].
        radius: Drawn radius [m].
        centre: Centre of mass on the x-axis [m].
        mass: Mass [kg].
        inertia: Planar inertia about y at the centre of mass [kg m²].
        material: Colour of the visual.
    """
    rod = (0.0, np.pi / 2, 0.0)  # a cylinder's axis is z; turn it onto x
    return Link(
        name=name,
        inertial=Inertial(
            origin=transform((centre, 0.0, 0.0)), mass=mass, inertia=_rod_inertia(mass, inertia)
        ),
        visuals=[
            Visual(
                name=name,
                origin=transform((length / 2, 0.0, 0.0), rpy=rod),
                geometry=Geometry(cylinder=Cylinder(radius=radius, length=length)),
                material=material,
            )
        ],
    )


def build_robot(params: ProsthesisParameters = NOMINAL) -> Robot:
    """The prosthesis test robot of Table 1 as a yourdfpy ``Robot``."""
    p = params
    mats = {k: Material(name=k, color=Color(rgba=np.array(v))) for k, v in COLORS.items()}
    world = Link(name="world")
    carriage = Link(
        name="hip",
        inertial=Inertial(
            origin=np.eye(4), mass=p.m1, inertia=np.diag([0.5, 0.5, 0.5]) * p.m1 * 0.02
        ),
        visuals=[
            Visual(
                name="carriage",
                origin=transform((0.0, -0.08, 0.0)),
                geometry=Geometry(box=Box(size=np.array([0.16, 0.08, 0.12]))),
                material=mats["carriage"],
            )
        ],
    )
    # the thigh's centre of mass is at l2 + c2 from the hip axis, as P2 and P4 imply
    thigh = _rod("thigh", p.l2, 0.035, p.l2 + p.c2, p.m2, p.I2z, mats["thigh"])
    shank = _rod("shank", p.l3, 0.025, p.c3, p.m3, p.I3z, mats["shank"])
    foot = Link(
        name="foot",
        visuals=[
            Visual(
                name="shoe",
                origin=transform((-0.02, 0.0, 0.05)),
                geometry=Geometry(box=Box(size=np.array([0.04, 0.09, 0.24]))),
                material=mats["shoe"],
            )
        ],
    )
    limits = [
        (e, v, lo, hi)
        for e, v, (lo, hi) in zip(EFFORT_LIMITS, VELOCITY_LIMITS, POSITION_LIMITS, strict=True)
    ]
    down, y = (0, 0, -1), (0, 1, 0)  # q1 positive downward; thigh and knee about +y
    at_knee = transform((p.l2, 0.0, 0.0))
    joints = [
        moving_joint(
            "hip_vertical", "prismatic", "world", "hip", np.eye(4), down, limits[0], (0, p.f)
        ),
        moving_joint("thigh", "revolute", "hip", "thigh", np.eye(4), y, limits[1], (p.b, 0)),
        moving_joint("knee", "revolute", "thigh", "shank", at_knee, y, limits[2], (0, 0)),
        Joint(
            name="foot_joint",
            type="fixed",
            parent="shank",
            child="foot",
            origin=transform((p.l3, 0.0, 0.0)),
        ),
    ]
    return Robot(
        name="prosthesis",
        links=[world, carriage, thigh, shank, foot],
        joints=joints,
        materials=list(mats.values()),
    )


def urdf_text(params: ProsthesisParameters = NOMINAL) -> str:
    """The URDF document for ``params``, as written to ``urdf/prosthesis.urdf``."""
    return urdf_document(
        build_robot(params),
        "robots/prosthesis/urdf_gen.py",
        " from Table 1 of Bavarsad, August and Gislason",
    )


def main(argv: list[str] | None = None) -> int:
    """Write the generated URDF to ``urdf/prosthesis.urdf`` (or ``--out``)."""
    return generator_main(
        __doc__.splitlines()[0],
        {"--out": (str(urdf.DIRECTORY / "prosthesis.urdf"), urdf_text)},
        argv,
    )


if __name__ == "__main__":
    raise SystemExit(main())
