"""`auv`: the operator's command. This module holds only the parser and the dispatch.

Each subcommand lives in its own module of `auv_tools/commands/` with a function
`add_parser(subparsers)` that adds its parser and sets `func=run(args) -> int` as default;
every module there whose name does not start with "_" is a command (the "_" modules are what
several commands share), so a new subcommand is one new file and no edit here.

Exit codes: 0 success, 1 the command ran but failed (e.g. a run diverged, a file could not be
written), 2 bad arguments or configuration (the message names the file and key).
"""

from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

from autopilot.config_io import ConfigError

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2

def command_modules() -> list[str]:
    """Names of the subcommand modules, sorted (the help lists them so)."""
    from auv_tools import commands

    return sorted(f"{commands.__name__}.{m.name}" for m in pkgutil.iter_modules(commands.__path__)
                  if not m.name.startswith("_"))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="auv", description="Operator tools for the AUV autopilot and its simulator.",
        epilog="Exit codes: 0 success, 1 the command failed, 2 bad arguments or configuration.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in command_modules():
        importlib.import_module(name).add_parser(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"auv {args.command}: configuration error: {exc}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print(f"auv {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
