"""Model tier: the default profile converges from any start without rolling over (issue 11).

The hard cases: the two roll-overs of seed 4242 with any heading (cases 7 and 93: 76° and 113°
of roll before the start and rejoin strategy), Section IV's vehicle facing 180° away from the
reference, one starting rolled 20°, and a new mission mid-flight whose reference runs the
other way (ControlCore.retarget)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.config.profiles import make_controller
from autopilot.control.reference import CircleReference
from autopilot.geometry import euler_to_quat
from auv_tools.offline.campaign import LOSS_ROLL_DEG, CampaignOptions, case_metrics, run_campaign, tasks
from auv_tools.offline.closed_loop import run_closed_loop
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle

VEHICLE = load_vehicle()
SCENARIO = load_scenario()
RESIDUAL_M = 5e-3
"""Largest |ξ̃| over the last 50 s the campaigns accept of `tuned` (issue 11: as before, < 5 mm)."""


def _forward(run) -> bool:
    last50 = run.t >= run.t[-1] - 50.0
    return float(np.mean(run.V[last50, 0])) > 0.5


@pytest.mark.parametrize("index", [7, 93])
def test_tuned_flies_the_roll_overs_of_seed_4242_at_any_heading(index):
    """`auv campaign --seed 4242 --only INDEX --heading-offset 180 --profile tuned`."""
    row = run_campaign(tasks(["tuned"], 4242, [index], CampaignOptions(heading_offset_deg=180.0)), workers=1)[0]
    assert row["converged"] and not row["loss_of_control"], f"4242:{index}: {row['loss_reason']}"
    assert row["max_roll_deg"] < 10.0, row
    assert row["max_err_last_50s"] < RESIDUAL_M, row


def _section_iv(roll_deg=0.0, pitch_deg=0.0, yaw_deg=75.0):
    q0 = euler_to_quat(math.radians(roll_deg), math.radians(pitch_deg), math.radians(yaw_deg))
    return dataclasses.replace(SCENARIO, q0=q0)


def test_a_vehicle_facing_away_turns_round_and_flies_forward():
    """Section IV with the vehicle pointing south, 180° from v_r(0) = north."""
    run = run_closed_loop(make_controller("tuned"), VEHICLE, _section_iv(yaw_deg=180.0), name="tuned")
    m = case_metrics(run)
    assert m["converged"] and not m["loss_of_control"], m["loss_reason"]
    assert _forward(run), "forward flight, not tail first"
    assert m["max_roll_deg"] < 10.0 and m["max_err_last_50s"] < RESIDUAL_M, m
    assert m["settle_time_0p1"] < 60.0, m


def test_a_vehicle_launched_rolled_20_degrees_is_righted_and_never_rolls_further():
    run = run_closed_loop(make_controller("tuned"), VEHICLE, _section_iv(roll_deg=20.0), name="tuned")
    m = case_metrics(run)
    roll = np.abs(np.degrees(run.euler[:, 0]))
    assert m["converged"] and not m["loss_of_control"], m["loss_reason"]
    assert roll.max() < 20.5, f"rolled further, to {roll.max():.1f}°"
    assert roll[run.t >= 10.0].max() < 5.0, "upright within 10 s"
    assert m["max_err_last_50s"] < RESIDUAL_M, m


def test_a_new_mission_mid_flight_behind_the_vehicle_is_joined_forward():
    """On the track at 60 s, a new mission: a circle from where the vehicle is, the other way
    round (its reference starts 180° from the vehicle's heading)."""
    ref = CircleReference(radius=20.0, speed=1.0)
    s = ref.sample(60.0)
    heading = math.atan2(s.v[1], s.v[0]) + math.pi
    behind = CircleReference(radius=20.0, speed=1.0, origin=s.xi, heading=heading, turn=+1)
    run = run_closed_loop(make_controller("tuned"), VEHICLE, SCENARIO, duration=200.0, name="tuned",
                          retargets=[(60.0, behind)])
    after = run.t >= 60.0
    roll = np.abs(np.degrees(run.euler[after, 0]))
    assert roll.max() < LOSS_ROLL_DEG and roll.max() < 10.0, f"roll {roll.max():.1f}°"
    assert np.allclose(run.xi_r[-1], behind.sample(run.t[-1] - 60.0).xi), "the new mission is flown"
    last50 = run.t >= run.t[-1] - 50.0
    assert run.err[last50].max() < RESIDUAL_M, f"{run.err[last50].max() * 1e3:.1f} mm"
    assert _forward(run)
    err_after = run.err[after]
    t_join = run.t[after][np.nonzero(err_after >= 0.1)[0][-1] + 1] - 60.0
    assert t_join < 60.0, f"joined after {t_join:.1f} s"
