"""Vehicle files: `--vehicle NAME|FILE` resolves to config/vehicles/NAME.toml, whose [vehicle]
table names everything that belongs to the vehicle; bad entries name the file, line and key."""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np
import pytest

from autopilot.config_io import ConfigError
from autopilot.vehicle_file import CONFIG_DIR, VEHICLE_DIR, read_vehicle_file, vehicle_path
from auv_tools.commands._run import add_run_files, resolve_run_files
from simulator.vehicle import VehicleParams, load_vehicle

PAPER = (VEHICLE_DIR / "paper.toml").read_text()


def test_a_name_is_a_file_of_config_vehicles_and_a_path_is_a_path(tmp_path):
    assert vehicle_path("paper") == VEHICLE_DIR / "paper.toml"
    assert vehicle_path("paper.toml") == Path("paper.toml")
    assert vehicle_path(str(tmp_path / "v")) == tmp_path / "v"
    with pytest.raises(ConfigError, match="unknown vehicle 'nope'.*vehicles: .*paper"):
        vehicle_path("nope")


def test_the_paper_vehicle_names_the_shipped_files():
    spec = read_vehicle_file("paper")
    assert spec.dynamics == "paper" and spec.name == "paper"
    assert spec.autopilot == CONFIG_DIR / "autopilot.toml"
    assert spec.profiles == CONFIG_DIR / "profiles"
    assert spec.scenario == CONFIG_DIR / "scenarios" / "paper.toml"
    assert spec.mission == CONFIG_DIR / "missions" / "paper_circle.toml"
    assert isinstance(load_vehicle("paper"), VehicleParams)


def test_a_table_i_file_without_a_vehicle_table_is_the_paper_kind(tmp_path):
    f = tmp_path / "old.toml"
    f.write_text(PAPER[PAPER.index("[environment]"):])
    spec = read_vehicle_file(f)
    assert spec.dynamics == "paper" and spec.autopilot == CONFIG_DIR / "autopilot.toml"
    old, new = load_vehicle(f), load_vehicle("paper")
    assert all(np.array_equal(getattr(old, k), getattr(new, k)) for k in VehicleParams.__dataclass_fields__)


def _copy(tmp_path, old, new):
    assert old in PAPER, old
    f = tmp_path / "v.toml"
    # keep the relative paths valid from tmp_path: point them at the shipped files
    text = PAPER.replace(old, new).replace('"../', f'"{CONFIG_DIR}/')
    f.write_text(text)
    return f


def line_of(f: Path, start: str) -> int:
    return next(n for n, line in enumerate(f.read_text().splitlines(), 1) if line.startswith(start))


@pytest.mark.parametrize("old,new,key,why", [
    ('dynamics = "paper"', 'dynamics = "glider"', "vehicle.dynamics", "must be one of paper, remus100"),
    ('scenario = "../scenarios/paper.toml"', 'scenario = "../scenarios/nowhere.toml"', "vehicle.scenario",
     "names a file that does not exist"),
    ('profiles = "../profiles"', 'profiles = "../autopilot.toml"', "vehicle.profiles",
     "names a directory that does not exist"),
    ('name = "paper"', 'name = "paper"\ncolour = "yellow"', "vehicle.colour", "is not a known key"),
])
def test_bad_entries_name_the_file_line_and_key(tmp_path, old, new, key, why):
    f = _copy(tmp_path, old, new)
    with pytest.raises(ConfigError) as info:
        read_vehicle_file(f)
    message = str(info.value)
    assert key in message and why in message, message
    assert f"{f}:{line_of(f, key.split('.')[1])}:" in message, message


def test_a_missing_entry_names_the_key_and_the_line_of_its_table(tmp_path):
    f = _copy(tmp_path, 'autopilot = "../autopilot.toml"          # the autopilot\'s estimates, limits, gains, rates\n', "")
    with pytest.raises(ConfigError) as info:
        read_vehicle_file(f)
    assert f"{f}:{line_of(f, '[vehicle]')}: missing key vehicle.autopilot" in str(info.value)


def test_one_switch_fills_scenario_config_and_profiles_unless_given(tmp_path):
    p = argparse.ArgumentParser()
    add_run_files(p)
    args = p.parse_args([])
    resolve_run_files(args)
    assert (args.vehicle, args.scenario, args.config, args.profile_dir) == (
        VEHICLE_DIR / "paper.toml", CONFIG_DIR / "scenarios" / "paper.toml", CONFIG_DIR / "autopilot.toml",
        CONFIG_DIR / "profiles")
    args = p.parse_args(["--vehicle", "paper", "--scenario", "x.toml"])
    resolve_run_files(args)
    assert args.scenario == Path("x.toml") and args.config == CONFIG_DIR / "autopilot.toml"
