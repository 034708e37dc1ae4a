"""Profiles on Section IV (what issue 6 requires of `tuned`), reproducible campaign cases, a
campaign in this process (the pooled and Dask paths start processes: tests/sitl/test_campaign_workers.py)."""

from __future__ import annotations

import json
import math

from pathlib import Path

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.config_io import ConfigError
from autopilot.control.conditions import check_gain_conditions
from autopilot.control.controller import pack_params
from autopilot.config.profiles import (PROFILE_NAMES, load_profile, make_controller, profile_index,
                                        profile_name)
from auv_tools.offline.campaign import CampaignOptions, case_run, make_case, run_campaign, tasks
from auv_tools.offline.closed_loop import run_closed_loop
from auv_tools.offline.metrics import compute_metrics
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle

ROOT = Path(__file__).resolve().parents[2]
VEHICLE = load_vehicle()
SCENARIO = load_scenario()
SHORT = CampaignOptions(duration=12.0)      # short cases: the execution paths, not the figures


@pytest.fixture(scope="module")
def section_iv():
    out = {}
    for name in ("paper", "tuned", "baseline"):
        run = run_closed_loop(make_controller(name), VEHICLE, SCENARIO, name=name)
        out[name] = compute_metrics(run)
    return out


def test_paper_profile_is_autopilot_toml_exactly():
    assert np.array_equal(pack_params(load_profile("paper").params), pack_params(load_autopilot_config().controller))
    assert load_profile("simple").params.law == "simple"


def test_profile_parameter_round_trips_and_errors_name_the_problem():
    for name in PROFILE_NAMES:
        assert profile_name(profile_index(name)) == name
    with pytest.raises(ConfigError, match="unknown profile 'fast'"):
        load_profile("fast")
    with pytest.raises(ConfigError, match="CTL_PROFILE"):
        profile_name(1.5)


def test_tuned_keeps_the_gain_conditions():
    violations = check_gain_conditions(load_profile("tuned").params, SCENARIO.reference.speed)
    assert not violations, "; ".join(v.message for v in violations)


def test_tuned_settles_faster_than_paper_and_baseline_and_is_accurate(section_iv):
    t = {n: m["settle_time_0p1"] for n, m in section_iv.items()}
    assert None not in t.values(), f"every profile should settle to 0.1 m on Section IV: {t}"
    assert t["tuned"] < t["paper"] and t["tuned"] < t["baseline"], f"settle times to 0.1 m: {t}"
    tuned = section_iv["tuned"]
    assert tuned["max_err_last_50s"] < 3e-3, f"tuned steady error {tuned['max_err_last_50s'] * 1e3:.2f} mm (≥ 3 mm)"
    assert tuned["max_roll_deg"] < 5.0, f"tuned roll peak {tuned['max_roll_deg']:.1f}° (≥ 5°)"


HARD_TUNING_CASES = [(2026, 20), (2027, 18), (2027, 59), (2027, 195)]
"""Tuning-seed vehicles (heavy sway added mass, weak yaw damping) on which the earlier tuned
gains settled tail first or looped round the circle (docs/controller.md)."""


@pytest.mark.parametrize("seed,index", HARD_TUNING_CASES)
def test_tuned_flies_the_hard_tuning_cases_forward(seed, index):
    row = run_campaign(tasks(["tuned"], seed, [index], CampaignOptions()), workers=1)[0]
    assert row["converged"] and not row["loss_of_control"], f"case {seed}:{index}: {row['loss_reason']}"
    assert row["max_roll_deg"] < 10.0 and row["settle_time_0p1"] < 100.0, row


def test_cases_are_reproducible_and_draw_valid_vehicles():
    opts = CampaignOptions()
    a, b = make_case(7, 3, VEHICLE, SCENARIO, opts), make_case(7, 3, VEHICLE, SCENARIO, opts)
    assert np.array_equal(a.vehicle.M_a, b.vehicle.M_a) and np.array_equal(a.scenario.xi0, b.scenario.xi0)
    assert not np.array_equal(make_case(7, 4, VEHICLE, SCENARIO, opts).vehicle.J0, a.vehicle.J0)
    for i in range(20):
        c = make_case(11, i, VEHICLE, SCENARIO, opts)
        for name in ("J0", "M_a", "J_a"):
            A, A0 = getattr(c.vehicle, name), getattr(VEHICLE, name)
            assert np.array_equal(A, A.T), f"case {i}: {name} not symmetric"
            assert np.all(np.linalg.eigvalsh(A) > 0), f"case {i}: {name} not positive definite"
            ratio = A / A0
            assert np.all((ratio >= 0.7 - 1e-12) & (ratio <= 1.3 + 1e-12)), f"case {i}: {name} beyond ±30 %"
        assert len({round(r, 12) for r in (c.vehicle.M_a / VEHICLE.M_a).ravel()}) >= 6, "entries must scale independently"
        assert np.linalg.norm(c.scenario.current.velocity_at(0.0)) <= 0.3 + 1e-12
        assert np.linalg.norm(c.scenario.xi0 - SCENARIO.xi0) <= 5.0 + 1e-12
    slow = make_case(11, 0, VEHICLE, SCENARIO, CampaignOptions(varying_current=True)).scenario.current
    speeds = [np.linalg.norm(slow.velocity_at(t)) for t in np.linspace(0, 300, 61)]
    assert max(speeds) <= 0.3 + 1e-12 and max(speeds) - min(speeds) > 1e-3, "the slow current should vary, within 0.3 m/s"


def test_campaign_flies_a_trajectory_mission_file(tmp_path, capsys):
    """--mission: the mission's reference, not the scenario's (a starboard circle here), and a
    waypoint mission (not a trajectory) is refused with the file named."""
    from auv_tools.cli import main

    mission = tmp_path / "starboard.toml"
    mission.write_text((ROOT / "config" / "missions" / "paper_circle.toml").read_text()
                       .replace('turn = "port"', 'turn = "starboard"'))
    opts = CampaignOptions(duration=12.0, mission=str(mission))
    case, run = case_run("tuned", 3, 0, opts)
    _, plain = case_run("tuned", 3, 0, SHORT)
    assert run.xi_r[-1, 1] > 0.5 and plain.xi_r[-1, 1] < -0.5, "starboard turns east, the paper's circle west"
    assert main(["campaign", "--runs", "1", "--seed", "3", "--workers", "1", "--duration", "5", "--no-figures",
                 "--out", str(tmp_path), "--mission", str(ROOT / "config" / "missions" / "box.toml")]) == 2
    assert "box.toml" in capsys.readouterr().err


def test_auv_compare_json(tmp_path, capsys):
    from auv_tools.cli import main

    code = main(["compare", "--profile", "paper", "--profile", "baseline", "--duration", "5",
                 "--out", str(tmp_path), "--json"])
    assert code == 0
    out = json.loads(capsys.readouterr().out)
    assert list(out) == ["paper", "baseline"]
    assert all(math.isfinite(m["iae"]) and m["effort"] > 0 for m in out.values())
    assert (tmp_path / "compare_error.png").exists()
