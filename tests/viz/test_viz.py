"""Tests of the Meshcat viewer: playback checks, HTML export, live server, meshes."""

from __future__ import annotations

import os
import re
import socket
import urllib.request

import numpy as np
import pinocchio as pin
import pytest

from rbc.exceptions import ParameterError, StateShapeError
from rbc.model import RobotModel
from tests.browser_utils import (
    PROSTHESIS_URDF,
    animation_tracks,
    page_commands,
    walk_playback,
    write_arm,
)
from viz import (
    MeshcatServer,
    MeshNotFoundError,
    Playback,
    PortInUseError,
    SceneStyle,
    render_html,
    serve,
    write_html,
)
from viz.geometry import check_meshes, default_package_dirs, load_visual_model

#: Namespace URIs that appear as strings inside three.js; they are not fetched.
_NAMESPACE_URIS = {"http://www.w3.org/1999/xhtml", "http://www.w3.org/2000/svg"}


@pytest.fixture(scope="module")
def leg() -> RobotModel:
    return RobotModel.from_urdf(PROSTHESIS_URDF)


@pytest.fixture(scope="module")
def walk(leg: RobotModel) -> Playback:
    return walk_playback(leg)


@pytest.fixture(scope="module")
def walk_html(leg: RobotModel, walk: Playback) -> str:
    return render_html(leg, walk, fps=30)


# ------------------------------------------------------------------- Playback
def _fields(n: int = 5) -> dict:
    return {"t": np.linspace(0.0, 1.0, n), "q": np.zeros((n, 3))}


@pytest.mark.parametrize(
    ("field", "value", "message"),
    [
        ("q", np.zeros((4, 3)), "'q' has shape (4, 3), expected (5, any)"),
        ("q", np.zeros(5), "'q' has shape (5,), expected (5, any)"),
        ("q_ref", np.zeros((5, 2)), "'q_ref' has shape (5, 2), expected (5, 3)"),
        ("contact_force", np.zeros((5, 2)), "'contact_force' has shape (5, 2), expected (5, 3)"),
        ("contact_point", np.zeros((6, 3)), "'contact_point' has shape (6, 3), expected (5, 3)"),
        ("phase", np.zeros((5, 1)), "'phase' has shape (5, 1), expected (5,)"),
        ("t", np.zeros((5, 1)), "'t' has shape (5, 1), expected (any,)"),
    ],
)
def test_playback_wrong_shape_names_field_and_shapes(field, value, message):
    """A wrong shape raises StateShapeError naming the field, its shape and the expected one."""
    with pytest.raises(StateShapeError) as info:
        Playback(**{**_fields(), field: value})
    assert message in str(info.value)


@pytest.mark.parametrize(
    ("fields", "message"),
    [
        ({"t": np.array([0.0, 0.1, 0.1, 0.3, 0.4])}, "strictly increasing"),
        ({"q": np.full((5, 3), np.nan)}, "'q' contains NaN"),
        ({"phase": np.full(5, 1.5)}, "'phase' must lie in [0, 1]"),
        ({"belt_speed": float("inf")}, "belt_speed must be finite"),
    ],
)
def test_playback_bad_values_raise_parameter_error(fields, message):
    """Non-increasing time, NaN, a phase outside [0, 1] or an infinite speed are refused."""
    with pytest.raises(ParameterError) as info:
        Playback(**{**_fields(), **fields})
    assert message in str(info.value)


def test_playback_owns_read_only_copies():
    """The playback copies its arrays and makes them read-only."""
    q = np.zeros((5, 3))
    playback = Playback(np.linspace(0.0, 1.0, 5), q)
    q[0, 0] = 1.0
    assert playback.q[0, 0] == 0.0
    with pytest.raises(ValueError):
        playback.q[0, 0] = 2.0


def test_playback_index_at_is_last_sample_at_or_before():
    """index_at(t) is the last sample not after t, clipped to the run."""
    playback = Playback(np.array([0.0, 0.5, 1.0]), np.zeros((3, 1)))
    assert [playback.index_at(x) for x in (-1.0, 0.0, 0.49, 0.5, 0.99, 5.0)] == [0, 0, 0, 1, 1, 2]


def test_configuration_width_must_match_robot(leg, tmp_path):
    """A playback with the wrong number of joints is refused before any page is written."""
    playback = Playback(np.linspace(0.0, 1.0, 4), np.zeros((4, 2)))
    with pytest.raises(StateShapeError, match=r"expected \(4, 3\)"):
        write_html(leg, playback, tmp_path / "bad.html")
    assert not list(tmp_path.iterdir())


