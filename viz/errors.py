"""Errors of the viewer: each a subclass of :class:`rbc.exceptions.RbcError`.

Control and simulation never import :mod:`viz`, so these live here rather than in
:mod:`rbc.exceptions`.
"""

from __future__ import annotations

from collections.abc import Iterable

from rbc.exceptions import RbcError


class ViewerError(RbcError):
    """Root of the viewer's errors: the scene or its server could not be made."""


class PortInUseError(ViewerError):
    """A requested Meshcat port on which another process is already listening."""

    def __init__(self, host: str, port: int) -> None:
        self.host = host
        self.port = port
        super().__init__(
            f"port {port} on {host} is already in use; pass another port, "
            "or port=None to pick a free one"
        )


class MeshNotFoundError(ViewerError):
    """A visual mesh of a URDF that is not a file in any of the searched places."""

    def __init__(self, urdf: str, filename: str, searched: Iterable[str]) -> None:
        self.urdf = urdf
        self.filename = filename
        self.searched = list(searched)
        super().__init__(
            f"{urdf}: mesh {filename!r} could not be found (looked in "
            f"{self.searched}); pass package_dirs=[...] that contain it"
        )


class ServerStartError(ViewerError):
    """The local Meshcat server process exited or did not answer in time."""
