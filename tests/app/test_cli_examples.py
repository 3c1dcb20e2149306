"""Every command's ``--help``: runnable examples whose options exist, every default stated.

Mirrors tests/test_docs.py's check of the commands in the docs: each example in a command's
epilog names the command itself, every ``--option`` it gives is one its help lists, and, for
the commands built on a parser of their own, the whole example parses.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import io
import re
import shlex

import pytest

from app.cli.common import ADVANCED, StatedDefaults
from robots.commands import COMMANDS

#: Command → its parser (the commands whose module builds one).
PARSERS = {
    "run": "robots.prosthesis.run",
    "table3": "robots.prosthesis.table3",
    "walking": "robots.prosthesis.walking",
    "robustness": "robots.prosthesis.robustness",
    "sweep": "robots.prosthesis.sweep.cli",
    "fault-campaign": "robots.prosthesis.fault_campaign",
    "device-table": "robots.prosthesis.device_table",
    "realtime": "robots.prosthesis.realtime",
    "track": "app.cli.track",
    "track-realtime": "app.cli.realtime",
}

#: Commands without examples (they take no experiment).
NO_EXAMPLES = {"urdf-gen"}


def help_text(name: str) -> str:
    """``rbc NAME --help``'s text."""
    module = importlib.import_module(COMMANDS[name][0])
    out = io.StringIO()
    with contextlib.redirect_stdout(out), pytest.raises(SystemExit) as exit_:
        module.main(["--help"])
    assert exit_.value.code == 0
    return out.getvalue()


def examples(text: str) -> list[list[str]]:
    """The example command lines of a help text, split into words."""
    _, found, tail = text.partition("\nexamples:\n")
    assert found, "no examples in the help"
    return [
        shlex.split(line.strip())
        for line in tail.splitlines()
        if line.strip().startswith("python -m ")
    ]


def parser_of(name: str) -> argparse.ArgumentParser:
    """The command's own parser."""
    return importlib.import_module(PARSERS[name]).build_parser()


@pytest.mark.parametrize("name", sorted(set(COMMANDS) - NO_EXAMPLES))
def test_every_example_names_the_command_and_existing_options(name):
    """Each example is ``python -m <this command>`` with options its help lists."""
    text = help_text(name)
    prog = re.search(r"usage: (python -m \S+)", text).group(1)
    found = examples(text)
    assert len(found) >= 2
    for words in found:
        assert " ".join(words[:3]) == prog, words
        for word in words[3:]:
            if word.startswith("--"):
                option = word.split("=", 1)[0]
                assert re.search(rf"{option}\b", text.split("\nexamples:\n")[0]), (name, option)


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_example_parses_with_the_commands_parser(name):
    """The whole example parses (choices, types, required options) without error."""
    parser = parser_of(name)
    for words in examples(parser.format_help()):
        parser.parse_args(words[3:])


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_every_value_option_states_its_default(name):
    """Every option that takes a value says its default in its help (or is required)."""
    parser = parser_of(name)
    formatter = StatedDefaults(parser.prog)
    for action in parser._actions:
        if not action.option_strings or action.nargs == 0 or action.required:
            continue
        if action.help == argparse.SUPPRESS or action.dest in ("help", "version"):
            continue
        assert "default" in formatter._get_help_string(action), (name, action.option_strings)


@pytest.mark.parametrize("name", sorted(PARSERS))
def test_timing_knobs_are_in_the_advanced_group_listed_last(name):
    """The timing knobs sit in one group, after every other group of the help."""
    parser = parser_of(name)
    text = parser.format_help()
    knobs = ("--gain-timing", "--control-period", "--period", "--priority", "--max-step")
    given = [knob for knob in knobs if re.search(rf"\[{knob}\b", text)]
    if not given:  # the device table: each row's timing is the table's
        return
    advanced = text.split(f"\n{ADVANCED}:\n")[1].split("\nexamples:\n")[0]
    for knob in given:
        assert re.search(rf"^  {knob}\b", advanced, flags=re.M), (name, knob)
    # nothing but the examples follows the group
    assert not re.search(r"^\S.*:$", advanced, flags=re.M), advanced
