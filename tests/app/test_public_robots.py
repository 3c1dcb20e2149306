"""Public robots by name (example-robot-data), their meshes, and the public-robot table."""

from __future__ import annotations

import importlib.metadata
import json
import os
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pytest

from app import public_robots
from app.public_robots import load, public_robot, robot_names
from rbc.exceptions import ChoiceError, MissingPackageError
from tests.utils import PUBLIC_URDF, track_main
from viz.geometry import mesh_candidates

REPO = Path(__file__).resolve().parents[2]
CHROMIUM = "/usr/bin/chromium"

try:
    importlib.metadata.distribution(public_robots.DISTRIBUTION)
    INSTALLED = True
except importlib.metadata.PackageNotFoundError:
    INSTALLED = False

needs_package = pytest.mark.skipif(not INSTALLED, reason="the 'robots' extra is not installed")


def _one_line(code, err: str) -> str:
    assert code != 0 and "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    return lines[0]


@needs_package
def test_names_are_those_of_example_robot_data_load():
    """The loader's usual names resolve to the package's files, and every file has a name."""
    names = robot_names()
    for name in ("ur5", "panda", "talos_arm", "solo12", "tiago", "allegro_right_hand"):
        assert name in names
    assert public_robot("ur5").urdf.name == "ur5_robot.urdf"
    assert public_robot("talos_arm").urdf.name == "talos_left_arm.urdf"
    folder = public_robots.robots_folder()
    assert len(names) == len(list(folder.glob("*/*/*.urdf")))
    assert load("ur5").n == 6


@needs_package
def test_every_mesh_of_a_named_robot_resolves_in_its_package_dirs():
    """UR5's and Panda's package:// meshes are all found in the folders public_robot gives."""
    for name in ("ur5", "panda"):
        robot = public_robot(name)
        meshes = [m.get("filename") for m in ET.parse(robot.urdf).getroot().iter("mesh")]
        assert meshes
        for filename in meshes:
            found = mesh_candidates(filename, str(robot.urdf), robot.package_dirs)
            assert any(os.path.isfile(p) for p in found), filename


@needs_package
def test_unknown_name_lists_the_valid_names(capsys):
    """A wrong name: ChoiceError listing the names; from the command line, one line."""
    with pytest.raises(ChoiceError, match=r"'ur55'.*'ur5'"):
        public_robot("ur55")
    line = _one_line(*track_main(["--robot", "ur55", "--reference", "auto"], capsys)[::2])
    assert "'ur55'" in line and "'panda'" in line


def test_missing_package_names_the_extra(monkeypatch, capsys):
    """Without example-robot-data: one line naming the package and the extra."""

    def absent(name):
        raise importlib.metadata.PackageNotFoundError(name)

    monkeypatch.setattr(public_robots.importlib.metadata, "distribution", absent)
    with pytest.raises(MissingPackageError, match=r"example-robot-data.*'robots' extra"):
        public_robot("ur5")
    line = _one_line(*track_main(["--robot", "ur5", "--reference", "auto"], capsys)[::2])
    assert "rbc-prosthesis[robots]" in line


def test_urdf_or_robot_is_required_but_not_both(capsys):
    """Neither or both of --urdf and --robot: one argparse line."""
    for argv in (
        ["--reference", "auto"],
        ["--robot", "ur5", "--urdf", str(PUBLIC_URDF / "ur5.urdf"), "--reference", "auto"],
    ):
        line = _one_line(*track_main(argv, capsys)[::2])
        assert "--urdf PATH or --robot NAME" in line


def test_both_problems_of_a_bravo_like_arm_are_named_with_both_fixes(capsys):
    """A massless jaw with effort 0: one line, both problems, --armature and effort_limit."""
    argv = ["--urdf", str(PUBLIC_URDF / "bravo7_like.urdf"), "--reference", "auto"]
    line = _one_line(*track_main(argv, capsys)[::2])
    assert "2 problems" in line
    assert "'jaw_joint' moves no inertia" in line and "have mass 0" in line
    assert "'jaw_joint' has effort limit 0" in line
    assert "--armature" in line and "effort_limit in a --tuning TOML" in line


