"""The generic tracking command: output contract, options and bad input."""

from __future__ import annotations

import importlib
import json

import numpy as np
import pytest

import urdf
from app.registry import TRACK_CONTROLLERS
from app.track import ContactSpec, check_finite_metrics, initial_state, track
from controllers.pd_sdre import PdSdre
from controllers.sdre import Sdre
from rbc.exceptions import ChoiceError, NonFiniteError
from robots.double_pendulum.urdf_gen import SHIPPED as PENDULUM_FILES
from robots.prr_mixed.urdf_gen import SHIPPED as ARM_FILES
from tests.utils import PUBLIC_URDF, run_module, track_main

KEYS = {"rmse", "rmse1_normalized", "rmsu", "rmsu_feedback", "iterations", "recoveries", "peak_grf"}
PENDULUM = str(PENDULUM_FILES.urdf_path)
PENDULUM_CSV = PENDULUM_FILES.reference_path
BASE = ["--urdf", PENDULUM, "--reference", str(PENDULUM_CSV)]


def _assert_one_line_error(code, err, *needles):
    assert code != 0
    assert "Traceback" not in err
    lines = [ln for ln in err.strip().splitlines() if ln.strip()]
    assert len(lines) == 1, err
    for needle in needles:
        assert needle in lines[0], lines[0]


def test_json_prints_only_the_metrics(tmp_path, capsys):
    """--json prints one JSON document with the leg's keys; --out writes the same metrics."""
    code, out, err = track_main(
        [*BASE, "--iterations", "2", "--duration", "0.2", "--json", "--out", str(tmp_path)], capsys
    )
    assert code == 0, err
    metrics = json.loads(out)
    assert KEYS <= metrics.keys()
    assert len(metrics["iterations"]) == 2 and len(metrics["rmse"]) == 2
    assert metrics["joint_names"] == ["shoulder", "elbow"]
    assert json.loads((tmp_path / "metrics.json").read_text())["rmse"] == metrics["rmse"]
    assert (tmp_path / "timeseries.csv").stat().st_size > 0


#: The prr_mixed arm's joints and their (position, effort) units: prismatic m / N,
#: revolute rad / N m.
ARM_UNITS = {"lift": ("m", "N"), "turn": ("rad", "N m"), "pitch": ("rad", "N m"),
             "extend": ("m", "N")}  # fmt: skip


def test_run_module_prints_a_table():
    """Python -m robots.prr_mixed.run (real subprocess) prints per-joint RMSEs of its run.

    One row per joint, in the URDF's order, with the joint's units; its RMSE, RMSU total,
    RMSU feedback and time saturated are those of the same run made in-process with
    :func:`app.track.track` (the shipped URDF and reference), at the printed 4 digits.
    """
    proc = run_module(
        "robots.prr_mixed.run",
        "--iterations",
        "1",
        "--duration",
        "0.2",
        "--quiet",
        timeout=120,
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    header = next(i for i, line in enumerate(lines) if line.startswith("| joint | RMSE |"))
    rows = [line.strip().strip("|").split("|") for line in lines[header + 2 :]]
    rows = [[cell.strip() for cell in row] for row in rows if len(row) == 5]
    result = track(ARM_FILES.urdf_path, ARM_FILES.reference_path, iterations=1, duration=0.2)
    m = result.run.final.metrics
    assert [row[0] for row in rows] == result.robot.joint_names == list(ARM_UNITS)
    for j, (name, *cells) in enumerate(rows):
        pu, eu = ARM_UNITS[name]
        assert cells == [
            f"{m.rmse[j]:.4g} {pu}",
            f"{m.rmsu[j]:.4g} {eu}",
            f"{m.rmsu_feedback[j]:.4g} {eu}",
            f"{100 * m.saturation_fraction[j]:.1f}%",
        ], name


def test_initial_state_defaults_to_the_reference():
    """x₀ is the reference's first sample and velocity; n values keep that velocity."""
    result = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=0.05)
    r, rd, _ = result.reference(0.0)
    np.testing.assert_array_equal(result.x0, np.concatenate([r, rd]))
    np.testing.assert_array_equal(initial_state(result.reference, 2, [0.1, 0.2]), [0.1, 0.2, *rd])
    np.testing.assert_array_equal(initial_state(result.reference, 2, [1, 2, 3, 4]), [1, 2, 3, 4])


def test_initial_error_is_recovered():
    """An initial error of 0.05 rad decays: after 0.5 s the error is that of a run from r(0).

    Within 1e-4 rad of the error of the run started on the reference.
    """
    plain = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=0.5)
    result = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=0.5, q0=list(plain.x0[:2] + 0.05))
    final = result.run.final.result
    assert np.abs(final.error[0]).max() == pytest.approx(0.05)
    np.testing.assert_allclose(final.error[-1], plain.run.final.result.error[-1], atol=1e-4)


