"""Unit tier: the ground segment's pure decisions (mode machine, parameter table), no sockets."""

from __future__ import annotations

import math

import pytest

from autopilot.config import PROFILES, load_autopilot_config
from autopilot.config_io import ConfigError
from autopilot.links.gcs.params import PARAMS, ParamTable, load_overrides, save_overrides
from autopilot.vehicle.modes import EndAction, FailsafeAction, Mode, ModeMachine


def test_mode_numbers_are_the_cli_contract():
    assert {m.name: m.value for m in Mode} == {"STANDBY": 0, "AUTO": 1, "GUIDED": 2, "LOITER": 3, "SURFACE": 4}


def test_modes_need_arming_and_a_mission_for_auto():
    mm = ModeMachine()
    d = mm.request(Mode.LOITER, mission_valid=True)
    assert not d.accepted and "armed" in d.reason and mm.mode is Mode.STANDBY, d
    assert not mm.arm(["no vehicle state received yet"]).accepted and not mm.armed
    assert mm.arm([]).accepted and mm.armed and mm.mode is Mode.STANDBY
    d = mm.request(Mode.AUTO, mission_valid=False)
    assert not d.accepted and "mission" in d.reason, d
    assert mm.request(Mode.AUTO, mission_valid=True).accepted and mm.mode is Mode.AUTO
    assert mm.mission_finished(EndAction.RTL).mode is Mode.LOITER
    assert mm.disarm().mode is Mode.STANDBY and not mm.armed


def test_failsafe_latches_surface_until_cleared():
    mm = ModeMachine()
    mm.arm([])
    mm.request(Mode.AUTO, mission_valid=True)
    assert mm.failsafe("gcs_lost", FailsafeAction.CONTINUE).mode is Mode.AUTO, "continue must not change the mode"
    d = mm.failsafe("stale_state", FailsafeAction.SURFACE)
    assert d.accepted and mm.mode is Mode.SURFACE
    assert mm.failsafe("gcs_lost", FailsafeAction.LOITER).mode is Mode.SURFACE, "a milder failsafe must not dive again"
    d = mm.request(Mode.AUTO, mission_valid=True)
    assert not d.accepted and "failsafe" in d.reason, d
    assert mm.request(Mode.LOITER, mission_valid=True).accepted
    mm.clear_failsafe()
    assert mm.request(Mode.AUTO, mission_valid=True).accepted


def test_param_table_rejects_and_keeps_the_old_value():
    table = ParamTable(load_autopilot_config())
    old = table.value("CTL_KP1")
    for value, why in ((math.nan, "finite"), (1e6, "range"), (0.5, "(38)")):
        r = table.propose("CTL_KP1", value, armed=True, max_ref_speed=1.0)
        assert not r.accepted and r.value == old and why in r.reason, (value, r)
    r = table.propose("CTL_KP1", 0.5, armed=False, max_ref_speed=1.0)
    assert r.accepted and "arming will be refused" in r.reason, r
    assert table.config.controller.gains.k_p1 == 0.5
    r = table.propose("FS_GCS_ACT", 1.5, armed=False, max_ref_speed=None)
    assert not r.accepted, "an enumeration takes whole numbers only"
    assert not table.propose("NO_SUCH", 1.0, armed=False, max_ref_speed=None).accepted


def test_param_names_fit_and_overrides_round_trip(tmp_path):
    assert all(len(p.name) <= 16 for p in PARAMS)
    table = ParamTable(load_autopilot_config())
    assert table.propose("INR_K1_Z", 1234.0, armed=False, max_ref_speed=None).accepted
    path = tmp_path / "p.json"
    save_overrides(path, table.overrides())
    fresh = ParamTable(load_autopilot_config())
    fresh.apply_overrides(load_overrides(path), str(path))
    assert fresh.value("INR_K1_Z") == 1234.0 and fresh.config.controller.inner.K1[2] == 1234.0
    path.write_text('{"LIM_THRUST": -5}')
    with pytest.raises(ConfigError, match="LIM_THRUST"):
        ParamTable(load_autopilot_config()).apply_overrides(load_overrides(path), str(path))


def test_param_set_uses_the_loaders_cross_rules_and_keeps_the_old_config():
    table = ParamTable(load_autopilot_config())
    before = table.config
    r = table.propose("FS_STALE_TMO", 0.015, armed=False, max_ref_speed=None)
    assert not r.accepted and r.value == 0.25 and r.config is before, r
    assert r.reason == "FS_STALE_TMO: failsafe.stale_state_timeout must cover at least two control periods (0.02 s)"
    assert table.config is before and table.value("FS_STALE_TMO") == 0.25


def test_param_set_changes_exactly_one_value_through_the_typed_config():
    table = ParamTable(load_autopilot_config())
    before = dict(table.config.values)
    assert table.propose("CTL_KXI_Y", 1500.0, armed=False, max_ref_speed=None).accepted
    changed = {k for k, v in table.config.values.items() if v != before[k]}
    assert changed == {"gains.K_xi"} and table.config.values["gains.K_xi"] == (900.0, 1500.0, 1870.0)
    assert list(table.config.controller.gains.K_xi) == [900.0, 1500.0, 1870.0]
    assert table.propose("MIS_END_ACT", 1.0, armed=True, max_ref_speed=None).accepted
    assert table.config.mission.end_action == "surface" and table.value("MIS_END_ACT") == 1.0
    assert table.propose("FS_GCS_ACT", 2.0, armed=False, max_ref_speed=None).accepted
    assert table.config.gcs.loss_action == "surface"
    assert table.overrides() == {"CTL_KXI_Y": 1500.0, "MIS_END_ACT": 1.0, "FS_GCS_ACT": 2.0}


def test_profile_parameter_switches_disarmed_only():
    table = ParamTable(load_autopilot_config())
    assert table.value("CTL_PROFILE") == PROFILES.index("tuned")
    r = table.propose("CTL_PROFILE", float(PROFILES.index("paper")), armed=True, max_ref_speed=None)
    assert not r.accepted and "disarm" in r.reason and table.config.profile == "tuned", r
    assert not table.propose("CTL_PROFILE", 4.0, armed=False, max_ref_speed=None).accepted
    assert table.propose("CTL_PROFILE", float(PROFILES.index("baseline")), armed=False, max_ref_speed=None).accepted
    assert table.config.profile == "baseline" and table.config.values["controller.profile"] == "baseline"


def test_param_table_ranges_are_the_declarations():
    table = ParamTable(load_autopilot_config())
    for spec in PARAMS:
        assert spec.min <= table.value(spec.name) <= spec.max, f"{spec.name}: the shipped value is out of range"
        r = table.propose(spec.name, spec.max + 1.0, armed=False, max_ref_speed=None)
        assert not r.accepted and "out of range" in r.reason, (spec.name, r)


def test_apply_overrides_says_what_it_applied(tmp_path):
    table = ParamTable(load_autopilot_config())
    applied = table.apply_overrides({"CTL_EPS": 0.101, "FS_GCS_TMO": 5.0}, "p.json")
    assert applied == [("CTL_EPS", 0.1, 0.101), ("FS_GCS_TMO", 5.0, 5.0)]
    with pytest.raises(ConfigError, match=r"^p\.json: unknown parameter 'CTL_NOPE'"):
        table.apply_overrides({"CTL_NOPE": 1.0}, "p.json")