@needs_package
def test_icub_is_refused_in_one_line_naming_its_point_mass_head(capsys):
    """The neck of iCub turns a head with <inertia> 0: M singular, one line with the fix."""
    argv = ["--robot", "icub", "--reference", "auto"]
    line = _one_line(*track_main(argv, capsys)[::2])
    assert "mass matrix M(q) is singular" in line and "neck_yaw" in line
    assert "'head'" in line and "point masses" in line and "--armature X" in line


def test_bullet_limits_option_is_named_and_works(capsys):
    """Lower > upper refused naming --joint-limits bullet; with it the arm runs."""
    argv = ["--urdf", str(PUBLIC_URDF / "bullet_limits.urdf"), "--reference", "auto"]
    assert "--joint-limits bullet" in _one_line(*track_main(argv, capsys)[::2])
    code, out, err = track_main(
        [*argv, "--joint-limits", "bullet", "--iterations", "1", "--duration", "0.3", "--json"],
        capsys,
    )
    assert code == 0, err
    assert json.loads(out)["joint_names"] == ["shoulder", "elbow"]


# --------------------------------------------------------------- the public-robot table
sys.path.insert(0, str(REPO / "bench"))
import public_robots as bench  # noqa: E402  (bench/public_robots.py)

#: The must-show reproductions: each tracks with --reference auto (defaults: 3 trials);
#: the fast subset runs by default, the larger two with --run-slow.
MUST_TRACK = (
    "mimic_order.urdf",
    "nao_hand_like.urdf",
    pytest.param("g1_dual_arm_like.urdf", marks=pytest.mark.slow),
    pytest.param("tiago_antenna_like.urdf", marks=pytest.mark.slow),
)


@pytest.mark.parametrize("urdf", MUST_TRACK)
def test_reproductions_track_with_the_automatic_reference(urdf):
    """Worst RMSE of the last trial < 0.01 and no saturation, as the table's verdict."""
    row = bench.run_one(["--urdf", str(PUBLIC_URDF / urdf)], [])
    assert row["verdict"] == "tracks", row
    assert row["rmse"] < bench.RMSE_TARGET and row["saturated"] == 0.0


def test_refusals_of_the_table_are_one_line_and_true_of_the_file():
    """Bravo-like: both problems; no moving joint: said so; neither a traceback."""
    bravo = bench.run_one(["--urdf", str(PUBLIC_URDF / "bravo7_like.urdf")], [])
    assert bravo["verdict"] == "refused" and "2 problems" in bravo["detail"]
    rotor = bench.run_one(["--urdf", str(PUBLIC_URDF / "quadrotor_base.urdf")], [])
    assert rotor["verdict"] == "refused" and "no moving joint" in rotor["detail"]


