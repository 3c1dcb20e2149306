"""Show a run of any URDF robot in Meshcat: live in a local server, or as one HTML file.

Example::

    from rbc.model import RobotModel
    from viz import Playback, serve, write_html

    robot = RobotModel.from_urdf("urdf/prosthesis.urdf")
    write_html(robot, playback, "walk.html")          # offline, plays when opened
    view = serve(robot, playback, loop=True)          # prints http://127.0.0.1:7000/static/
"""

from __future__ import annotations

import os
import tempfile
import time
from collections.abc import Callable, Sequence
from typing import Protocol

from rbc.exceptions import ViewerError
from viz.animation import record_animation
from viz.playback import Playback
from viz.scene import Scene, SceneStyle
from viz.server import MeshcatServer


class RobotLike(Protocol):
    """What the viewer needs of a robot: :class:`rbc.model.RobotModel` has it."""

    model: object  # pinocchio.Model
    path: str | None


def urdf_path(robot: RobotLike) -> str:
    """The URDF path of ``robot``; raises ViewerError when it has none."""
    path = getattr(robot, "path", None)
    if path is None:
        raise ViewerError("the robot has no URDF path; build it with RobotModel.from_urdf(path)")
    return os.fspath(path)


class LiveView:
    """A running local Meshcat server showing one playback.

    Attributes:
        url: Viewer page, on ``host`` (127.0.0.1 by default).
        server: The :class:`~viz.server.MeshcatServer`.
        scene: The :class:`~viz.scene.Scene` in it.
    """

    def __init__(self, server: MeshcatServer, scene: Scene, fps: float) -> None:
        self.server = server
        self.scene = scene
        self.url = server.url
        self.fps = fps

    def play(self, *, loop: bool = False, realtime: bool = True) -> None:
        """Play the run once (or forever with ``loop``; stop with Ctrl-C).

        Args:
            loop: Start over after the last sample, until interrupted.
            realtime: Pace frames by the wall clock; ``False`` sends them at once.
        """
        playback, vis = self.scene.playback, self.server.visualizer
        frame_period = 1.0 / self.fps  # [s]
        while True:
            start = time.monotonic()
            clock, first = 0.0, True
            while clock <= playback.duration + 1e-9:
                k = playback.index_at(float(playback.t[0]) + clock)
                self.scene.apply(vis, k, clock, first=first)
                first = False
                if realtime:
                    clock = time.monotonic() - start
                    next_frame = (int(clock / frame_period) + 1) * frame_period
                    time.sleep(max(next_frame - clock, 0.0))
                    clock = time.monotonic() - start
                else:
                    clock += frame_period
            k_last = playback.n_samples - 1
            self.scene.apply(vis, k_last, playback.duration)
            if not loop:
                return

    def close(self) -> None:
        """Stop the server."""
        self.server.close()

    def __enter__(self) -> LiveView:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


def serve(
    robot: RobotLike,
    playback: Playback,
    *,
    port: int | None = None,
    host: str = "127.0.0.1",
    loop: bool = False,
    realtime: bool = True,
    fps: float = 30.0,
    package_dirs: Sequence[str] | None = None,
    style: SceneStyle | None = None,
    announce: Callable[[str], None] | None = print,
    notice: Callable[[str], None] | None = None,
) -> LiveView:
    """Start a local Meshcat server, print its URL and play ``playback`` in it.

    Never opens a browser and needs no display. The server keeps running after the
    play (showing the last sample) until :meth:`LiveView.close` or interpreter exit.

    Args:
        robot: A robot built from a URDF (``.model`` and ``.path``), e.g.
            :class:`rbc.model.RobotModel`.
        playback: The run to show.
        port: HTTP port of the viewer; ``None`` takes the first free one from 7000.
        host: Interface to listen on; the default keeps the viewer local.
        loop: Play forever (until Ctrl-C) instead of once.
        realtime: Pace the play by the wall clock.
        fps: Frames sent per second of playback [1/s].
        package_dirs: Folders searched for ``package://`` meshes.
        style: Sizes and colours of belt, arrow, ghost and labels.
        announce: Called with the URL once the scene is loaded (``None``: silent).
        notice: Called with one line if missing meshes are drawn as capsules (default:
            stderr).

    Returns:
        The live view; its ``url`` is the viewer page.

    Raises:
        PortInUseError: If ``port`` is taken.
    """
    server = MeshcatServer(host=host, port=port)
    try:
        scene = _scene(server.visualizer, robot, playback, package_dirs, style, notice)
        view = LiveView(server, scene, fps)
        view.scene.apply(server.visualizer, 0, 0.0, first=True)
        if announce is not None:
            announce(f"Meshcat viewer: {server.url}")
        view.play(loop=loop, realtime=realtime)
    except BaseException:
        server.close()
        raise
    return view


def _scene(vis, robot: RobotLike, playback: Playback, package_dirs, style, notice) -> Scene:
    """The :class:`Scene` of ``robot`` (its model and URDF) playing ``playback`` in ``vis``."""
    return Scene(
        vis,
        robot.model,
        urdf_path(robot),
        playback,
        package_dirs=package_dirs,
        style=style,
        notice=notice,
    )


def render_html(
    robot: RobotLike,
    playback: Playback,
    *,
    fps: float = 30.0,
    loop: bool = True,
    package_dirs: Sequence[str] | None = None,
    style: SceneStyle | None = None,
    notice: Callable[[str], None] | None = None,
) -> str:
    """The self-contained animated page of ``playback`` (see :func:`write_html`), as text.

    Args:
        robot: A robot built from a URDF (``.model`` and ``.path``).
        playback: The run to show.
        fps: Keyframe rate of the animation [1/s].
        loop: Repeat the animation forever; ``False`` plays it once.
        package_dirs: Folders searched for ``package://`` meshes.
        style: Sizes and colours of belt, arrow, ghost and labels.
        notice: Called with one line if missing meshes are drawn as capsules (default:
            stderr).
    """
    if not fps > 0.0:
        raise ViewerError(f"fps must be positive, got {fps}")
    with MeshcatServer() as server:
        vis = server.visualizer
        scene = _scene(vis, robot, playback, package_dirs, style, notice)
        # no still pose: animated properties must keep their defaults (see Scene._create_hud)
        animation = record_animation(scene, vis, fps)
        vis.set_animation(animation, play=True, repetitions=float("inf") if loop else 1)
        return vis.static_html()


def write_html(
    robot: RobotLike, playback: Playback, path: str | os.PathLike, fps: float = 30.0, **options
) -> str:
    """Write one HTML file that shows ``playback`` animated, offline, in any browser.

    The Meshcat viewer's JavaScript and every object are inlined; the page loads
    nothing from the network and starts playing when opened. The file is written to
    a temporary file next to ``path`` and renamed, so readers never see half a page.

    Args:
        robot: A robot built from a URDF (``.model`` and ``.path``).
        playback: The run to show.
        path: Output file (e.g. ``walk.html``).
        fps: Keyframe rate of the animation [1/s].
        **options: ``loop``, ``package_dirs``, ``style``, ``notice`` of :func:`render_html`.

    Returns:
        The path written.
    """
    html = render_html(robot, playback, fps=fps, **options)
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    handle, temporary = tempfile.mkstemp(prefix=".tmp-", suffix=".html", dir=folder)
    try:
        with os.fdopen(handle, "w", encoding="utf-8") as file:
            file.write(html)
        os.chmod(temporary, 0o644)  # mkstemp makes it private; a page is for sharing
        os.replace(temporary, path)
    except BaseException:
        if os.path.exists(temporary):
            os.unlink(temporary)
        raise
    return path
