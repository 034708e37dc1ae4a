"""Unit tier: profile files through the declarations, loaded once, then served without file I/O."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from autopilot.config import DEFAULT_AUTOPILOT, ConfigError, load_autopilot_config
from autopilot.config.profiles import (PROFILE_DIR, PROFILE_NAMES, controller_for, load_profile, load_profiles)
from autopilot.control.baseline import BaselineController
from autopilot.control.controller import TrackingController


@pytest.fixture
def copies(tmp_path):
    """A copy of the shipped configuration and profile directory that a test may change or delete."""
    config = tmp_path / "autopilot.toml"
    shutil.copy(DEFAULT_AUTOPILOT, config)
    profiles = tmp_path / "profiles"
    shutil.copytree(PROFILE_DIR, profiles)
    return config, profiles


def _edit(file, old: str, new: str) -> None:
    text = file.read_text(encoding="utf-8")
    assert old in text, f"{file.name} lacks {old!r}"
    file.write_text(text.replace(old, new, 1), encoding="utf-8")


def test_profiles_lay_their_keys_over_the_configuration():
    config = load_autopilot_config()
    profiles = load_profiles()
    assert profiles.names == PROFILE_NAMES
    tuned = profiles.get("tuned").params
    assert tuned.gains.epsilon == 150.0 and tuned.join.enabled, "tuned.toml's own keys"
    assert tuned.gains.k_p1 == config.controller.gains.k_p1, "a key tuned.toml does not set is the config's"
    assert profiles.get("simple").params.law == "simple" and profiles.get("simple").kind == "tracking"
    baseline = profiles.get("baseline")
    assert baseline.kind == "baseline" and baseline.params.gains.zone_psi == pytest.approx(np.radians(17.2))
    assert baseline.params.model.m2 == config.controller.model.m2, "the baseline flies the config's [model]"
    assert np.array_equal(baseline.params.model.J, config.controller.model.J)
    with pytest.raises(ConfigError, match="unknown profile 'fast'"):
        profiles.get("fast")


def test_controller_for_follows_todays_rules():
    config = load_autopilot_config()
    profiles = load_profiles()
    stronger = config.with_values({"limits.thrust_max": 300.0, "gains.k_u": 3.0})
    paper = profiles.controller_for(stronger, "paper")
    assert isinstance(paper, TrackingController) and paper.params.gains.k_u == 3.0, "paper flies the config's gains"
    assert profiles.controller_for(stronger, "simple").params.law == "simple"
    tuned = profiles.controller_for(stronger, "tuned")
    assert tuned.params.gains.k_u == profiles.get("tuned").params.gains.k_u, "tuned keeps its file's gains"
    assert tuned.params.limits.thrust_max == 300.0, "the vehicle's limits apply to every profile"
    baseline = profiles.controller_for(stronger, "baseline")
    assert isinstance(baseline, BaselineController) and baseline.params.limits.thrust_max == 300.0
    assert profiles.controller_for(config).params.join.enabled, "config.profile (tuned) by default"


def test_loaded_profiles_never_read_a_file_again(copies):
    config_file, profile_dir = copies
    config = load_autopilot_config(config_file)
    profiles = load_profiles(config_file, profile_dir)
    first = controller_for(config, "baseline", profile_dir)      # the module-level cache, filled now
    shutil.rmtree(profile_dir)
    config_file.unlink()
    for name in PROFILE_NAMES:                   # would raise "cannot read configuration file" on a read
        profiles.controller_for(config, name)
    again = controller_for(config, "baseline", profile_dir)
    assert np.array_equal(again.params.model.J, first.params.model.J)


@pytest.mark.parametrize("profile, old, new, message", [
    ("tuned", "eta = 560.0", "eta = 0.5", "tuned.toml:{line}: gains.eta must be in [1, 100000], got 0.5"),
    ("tuned", "eta = 560.0", "etta = 560.0", "tuned.toml:{line}: gains.etta is not a known key here"),
    ("tuned", "[join]", "[rates]", "tuned.toml:{line}: rates is not a table a tracking profile may set"),
    ("baseline", "zeta = 0.9", "zeta = -0.9", "baseline.toml:{line}: baseline.yaw.zeta must be > 0, got -0.9"),
    ("baseline", "zone_deg = 17.2", "zone_deg = 200.0", "baseline.toml:{line}: baseline.yaw.zone_deg must be in (0, 180]"),
    ("paper", 'kind = "tracking"', 'kind = "pid"', "paper.toml:{line}: profile.kind must be one of tracking, baseline"),
])
def test_a_bad_profile_file_is_named_with_line_and_key(copies, profile, old, new, message):
    config_file, profile_dir = copies
    file = profile_dir / f"{profile}.toml"
    _edit(file, old, new)
    line = next(i for i, text in enumerate(file.read_text().splitlines(), start=1) if text.startswith(new.split("\n")[0]))
    with pytest.raises(ConfigError) as info:
        load_profile(profile, config_file, profile_dir)
    assert message.format(line=line) in str(info.value), str(info.value)
    with pytest.raises(ConfigError):
        load_profiles(config_file, profile_dir)       # at start: every profile is checked


def test_a_missing_baseline_table_is_named(copies):
    config_file, profile_dir = copies
    _edit(profile_dir / "baseline.toml", "[baseline.roll]", "[baseline.rol]")
    with pytest.raises(ConfigError, match="missing key baseline.roll"):
        load_profile("baseline", config_file, profile_dir)


def test_a_cross_rule_broken_by_a_profile_names_the_profile_file(copies):
    config_file, profile_dir = copies
    _edit(profile_dir / "tuned.toml", "[gains]", "[model]\nadded_mass = [30.0, 440.0, 400.0]\n\n[gains]")
    with pytest.raises(ConfigError, match=r"tuned\.toml:\d+: model\.added_mass must be axisymmetric"):
        load_profile("tuned", config_file, profile_dir)