@pytest.mark.parametrize("name", sorted(TRACK_CONTROLLERS))
def test_every_listed_controller_runs(name):
    """Each controller of the table builds its class and tracks 0.1 s without saturating."""
    result = track(PENDULUM, PENDULUM_CSV, controller=name, iterations=1, duration=0.1)
    build = TRACK_CONTROLLERS[name].build
    assert type(result.controller) is build.law and build.law in (PdSdre, Sdre)
    assert (result.controller.sliding_mode is not None) == build.sliding_mode
    assert (result.controller.learning is not None) == build.learning
    assert TRACK_CONTROLLERS[name].learns == build.learning
    assert max(result.run.final.metrics.rmse) < 1e-2


def test_unknown_controller_lists_the_choices(capsys):
    """An unknown --controller is a one-line error listing the valid names."""
    code, _, err = track_main([*BASE, "--controller", "mpc"], capsys)
    _assert_one_line_error(code, err, "mpc", *TRACK_CONTROLLERS)
    with pytest.raises(ChoiceError):
        track(PENDULUM, PENDULUM_CSV, controller="mpc")


def test_contact_is_felt_and_compensated():
    """A plane 2 cm above the tip's lowest point pushes back (peak GRF > 0) and tracking holds."""
    result = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=1.0)
    lowest = result.run.final.result.contact_point  # zeros: no contact configured
    assert not lowest.any()
    robot = result.robot
    r = result.reference.evaluate(np.linspace(0.0, 1.0, 201))[0]
    z_min = min(robot.frame_placement(q, "tip").translation[2] for q in r)
    contact = ContactSpec("tip", height=z_min + 0.02, stiffness=200.0)
    with_contact = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=1.0, contact=contact)
    metrics = with_contact.run.final.metrics
    assert metrics.peak_grf > 1.0
    assert max(metrics.rmse) < 2 * max(result.run.final.metrics.rmse) + 1e-4


def test_missing_meshes_do_not_matter(tmp_path, capsys):
    """A URDF whose visual names an absent mesh file still loads, simulates and tracks."""
    text = urdf.path("double_pendulum").read_text(encoding="utf-8")
    mesh = (
        '<visual><geometry><mesh filename="package://missing/x.stl"/></geometry></visual>'
        "\n  </link>"
    )
    broken = text.replace("</link>", mesh, 1)
    assert "package://missing/x.stl" in broken
    path = tmp_path / "with_mesh.urdf"
    path.write_text(broken, encoding="utf-8")
    code, out, err = track_main(
        [
            "--urdf",
            str(path),
            "--reference",
            str(PENDULUM_CSV),
            "--iterations",
            "1",
            "--duration",
            "0.2",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    reference = json.loads(out)["rmse"]
    plain = track(PENDULUM, PENDULUM_CSV, iterations=1, duration=0.2).run.final.metrics.rmse
    np.testing.assert_allclose(reference, plain, rtol=1e-9)


def _urdf_with_joint(tmp_path, joint_type):
    text = urdf.path("double_pendulum").read_text(encoding="utf-8")
    text = text.replace('name="elbow" type="revolute"', f'name="elbow" type="{joint_type}"')
    assert f'type="{joint_type}"' in text
    path = tmp_path / f"{joint_type}.urdf"
    path.write_text(text, encoding="utf-8")
    return str(path)


@pytest.mark.parametrize("joint_type", ["spherical", "bogus"])
def test_unsupported_joint_is_one_line(tmp_path, capsys, joint_type):
    """A spherical or unknown joint: one line naming the joint and the valid types."""
    code, _, err = track_main(
        ["--urdf", _urdf_with_joint(tmp_path, joint_type), "--reference", str(PENDULUM_CSV)], capsys
    )
    _assert_one_line_error(code, err, "elbow", joint_type, "revolute", "prismatic")


GOOD = "t,shoulder,elbow\n" + "".join(f"{0.1 * k:.1f},0.1,{0.2 + 0.01 * k:.2f}\n" for k in range(6))


@pytest.mark.parametrize(
    ("name", "text", "needles"),
    [
        ("columns.csv", GOOD.replace(",elbow", ",knee"), ["columns.csv", "shoulder", "elbow"]),
        ("nan.csv", GOOD.replace("0.2,0.1", "0.2,nan"), ["nan.csv", "row 3"]),
        ("time.csv", GOOD.replace("0.3,0.1", "0.1,0.1"), ["time.csv", "row 4"]),
    ],
)
def test_bad_reference_is_one_line(tmp_path, capsys, name, text, needles):
    """Columns that are not the URDF's joints (names listed), NaN, non-monotonic time (row)."""
    path = tmp_path / name
    path.write_text(text)
    code, _, err = track_main(["--urdf", PENDULUM, "--reference", str(path)], capsys)
    _assert_one_line_error(code, err, *needles)


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--q0", "0.1", "0.2", "0.3"], ["--q0 has 3 values", "2 positions"]),
        (["--stiffness", "100"], ["--contact-frame"]),
        (["--contact-frame", "nose"], ["nose", "tip"]),
        (["--iterations", "0"], ["--iterations"]),
    ],
)
def test_bad_options_are_one_line(capsys, extra, needles):
    """Wrong --q0 length, contact options without a frame, an unknown frame, 0 iterations."""
    code, _, err = track_main([*BASE, "--duration", "0.05", *extra], capsys)
    _assert_one_line_error(code, err, *needles)


