"""A real headless Chromium (SwiftShader WebGL) renders the exported page of a walk.

Each screenshot is taken at a set animation time: the page is paused and seeked to it
(:func:`tests.browser_utils.seek_page`) and its 3-D pane stays hidden until then, so the
moment shown does not depend on how fast the machine loads the page.
"""

from __future__ import annotations

import math
import os
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from tests.browser_utils import CHROMIUM, screenshot, seek_page, walk_playback
from viz import MeshcatServer, Scene, write_html

pytestmark = pytest.mark.skipif(
    not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is absent (apt-get install chromium)"
)

WIDTH, HEIGHT = 800, 600
#: Animation times of the two screenshots [s]: 0.5 s apart in the 1 Hz walk, half-way
#: between two 30 fps keyframes (a key's own time is a rounding away from its neighbour).
MOMENTS = (9.5 / 30, 24.5 / 30)
#: Virtual-time budget of a screenshot [ms]: the seek is done by 100 ms (virtual time waits
#: for the inlined fetches); the moment itself is set by seeking, not by this budget.
BUDGET_MS = 2000
#: Colours of the phase bar (unlit MeshBasicMaterial): fill 0x2A9D8F, back 0xC8C8C8.
BAR_FILL, BAR_BACK = (42, 157, 143), (200, 200, 200)


def _is_orange(rgb: np.ndarray) -> np.ndarray:
    """Thigh pixels, rgba(0.90, 0.45, 0.10) under any shading: red high, blue low."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (r > 120) & (r - b > 90) & (g > 0.3 * r) & (g < 0.75 * r)


def _is_blue(rgb: np.ndarray) -> np.ndarray:
    """Shank pixels, rgba(0.10, 0.45, 0.90): blue high, red low (background is grey)."""
    r, g, b = (rgb[..., i].astype(int) for i in range(3))
    return (b > 120) & (b - r > 90) & (g > 0.25 * b) & (g < 0.8 * b)


def _project(points: np.ndarray, target: np.ndarray, distance: float) -> np.ndarray:
    """Pixel (column, row) of world points (m, 3) seen by the scene's side camera."""
    relative = points - target  # the scene root is shifted by −target; camera at (0, −d, 0)
    depth = distance + relative[:, 1]
    tan_half = math.tan(math.radians(75.0) / 2)
    ndc_x = relative[:, 0] / (depth * tan_half * WIDTH / HEIGHT)
    ndc_y = relative[:, 2] / (depth * tan_half)
    return np.stack([(ndc_x + 1) / 2 * WIDTH, (1 - ndc_y) / 2 * HEIGHT], axis=1)


def _segment_box(robot, playback, scene, start: str, end: str, margin: float = 35.0, q=None):
    """Pixel box (c0, r0, c1, r1) holding the link from ``start`` to ``end`` (all run or at q)."""
    points = []
    for pose in playback.q[::5] if q is None else [q]:
        for frame in (start, end):
            points.append(robot.frame_placement(pose, frame).translation)
    pixels = _project(np.array(points), scene.target, scene.camera_distance)
    low, high = pixels.min(axis=0) - margin, pixels.max(axis=0) + margin
    return (*low, *high)


def _inside(mask: np.ndarray, box) -> float:
    """Fraction of the mask's pixels inside the pixel box."""
    rows, columns = np.nonzero(mask)
    c0, r0, c1, r1 = box
    inside = (columns >= c0) & (columns <= c1) & (rows >= r0) & (rows <= r1)
    return float(inside.mean())


@pytest.fixture(scope="module")
def shots(tmp_path_factory, leg_model) -> dict:
    folder = tmp_path_factory.mktemp("browser")
    robot = leg_model
    playback = walk_playback(robot, duration=4.0)
    page = Path(write_html(robot, playback, folder / "walk.html"))
    with MeshcatServer() as server:  # the same scene, to know where its camera looks
        scene = Scene(server.visualizer, robot.model, str(robot.path), playback)
    html = page.read_text(encoding="utf-8")
    images = []
    for i, moment in enumerate(MOMENTS):
        still = folder / f"walk_{i}.html"
        still.write_text(seek_page(html, moment), encoding="utf-8")
        png = folder / f"walk_{i}.png"
        screenshot(still, png, folder / f"profile_{i}", BUDGET_MS)
        images.append(np.asarray(Image.open(png).convert("RGB")))
    return {
        "robot": robot,
        "playback": playback,
        "scene": scene,
        "images": images,
        "folder": folder,
    }