def test_table_rows_are_cached_and_only_missing_stale_or_named_rows_run(tmp_path, monkeypatch):
    """A rerun runs nothing; --stale runs the rows of other code; --rerun the named ones.

    ``run_one`` is replaced by a counter (the rows' content is not what is tested here),
    and two rows run at once (``jobs=2``) write their own files.
    """
    ran: list[str] = []

    def fake(source, extra):
        ran.append(source[1])
        return {"wall": 1.0, "code": 0, "notices": [], "verdict": "tracks", "rmse": 1e-5}

    monkeypatch.setattr(bench, "run_one", fake)
    runs = bench.plan(["twodofs.urdf", "ur5.urdf"], package=False)
    rows, count = bench.cached_rows(runs, tmp_path, jobs=2)
    assert count == 2 and sorted(ran) == sorted(r[2][1] for r in runs)
    assert len(list(tmp_path.glob("*.json"))) == 2
    assert all(row["code"] == bench.code_fingerprint() for *_, row in rows)
    ran.clear()
    assert bench.cached_rows(runs, tmp_path, jobs=2)[1] == 0 and not ran
    assert bench.cached_rows(runs, tmp_path, jobs=1, rerun=["ur5.urdf"])[1] == 1
    assert ran == [str(bench.FIXTURES / "ur5.urdf")]
    stale = next(tmp_path.glob("twodofs-*.json"))
    entry = json.loads(stale.read_text())
    stale.write_text(json.dumps({**entry, "code": "other"}))
    kept, count = bench.cached_rows(runs, tmp_path, jobs=1)
    codes = {label: row["code"] for label, _, _, row in kept}
    assert count == 0 and codes["twodofs.urdf"] == "other"  # kept, and said to be other code
    ran.clear()
    assert bench.cached_rows(runs, tmp_path, jobs=1, rerun="stale")[1] == 1
    assert ran == [str(bench.FIXTURES / "twodofs.urdf")]
    toml = bench.plan(["double_pendulum_continuous.urdf"], package=False)[0]
    other = (toml[0], toml[1], toml[2], [])
    assert bench.cache_path(tmp_path, *toml[::2], toml[3]) != bench.cache_path(
        tmp_path, *other[::2], other[3]
    )  # the options are part of a row's name


def test_share_of_valid_descriptions_leaves_out_refusals_of_the_file_only():
    """Effort 0 or no moving joint: left out; a CARE failure or a divergence: counted."""
    plain = bench.PACKAGE_OPTIONS

    def row(verdict, detail=""):
        return ("x", "", plain, {"verdict": verdict, "detail": detail})

    rows = [
        row("tracks"),
        row("refused", "f.urdf: joint 'a' has effort limit 0; give <limit effort=...>"),
        row("refused", "f.urdf: robot 'r' has no moving joint (0 fixed joint(s))"),
        row("refused", "simulation diverged at t = 0.7 s: ..."),
        row("HANG"),
        ("x", "", [*plain, "--armature", "1e-4"], {"verdict": "tracks", "detail": ""}),
    ]
    assert bench.package_share(rows) == (1, 3)


# --------------------------------------------------------------- the page of a named robot
@needs_package
@pytest.mark.skipif(not os.path.exists(CHROMIUM), reason=f"{CHROMIUM} is absent")
def test_named_robot_page_draws_its_meshes_in_chromium(tmp_path, capsys):
    """--robot ur5 --html: the page holds UR5's 7 meshes (no capsule), and Chromium draws them.

    The UR5's joint caps are blue (≈ RGB 70, 110, 140); the capsule fallback is grey, so
    blue pixels mean the meshes were loaded and rendered.
    """
    from PIL import Image

    from tests.browser_utils import page_commands, screenshot, seek_page

    page = tmp_path / "page.html"
    argv = ["--robot", "ur5", "--reference", "auto", "--iterations", "1", "--duration", "0.2"]
    code, out, err = track_main([*argv, "--html", str(page)], capsys)
    assert code == 0, err
    assert "not found" not in out + err
    html = page.read_text(encoding="utf-8")
    objects = [c for c in page_commands(html) if c.get("type") == "set_object"]
    paths = [c["path"] for c in objects if c["object"]["object"]["type"] == "_meshfile_object"]
    capsules = [
        c for c in objects if c["path"].startswith("/meshcat/robot/") and "capsule" in c["path"]
    ]
    assert len(paths) == 7 and not capsules  # (the reference's ghost is drawn as capsules)
    still = tmp_path / "still.html"
    still.write_text(seek_page(html, 0.1), encoding="utf-8")
    png = tmp_path / "still.png"
    screenshot(still, png, tmp_path / "profile", 2000)
    rgb = np.asarray(Image.open(png).convert("RGB")).astype(int)
    blue = (rgb[..., 2] - rgb[..., 0] > 40) & (rgb[..., 2] > 90)
    assert blue.sum() > 500, blue.sum()
