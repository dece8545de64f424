"""The ``assys`` command line: one program, one subcommand per job.

Each area registers its own subcommands: a module listed in ``COMMAND_MODULES`` defines
``register(subparsers)``, adding parsers whose ``func(args) -> int`` does the work.
"""

from __future__ import annotations

import argparse
import importlib
import sys

# Modules that add subcommands, in the order they appear in --help.
COMMAND_MODULES = [
    "assys.app.demo",
    "assys.app.run",
    "assys.app.replay",
    "assys.app.reconstruct",
    "assys.app.coverage",
    "assys.calibration.cli",
    "assys.cameras.cli",
    "assys.sim.cli",
    "assys.avoidance.cli",
]


def build_parser() -> argparse.ArgumentParser:
    from . import __version__

    parser = argparse.ArgumentParser(prog="assys", description="Active safety system for industrial robot cells.")
    parser.add_argument("--version", action="version", version=f"assys {__version__}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        importlib.import_module(name).register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ValueError, OSError) as exc:  # bad input or files: a message, not a traceback
        print(f"assys {args.command}: error: {exc}", file=sys.stderr)
        return 1


if __name__ == "__main__":
    sys.exit(main())
