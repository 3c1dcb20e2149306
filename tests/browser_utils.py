"""Fixtures of the viewer tests: a synthetic walk, small URDFs, page decoding, Chromium."""

from __future__ import annotations

import base64
import os
import re
import subprocess
from pathlib import Path

import numpy as np
import umsgpack

from rbc.model import RobotModel
from viz import Playback

REPO = Path(__file__).resolve().parents[1]
PROSTHESIS_URDF = REPO / "urdf" / "prosthesis.urdf"
CHROMIUM = "/usr/bin/chromium"
#: Belt plane S_z of the test bench [m].
PLANE_HEIGHT = -0.905

CHROMIUM_FLAGS = (
    "--headless",
    "--no-sandbox",
    "--use-gl=angle",
    "--use-angle=swiftshader",
    "--enable-unsafe-swiftshader",
    "--disable-gpu-sandbox",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--no-first-run",
    "--disable-quic",
    "--host-resolver-rules=MAP * ~NOTFOUND",  # the page must not need the network
    "--window-size=800,600",
)


def walk_playback(
    robot: RobotModel, duration: float = 2.0, rate: float = 100.0, belt_speed: float = 1.0
) -> Playback:
    """Sinusoidal 1 Hz walk of the leg with reference, ground force, belt and phase.

    q(t) = (0.02 + 0.01 sin ωt, 1.3 + 0.3 sin ωt, 0.5 + 0.4 sin ωt); stance (force up to
    600 N) while sin ωt > 0, swing (zero force) otherwise.
    """
    t = np.arange(0.0, duration, 1.0 / rate)  # (N,) [s]
    omega = 2.0 * np.pi  # [rad/s]
    s = np.sin(omega * t)
    q = np.stack([0.02 + 0.01 * s, 1.3 + 0.3 * s, 0.5 + 0.4 * s], axis=1)  # (N, 3)
    q_ref = q + np.array([0.0, 0.05, 0.1])
    foot = np.array([robot.frame_placement(qk, "foot").translation for qk in q])  # (N, 3) [m]
    point = foot.copy()
    point[:, 2] = PLANE_HEIGHT
    force = np.zeros_like(point)  # (N, 3) [N]
    force[:, 2] = np.where(s > 0.0, 600.0 * s, 0.0)
    force[:, 0] = -0.1 * force[:, 2]
    phase = t % 1.0
    return Playback(t, q, q_ref, force, point, PLANE_HEIGHT, belt_speed, phase)


ARM_URDF = """<robot name="arm">
  <link name="base"><visual><geometry><cylinder radius="0.05" length="0.1"/></geometry>
    <material name="grey"><color rgba="0.5 0.5 0.5 1"/></material></visual></link>
  <link name="upper"><visual><geometry><mesh filename="{upper}" scale="2 2 2"/></geometry>
    </visual>{inertial}</link>
  <link name="fore"><visual><geometry><mesh filename="{fore}"/></geometry></visual>{inertial}
  </link>
  <joint name="shoulder" type="revolute"><parent link="base"/><child link="upper"/>
    <axis xyz="0 0 1"/><limit effort="1" velocity="1" lower="-3" upper="3"/></joint>
  <joint name="elbow" type="revolute"><parent link="upper"/><child link="fore"/>
    <origin xyz="0 0 0.3"/><axis xyz="1 0 0"/><limit effort="1" velocity="1" lower="-3" upper="3"/>
  </joint>
</robot>
"""

#: Each moving link of the arm: 0.5 kg, 0.15 m along z (the loader needs a mass matrix).
ARM_INERTIAL = """<inertial><origin xyz="0 0 0.15"/><mass value="0.5"/>
    <inertia ixx="1e-3" iyy="1e-3" izz="1e-4" ixy="0" ixz="0" iyz="0"/></inertial>"""

TRIANGLE_STL = """solid triangle
facet normal 0 0 1
outer loop
vertex 0 0 0
vertex 0.1 0 0
vertex 0 0.1 0
endloop
endfacet
endsolid triangle
"""


