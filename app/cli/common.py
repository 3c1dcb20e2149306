"""Shared pieces of the command-line entry points."""

from __future__ import annotations

import argparse
import math
import sys
from collections.abc import Callable, Sequence

import rbc
from app.output import ResultsWritten
from rbc.exceptions import ChoiceError, ParameterError, RbcError

#: Title of the option group of the timing knobs (``app.cli.options.advanced_group``).
ADVANCED = "advanced: timing"


class StatedDefaults(argparse.RawDescriptionHelpFormatter):
    """Help that states each value option's default, unless its text already says it.

    The description and the epilog (the examples, :func:`examples_epilog`) keep their lines.
    """

    def _get_help_string(self, action: argparse.Action) -> str:
        text = action.help or ""
        default = action.default
        takes_value = action.nargs != 0 and action.option_strings and not action.required
        if takes_value and default is not argparse.SUPPRESS and "default" not in text:
            unset = default is None or (isinstance(default, list | tuple) and not default)
            text += " (default: none)" if unset else " (default: %(default)s)"
        return text


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2).

    Every command built on it also answers ``--version`` with the framework's version, and
    its help states each value option's default (:class:`StatedDefaults`).
    """

    def __init__(self, *args, **kwargs) -> None:
        kwargs.setdefault("formatter_class", StatedDefaults)
        super().__init__(*args, **kwargs)
        self.add_argument("--version", action="version", version=version_line())

    def format_help(self) -> str:
        """The help, the timing knobs' group (:data:`ADVANCED`) after every other group."""
        groups = self._action_groups
        self._action_groups = [g for g in groups if g.title != ADVANCED] + [
            g for g in groups if g.title == ADVANCED
        ]
        try:
            return super().format_help()
        finally:
            self._action_groups = groups

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``prog: error: message`` and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def version_line() -> str:
    """``rbc-prosthesis X.Y.Z`` (:data:`rbc.__version__`)."""
    return f"rbc-prosthesis {rbc.__version__}"


def command_parser(
    module: str, description: str, examples: Sequence[tuple[str, str]] = ()
) -> OneLineParser:
    """The parser of ``python -m module`` (``prog`` says how the command is run).

    Args:
        module: The command's module.
        description: One line: what the command does.
        examples: (options, what they do) pairs shown under ``--help`` (:func:`examples_epilog`).
    """
    return OneLineParser(
        prog=f"python -m {module}",
        description=description,
        epilog=examples_epilog(module, examples) if examples else None,
    )


def examples_epilog(module: str, examples: Sequence[tuple[str, str]]) -> str:
    """``--help``'s examples: each a runnable ``python -m module OPTIONS`` under what it does.

    tests/app/test_cli_examples.py parses every example with the command's own parser.
    """
    lines = ["examples:"]
    for options, what in examples:
        lines += [f"  # {what}", f"  python -m {module} {options}".rstrip()]
    return "\n".join(lines)


def add_cluster_options(parser: argparse.ArgumentParser) -> None:
    """The Dask options shared by the sweep commands: --scheduler, --workers, --serial."""
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        default=None,
        help="address of an existing Dask scheduler (default: embedded LocalCluster)",
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=2,
        help="worker processes of the embedded cluster (default: %(default)s)",
    )
    parser.add_argument("--serial", action="store_true", help="run in this process, no Dask")


def run_cluster_tasks(fn: Callable, items: Sequence, args: argparse.Namespace) -> list:
    """:func:`app.tasks.run_tasks` as :func:`add_cluster_options` and ``--quiet`` ask."""
    from app.tasks import run_tasks

    return run_tasks(
        fn,
        items,
        scheduler=args.scheduler,
        workers=args.workers,
        serial=args.serial,
        progress=not args.quiet,
        desc="plants",
    )


def add_names_option(
    parser: argparse.ArgumentParser,
    flag: str,
    choices: Sequence[str],
    default: Sequence[str],
    what: str,
) -> None:
    """Add ``flag A,B``: a comma-separated list of ``what`` (read by :func:`parse_names`)."""
    parser.add_argument(
        flag,
        default=",".join(default),
        metavar="A,B",
        help=f"comma-separated {what}, of: {', '.join(choices)} (default: %(default)s)",
    )


def parse_names(text: str, flag: str, choices: Sequence[str], what: str) -> list[str]:
    """The names of a comma-separated ``flag`` value, each one of ``choices``.

    Raises:
        ParameterError: If the list is empty.
        ChoiceError: If a name is not one of ``choices`` (the message lists them).
    """
    names = [s.strip() for s in text.split(",") if s.strip()]
    if not names:
        raise ParameterError(f"{flag} is empty")
    for name in names:
        if name not in choices:
            raise ChoiceError(what, name, list(choices))
    return names