def test_bad_tuning_file_is_one_line(tmp_path, capsys):
    """An unknown tuning key is one line listing the valid keys."""
    path = tmp_path / "t.toml"
    path.write_text("Kp = 1\n")
    code, _, err = track_main([*BASE, "--tuning", str(path)], capsys)
    _assert_one_line_error(code, err, "Kp", "omega", "k_d")


def test_floating_joint_via_subprocess_has_no_traceback(tmp_path):
    """The real command (python -m app.track) on a floating joint: exit 2, one line."""
    proc = run_module(
        "app.track",
        "--urdf",
        _urdf_with_joint(tmp_path, "floating"),
        "--reference",
        str(PENDULUM_CSV),
        "--json",
        "--base",
        "auto",
        timeout=60,
    )
    assert proc.stdout == ""
    _assert_one_line_error(proc.returncode, proc.stderr, "floating")


def _degrees_csv(tmp_path):
    """The shipped pendulum reference with its angles in degrees instead of radians."""
    lines = PENDULUM_CSV.read_text().splitlines()
    rows = [lines[0]]
    for line in lines[1:]:
        t, *q = line.split(",")
        rows.append(",".join([t, *(f"{np.degrees(float(x)):.9g}" for x in q)]))
    path = tmp_path / "degrees.csv"
    path.write_text("\n".join(rows) + "\n")
    return str(path)


def _urdf_with_effort(tmp_path, effort):
    text = urdf.path("double_pendulum").read_text(encoding="utf-8")
    assert 'effort="10.0"' in text
    path = tmp_path / f"effort_{effort}.urdf"
    path.write_text(text.replace('effort="10.0"', f'effort="{effort}"'), encoding="utf-8")
    return str(path)


def test_diverging_run_stops_with_a_divergence_error(capsys):
    """--q0 100 100 (far outside ±π) stops with DivergenceError: exit 2, no JSON, one line.

    Before position limits were passed to the simulator, this run exited 0 with an RMSE
    of about 99 rad.
    """
    code, out, err = track_main([*BASE, "--q0", "100", "100", "--json"], capsys)
    assert out == ""
    _assert_one_line_error(code, err, "diverged", "shoulder", "limits")
    assert code == 2


def test_reference_in_degrees_is_refused(tmp_path, capsys):
    """A reference outside the URDF limits names the column and says SI units (m, rad)."""
    code, out, err = track_main(
        ["--urdf", PENDULUM, "--reference", _degrees_csv(tmp_path), "--json"], capsys
    )
    assert out == ""
    _assert_one_line_error(code, err, "degrees.csv", "'shoulder'", "SI units (m, rad)")


def test_zero_effort_limit_is_refused_naming_the_joint(tmp_path, capsys):
    """A moving joint with effort limit 0 (actuator off under saturation) is one line."""
    code, _, err = track_main(
        ["--urdf", _urdf_with_effort(tmp_path, 0), "--reference", str(PENDULUM_CSV), "--json"],
        capsys,
    )
    _assert_one_line_error(code, err, "'elbow'", "effort")


@pytest.mark.parametrize(
    ("extra", "needles"),
    [
        (["--contact-frame", "tip", "--plane-height", "nan"], ["--plane-height", "finite"]),
        (["--contact-frame", "tip", "--stiffness", "inf"], ["--stiffness", "finite"]),
        (["--contact-frame", "tip", "--friction", "-1"], ["--friction", ">= 0"]),
        (["--duration", "nan"], ["--duration", "finite"]),
        (["--normalisation", "inf"], ["--normalisation", "finite"]),
        (["--q0", "nan", "0"], ["--q0", "finite"]),
        (["--duration", "10"], ["reference.csv", "longer than the reference", "--periodic"]),
    ],
)
def test_non_finite_or_too_long_options_are_one_line(capsys, extra, needles):
    """NaN/Inf numbers, negative friction, a run longer than the reference: no JSON."""
    code, out, err = track_main([*BASE, "--json", *extra], capsys)
    assert out == ""
    _assert_one_line_error(code, err, *needles)