def test_screenshot_has_the_page_size(shots):
    """Chromium rendered an 800 × 600 page."""
    for image in shots["images"]:
        assert image.shape == (HEIGHT, WIDTH, 3)


def test_leg_is_drawn_where_the_side_camera_sees_it(shots):
    """Orange thigh and blue shank pixels exist, and lie where the links project."""
    robot, playback, scene = shots["robot"], shots["playback"], shots["scene"]
    thigh_box = _segment_box(robot, playback, scene, "hip", "shank")
    shank_box = _segment_box(robot, playback, scene, "shank", "foot")
    for image in shots["images"]:
        orange, blue = _is_orange(image), _is_blue(image)
        assert orange.sum() > 800, orange.sum()
        assert blue.sum() > 800, blue.sum()
        assert _inside(orange, thigh_box) > 0.95
        assert _inside(blue, shank_box) > 0.95
        # the thigh is above the shank on screen: the leg hangs from the hip
        assert np.nonzero(orange)[0].mean() < np.nonzero(blue)[0].mean()


def test_belt_is_drawn_below_the_leg(shots):
    """The dark belt spans much of the width at the projected plane height."""
    scene, playback = shots["scene"], shots["playback"]
    row = _project(
        np.array([[scene.target[0], 0.0, playback.plane_height]]),
        scene.target,
        scene.camera_distance,
    )[0, 1]
    for image in shots["images"]:
        band = image[int(row) - 25 : int(row) + 25].astype(int)
        dark = (band.max(axis=2) < 90).any(axis=0)  # columns with belt pixels
        assert dark.mean() > 0.5


def _bar_fraction(image: np.ndarray) -> float:
    """Filled fraction of the HUD's phase bar: fill columns / (fill + back columns)."""
    fill = (np.abs(image.astype(int) - BAR_FILL) <= 3).all(axis=2)
    back = (np.abs(image.astype(int) - BAR_BACK) <= 3).all(axis=2)
    rows = np.unique(np.nonzero(fill)[0])
    assert rows.size, "no phase bar drawn"
    band = slice(rows.min(), rows.max() + 1)
    fill_columns = fill[band].any(axis=0)
    back_columns = back[band].any(axis=0) & ~fill_columns
    return fill_columns.sum() / (fill_columns.sum() + back_columns.sum())


def test_each_screenshot_shows_its_own_moment(shots):
    """The phase bar reads the seeked time's phase, and each link is where it is then.

    The walk's phase is t mod 1 s, so the bar's filled fraction is the animation time
    (within 0.02: a pixel of the bar and the keyframe interpolation). The thigh's pixels
    lie in the box of the thigh at that moment, and nearer its own moment's projected
    mid-point than the other moment's.
    """
    robot, playback, scene = shots["robot"], shots["playback"], shots["scene"]
    middles = []
    for moment in MOMENTS:
        q = playback.q[playback.index_at(moment)]
        ends = np.array([robot.frame_placement(q, f).translation for f in ("hip", "shank")])
        middles.append(_project(ends, scene.target, scene.camera_distance).mean(axis=0))
    for i, (moment, image) in enumerate(zip(MOMENTS, shots["images"], strict=True)):
        assert _bar_fraction(image) == pytest.approx(moment % 1.0, abs=0.02), moment
        q = playback.q[playback.index_at(moment)]
        orange = _is_orange(image)
        assert _inside(orange, _segment_box(robot, playback, scene, "hip", "shank", q=q)) > 0.95
        rows, columns = np.nonzero(orange)
        centroid = np.array([columns.mean(), rows.mean()])
        own, other = (np.linalg.norm(centroid - middles[j]) for j in (i, 1 - i))
        assert own < other, (moment, own, other)


def test_two_moments_of_the_animation_differ(shots):
    """Screenshots 0.5 s apart differ: the leg, the belt stripes and the clock move."""
    first, second = (image.astype(int) for image in shots["images"])
    changed = np.abs(first - second).max(axis=2) > 40
    assert changed.mean() > 0.005, changed.mean()
    moved = _is_orange(shots["images"][0]) ^ _is_orange(shots["images"][1])
    assert moved.sum() > 200
