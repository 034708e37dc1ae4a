"""`auv`: the operator's command. This module holds only the parser and the dispatch.

Each subcommand lives in its own module of `auv_tools/commands/` with a literal
`COMMANDS = {name: one-line help}` and a function `add_parser(subparsers)` that adds those
commands' parsers and sets `func=run(args) -> int` as default; every module there whose name
does not start with "_" is a command module (the "_" modules are what several commands share),
so a new subcommand is one new file and no edit here.

Only the module of the command being run is imported: `auv --help` reads the COMMANDS
literals from the sources, so a command that does not fly never loads numpy, the compiled laws or scipy
because another one does (tests/unit/test_cli_startup.py).

Exit codes: 0 success, 1 the command ran but failed (e.g. a run diverged, a file could not be
written), 2 bad arguments or configuration (the message names the file and key).
"""

from __future__ import annotations

import argparse
import ast
import importlib
import importlib.util
import pkgutil
import sys

EXIT_OK = 0
EXIT_FAILED = 1
EXIT_USAGE = 2


def command_modules() -> list[str]:
    """Names of the subcommand modules, sorted (the help lists them so)."""
    from auv_tools import commands

    return sorted(f"{commands.__name__}.{m.name}" for m in pkgutil.iter_modules(commands.__path__)
                  if not m.name.startswith("_"))


COMMANDS_MAX_LINES = 40
"""How many lines a COMMANDS literal may span (they are one line each today)."""


def declared_commands(module: str) -> dict[str, str]:
    """The module's COMMANDS literal, read from its source without importing it.

    Only the statement is parsed, from its first line until it parses: parsing the whole of
    every command module cost `auv <command>` about 30 ms, a tenth of its start-up."""
    spec = importlib.util.find_spec(module)
    with open(spec.origin, encoding="utf-8") as f:
        lines = f.read().splitlines()
    start = next((i for i, line in enumerate(lines) if line.startswith("COMMANDS")), len(lines))
    for end in range(start + 1, min(len(lines), start + COMMANDS_MAX_LINES) + 1):
        try:
            node = ast.parse("\n".join(lines[start:end]), spec.origin).body[0]
        except SyntaxError:
            continue
        if isinstance(node, (ast.Assign, ast.AnnAssign)) and node.value is not None:
            return ast.literal_eval(node.value)
        break
    raise LookupError(f"{spec.origin}: no COMMANDS = {{name: help}} at the top level")


def command_table() -> dict[str, tuple[str, str]]:
    """{command: (module, one-line help)} for every subcommand."""
    return {name: (module, help) for module in command_modules()
            for name, help in declared_commands(module).items()}


def build_parser(command: str | None = None) -> argparse.ArgumentParser:
    """The parser; with `command`, only the module of that command is imported and the others
    are listed by name and help alone (enough for `auv --help` and for an unknown command)."""
    parser = argparse.ArgumentParser(
        prog="auv", description="Operator tools for the AUV autopilot and its simulator.",
        epilog="Exit codes: 0 success, 1 the command failed, 2 bad arguments or configuration.")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    table = command_table()
    wanted = table[command][0] if command in table else None
    added: set[str] = set()
    for name, (module, help) in table.items():
        if command is None or module == wanted:
            if module not in added:
                importlib.import_module(module).add_parser(subparsers)
                added.add(module)
        else:
            subparsers.add_parser(name, help=help, add_help=False)
    return parser


def invoked_command(argv: list[str]) -> str:
    """The subcommand named on the command line ("" when there is none: `auv --help`)."""
    return next((a for a in argv if not a.startswith("-")), "")


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = build_parser(invoked_command(argv)).parse_args(argv)
    from autopilot.config_io import ConfigError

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
