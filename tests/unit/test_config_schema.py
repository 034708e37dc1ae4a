"""Unit tier: the configuration declarations and the TOML loader built on them (no processes)."""

from __future__ import annotations

import re
import tomllib

import numpy as np
import pytest

from autopilot.config import (DEFAULT_AUTOPILOT, DEFAULT_GCS, DEFAULT_GEODETIC, ConfigError, build_config,
                              load_autopilot_config)
from autopilot.config.profiles import PROFILE_DIR
from autopilot.config.schema import (CHOICE, FLOAT, MAVLINK_PARAMS, PARAM, POSITIVE, SECTION, SECTIONS, VECTOR,
                                     Range, check_value)
from autopilot.control.join import JoinParams
from autopilot.guidance.envelope import Envelope
from autopilot.links.gcs.params import PARAMS

TEXT = DEFAULT_AUTOPILOT.read_text(encoding="utf-8")


def _keys(data: dict, path: str = "") -> list[str]:
    """Every leaf key path of a TOML document (tables that are sections are walked into)."""
    out = []
    for name, value in data.items():
        key = f"{path}.{name}" if path else name
        out += _keys(value, key) if isinstance(value, dict) and key in SECTION else [key]
    return out


@pytest.mark.parametrize("file", [DEFAULT_AUTOPILOT, *sorted(PROFILE_DIR.glob("*.toml"))], ids=lambda p: p.name)
def test_every_key_of_the_shipped_files_is_declared_and_within_its_range(file):
    data = tomllib.loads(file.read_text(encoding="utf-8"))
    keys = _keys(data)
    assert keys, f"{file} holds no keys"
    for key in keys:
        assert key in PARAM, f"{file.name}: {key} has no declaration in autopilot/config/schema.py"
        value = data
        for part in key.split("."):
            value = value[part]
        check_value(key, value)      # raises, naming the key, when the shipped value breaks its range


def test_every_declaration_has_a_doc_and_numbers_a_unit_or_a_reason_not_to():
    unitless = {"baseline.yaw.zeta", "baseline.pitch.zeta", "baseline.roll.zeta", "mission.max_items",
                "join.turn_share"}
    for p in PARAM.values():
        assert p.doc and "\n" not in p.doc, f"{p.key}: a one-line doc is required"
        if p.kind in (FLOAT, VECTOR) and p.key not in unitless:
            assert p.unit, f"{p.key}: a number needs its unit"


def test_mavlink_parameters_are_todays_contract_in_todays_order():
    names = [p.name for p in PARAMS]
    assert names == ["CTL_KP1", "CTL_KP2", "CTL_KXI_X", "CTL_KXI_Y", "CTL_KXI_Z", "CTL_KI_X", "CTL_KI_Y",
                     "CTL_KI_Z", "CTL_ETA", "CTL_KU", "CTL_EPS", "CTL_KLAMBDA", "INT_IDD_MAX", "INT_DELTA",
                     "INT_KPI", "INT_KVI", "INR_K1_X", "INR_K1_Y", "INR_K1_Z", "INR_K2_X", "INR_K2_Y", "INR_K2_Z",
                     "DRV_TAU", "LIM_THRUST", "LIM_TORQUE_X", "LIM_TORQUE_Y", "LIM_TORQUE_Z", "FS_STALE_TMO",
                     "FS_LINK_TMO", "FS_GCS_TMO", "FS_GCS_ACT", "MIS_END_ACT", "CTL_PROFILE", "FS_DEPTH_MAX",
                     "FS_DEPTH_MIN", "FS_DEPTH_MRG", "FS_DEPTH_ACT", "FS_RANGE_MAX", "FS_RANGE_ACT", "FS_ROLL_MAX",
                     "FS_XI_GROW", "FS_XI_TRACK", "FS_XI_DWELL", "FS_LOC_ACT"] + [
                     f"SERVO{n}_{what}" for n in range(1, 9) for what in ("FUNCTION", "REVERSED", "TRIM", "MIN", "MAX")]
    keys = {p.name: (p.key, p.index) for p in PARAMS}
    assert keys["CTL_KP1"] == ("gains.k_p1", None) and keys["CTL_KXI_Z"] == ("gains.K_xi", 2)
    assert keys["DRV_TAU"] == ("derivatives.filter_tau", None) and keys["FS_GCS_TMO"] == ("gcs.heartbeat_timeout", None)
    assert keys["MIS_END_ACT"] == ("mission.end_action", None) and keys["CTL_PROFILE"] == ("controller.profile", None)
    assert keys["FS_ROLL_MAX"] == ("failsafe.roll_max_deg", None) and keys["FS_LOC_ACT"] == ("failsafe.loc_action", None)


