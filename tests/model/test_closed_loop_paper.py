"""Section IV in one process: what the paper's figures show, asserted on the Table I vehicle."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from auv_tools.offline.closed_loop import nominal_vehicle, run_closed_loop
from auv_tools.offline.metrics import compute_metrics
from simulator.scenario import Current, load_scenario
from simulator.vehicle import load_vehicle

PAPER = load_autopilot_config().controller
VEHICLE = load_vehicle()
SCENARIO = load_scenario()


@pytest.fixture(scope="module")
def runs():
    out = {}
    for name, params in (("proposed", PAPER), ("simple", PAPER._replace(law="simple"))):
        run = run_closed_loop(params, VEHICLE, SCENARIO)
        out[name] = (run, compute_metrics(run))
    return out


def test_nominal_plant_is_tracked_to_rounding():
    """On its own model, with the `model` ḟ̄_p, the law is exact: what is left is rounding
    (2e-14 m at 200 s, under 1e-13 m over the last 50 s, with the plant at 200 Hz)."""
    calm = dataclasses.replace(SCENARIO, current=Current(np.zeros(3)))
    run = run_closed_loop(PAPER, nominal_vehicle(PAPER, VEHICLE), calm)
    worst = run.err[run.t >= run.t[-1] - 50.0].max()
    assert worst < 1e-11, (f"on its own model the controller should track to rounding (< 1e-11 m over the "
                           f"last 50 s), got {worst:.2e} m")


def test_both_controllers_converge_under_current_and_model_error(runs):
    for name, (run, m) in runs.items():
        assert not run.diverged, f"{name} diverged"
        assert m["err_norm_at"]["200"] < 0.1, f"{name} ended {m['err_norm_at']['200']:.3f} m from the reference"
        assert m["settle_time_0p1"] is not None, f"{name} never stayed within 0.1 m"


def test_proposed_converges_faster_rolls_less_and_oscillates_less(runs):
    p, s = runs["proposed"][1], runs["simple"][1]
    assert p["settle_time_0p1"] < s["settle_time_0p1"], (
        f"proposed settles to 0.1 m at {p['settle_time_0p1']} s, simple at {s['settle_time_0p1']} s")
    assert p["max_roll_deg_after_10s"] < s["max_roll_deg_after_10s"]
    assert p["euler_total_variation_10s_deg"] < 0.7 * s["euler_total_variation_10s_deg"], (
        "Figs. 5 vs 8: the proposed law's attitude should oscillate much less in the first 10 s "
        f"({p['euler_total_variation_10s_deg']:.0f}° vs {s['euler_total_variation_10s_deg']:.0f}°)")


def test_saturation_pattern_of_fig6(runs):
    run, m = runs["proposed"]
    assert 15.0 <= m["thrust_saturated_s"] <= 28.0, f"thrust saturated {m['thrust_saturated_s']:.1f} s (paper: ~23 s)"
    first = run.t[run.flags[:, 0] != 0]
    assert first.max() < 30.0, "thrust saturation should be confined to the transient"
    yaw = m["torque_saturated_s"][2]
    assert 0.5 <= yaw <= 6.0, f"yaw torque saturated {yaw:.1f} s (paper: ~3 s)"
    assert run.t[run.flags[:, 3] != 0].max() < 10.0


def test_integral_term_removes_the_current_induced_offset(runs):
    without = compute_metrics(run_closed_loop(PAPER._replace(use_integral=False), VEHICLE, SCENARIO))
    with_ = runs["proposed"][1]
    assert without["rms_err_last_50s"] > 2.0 * with_["rms_err_last_50s"], (
        f"without (29)–(31): {without['rms_err_last_50s']:.3f} m rms, with: {with_['rms_err_last_50s']:.3f} m")


def test_without_anti_windup_the_transient_is_much_worse(runs):
    naive = PAPER._replace(inner=PAPER.inner._replace(anti_windup=False))
    m = compute_metrics(run_closed_loop(naive, VEHICLE, SCENARIO, duration=100.0))
    run, protected = runs["proposed"]
    iae_100 = float(run.err[run.t < 100.0].sum() * (run.t[1] - run.t[0]))
    assert m["diverged"] or m["iae"] > 2.0 * iae_100, (
        f"IAE over 100 s: {m['iae']:.0f} m·s without anti-windup vs {iae_100:.0f} m·s with it")
    assert m["max_roll_deg"] > 3 * protected["max_roll_deg"], "without anti-windup the vehicle should tumble"
