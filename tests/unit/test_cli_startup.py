"""`auv --help` and the vehicle commands start without what only flying needs (issue 15):
the modules a command's parser pulls in are checked in a fresh interpreter."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from auv_tools.cli import build_parser, command_table, main

pytestmark = pytest.mark.unit

FLYING_ONLY = ("scipy", "numba", "zenoh", "matplotlib", "autopilot.control", "autopilot.config.schema")
"""What the compiled laws, the planner, Zenoh and the figures need: no command that talks to the
vehicle over MAVLink or prints help loads them."""


def modules_loaded_by(code: str) -> set[str]:
    script = code + "\nimport json, sys\nprint(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=120, check=True)
    return set(json.loads(out.stdout.splitlines()[-1]))


def heavy(loaded: set[str], names) -> list[str]:
    return sorted(m for m in loaded if any(m == n or m.startswith(n + ".") for n in names))


def test_top_level_help_imports_no_command_module_and_nothing_heavy():
    loaded = modules_loaded_by("from auv_tools.cli import build_parser\nbuild_parser('').format_help()")
    assert heavy(loaded, FLYING_ONLY + ("numpy", "pymavlink", "rich")) == []
    assert not [m for m in loaded if m.startswith("auv_tools.commands.")]


@pytest.mark.parametrize("command", ["arm", "mode", "param", "start", "mission", "monitor"])
def test_vehicle_commands_parsers_load_none_of_the_flying_code(command):
    loaded = modules_loaded_by(f"from auv_tools.cli import build_parser\nbuild_parser({command!r})")
    assert heavy(loaded, FLYING_ONLY) == []
    assert f"auv_tools.commands.{command}" in loaded


@pytest.mark.parametrize("command", ["arm", "mode", "param", "start"])
def test_the_help_of_a_vehicle_command_loads_neither_pymavlink_nor_rich(command):
    """Their --help needs only argparse: pymavlink (with numpy) and rich cost more than the rest."""
    loaded = modules_loaded_by(f"from auv_tools.cli import build_parser\nbuild_parser({command!r}).format_help()")
    assert heavy(loaded, ("pymavlink", "numpy", "rich")) == []


@pytest.mark.parametrize("argv", [["arm"], ["mode", "LOITER"], ["param", "set", "K_P1", "1"], ["start"]])
def test_a_vehicle_command_without_a_vehicle_opens_its_link_with_pymavlink_and_no_numpy(argv):
    """The run itself: pymavlink's connection and the refusal as a plain line (no spinner off a
    terminal), without rich, or the numpy that pymavlink's log tools and the mission types
    bring (`autopilot/mav.py`, issue 15's `auv arm` row)."""
    code = ("import contextlib, io\nfrom auv_tools.cli import main\nerr = io.StringIO()\n"
            "with contextlib.redirect_stderr(err):\n"
            f"    rc = main({argv!r} + ['--connect', 'udpout:127.0.0.1:9', '--timeout', '0.05'])\n"
            "assert rc == 1, rc\n"
            "assert 'no HEARTBEAT from system 1 within 0.05 s' in err.getvalue(), err.getvalue()")
    loaded = modules_loaded_by(code)
    assert "pymavlink.mavutil" in loaded
    assert heavy(loaded, FLYING_ONLY + ("numpy", "rich")) == []


def test_mavutil_s_deferred_expression_module_loads_on_first_use():
    """The deferral changes when pymavlink's log-expression code loads, not what it does."""
    code = ("import sys\nfrom autopilot.mav import mavutil\n"
            "assert 'numpy' not in sys.modules and 'pymavlink.mavextra' not in sys.modules\n"
            "assert mavutil.evaluate_expression('kmh(10) + 1', {}) == 37.0\n"
            "assert 'pymavlink.mavextra' in sys.modules")
    assert "numpy" in modules_loaded_by(code)


def test_mavutil_s_pyinstaller_import_of_the_mavlink1_all_dialect_loads_on_first_use():
    code = ("import os, sys\nfrom autopilot.mav import mavutil\n"
            "lazy = sys.modules['pymavlink.dialects.v10.all']\n"
            "assert type(lazy).__name__ == '_LazyModule', 'executed at import'\n"
            "assert lazy.HEADER_LEN_V1 == 6 and type(lazy).__name__ == 'module'")
    modules_loaded_by(code)


def test_every_declared_command_is_the_parser_its_module_adds_with_the_same_help():
    table = command_table()
    full = build_parser()
    sub = next(a for a in full._actions if a.dest == "command")
    assert set(sub.choices) == set(table)
    helps = {a.dest: a.help for a in sub._choices_actions}
    assert helps == {name: help for name, (_, help) in table.items()}


def test_a_lazily_built_parser_parses_as_the_full_one():
    argv = ["param", "set", "K_P1", "2.5", "--connect", "udpin:127.0.0.1:1", "--timeout", "0.5"]
    lazy, full = build_parser("param").parse_args(argv), build_parser().parse_args(argv)
    assert {k: v for k, v in vars(lazy).items() if k != "func"} == {k: v for k, v in vars(full).items() if k != "func"}


def test_an_unknown_command_is_refused_naming_the_commands(capsys):
    with pytest.raises(SystemExit) as exc:
        main(["armm"])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert "invalid choice: 'armm'" in err and "'arm'" in err and "'campaign'" in err
