"""Public robots by name: the descriptions of the ``example-robot-data`` package.

``pip install "rbc-prosthesis[robots]"`` installs ``example-robot-data`` (its wheel ships
the URDFs and their meshes under ``cmeel.prefix/share/example-robot-data/robots``, and no
Python module). :func:`public_robot` finds a description by name (the names of
``example_robot_data.load``: ``ur5``, ``panda``, ``talos_arm`` …; :func:`robot_names` lists
them), with the folder that resolves its ``package://example-robot-data/…`` meshes;
:func:`load` builds its :class:`~rbc.model.RobotModel`. ``python -m app.track --robot NAME``
is the same lookup.
"""

from __future__ import annotations

import importlib.metadata
import os
from functools import cache
from pathlib import Path
from typing import NamedTuple

from rbc.exceptions import ChoiceError, MissingPackageError
from rbc.model import RobotModel

__all__ = [
    "DISTRIBUTION",
    "EXTRA",
    "NAMES",
    "PublicRobot",
    "load",
    "public_robot",
    "robot_names",
    "robots_folder",
]

#: The PyPI distribution that ships the descriptions.
DISTRIBUTION = "example-robot-data"

#: The optional extra of this project that installs it.
EXTRA = "robots"

#: Where the wheel puts the descriptions, relative to its install location.
_ROBOTS = "cmeel.prefix/share/example-robot-data/robots"

#: The names of ``example_robot_data.load`` → description file below :func:`robots_folder`;
#: every other description is named after its file (lower case, ``-`` and ``.`` as ``_``).
NAMES = {
    "ur3": "ur_description/urdf/ur3_robot.urdf",
    "ur3_gripper": "ur_description/urdf/ur3_gripper.urdf",
    "ur3_limited": "ur_description/urdf/ur3_joint_limited_robot.urdf",
    "ur3_simple": "ur_description/urdf/ur3.urdf",
    "ur5": "ur_description/urdf/ur5_robot.urdf",
    "ur5_gripper": "ur_description/urdf/ur5_gripper.urdf",
    "ur5_limited": "ur_description/urdf/ur5_joint_limited_robot.urdf",
    "ur10": "ur_description/urdf/ur10_robot.urdf",
    "ur10_limited": "ur_description/urdf/ur10_joint_limited_robot.urdf",
    "talos": "talos_data/robots/talos_reduced.urdf",
    "talos_box": "talos_data/robots/talos_reduced_box.urdf",
    "talos_full": "talos_data/robots/talos_full_v2.urdf",
    "talos_full_box": "talos_data/robots/talos_full_v2_box.urdf",
    "talos_arm": "talos_data/robots/talos_left_arm.urdf",
    "solo8": "solo_description/robots/solo.urdf",
    "anymal": "anymal_b_simple_description/robots/anymal.urdf",
    "anymal_kinova": "anymal_b_simple_description/robots/anymal-kinova.urdf",
    "anymal_c": "anymal_c_simple_description/urdf/anymal.urdf",
    "hyq": "hyq_description/robots/hyq_no_sensors.urdf",
    "hector": "hector_description/robots/quadrotor_base.urdf",
    "asr_twodof": "asr_twodof_description/urdf/TwoDofs.urdf",
    "borinot": "borinot_description/urdf/borinot_flying_arm_2.urdf",
    "hextilt": "hextilt_description/urdf/hextilt_flying_arm_5.urdf",
    "g1": "g1_description/urdf/g1_29dof_rev_1_0.urdf",
    "g1_with_hand": "g1_description/urdf/g1_29dof_with_hand_rev_1_0.urdf",
    "alexander": "alexander_description/urdf/alexander_v1.lowerBodyOnly.urdf",
}


class PublicRobot(NamedTuple):
    """A description of ``example-robot-data``.

    Attributes:
        name: Its name (:func:`robot_names`).
        urdf: The URDF file.
        package_dirs: Folders that resolve its ``package://`` meshes (for ``--html``,
            ``--viz`` and :func:`viz.write_html`'s ``package_dirs``).
    """

    name: str
    urdf: Path
    package_dirs: tuple[str, ...]


def robots_folder() -> Path:
    """The installed ``…/share/example-robot-data/robots`` folder.

    Raises:
        MissingPackageError: If ``example-robot-data`` is not installed (the message names
            the extra that installs it).
    """
    try:
        dist = importlib.metadata.distribution(DISTRIBUTION)
    except importlib.metadata.PackageNotFoundError:
        raise MissingPackageError(DISTRIBUTION, EXTRA, "public robots by name") from None
    folder = Path(os.fspath(dist.locate_file(_ROBOTS)))
    if not folder.is_dir():
        raise MissingPackageError(DISTRIBUTION, EXTRA, f"its robots folder {folder}")
    return folder


@cache
def _catalogue(folder: Path) -> dict[str, Path]:
    files = sorted(folder.glob("*/*/*.urdf"))
    named = {(folder / rel).resolve(): name for name, rel in NAMES.items()}
    out: dict[str, Path] = {}
    for path in files:
        name = named.get(path.resolve())
        if name is None:
            name = path.stem.lower().replace("-", "_").replace(".", "_")
            if name in out or name in NAMES:
                name = f"{path.parts[-3].removesuffix('_description')}_{name}"
        out[name] = path
    return dict(sorted(out.items()))


def robot_names() -> list[str]:
    """The names of the installed descriptions, sorted (raises MissingPackageError)."""
    return list(_catalogue(robots_folder()))


def public_robot(name: str) -> PublicRobot:
    """The description called ``name`` and the folder of its meshes.

    Raises:
        MissingPackageError: If ``example-robot-data`` is not installed.
        ChoiceError: If ``name`` is not one of :func:`robot_names` (listed).
    """
    folder = robots_folder()
    catalogue = _catalogue(folder)
    if name not in catalogue:
        raise ChoiceError("public robot", name, list(catalogue))
    return PublicRobot(name, catalogue[name], (str(folder.parent.parent),))


def load(name: str, **options) -> RobotModel:
    """The :class:`~rbc.model.RobotModel` of the public robot ``name``.

    Args:
        name: One of :func:`robot_names`.
        **options: Keyword arguments of :meth:`rbc.model.RobotModel.from_urdf` (``base``,
            ``armature``, ``joint_limits``).
    """
    return RobotModel.from_urdf(public_robot(name).urdf, **options)
