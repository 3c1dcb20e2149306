"""Visual geometry of a URDF robot, with every mesh file checked before Pinocchio loads it."""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence

import pinocchio as pin

from rbc.exceptions import MeshNotFoundError, ViewerError


def default_package_dirs(urdf_path: str) -> list[str]:
    """Folders searched for ``package://`` meshes: URDF folder, its parent, ROS_PACKAGE_PATH."""
    folder = os.path.dirname(os.path.abspath(urdf_path))
    dirs = [folder, os.path.dirname(folder)]
    dirs += [d for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    return dirs


def mesh_candidates(filename: str, urdf_path: str, package_dirs: Sequence[str]) -> list[str]:
    """Paths where the mesh ``filename`` of a URDF may be, in search order.

    Args:
        filename: The ``<mesh filename=...>`` attribute: ``package://pkg/rest``,
            ``file:///abs``, an absolute path or a path relative to the URDF.
        urdf_path: The URDF file.
        package_dirs: Folders that contain packages (``pkg/rest``) or are the package.
    """
    if filename.startswith("package://"):
        relative = filename[len("package://") :]
        package, _, rest = relative.partition("/")
        candidates = [os.path.join(d, relative) for d in package_dirs]
        candidates += [
            os.path.join(d, rest) for d in package_dirs if os.path.basename(d) == package
        ]
        return candidates
    if filename.startswith("file://"):
        return [filename[len("file://") :]]
    if os.path.isabs(filename):
        return [filename]
    return [os.path.join(os.path.dirname(os.path.abspath(urdf_path)), filename)]


def check_meshes(urdf_path: str, package_dirs: Sequence[str]) -> None:
    """Raise :class:`MeshNotFoundError` for the first visual mesh that is not a file.

    Raises:
        MeshNotFoundError: Naming the mesh as written in the URDF and the paths tried.
        ViewerError: If the URDF is not well-formed XML.
    """
    try:
        root = ET.parse(urdf_path).getroot()
    except (OSError, ET.ParseError) as exc:
        raise ViewerError(f"{urdf_path}: cannot read the URDF: {exc}") from exc
    for visual in root.iter("visual"):
        for mesh in visual.iter("mesh"):
            filename = mesh.get("filename", "")
            candidates = mesh_candidates(filename, urdf_path, package_dirs)
            if not any(os.path.isfile(c) for c in candidates):
                raise MeshNotFoundError(urdf_path, filename, candidates)


def load_visual_model(
    model: pin.Model, urdf_path: str, package_dirs: Sequence[str] | None = None
) -> pin.GeometryModel:
    """Visual geometry of the robot ``model`` built from ``urdf_path``.

    Args:
        model: The kinematic model built from the same URDF.
        urdf_path: The URDF file.
        package_dirs: Folders searched for ``package://`` meshes; default
            :func:`default_package_dirs`.

    Raises:
        MeshNotFoundError: If a visual mesh file is missing.
        ViewerError: If Pinocchio cannot build the geometry for another reason.
    """
    dirs = list(package_dirs) if package_dirs is not None else default_package_dirs(urdf_path)
    check_meshes(urdf_path, dirs)
    try:
        return pin.buildGeomFromUrdf(model, urdf_path, pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError) as exc:
        message = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        raise ViewerError(f"{urdf_path}: cannot build the visual geometry: {message}") from exc
