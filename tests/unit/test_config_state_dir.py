"""Unit tier: where runtime state lives (saved parameters, stored mission), never beside config/."""

from __future__ import annotations

from pathlib import Path

import pytest

from autopilot.config import CONFIG_DIR, DEFAULT_AUTOPILOT
from autopilot.config.state_dir import (default_state_dir, legacy_files, start_report, state_files,
                                        xdg_state_home)


def test_xdg_state_home_follows_the_spec():
    assert xdg_state_home({"XDG_STATE_HOME": "/srv/state", "HOME": "/home/op"}) == Path("/srv/state")
    assert xdg_state_home({"HOME": "/home/op"}) == Path("/home/op/.local/state")
    assert xdg_state_home({"XDG_STATE_HOME": "", "HOME": "/home/op"}) == Path("/home/op/.local/state")
    assert xdg_state_home({"XDG_STATE_HOME": "rel/state", "HOME": "/home/op"}) == Path("/home/op/.local/state"), \
        "a relative XDG_STATE_HOME is invalid and must be ignored"


def test_one_state_directory_per_vehicle():
    env = {"HOME": "/home/op"}
    assert default_state_dir(1, env) == Path("/home/op/.local/state/auv-autopilot/vehicle-1")
    assert default_state_dir(2, env) != default_state_dir(1, env)


def test_state_files_explicit_files_win_then_the_directory_then_xdg(tmp_path):
    env = {"XDG_STATE_HOME": str(tmp_path / "xdg")}
    default = state_files(3, environ=env)
    assert default.params == tmp_path / "xdg/auv-autopilot/vehicle-3/params.json"
    assert default.mission == tmp_path / "xdg/auv-autopilot/vehicle-3/mission.json" and default.uses_directory
    chosen = state_files(3, tmp_path / "s", environ=env)
    assert (chosen.params, chosen.mission) == (tmp_path / "s/params.json", tmp_path / "s/mission.json")
    mixed = state_files(3, tmp_path / "s", params=tmp_path / "p.json", environ=env)
    assert mixed.params == tmp_path / "p.json" and mixed.mission == tmp_path / "s/mission.json"
    explicit = state_files(3, params=tmp_path / "p.json", mission=tmp_path / "m.json", environ=env)
    assert not explicit.uses_directory and str(tmp_path / "p.json") in explicit.describe()


@pytest.mark.parametrize("env", [{}, {"XDG_STATE_HOME": ""}, {"HOME": str(CONFIG_DIR)}])
def test_nothing_defaults_beside_the_shipped_config(env):
    files = state_files(1, environ=env)
    for path in (files.params, files.mission):
        assert path.parent != CONFIG_DIR and path.parent != DEFAULT_AUTOPILOT.parent, path


def test_the_start_report_names_the_directory_each_saved_value_and_old_files(tmp_path):
    files = state_files(1, tmp_path / "state")
    old = tmp_path / "autopilot.params.json"
    old.write_text("{}")
    (tmp_path / "autopilot.toml").write_text("")
    assert legacy_files(tmp_path / "autopilot.toml") == [old]
    lines = start_report(files, [("CTL_EPS", 0.1, 0.101), ("FS_GCS_ACT", 0.0, 1.0)], [old])
    assert lines[0] == f"state directory {tmp_path / 'state'}: saved parameters params.json, mission mission.json"
    assert lines[1] == f"saved parameter CTL_EPS = 0.101 (configuration 0.1) from {files.params}"
    assert lines[2].startswith("saved parameter FS_GCS_ACT = 1 ")
    assert lines[3].startswith(f"WARNING {old} is ignored") and str(tmp_path / "state") in lines[3]
    assert start_report(files, [], []) == lines[:1]


def test_a_damaged_params_file_falls_back_and_a_refused_value_is_skipped_naming_them(tmp_path):
    """As ArduPilot boots on whatever its parameter storage holds, a damaged or refused saved
    parameter never stops the start (what the start does instead: tests/unit/test_state_files.py)."""
    from autopilot.config import load_autopilot_config
    from autopilot.links.gcs.params import ParamTable, load_saved_parameters

    path = tmp_path / "params.json"
    path.write_text('{"CTL_EPS": ')
    saved = load_saved_parameters(path)
    assert saved.value is None and saved.lost and saved.damaged.startswith(f"{path}:1: saved parameters file "
                                                                           "is not valid JSON"), saved
    path.write_text('{"CTL_EPS": 5000}')
    saved = load_saved_parameters(path)
    applied, rejected = ParamTable(load_autopilot_config()).apply_saved(saved.value, str(path))
    assert applied == [] and rejected == [f"{path}: CTL_EPS: 5000 out of range [0.0001, 1000] kg.m/s"], rejected