def add_noise_options(parser, seed: str = "seed of the sensor noise") -> None:
    """Add ``--noise-q``, ``--noise-v`` (Gaussian sensor noise) and ``--seed`` to ``parser``.

    Args:
        parser: An argparse parser or argument group; check the values with
            :func:`check_noise_options`.
        seed: What ``--seed`` seeds, for its help (a command may seed more with it).
    """
    parser.add_argument(
        "--noise-q",
        type=float,
        default=0.0,
        metavar="STD",
        help="Gaussian noise on the measured positions [m or rad]",
    )
    parser.add_argument(
        "--noise-v",
        type=float,
        default=0.0,
        metavar="STD",
        help="Gaussian noise on the measured velocities [m/s or rad/s]",
    )
    parser.add_argument("--seed", type=int, default=0, help=seed)


def check_noise_options(parser: argparse.ArgumentParser, args: argparse.Namespace) -> None:
    """``parser.error`` unless ``--noise-q`` and ``--noise-v`` are finite and >= 0."""
    for name in ("noise_q", "noise_v"):
        value = getattr(args, name)
        if not (math.isfinite(value) and value >= 0):
            parser.error(f"--{name.replace('_', '-')} must be a finite number >= 0, got {value}")


def add_duration_option(parser: argparse.ArgumentParser, default: float | None, help: str) -> None:
    """``--duration S``: the trial length [s] (check it with :func:`check_duration_option`)."""
    parser.add_argument("--duration", type=float, default=default, metavar="S", help=help)


def add_iterations_option(
    parser: argparse.ArgumentParser, default: int, help: str, metavar: str | None = None
) -> None:
    """``--iterations N``: the number of ILC trials."""
    parser.add_argument("--iterations", type=int, default=default, metavar=metavar, help=help)


def add_strides_option(parser: argparse.ArgumentParser, default: int = 4) -> None:
    """``--strides N``: strides of the default gait reference."""
    parser.add_argument(
        "--strides",
        type=int,
        default=default,
        help="strides of the default reference (default: %(default)s)",
    )


def add_output_options(
    parser: argparse.ArgumentParser,
    files: str,
    quiet: str | None = "no progress bar",
    json: str | None = None,
) -> None:
    """``--out DIR`` (write ``files`` there), ``--json`` and ``--quiet``.

    Args:
        parser: The command's parser.
        files: What ``--out`` writes, for its help.
        quiet: Help text of ``--quiet`` (None: no such option).
        json: What ``--json`` prints instead of the text (None: no such option).
    """
    parser.add_argument("--out", metavar="DIR", default=None, help=f"write {files} here")
    if json is not None:
        parser.add_argument("--json", action="store_true", help=f"print {json} and nothing else")
    if quiet is not None:
        parser.add_argument("--quiet", action="store_true", help=quiet)


def check_duration_option(value: float | None) -> None:
    """Refuse a ``--duration`` that is not a finite number > 0 s (``None``: the default).

    Raises:
        ParameterError: Naming ``--duration`` and the value.
    """
    if value is not None and not (math.isfinite(value) and value > 0):
        raise ParameterError(f"--duration must be a finite number > 0 s, got {value}")


def command_main(
    parser: argparse.ArgumentParser,
    run: Callable[[argparse.Namespace], int],
    argv: list[str] | None = None,
    *,
    check: Callable[[argparse.ArgumentParser, argparse.Namespace], None] | None = None,
) -> int:
    """An entry point: parse ``argv``, run, and turn framework errors into one line.

    ``check(parser, args)``, if given, runs after parsing (``parser.error`` for bad options).
    """
    args = parser.parse_args(argv)
    if check is not None:
        check(parser, args)
    return guarded(lambda: run(args))


def entry_point(
    build_parser: Callable[[], argparse.ArgumentParser],
    run: Callable[[argparse.Namespace], int],
    check: Callable[[argparse.ArgumentParser, argparse.Namespace], None] | None = None,
) -> Callable[[list[str] | None], int]:
    """A command's ``main(argv=None)``: :func:`command_main` of ``build_parser()`` and ``run``."""

    def main(argv: list[str] | None = None) -> int:
        """Entry point: parse, run, and turn framework errors into one line on stderr."""
        return command_main(build_parser(), run, argv, check=check)

    return main


def guarded(run: Callable[[], int]) -> int:
    """Run ``run``; a framework error becomes one line on stderr and exit status 2.

    A Ctrl-C becomes exit status 130 with a line saying that no partial results
    were written (results are staged and moved into place only when complete).
    """
    try:
        return run()
    except RbcError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except ResultsWritten as exc:
        print(f"interrupted: the complete new results are in {exc.out_dir}", file=sys.stderr)
        return 130
    except KeyboardInterrupt:
        print(
            "interrupted: no new results were written (previous ones, if any, are intact)",
            file=sys.stderr,
        )
        return 130
