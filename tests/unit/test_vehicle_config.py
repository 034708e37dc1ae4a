"""The vehicle file: Table I is read once, and invalid values name the file, line and key."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from autopilot.config_io import ConfigError
from simulator.scenario import SCENARIO_DIR, load_scenario
from simulator.vehicle import DEFAULT_VEHICLE, load_vehicle

TEXT = DEFAULT_VEHICLE.read_text()


def test_table_i_values():
    p = load_vehicle()
    assert p.m == 100.0 and p.F_b == pytest.approx(p.m * p.g)
    np.testing.assert_array_equal(p.r_G, [0, 0, 0.01])
    np.testing.assert_array_equal(p.M_a, [[32.6, 3, 4], [3, 484.8, 1], [4, 1, 394]])
    np.testing.assert_array_equal(p.J0 + p.J_a, [[22.7, 6, 12], [6, 233.4, 9], [12, 9, 203.1]])
    np.testing.assert_array_equal(p.K_Omega_q, [10, 352, 437])
    assert p.thrust_max == 200.0 and list(p.torque_max) == [160.0] * 3


def mutate(tmp_path, pattern, replacement):
    text, n = re.subn(pattern, replacement, TEXT, count=1, flags=re.M)
    assert n == 1, pattern
    f = tmp_path / "vehicle.toml"
    f.write_text(text)
    return f


def line_of(file: Path, key_start: str) -> int:
    for number, line in enumerate(file.read_text().splitlines(), start=1):
        if line.startswith(key_start):
            return number
    raise AssertionError(key_start)


@pytest.mark.parametrize("pattern,replacement,key,why", [
    (r"^mass = 100\.0", "mass = -1.0", "body.mass", "must be > 0"),
    (r"^thrust_max = 200\.0", "thrust_max = 0", "actuators.thrust_max", "must be > 0"),
    (r"^torque_max = \[160\.0, 160\.0, 160\.0\]", "torque_max = [160.0, 160.0]", "actuators.torque_max", "list of 3"),
    (r"^K_dq = \[33\.0", "K_dq = [-33.0", "damping.K_dq", "must be >= 0"),
    (r"^r_G = \[0\.0, 0\.0, 0\.01\]", 'r_G = [0.0, 0.0, "1 cm"]', "body.r_G", "must be a number"),
    (r"^  \[10\.0, 1\.0, 2\.0\],", "  [10.0, 1.0, 3.0],", "body.J0", "must be symmetric"),
    (r"^g = 9\.81", "g = 9.81\ngravity = 9.81", "environment.gravity", "is not a known key"),
])
def test_invalid_values_name_the_file_line_and_key(tmp_path, pattern, replacement, key, why):
    f = mutate(tmp_path, pattern, replacement)
    with pytest.raises(ConfigError) as info:
        load_vehicle(f)
    message = str(info.value)
    assert key in message and why in message, message
    table, name = key.split(".")
    assert f"{f}:{line_of(f, name)}:" in message, message


def test_missing_key_is_named(tmp_path):
    f = mutate(tmp_path, r"^water_density = .*$", "")
    with pytest.raises(ConfigError, match="missing key environment.water_density"):
        load_vehicle(f)


def test_scenario_typo_is_named(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text((SCENARIO_DIR / "paper.toml").read_text().replace("rates =", "rate ="))
    with pytest.raises(ConfigError, match="missing key initial.rates"):
        load_scenario(f)


def test_every_shipped_scenario_loads():
    names = {f.stem: load_scenario(f) for f in SCENARIO_DIR.glob("*.toml")}
    assert {"paper", "calm", "downwelling", "current_step", "knockdown", "upwelling"} <= set(names), sorted(names)


def test_a_step_current_changes_at_its_time():
    s = load_scenario(SCENARIO_DIR / "current_step.toml")
    assert np.array_equal(s.current.velocity_at(0.0), [0.0, 0.0, 0.0])
    assert np.array_equal(s.current.velocity_at(14.99), [0.0, 0.0, 0.0])
    assert np.array_equal(s.current.velocity_at(15.0), [0.0, 3.0, 0.0]), "the step is in force from step_time on"
    assert s.reference.start == (0.0, 0.0, 10.0) and np.array_equal(s.xi0, [0.0, 0.0, 10.0])


def test_a_step_current_needs_its_keys(tmp_path):
    f = tmp_path / "s.toml"
    f.write_text((SCENARIO_DIR / "current_step.toml").read_text().replace("step_time =", "step_tim ="))
    with pytest.raises(ConfigError, match="missing key current.step_time"):
        load_scenario(f)
    f.write_text((SCENARIO_DIR / "paper.toml").read_text().replace('kind = "constant"', 'kind = "gusty"'))
    with pytest.raises(ConfigError, match="current.kind"):
        load_scenario(f)
