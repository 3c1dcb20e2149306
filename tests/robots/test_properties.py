"""Property-based tests of the public inputs: every input gets a clean error or a result."""

from __future__ import annotations

import contextlib
import io
import json

import numpy as np
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from rbc.exceptions import RbcError
from rbc.model import RobotModel
from rbc.trajectory import load_csv
from robots.prosthesis import run as run_cli
from tests.utils import LEG_URDF

URDF_TEXT = LEG_URDF.read_text()
JOINTS = ["hip_vertical", "thigh", "knee"]
SETTINGS = settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@st.composite
def mutated_urdf(draw) -> str:
    """The leg's URDF with one random edit: a cut, an insertion, or a changed value."""
    text = URDF_TEXT
    kind = draw(st.sampled_from(["cut", "insert", "value", "type", "truncate"]))
    i = draw(st.integers(0, len(text) - 1))
    if kind == "cut":
        return text[:i] + text[i + draw(st.integers(1, 200)) :]
    if kind == "insert":
        return text[:i] + draw(st.sampled_from(["<", ">", '"', "<joint/>", "nan", "&"])) + text[i:]
    if kind == "value":
        value = draw(st.sampled_from(["nan", "-1", "1e400", "abc", "", "0 0"]))
        return text.replace('value="8.5731"', f'value="{value}"')
    if kind == "type":
        new = draw(st.sampled_from(["floating", "planar", "continuous", "spherical", "bogus"]))
        return text.replace('type="prismatic"', f'type="{new}"')
    return text[:i]


@SETTINGS
@given(mutated_urdf())
def test_mutated_urdf_loads_or_raises_a_framework_error(tmp_path, text):
    """A mutated URDF gives a RobotModel with a finite positive definite M, or an RbcError."""
    path = tmp_path / "mutated.urdf"
    path.write_text(text)
    try:
        robot = RobotModel.from_urdf(path)
    except RbcError as exc:
        assert str(exc)
        return
    q = np.clip(np.array([0.02, 1.3, 0.3])[: robot.n], robot.lower, robot.upper)
    M = robot.mass_matrix(q)
    assert M.shape == (robot.n, robot.n)
    assert np.all(np.isfinite(M))
    assert np.linalg.eigvalsh(M).min() > 0


cell = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
    st.sampled_from(["", "abc", "1e999", "0.0", "1", "-3.2", "nan"]),
)


@st.composite
def csv_text(draw) -> str:
    """A reference CSV: maybe wrong header, random rows, NaN, duplicates, wrong magnitudes."""
    header = draw(
        st.sampled_from(
            [
                ["t", *JOINTS],
                ["t", *JOINTS, "extra"],
                ["t", "hip_vertical", "thigh"],
                [*JOINTS],
                ["t", "knee", "thigh", "hip_vertical"],
            ]
        )
    )
    rows = draw(st.integers(0, 8))
    lines = [",".join(header)]
    t = 0.0
    for _ in range(rows):
        t += draw(st.sampled_from([0.1, 0.1, 0.1, 0.0, -0.05]))
        scale = draw(st.sampled_from([1.0, 1.0, 57.3]))  # degrees by mistake
        values = [f"{t:.3f}"] + [
            draw(st.one_of(st.just(f"{scale * 0.3:.4f}"), cell)) for _ in header[1:]
        ]
        lines.append(",".join(values[: len(header)]))
    return "\n".join(lines) + "\n"


@SETTINGS
@given(csv_text(), st.booleans())
def test_reference_csv_loads_or_raises_a_framework_error(tmp_path, text, periodic):
    """A CSV gives a finite trajectory or an RbcError naming the file."""
    path = tmp_path / "ref.csv"
    path.write_text(text)
    try:
        ref = load_csv(path, JOINTS, periodic=periodic)
    except RbcError as exc:
        assert "ref.csv" in str(exc)
        return
    r, rd, rdd = ref.evaluate(np.linspace(0.0, ref.duration, 7))
    assert np.all(np.isfinite(r)) and np.all(np.isfinite(rd)) and np.all(np.isfinite(rdd))


OPTIONS = {
    "--iterations": ["-1", "0", "1", "2", "x"],
    "--strides": ["0", "1", "a"],
    "--blend": ["-1", "0", "0.1", "nan"],
    "--control-period": ["0", "-1", "0.001", "0.002", "inf", "0.0005"],
    "--max-step": ["0", "0.001", "nan"],
    "--noise-q": ["-1", "0", "1e-5"],
    "--noise-v": ["0", "1e-3", "nan"],
    "--delay": ["-1", "0", "1"],
    "--quantization": ["0", "1e-4", "-2"],
    "--push": ["foot,0,0.01,1,0,0", "toe,0,0.01,1,0,0", "foot,1", "foot,0,-1,0,0,0"],
    "--reference": ["/nonexistent/ref.csv"],
    "--viz-iteration": ["0", "1", "5"],
    "--controller-urdf": [
        "/nonexistent/x.urdf",
        str(LEG_URDF),
        str(LEG_URDF.parent / "double_pendulum.urdf"),
    ],
    "--out": ["/etc/passwd", "/proc/rbc-test-out"],
    "--html": ["/nonexistent-dir/x.html", "/etc"],
    "--port": ["99999", "-1", "0"],
}
FLAGS = ["--json", "--no-learning", "--continuous", "--periodic", "--bogus-flag"]


@st.composite
def cli_args(draw) -> list[str]:
    """A random command line of the run command (always a very short run)."""
    args: list[str] = []
    for option in draw(st.lists(st.sampled_from(sorted(OPTIONS)), max_size=4, unique=True)):
        args += [option, draw(st.sampled_from(OPTIONS[option]))]
    args += draw(st.lists(st.sampled_from(FLAGS), max_size=2, unique=True))
    return [*args, "--duration", "0.03", "--quiet"]


@settings(max_examples=30, deadline=None)
@given(cli_args())
def test_cli_arguments_give_a_clean_error_or_a_result(args):
    """Any command line exits 0 or with a one-line error: no traceback escapes main()."""
    out, err = io.StringIO(), io.StringIO()
    with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
        try:
            code = run_cli.main(args)
        except SystemExit as exc:  # argparse
            code = exc.code
    assert code in (0, 2), (args, err.getvalue())
    if code != 0:
        lines = [ln for ln in err.getvalue().splitlines() if ln.strip()]
        assert len(lines) == 1, (args, err.getvalue())
    elif "--json" in args:
        assert "rmse" in json.loads(out.getvalue())
    else:
        assert "RMSE1 / 0.02 m" in out.getvalue()