def write_arm(folder: Path, *, with_meshes: bool = True) -> Path:
    """A two-joint spatial arm whose links are STL meshes (relative and package:// paths)."""
    package = folder / "arm"
    (package / "meshes").mkdir(parents=True)
    if with_meshes:
        (package / "meshes" / "link.stl").write_text(TRIANGLE_STL)
    urdf = package / "arm.urdf"
    urdf.write_text(
        ARM_URDF.format(
            upper="meshes/link.stl", fore="package://arm/meshes/link.stl", inertial=ARM_INERTIAL
        )
    )
    return urdf


def page_commands(html: str) -> list[dict]:
    """Meshcat commands inlined in an exported page, decoded from their msgpack blobs."""
    blobs = re.findall(r'fetch\("data:application/octet-binary;base64,([^"]+)"\)', html)
    return [umsgpack.unpackb(base64.b64decode(blob)) for blob in blobs]


def animation_tracks(html: str) -> dict[tuple[str, str], list[dict]]:
    """Keys of every animation track of a page, by (object path, property)."""
    animations = [c for c in page_commands(html) if c["type"] == "set_animation"]
    tracks = {}
    for entry in animations[-1]["animations"]:
        for track in entry["clip"]["tracks"]:
            tracks[(entry["path"], track["name"].lstrip("."))] = track["keys"]
    return tracks


#: Script appended to an exported page by :func:`seek_page`; ``{count}`` and ``{time}`` filled.
_SEEK_SCRIPT = """<script>
(function () {{
  // The pane stays hidden until the animation has been paused and set to {time} s: a
  // screenshot taken any earlier is blank, never a moment chosen by the wall clock.
  var pane = document.getElementById("meshcat-pane");
  pane.style.visibility = "hidden";
  var handled = 0;
  var handle = viewer.handle_command_bytearray.bind(viewer);
  viewer.handle_command_bytearray = function (bytes) {{
    handle(bytes);
    handled += 1;
    if (handled === {count}) {{
      requestAnimationFrame(function () {{ requestAnimationFrame(seek); }});
    }}
  }};
  function seek() {{
    viewer.animator.pause();
    viewer.animator.seek({time});
    viewer.render();
    requestAnimationFrame(function () {{ pane.style.visibility = "visible"; }});
  }}
}})();
</script>
"""


def seek_page(html: str, time: float) -> str:
    """The exported page ``html``, its animation paused at ``time`` [s] once every command ran.

    The page's commands arrive through asynchronous ``fetch`` calls; the appended script
    counts them, then pauses the viewer's animator and seeks it to ``time`` (Meshcat's
    ``Animator.seek``), renders, and only then shows the 3-D pane.
    """
    count = html.count('fetch("data:application/octet-binary;base64,')
    if count == 0 or "var viewer = new MeshCat.Viewer" not in html:
        raise ValueError("not an exported Meshcat page (no viewer, no inlined commands)")
    head, body, tail = html.rpartition("</body>")
    if not body:
        raise ValueError("the page has no </body>")
    return head + _SEEK_SCRIPT.format(count=count, time=repr(float(time))) + body + tail


def screenshot(page: Path, png: Path, profile: Path, budget_ms: int, timeout: float = 90.0) -> None:
    """Render ``page`` in headless Chromium (SwiftShader WebGL) after ``budget_ms`` virtual ms."""
    command = [
        CHROMIUM,
        *CHROMIUM_FLAGS,
        f"--user-data-dir={profile}",
        f"--screenshot={png}",
        f"--virtual-time-budget={budget_ms}",
        page.resolve().as_uri(),
    ]
    result = subprocess.run(
        command,
        capture_output=True,
        text=True,
        timeout=timeout,
        env={**os.environ, "HOME": str(profile)},
    )
    if result.returncode != 0 or not png.is_file():
        raise RuntimeError(f"chromium failed ({result.returncode}): {result.stderr[-2000:]}")
