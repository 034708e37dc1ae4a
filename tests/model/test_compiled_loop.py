"""The compiled closed loop (auv_tools/offline/compiled_loop.py) flies run_closed_loop's record
bit for bit: every column (ξ, ξ_r, q, V, Ω, commands, flags, diagnostics), the length and the
`diverged` flag, and so the campaign metrics, on the paper scenario for every profile and on
perturbed campaign cases (model error, currents constant and slowly varying, a heading offset
beyond 120° so the turn leg and the join run, a rolled start), on REMUS 100 with its fins,
including runs that diverge. What it cannot fly falls back to the per-tick loop and says why."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import make_controller
from autopilot.vehicle_file import read_vehicle_file
from autopilot.control.reference import CircleReference
from auv_tools.offline.campaign import CampaignOptions, case_metrics, make_case
from auv_tools.offline.closed_loop import RunRecord, run_closed_loop
from auv_tools.offline.compiled_loop import fly, run_compiled
from simulator.scenario import SCENARIO_DIR, Current, StepCurrent, load_scenario
from simulator.vehicle import load_vehicle

VEHICLE = load_vehicle()
SCENARIO = load_scenario()
COLUMNS = ("t", "xi", "xi_r", "q", "V", "Omega", "thrust", "torque", "flags", "diag")


def assert_same_record(a: RunRecord, b: RunRecord) -> None:
    assert (a.name, a.diverged, len(a.t)) == (b.name, b.diverged, len(b.t))
    for col in COLUMNS:
        x, y = getattr(a, col), getattr(b, col)
        assert x.dtype == y.dtype and x.shape == y.shape, col
        rows = np.nonzero(~np.all((x == y) | (np.isnan(x) & np.isnan(y)) if x.dtype.kind == "f" else x == y,
                                  axis=tuple(range(1, x.ndim))))[0]
        assert len(rows) == 0, f"{col} differs first at row {rows[0]} of {len(x)}"
    np.testing.assert_array_equal(a.torque_max, b.torque_max)
    assert a.thrust_max == b.thrust_max


def both(controller, vehicle, scenario, **kw) -> tuple[RunRecord, RunRecord]:
    return run_closed_loop(controller, vehicle, scenario, **kw), run_compiled(controller, vehicle, scenario, **kw)


@pytest.mark.parametrize("profile", ["tuned", "paper", "baseline", "simple"])
def test_the_paper_scenario_is_the_per_tick_record_bit_for_bit(profile):
    per_tick, compiled = both(make_controller(profile), VEHICLE, SCENARIO, name=profile)
    assert len(compiled.t) == 20000 and not compiled.diverged
    assert_same_record(per_tick, compiled)
    assert case_metrics(per_tick) == case_metrics(compiled)


CASES = [
    ("tuned", 9001, 3, CampaignOptions()),
    ("baseline", 9001, 3, CampaignOptions()),
    ("tuned", 4242, 9, CampaignOptions(heading_offset_deg=180.0)),        # facing 176° away
    ("tuned", 2027, 5, CampaignOptions(varying_current=True, current_max=0.5, attitude_offset_deg=20.0)),
    ("baseline", 2027, 5, CampaignOptions(varying_current=True, current_max=0.5, attitude_offset_deg=20.0)),
]


@pytest.mark.parametrize("profile, seed, index, options", CASES)
def test_perturbed_campaign_cases_are_the_per_tick_record_bit_for_bit(profile, seed, index, options):
    case = make_case(seed, index, VEHICLE, SCENARIO, options)
    per_tick, compiled = both(make_controller(profile), case.vehicle, case.scenario, duration=100.0, name=profile)
    assert_same_record(per_tick, compiled)
    assert case_metrics(per_tick) == case_metrics(compiled)
    if options.heading_offset_deg > 90.0:
        assert abs(case.describe["heading_offset_deg"]) > 120.0, "the case turns round"
        assert np.nanmax(compiled.diag_column("join_offset")) > 1.0, "the turn leg and the join ran"


REMUS = read_vehicle_file("remus100")
REMUS_RATES = load_autopilot_config(REMUS.autopilot).rates


@pytest.mark.parametrize("profile", ["tuned", "paper", "baseline"])
def test_remus_100_with_its_fins_is_the_per_tick_record_bit_for_bit(profile):
    """The allocation's actuator commands out on the channel map and back through the
    vehicle's wiring: its scenario, and a perturbed campaign case of it."""
    controller = make_controller(profile, REMUS.autopilot, REMUS.profiles)
    scenario = load_scenario(REMUS.scenario)
    per_tick, compiled = both(controller, load_vehicle("remus100"), scenario, rates=REMUS_RATES, name=profile)
    assert len(compiled.t) == round(scenario.duration * REMUS_RATES.inner_hz) and not compiled.diverged
    assert_same_record(per_tick, compiled)
    assert case_metrics(per_tick) == case_metrics(compiled)
    case = make_case(7312, 4, load_vehicle("remus100"), scenario, CampaignOptions(varying_current=True))
    per_tick, compiled = both(controller, case.vehicle, case.scenario, duration=60.0, rates=REMUS_RATES)
    assert_same_record(per_tick, compiled)


