"""Model tier: the paper controller on the simulated vehicle flies a planned waypoint mission
(planner, progress and the in-process closed loop together)."""

from __future__ import annotations

import dataclasses

import numpy as np

from auv_tools.offline.closed_loop import run_closed_loop
from autopilot.config import load_autopilot_config
from autopilot.control.conditions import max_admissible_speed
from autopilot.geometry import euler_to_quat
from autopilot.guidance import Envelope
from autopilot.mission.items import waypoint_item
from autopilot.mission.plan import build_mission_plan
from autopilot.mission.progress import MissionProgress, ProgressKind
from autopilot.mission.validation import Ok, validate
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle


def test_closed_loop_flies_waypoint_mission():
    """The paper controller on the simulated vehicle flies a small mission: every item reached in order."""
    params = load_autopilot_config().controller
    env = Envelope(min_turn_radius_m=10.0, cruise_speed=0.7).limited_by(max_admissible_speed(params))
    items = [waypoint_item(0, [40, 0, 5]), waypoint_item(1, [60, 40, 5]), waypoint_item(2, [20, 60, 8])]
    v = validate(items, env)
    assert isinstance(v, Ok), v
    plan = build_mission_plan(v.mission, env, [0.0, 0.0, 5.0], 0.0)
    scenario = load_scenario("config/scenarios/calm.toml")
    scenario = dataclasses.replace(scenario, xi0=np.array([-1.0, 1.0, 5.5]), q0=euler_to_quat(0, 0, 0.2),
                                   v0=np.array([0.6, 0.0, 0.0]))
    rec = run_closed_loop(params, load_vehicle(), scenario, duration=plan.items[-1].t + 20.0,
                          reference=plan.reference)
    assert not rec.diverged
    progress = MissionProgress(plan)
    events = [e for t, x in zip(rec.t, rec.xi) for e in progress.update(t, x)]
    reached = [e.seq for e in events if e.kind is ProgressKind.REACHED]
    assert reached == [0, 1, 2], f"reached {reached}, missed {progress.missed}"
    for it in plan.items:
        closest = np.linalg.norm(rec.xi - it.point, axis=1).min()
        assert closest < 1.0, f"item {it.seq}: closest approach {closest:.2f} m"
    assert rec.err[len(rec.err) // 2:].max() < 0.5, "tracking error after the transient"