# ----------------------------------------------------------------- HTML export
def test_html_is_self_contained(walk_html):
    """The page references nothing on the network: no http(s) src/href/url/import/fetch."""
    assert "<html>" in walk_html
    assert "MeshCat.Viewer" in walk_html
    referencing = re.compile(
        r"""(?:src|href|action)\s*=\s*["']?\s*(?:https?:)?//|url\(\s*["']?(?:https?:)?//"""
        r"""|import\s*\(?\s*["']https?://|fetch\(\s*["']https?://""",
        re.IGNORECASE,
    )
    assert not referencing.findall(walk_html)
    assert not re.findall(r"<script[^>]*\ssrc\s*=", walk_html, re.IGNORECASE)
    assert not re.findall(r"<link[^>]*>", walk_html, re.IGNORECASE)
    uris = set(re.findall(r"https?://[^\s\"'<>()]+", walk_html))
    assert uris <= _NAMESPACE_URIS, uris - _NAMESPACE_URIS


def test_html_contains_animation_of_robot_belt_arrow_and_clock(walk, walk_html):
    """The page plays on open and keys the robot, ghost, belt, arrow and labels."""
    animation = [c for c in page_commands(walk_html) if c["type"] == "set_animation"]
    assert len(animation) == 1
    assert animation[0]["options"]["play"] is True
    tracks = animation_tracks(walk_html)
    n_frames = int(np.floor(walk.duration * 30 + 1e-9)) + 1
    for path in (
        "/meshcat/robot/visuals/thigh_0",
        "/meshcat/robot/visuals/shank_0",
        "/meshcat/reference/visuals/shank_0",
        "/meshcat/force/shaft",
    ):
        keys = tracks[(path, "position")]
        assert len(keys) == n_frames
        assert keys[-1]["time"] == n_frames - 1
    assert (("/meshcat/hud/time/012", "visible")) in tracks
    assert (("/meshcat/hud/phase/10", "visible")) in tracks
    assert (("/meshcat/belt/stripes", "position")) in tracks


def test_every_label_track_spans_the_whole_animation(walk_html):
    """Each label is keyed at the first and last frame (meshcat loops clips separately)."""
    tracks = animation_tracks(walk_html)
    last = max(k["time"] for k in tracks[("/meshcat/robot/visuals/thigh_0", "position")])
    labels = [keys for (path, _), keys in tracks.items() if "/hud/" in path and "bar" not in path]
    assert labels
    for keys in labels:
        assert keys[0]["time"] == 0 and keys[-1]["time"] == last


def test_one_time_label_visible_per_frame(walk_html):
    """At every frame exactly one time label and one phase label are shown."""
    tracks = animation_tracks(walk_html)
    last = int(max(k["time"] for k in tracks[("/meshcat/robot/visuals/thigh_0", "position")]))
    for kind in ("time", "phase"):
        shown = np.zeros(last + 1, dtype=int)
        for (path, _prop), keys in tracks.items():
            if f"/hud/{kind}/" not in path:
                continue
            times = np.array([k["time"] for k in keys])
            values = np.array([k["value"] for k in keys])
            index = np.searchsorted(times, np.arange(last + 1), side="right") - 1  # discrete
            shown += values[index].astype(int)
        assert np.all(shown == 1), kind


