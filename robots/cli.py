"""Shared pieces of the command-line entry points."""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable

from rbc.exceptions import RbcError
from robots.output import ResultsWritten


class OneLineParser(argparse.ArgumentParser):
    """An argument parser whose errors are one line on stderr (exit status 2)."""

    def error(self, message: str) -> None:  # type: ignore[override]
        """Print ``prog: error: message`` and exit with status 2."""
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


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