def test_the_limits_are_si_inside_and_their_rule_is_checked():
    config = load_autopilot_config()
    assert config.values["failsafe.roll_max_deg"] == 45.0, "the file and MAVLink say degrees"
    assert config.failsafes.roll_max == pytest.approx(np.radians(45.0)), "the typed config says radians"
    tight = config.with_values({"failsafe.roll_max_deg": 30.0, "failsafe.depth_max": 20.0})
    assert tight.failsafes.roll_max == pytest.approx(np.radians(30.0)) and tight.failsafes.depth_max == 20.0
    with pytest.raises(ConfigError, match=r"failsafe\.depth_min must be below depth_max \(20 m\)"):
        tight.with_values({"failsafe.depth_min": 25.0})
    assert config.with_values({"failsafe.depth_max": 0.0, "failsafe.depth_min": 25.0}).failsafes.depth_max == 0.0, \
        "with the depth limit off, depth_min is free"


def test_one_range_per_parameter_for_toml_and_mavlink():
    for spec in PARAMS:
        decl = PARAM[spec.key]
        if decl.kind == CHOICE:
            assert (spec.min, spec.max) == (0, len(decl.choices) - 1), spec.name
            continue
        assert (spec.min, spec.max) == (decl.range.lo, decl.range.hi), spec.name
        above = spec.max * 1.01 + 0.01
        value = above if decl.kind != VECTOR else [above] * decl.size
        with pytest.raises(ConfigError, match=re.escape(spec.key)):
            check_value(spec.key, value)
    assert all(p.range.closed for p in MAVLINK_PARAMS)


def test_range_text_and_problems():
    assert Range(0.01, 100.0).text() == "[0.01, 100]" and POSITIVE.text() == "> 0"
    assert Range(0.0, 60.0, lo_open=True, hi_open=True).text() == "(0, 60)"
    assert POSITIVE.problem(0.0) == "must be > 0, got 0.0" and POSITIVE.problem(1e-9) is None
    assert Range(0.01, 100.0).problem(500.0) == "must be in [0.01, 100], got 500.0"


def _load_with(tmp_path, old: str, new: str):
    assert old in TEXT, f"the shipped config lacks {old!r}"
    file = tmp_path / "autopilot.toml"
    file.write_text(TEXT.replace(old, new, 1), encoding="utf-8")
    return file, load_autopilot_config(file)


def _line_of(file, needle: str) -> int:
    return next(i for i, line in enumerate(file.read_text().splitlines(), start=1) if line.startswith(needle))