def test_belt_moves_at_belt_speed_and_wraps_without_interpolation(walk, walk_html):
    """Stripes advance by −v/fps per frame; each wrap is a jump of one spacing in < 1e-3 frame."""
    keys = animation_tracks(walk_html)[("/meshcat/belt/stripes", "position")]
    times = np.array([k["time"] for k in keys])  # [frames]
    x = np.array([k["value"][0] for k in keys])  # [m]
    spacing = SceneStyle().stripe_spacing
    assert np.all(np.diff(times) > 0.0)
    assert np.all((x <= 1e-12) & (x > -spacing - 1e-12))
    velocity = np.diff(x) / (np.diff(times) / 30.0)  # [m/s]
    jumps = np.abs(np.diff(x)) > spacing / 2
    whole = np.diff(times) > 0.5  # the tiny intervals beside a wrap move < 1 mm
    assert np.allclose(velocity[whole & ~jumps], -walk.belt_speed, rtol=1e-2)
    assert np.all(np.diff(times)[jumps] < 1e-2)
    assert jumps.sum() == int(walk.belt_speed * walk.duration // spacing)


def test_force_arrow_hidden_exactly_when_force_is_zero(walk, walk_html):
    """The arrow is visible at a frame iff the force there is at least force_min."""
    keys = animation_tracks(walk_html)[("/meshcat/force", "visible")]
    for key in keys:
        k = walk.index_at(walk.t[0] + key["time"] / 30.0)
        magnitude = np.linalg.norm(walk.contact_force[k])
        assert key["value"] == bool(magnitude >= SceneStyle().force_min)


def test_write_html_is_atomic_and_readable(leg, walk, tmp_path):
    """write_html leaves only the page (no temporary file), readable by others."""
    path = write_html(leg, walk, tmp_path / "walk.html", fps=10)
    assert os.listdir(tmp_path) == ["walk.html"]
    assert os.stat(path).st_mode & 0o044 == 0o044
    with open(path, encoding="utf-8") as file:
        assert "set_animation" not in file.read(200)  # the scene is base64, not plain text


def test_any_urdf_robot_with_meshes(tmp_path):
    """A spatial arm with STL meshes (relative and package:// paths) exports a page."""
    urdf = write_arm(tmp_path)
    robot = RobotModel.from_urdf(urdf)
    t = np.linspace(0.0, 1.0, 11)
    html = render_html(robot, Playback(t, np.stack([t, -t], axis=1)), fps=10)
    objects = [c for c in page_commands(html) if c["type"] == "set_object"]
    mesh_paths = [c["path"] for c in objects if "visuals" in c["path"]]
    assert len(mesh_paths) == 3
    assert ("/meshcat/robot/visuals/fore_0", "position") in animation_tracks(html)


def test_missing_meshes_fall_back_to_capsules_with_a_notice(tmp_path):
    """Missing mesh files: the page is written with capsules and one notice names a mesh."""
    urdf = write_arm(tmp_path, with_meshes=False)
    robot = RobotModel.from_urdf(urdf)
    playback = Playback(np.array([0.0, 1.0]), np.zeros((2, 2)), q_ref=np.zeros((2, 2)))
    notices = []
    write_html(robot, playback, tmp_path / "arm.html", notice=notices.append)
    assert len(notices) == 1 and "meshes/link.stl" in notices[0]
    assert "--package-dir" in notices[0]
    html = (tmp_path / "arm.html").read_text(encoding="utf-8")
    paths = [c["path"] for c in page_commands(html) if c["type"] == "set_object"]
    assert any("upper_capsule" in p for p in paths) and any("fore_" in p for p in paths)
    with pytest.raises(MeshNotFoundError, match=r"meshes/link\.stl"):  # the strict check
        check_meshes(str(urdf), default_package_dirs(str(urdf)))


def test_capsules_join_consecutive_joint_frames(tmp_path):
    """Each fallback capsule spans its link frame to the next joint: its ends are joint origins."""
    urdf = write_arm(tmp_path, with_meshes=False)
    robot = RobotModel.from_urdf(urdf)
    geometry = load_visual_model(robot.model, str(urdf), notice=lambda text: None)
    data, gdata = robot.model.createData(), geometry.createData()
    q = np.array([0.4, -0.7])
    pin.forwardKinematics(robot.model, data, q)
    pin.updateGeometryPlacements(robot.model, data, geometry, gdata)
    upper = next(k for k, g in enumerate(geometry.geometryObjects) if g.name == "upper_capsule_0")
    placement = gdata.oMg[upper]
    half = geometry.geometryObjects[upper].geometry.halfLength
    ends = [placement.act(np.array([0.0, 0.0, s * half])) for s in (-1.0, 1.0)]
    joints = [data.oMi[robot.model.getJointId(j)].translation for j in ("shoulder", "elbow")]
    np.testing.assert_allclose(sorted(map(tuple, ends)), sorted(map(tuple, joints)), atol=1e-9)


# ----------------------------------------------------------------- live server
def test_live_server_is_local_and_serves_the_viewer(leg, walk):
    """serve() listens on 127.0.0.1, returns that URL and serves the viewer page there."""
    printed = []
    view = serve(leg, walk, realtime=False, announce=printed.append)
    try:
        assert re.fullmatch(r"http://127\.0\.0\.1:\d+/static/", view.url)
        assert printed == [f"Meshcat viewer: {view.url}"]
        assert view.server.zmq_url.startswith("tcp://127.0.0.1:")
        with urllib.request.urlopen(view.url, timeout=10) as response:
            assert b"<title>MeshCat</title>" in response.read()
    finally:
        view.close()
    assert not view.server.running


def test_port_in_use_is_a_clear_error(leg, walk):
    """Asking for a port another process listens on raises PortInUseError naming it."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        with pytest.raises(PortInUseError, match=f"port {port} on 127.0.0.1 is already in use"):
            serve(leg, walk, port=port, realtime=False, announce=None)


def test_requested_free_port_is_used():
    """A free port given explicitly is the port of the URL."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    with MeshcatServer(port=port) as server:
        assert server.url == f"http://127.0.0.1:{port}/static/"


def test_animated_properties_have_no_static_commands(walk_html):
    """Static commands never contradict the animation's first frame.

    The page replays its commands asynchronously and Three.js' mixer writes a value only
    when it changes from the mixer's last write, so a static command on an animated
    property (e.g. hiding a label) could win over the animation for good. No animated
    property gets a static set_property; a static set_transform is the frame-0 pose.
    """
    tracks = animation_tracks(walk_html)
    for command in page_commands(walk_html):
        path = command.get("path")
        if command["type"] == "set_property":
            assert (path, command["property"]) not in tracks, path
        elif command["type"] == "set_transform" and (path, "position") in tracks:
            position = np.array(command["matrix"][12:15])  # column-major 4 × 4
            first = np.array(tracks[(path, "position")][0]["value"])
            assert np.allclose(position, first, atol=1e-9), path
