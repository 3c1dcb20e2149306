"""The README's Python example runs as written and its Quick start matches CI."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def test_python_example_runs_and_learns():
    """The ```python block of the README executes; its printed RMSEs fall per trial."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert blocks, "the README has no Python example"
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(blocks[0], "README.md", "exec"), {"__name__": "readme"})
    lines = out.getvalue().splitlines()
    assert len(lines) == 4
    thigh = [float(re.findall(r"[-+0-9.e]+", line.split("[", 1)[1])[1]) for line in lines[:3]]
    assert thigh[0] > thigh[1] > thigh[2] > 0


def test_ci_runs_the_readme_test_command():
    """.ci/run contains the README's test command exactly as written."""
    text = README.read_text()
    command = re.search(r"^pip install -e \"\.\[test\]\".*$", text, flags=re.M).group(0)
    assert command in (README.parent / ".ci" / "run").read_text()
