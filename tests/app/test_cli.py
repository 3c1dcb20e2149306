"""The command line's shared conventions: every command answers --version with the one version."""

from __future__ import annotations

import contextlib
import importlib
import io

import pytest

import rbc
from robots.commands import COMMANDS
from robots.commands import main as rbc_main


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_prints_the_one_version(name):
    """``python -m MODULE --version`` prints ``rbc-prosthesis`` and rbc.__version__, exit 0."""
    module = importlib.import_module(COMMANDS[name][0])
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exit_:
        module.main(["--version"])
    assert exit_.value.code == 0
    assert out.getvalue().strip() == f"rbc-prosthesis {rbc.__version__}"


def test_the_console_script_prints_the_version(capsys):
    """``rbc --version`` prints the same line and exits 0."""
    assert rbc_main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"rbc-prosthesis {rbc.__version__}"