@pytest.mark.parametrize("old, new, needle, message", [
    ("k_p1 = 5.6154", "k_p1 = -1", "k_p1 =", "gains.k_p1 must be in [0.01, 100], got -1.0"),
    ("k_p1 = 5.6154", "k_p1 = 150.0", "k_p1 =", "gains.k_p1 must be in [0.01, 100], got 150.0"),
    ("k_p1 = 5.6154", 'k_p1 = "fast"', "k_p1 =", "gains.k_p1 must be a number, got 'fast'"),
    ("k_u = 2.0", "k_u = 2.0\nk_uu = 1.0", "k_uu", "gains.k_uu is not a known key here"),
    ("K_dl = [1.0, 6.0]", "K_dl = [1.0, -6.0]", "K_dl", "model.K_dl entry 2 must be >= 0, got -6.0"),
    ("K_dl = [1.0, 6.0]", "K_dl = [1.0]", "K_dl", "model.K_dl must be a list of 2 numbers"),
    ('loss_action = "continue"', 'loss_action = "panic"', "loss_action", "gcs.loss_action must be one of"),
    ("integral = true", "integral = 1", "integral", "controller.integral must be true or false"),
    ("sys_status = 1.0", "sys_status = 60.0", "sys_status", "gcs.rates.sys_status must be in [0, 50]"),
    ("[mission]", "[missions]", "[missions]", "missions is not a known key here"),
    # the cross-field rules, at the key to change
    ("added_mass = [30.0, 440.0, 440.0]", "added_mass = [30.0, 440.0, 441.0]", "added_mass",
     "model.added_mass must be axisymmetric"),
    ("added_mass = [30.0, 440.0, 440.0]", "added_mass = [500.0, 440.0, 440.0]", "added_mass",
     "model.added_mass must describe a slender body"),
    ("inner_hz = 100.0", "inner_hz = 150.0", "inner_hz", "rates.inner_hz must be an integer multiple of control_hz"),
    ("stale_state_timeout = 0.25", "stale_state_timeout = 0.015", "stale_state_timeout",
     "failsafe.stale_state_timeout must cover at least two control periods (0.02 s)"),
    ("cruise_speed = 0.8", "cruise_speed = 2.0", "[mission]", "[mission] invalid mission envelope: need 0 < min_speed"),
    ("max_climb_angle_deg = 15.0", "max_climb_angle_deg = 60.0", "max_climb_angle_deg",
     "mission.max_climb_angle_deg must be in (0, 60), got 60.0"),
])
def test_bad_values_fail_with_file_line_and_key(tmp_path, old, new, needle, message):
    with pytest.raises(ConfigError) as info:
        _load_with(tmp_path, old, new)
    file = tmp_path / "autopilot.toml"
    text = str(info.value)
    assert text.startswith(f"{file}:{_line_of(file, needle)}: "), text
    assert message in text, text


def test_a_missing_required_key_or_table_is_named(tmp_path):
    with pytest.raises(ConfigError, match=r"missing key gains\.k_p1"):
        _load_with(tmp_path, "k_p1 = 5.6154", "# k_p1 removed")
    with pytest.raises(ConfigError, match=r"missing key rates$"):
        _load_with(tmp_path, "[rates]\n", "[ratez]\n")


def test_optional_tables_take_the_declared_defaults(tmp_path):
    data = TEXT
    for name in ("mission", "gcs.rates", "gcs", "geodetic", "join"):
        data = re.sub(rf"(?ms)^\[{re.escape(name)}\]\n.*?(?=^\[|\Z)", "", data)
    file = tmp_path / "minimal.toml"
    file.write_text(data, encoding="utf-8")
    config = load_autopilot_config(file)
    assert config.mission == Envelope() and config.geodetic == DEFAULT_GEODETIC
    assert config.gcs == DEFAULT_GCS and config.controller.join == JoinParams()
    assert set(config.gcs.rates) == {p.name for p in SECTION["gcs.rates"].params}


def test_values_rebuild_the_same_config_and_with_values_checks_like_the_loader():
    config = load_autopilot_config()
    again = build_config(config.values, config.source)
    for a, b in zip(config.controller, again.controller):
        for x, y in zip(a, b) if isinstance(a, tuple) else [(a, b)]:
            assert np.array_equal(x, y), (a, b)
    assert (again.rates, again.failsafes, again.gcs, again.mission) == \
           (config.rates, config.failsafes, config.gcs, config.mission)
    faster = config.with_values({"rates.control_hz": 50.0, "rates.inner_hz": 200.0})
    assert faster.rates.control_dt == 0.02 and faster.values["rates.inner_hz"] == 200.0
    assert config.rates.control_hz == 100.0, "with_values must not change the config it was called on"
    with pytest.raises(ConfigError, match=r"rates\.inner_hz must be an integer multiple"):
        config.with_values({"rates.inner_hz": 150.0})
    with pytest.raises(ConfigError, match=r"gains\.k_p1 must be in \[0\.01, 100\]"):
        config.with_values({"gains.k_p1": 0.0})
    with pytest.raises(ConfigError, match="not a known key"):
        config.with_values({"gains.kp1": 1.0})


def test_sections_are_declared_parent_first():
    seen = set()
    for s in SECTIONS:
        parent = s.path.rpartition(".")[0]
        assert not parent or parent in seen, f"[{s.path}] declared before [{parent}]"
        seen.add(s.path)