def test_out_is_checked_before_the_run(tmp_path, capsys, monkeypatch):
    """--out naming a file: one line naming --out, and no trial is run."""
    file = tmp_path / "results.txt"
    file.write_text("keep\n")
    building = importlib.import_module("app.build")  # the module (app.build is also a function)
    monkeypatch.setattr(building, "run_trials", _must_not_run)  # where the trials run
    code, _, err = track_main([*BASE, "--out", str(file), "--quiet"], capsys)
    _assert_one_line_error(code, err, "--out", "is a file")
    assert file.read_text() == "keep\n"


def _must_not_run(*args, **kwargs):
    raise AssertionError("the run started before --out was checked")


def test_json_output_is_strict_json(capsys):
    """The printed metrics parse with a parser that refuses NaN and Infinity."""
    code, out, err = track_main([*BASE, "--iterations", "1", "--duration", "0.1", "--json"], capsys)
    assert code == 0, err

    def refuse(token):
        raise ValueError(f"non-finite {token} in the JSON")

    json.loads(out, parse_constant=refuse)


def test_non_finite_metrics_are_refused_not_printed():
    """A NaN anywhere in the metrics raises NonFiniteError naming the key."""
    with pytest.raises(NonFiniteError, match=r"metrics\.iterations\[1\]\.peak_grf"):
        check_finite_metrics(
            {"rmse": [0.1], "iterations": [{"peak_grf": 0.0}, {"peak_grf": float("nan")}]}
        )


def test_track_writes_the_viewer_page_for_any_robot(tmp_path):
    """--html works for another robot: a self-contained page with the arm's animation."""
    from app.track import main

    page = tmp_path / "arm.html"
    code = main(
        [
            "--urdf",
            "urdf/arm6.urdf",
            "--reference",
            "robots/arm6/data/reference.csv",
            "--iterations",
            "1",
            "--duration",
            "0.2",
            "--quiet",
            "--json",
            "--html",
            str(page),
        ]
    )
    assert code == 0
    text = page.read_text()
    assert "<script" in text and "animation" in text.lower()
    assert "http://" not in text.replace("http://www.w3.org", "")


# ------------------------------------------------ public descriptions, --reference auto
def _public(name: str) -> str:
    return str(PUBLIC_URDF / name)


def test_auto_reference_json_carries_the_feasibility_verdict(capsys):
    """--reference auto --json: metrics plus within-limits, worst joint and % of its limit."""
    code, out, err = track_main(
        [
            "--urdf",
            _public("twodofs.urdf"),
            "--reference",
            "auto",
            "--duration",
            "0.3",
            "--iterations",
            "1",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    metrics = json.loads(out)
    verdict = metrics["feasibility"]
    assert verdict["within_limits"] and verdict["within_position_limits"]
    assert verdict["worst_joint"] in metrics["joint_names"]
    assert 0.0 < verdict["worst_percent_of_limit"] <= 80.0
    assert max(verdict["percent_of_limit"]) == verdict["worst_percent_of_limit"]
    assert metrics["integrator"] == "RK45" and metrics["reference"] == "auto"
    assert max(metrics["rmse"]) < 0.01


def test_effort_limits_from_the_tuning_file(capsys):
    """Continuous joints with effort 0: refused naming the TOML key, then run with the TOML."""
    base = [
        "--urdf",
        _public("double_pendulum_continuous.urdf"),
        "--reference",
        "auto",
        "--duration",
        "0.2",
        "--iterations",
        "1",
        "--json",
    ]
    code, _, err = track_main(base, capsys)
    _assert_one_line_error(code, err, "joint1", "effort limit 0", "effort_limit", "--tuning")
    toml = str(PUBLIC_URDF / "double_pendulum_continuous.toml")
    code, out, err = track_main([*base, "--tuning", toml], capsys)
    assert code == 0, err
    assert json.loads(out)["feasibility"]["effort_limit"] == [5.0, 5.0]


@pytest.mark.parametrize(
    ("name", "needles"),
    [
        ("solo12.urdf", ["floating-base", "--base fixed"]),
        ("quadrotor_base.urdf", ["no moving joint"]),
        ("romeo_left_arm.urdf", ["'LHand' moves no inertia", "--armature"]),
    ],
)
def test_refused_public_robots_are_one_line(capsys, name, needles):
    """A floating base, no moving joint, a massless hand: one line, no traceback, exit 2."""
    code, _, err = track_main(
        ["--urdf", _public(name), "--reference", "auto", "--base", "auto"], capsys
    )
    _assert_one_line_error(code, err, *needles)


def test_missing_package_dir_is_refused_before_the_run(tmp_path, capsys):
    """--package-dir that is not a folder: one line before anything runs."""
    code, _, err = track_main(
        [*BASE, "--package-dir", str(tmp_path / "nowhere"), "--html", str(tmp_path / "page.html")],
        capsys,
    )
    _assert_one_line_error(code, err, "--package-dir", "nowhere")
