"""Views of robots and their runs (Meshcat): live in a local server, or one offline HTML page."""

from rbc.exceptions import MeshNotFoundError, PortInUseError, ServerStartError, ViewerError
from viz.meshcat_view import LiveView, render_html, serve, write_html
from viz.playback import Playback
from viz.scene import Scene, SceneStyle
from viz.server import MeshcatServer

__all__ = [
    "LiveView",
    "MeshNotFoundError",
    "MeshcatServer",
    "Playback",
    "PortInUseError",
    "Scene",
    "SceneStyle",
    "ServerStartError",
    "ViewerError",
    "render_html",
    "serve",
    "write_html",
]
