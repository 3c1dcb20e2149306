"""The README's Python example runs as written and its Quick start matches CI."""

from __future__ import annotations

import contextlib
import io
import re
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _printed(block: str) -> list[str]:
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        exec(compile(block, "README.md", "exec"), {"__name__": "readme"})
    return out.getvalue().splitlines()


def test_python_examples_run_learn_and_agree():
    """The two ```python blocks (the spec, the pieces) run; RMSEs fall; they print the same."""
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) >= 2, "the README has no Python examples"
    spec_lines, piece_lines = _printed(blocks[0]), _printed(blocks[1])
    assert len(spec_lines) == 4
    thigh = [float(re.findall(r"[-+0-9.e]+", line.split("[", 1)[1])[1]) for line in spec_lines[:3]]
    assert thigh[0] > thigh[1] > thigh[2] > 0
    assert spec_lines == piece_lines  # the spec builds exactly the run spelled out


def test_ci_runs_the_readme_test_command():
    """.ci/run contains the README's test command exactly as written."""
    text = README.read_text()
    command = re.search(r"^pip install -e \"\.\[test\]\".*$", text, flags=re.M).group(0)
    assert command in (README.parent / ".ci" / "run").read_text()