def test_a_step_current_and_a_turned_circle_are_the_per_tick_record():
    scenario = dataclasses.replace(SCENARIO, current=StepCurrent(np.array([0.1, 0.0, 0.0]), step_time=30.0,
                                                                 step_velocity=np.array([-0.2, 0.3, 0.05])))
    reference = CircleReference(radius=15.0, speed=0.8, origin=(1.0, -2.0, 0.5), turn=1, t0=3.0, heading=0.7)
    per_tick, compiled = both(make_controller("tuned"), VEHICLE, scenario, duration=60.0, reference=reference)
    assert_same_record(per_tick, compiled)


@pytest.mark.parametrize("when", [0.0, 2.5])
def test_a_run_that_diverges_stops_at_the_same_frame(when):
    """A current of 1e200 m/s from `when` on: tuned's command stops being a number at that
    frame (the baseline's bounded guidance flies on, or its state overflows a frame later)."""
    scenario = dataclasses.replace(SCENARIO, current=StepCurrent(np.zeros(3), step_time=when,
                                                                 step_velocity=np.array([1e200, 0.0, 0.0])))
    for profile in ("tuned", "baseline"):
        per_tick, compiled = both(make_controller(profile), VEHICLE, scenario, duration=5.0)
        if profile == "tuned":
            assert compiled.diverged and len(compiled.t) == round(when * 100)
        assert_same_record(per_tick, compiled)


def test_inner_loop_at_twice_the_outer_rate_is_the_per_tick_record():
    from autopilot.config import Rates

    per_tick, compiled = both(make_controller("tuned"), VEHICLE, SCENARIO, duration=30.0,
                              rates=Rates(control_hz=50.0, inner_hz=100.0))
    assert_same_record(per_tick, compiled)


def test_what_it_cannot_fly_falls_back_and_says_why():
    controller = make_controller("tuned")
    run, why = fly(controller, VEHICLE, SCENARIO, duration=1.0)
    assert why is None and len(run.t) == 100
    run, why = fly(controller, VEHICLE, SCENARIO, duration=1.0, per_tick=True)
    assert why == "--per-tick" and len(run.t) == 100
    run, why = fly(controller, VEHICLE, SCENARIO, duration=1.0, retargets=[(0.5, CircleReference())])
    assert why == "a retarget mid-flight" and len(run.t) == 100
    _, why = fly(make_controller("tuned"), load_vehicle("remus100"), load_scenario(SCENARIO_DIR / "remus100.toml"),
                 duration=0.1)
    assert why.startswith("a finned vehicle flown with torque actuators"), why

    class Wobbly(Current):
        def velocity_at(self, t):
            return self.velocity * math.cos(t)

    _, why = fly(controller, VEHICLE, dataclasses.replace(SCENARIO, current=Wobbly(np.ones(3))), duration=0.1)
    assert why == "the current is a Wobbly"
    with pytest.raises(ValueError, match="cannot fly this run: the current is a Wobbly"):
        run_compiled(controller, VEHICLE, dataclasses.replace(SCENARIO, current=Wobbly(np.ones(3))), duration=0.1)


def test_auv_campaign_and_compare_give_the_same_results_on_either_loop(tmp_path, capsys):
    """The CSV of a campaign (two workers: the pool loads the loop the main process compiled)
    and `auv compare --json` are the same with --per-tick; stderr names the loop each profile flew."""
    from auv_tools.cli import main

    csv = {}
    for flag in ([], ["--per-tick"]):
        out = tmp_path / ("per_tick" if flag else "compiled")
        assert main(["campaign", "--runs", "2", "--seed", "9001", "--profile", "tuned", "--profile", "baseline",
                     "--duration", "20", "--workers", "2", "--no-figures", "--out", str(out), *flag]) == 0
        err = capsys.readouterr().err
        note = "per-tick loop (--per-tick)" if flag else "compiled loop"
        assert f"tuned: {note}" in err and f"baseline: {note}" in err, err
        csv[bool(flag)] = (out / "results.csv").read_text()
    assert csv[False] == csv[True] and csv[False].count("\n") == 5
    compare = {}
    for flag in ([], ["--per-tick"]):
        assert main(["compare", "--profile", "tuned", "--profile", "baseline", "--duration", "20", "--json",
                     "--no-figures", *flag]) == 0
        compare[bool(flag)] = capsys.readouterr().out
    assert compare[False] == compare[True]
