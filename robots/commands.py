"""The ``rbc`` console script: every command of the framework as a subcommand.

``rbc run`` is ``python -m robots.prosthesis.run``, ``rbc track`` is ``python -m app.track``,
and so on (:data:`COMMANDS`); ``rbc`` alone or ``rbc --help`` lists them. Every subcommand
takes the options of its ``python -m`` form (``rbc run --help``).
"""

from __future__ import annotations

import importlib
import sys

from app.cli.common import version_line

#: Subcommand → (module whose ``main(argv)`` runs it, what it does).
COMMANDS: dict[str, tuple[str, str]] = {
    "run": ("robots.prosthesis.run", "the leg's nominal experiment (section 4.1), or --walk N"),
    "table3": ("robots.prosthesis.table3", "every leg controller beside the paper's Table 3"),
    "walking": ("robots.prosthesis.walking", "every law walking N strides, stride 1 and N"),
    "robustness": ("robots.prosthesis.robustness", "section 4.2: P +-30 % at once and each P_i"),
    "sweep": ("robots.prosthesis.sweep.cli", "Monte Carlo +-30 % plants (Dask, or --batch)"),
    "fault-campaign": ("robots.prosthesis.fault_campaign", "the nominal run under each fault"),
    "device-table": ("robots.prosthesis.device_table", "the leg on the OSL-class device"),
    "realtime": ("robots.prosthesis.realtime", "the leg at 1 kHz in the soft real-time loop"),
    "track": ("app.track", "any fixed-base URDF robot with the same controller stack"),
    "track-realtime": ("app.realtime", "any fixed-base URDF robot in the real-time loop"),
    "double-pendulum": ("robots.double_pendulum.run", "the shipped double pendulum"),
    "arm6": ("robots.arm6.run", "the shipped 6-joint arm"),
    "prr-mixed": ("robots.prr_mixed.run", "the shipped prismatic-revolute-revolute robot"),
    "urdf-gen": ("robots.prosthesis.urdf_gen", "regenerate urdf/prosthesis.urdf from Table 1"),
}


def usage() -> str:
    """The list of subcommands."""
    width = max(map(len, COMMANDS))
    lines = [
        "usage: rbc COMMAND [OPTIONS]  (rbc COMMAND --help: its options; rbc --version)",
        "",
        "commands:",
    ]
    lines += [f"  {name:<{width}}  {what}" for name, (_, what) in COMMANDS.items()]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``rbc``: run the subcommand ``argv[0]`` with the rest of ``argv``."""
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(usage())
        return 0
    if argv[0] == "--version":
        print(version_line())
        return 0
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(
            f"rbc: error: unknown command {name!r}; one of: {', '.join(COMMANDS)}",
            file=sys.stderr,
        )
        return 2
    module = importlib.import_module(COMMANDS[name][0])
    code = module.main(rest)
    return 0 if code is None else int(code)


if __name__ == "__main__":
    raise SystemExit(main())
