"""Guidance: smoothness of the mission references, speed bound, geometry, builders (the flight of
a planned mission is tests/model/test_mission_flight.py)."""

import math
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.guidance import (Envelope, PathBuilder, PlanError, guided_to, guided_velocity, loiter_at,  # noqa: E402
                                surface_from)
from autopilot.mission.items import Mission, MissionItem, waypoint_item  # noqa: E402
from autopilot.mission.plan import build_mission_plan  # noqa: E402
from autopilot.mission.validation import Ok, validate  # noqa: E402

ENV = Envelope(min_turn_radius_m=8.0, cruise_speed=0.8)


def speed_item(seq, v):
    return MissionItem(seq, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=v, param3=-1)


def mixed_mission():
    items = [waypoint_item(0, [40, 0, 5]), waypoint_item(1, [40, 40, 8]), speed_item(2, 0.5),
             waypoint_item(3, [0, 40, 8]),
             waypoint_item(4, [-10, -30, 4], command=M.MAV_CMD_NAV_LOITER_TURNS, param1=1.5, param3=-10),
             speed_item(5, -2), waypoint_item(6, [60, -40, 12], command=M.MAV_CMD_NAV_LOITER_TURNS,
                                             param1=2, param3=12)]
    v = validate(items, ENV)
    assert isinstance(v, Ok), v
    return v.mission


def samples(ref, t_end, dt=0.01):
    ts = np.arange(0.0, t_end, dt)
    S = [ref.sample(t) for t in ts]
    return ts, {k: np.array([getattr(s, k) for s in S]) for k in ("xi", "v", "a", "j")}


@pytest.fixture(scope="module")
def plan():
    return build_mission_plan(mixed_mission(), ENV, [0.0, 0.0, 0.0], math.radians(-120))


@pytest.fixture(scope="module")
def dense(plan):
    return samples(plan.reference, plan.items[-1].t + 60.0)


def test_finite_differences_match_analytic_derivatives(plan, dense):
    ts, d = dense
    dt = ts[1] - ts[0]
    for lo, hi, tol in (("xi", "v", 2e-4), ("v", "a", 2e-4), ("a", "j", 2e-4)):
        fd = (d[lo][2:] - d[lo][:-2]) / (2 * dt)
        err = np.abs(fd - d[hi][1:-1]).max()
        assert err < tol, f"d/dt {lo} differs from analytic {hi} by {err:.2e}"


def test_continuity_across_joins(dense):
    ts, d = dense
    for k, bound in (("xi", 1.01 * 0.01 * np.abs(d["v"]).max() * math.sqrt(3)), ("v", 0.01 * 0.2),
                     ("a", 0.01 * 0.2), ("j", 0.01)):
        jump = np.linalg.norm(np.diff(d[k], axis=0), axis=1).max()
        assert jump < bound, f"{k} jumps by {jump:.3g} in one 10 ms step (bound {bound:.3g})"
    assert np.linalg.norm(d["j"], axis=1).max() < 0.1, "jerk must stay small and bounded"


def test_speed_stays_within_min_and_max(plan, dense):
    _, d = dense
    speed = np.linalg.norm(d["v"], axis=1)
    assert speed.min() >= ENV.min_speed - 1e-9
    assert speed.min() >= plan.reference.min_speed - 1e-9
    assert speed.max() <= ENV.max_speed + 1e-9 and speed.max() <= plan.reference.max_speed + 1e-9
    vh, ah = d["v"][:, :2], d["a"][:, :2]
    lateral = np.abs(vh[:, 0] * ah[:, 1] - vh[:, 1] * ah[:, 0]) / np.linalg.norm(vh, axis=1)
    assert lateral.max() <= ENV.cruise_speed ** 2 / ENV.min_turn_radius_m * 1.001


def test_climbs_are_flown_slower_so_the_speed_stays_within_the_envelope():
    """DO_CHANGE_SPEED to the largest admissible speed, then a climb and a dive between level
    legs: accepted; level legs fly it, depth changes fly slower horizontally, |v_r| ≤ max_speed."""
    items = [speed_item(0, ENV.max_speed), waypoint_item(1, [40, 0, 5]), waypoint_item(2, [90, 0, 15]),
             waypoint_item(3, [90, 60, 15]), waypoint_item(4, [30, 60, 5])]
    v = validate(items, ENV)
    assert isinstance(v, Ok), v
    plan = build_mission_plan(v.mission, ENV, [0.0, 0.0, 5.0], 0.0)
    ts, d = samples(plan.reference, plan.items[-1].t, dt=0.05)
    speed = np.linalg.norm(d["v"], axis=1)
    horizontal = np.linalg.norm(d["v"][:, :2], axis=1)
    climbing = np.abs(d["v"][:, 2]) > 1e-6
    assert speed.max() <= ENV.max_speed * (1 + 1e-9), f"|v_r| up to {speed.max():.4f} m/s"
    assert plan.reference.max_speed <= ENV.max_speed * (1 + 1e-9)
    level = (~climbing) & (ts > 60.0)
    assert np.isclose(horizontal[level].max(), ENV.max_speed), "level legs fly the commanded speed"
    slope = ENV.tan_climb
    assert horizontal[climbing].min() >= ENV.climb_speed(slope) - 1e-9, "never slower than the steepest climb needs"
    assert horizontal[climbing].max() < ENV.max_speed - 1e-3, "climbs are flown slower"


def test_the_papers_own_mission_is_accepted():
    """Section IV over MAVLink: DO_CHANGE_SPEED 1 m/s, a level loiter of 20 m radius centred 20 m
    west of the origin (the reference turns to port from the origin)."""
    items = [speed_item(0, 1.0), waypoint_item(1, [0.0, -20.0, 0.0], command=M.MAV_CMD_NAV_LOITER_UNLIM,
                                               param3=-20.0)]
    assert isinstance(validate(items, ENV), Ok)


def test_an_envelope_too_slow_to_climb_is_refused():
    with pytest.raises(ValueError, match="slowest a climb can be flown"):
        Envelope(min_speed=0.98, cruise_speed=0.99, max_speed=1.0, max_climb_angle_deg=15.0)


def test_plan_starts_at_vehicle_and_passes_waypoints(plan):
    ref = plan.reference
    s0 = ref.sample(0.0)
    assert np.allclose(s0.xi, [0, 0, 0]) and abs(math.atan2(s0.v[1], s0.v[0]) - math.radians(-120)) < 1e-9
    mission = mixed_mission()
    for it in plan.items:
        if it.command == M.MAV_CMD_NAV_WAYPOINT:
            want = np.array([mission[it.seq].x, mission[it.seq].y, mission[it.seq].z]) * [1e-4, 1e-4, 1]
            assert np.linalg.norm(ref.sample(it.t).xi - want) < 1e-3, f"item {it.seq} missed"
    assert [i.seq for i in plan.items] == list(range(7))
    assert all(b.t > a.t for a, b in zip(plan.items, plan.items[1:]) if b.point is not None)


def test_loiter_and_helix_geometry(plan, dense):
    ts, d = dense
    it4, it6 = plan.items[4], plan.items[6]
    # loiter 4: centre (-10, -30), radius 10, counter-clockwise, 1.5 turns at the end depth 4 m
    lap = 2 * math.pi * 10 / 0.5
    on = (ts > it4.t - 1.5 * lap + 5) & (ts < it4.t)
    r = np.linalg.norm(d["xi"][on, :2] - [-10, -30], axis=1)
    assert np.abs(r - 10).max() < 1e-6
    psi_rate = np.gradient(np.unwrap(np.arctan2(d["v"][on, 1], d["v"][on, 0])), ts[on])
    assert psi_rate.max() < 0, "param3 < 0 must loiter counter-clockwise"
    # helix 6: centre (60, -40), radius 12, clockwise, depth 4 → 12 m while circling
    lap6 = 2 * math.pi * 12 / 0.8
    on = (ts > it6.t - 2 * lap6 + 10) & (ts < it6.t + 30)
    r = np.linalg.norm(d["xi"][on, :2] - [60, -40], axis=1)
    assert np.abs(r - 12).max() < 1e-6
    z = d["xi"][on, 2]
    assert z.max() - z.min() > 4.0 and abs(plan.reference.sample(it6.t).xi[2] - 12.0) < 1e-6
    slope = np.abs(d["v"][:, 2]) / np.linalg.norm(d["v"][:, :2], axis=1)
    assert slope.max() <= ENV.tan_climb + 1e-9
    # after the last item the plan keeps circling on the same circle (end action loiter)
    late = plan.reference.sample(it6.t + 3 * lap6).xi
    assert abs(np.linalg.norm(late[:2] - [60, -40]) - 12) < 1e-6


def test_speed_change_is_smooth_and_applied(plan):
    ref = plan.reference
    assert abs(np.linalg.norm(ref.sample(plan.items[3].t - 1).v[:2]) - 0.5) < 1e-9
    assert abs(np.linalg.norm(ref.sample(plan.items[6].t).v[:2]) - 0.8) < 1e-9


def test_start_inside_turn_circle_of_first_waypoint():
    m = Mission.of([waypoint_item(0, [3, 6, 2]), waypoint_item(1, [60, 6, 2])])
    p = build_mission_plan(m, ENV, [0, 0, 2], 0.0)
    assert np.linalg.norm(p.reference.sample(p.items[0].t).xi - [3, 6, 2]) < 1e-3


@pytest.mark.parametrize("ahead, abeam, heading", [(0.0, 0.0, 0.0), (-3.0, 2.5, -0.7), (-1.0, 0.2, 0.0)])
def test_a_waypoint_too_close_to_turn_onto_is_reached_after_coming_around(ahead, abeam, heading):
    """On top of the first waypoint (a mission restarted there) or inside both turning circles:
    no turn-then-straight leg reaches it, so the plan runs on and comes back through it."""
    wp = np.array([40.0, 0.0, 5.0])
    m = Mission.of([waypoint_item(0, wp), waypoint_item(1, [40.0, 60.0, 5.0])])
    start = wp + [ahead, abeam, 0.0]
    with pytest.raises(PlanError):
        PathBuilder(start, heading, ENV, 0.8).to_point(wp)
    p = build_mission_plan(m, ENV, start, heading)
    assert np.linalg.norm(p.items[0].point - wp) < 1e-6 and p.items[0].s > ENV.min_leg_m
    assert np.linalg.norm(p.reference.sample(p.items[1].t).xi - [40.0, 60.0, 5.0]) < 1e-3


def test_a_waypoint_dead_ahead_is_a_straight_run():
    b = PathBuilder([36.25, 0.0, 5.0], 0.0, ENV, 0.8)
    b.to_point([40.0, 0.0, 5.0])
    assert abs(b.s - 3.75) < 1e-9, "already on its bearing: no turn, 3.75 m straight on"


def test_rtl_and_end_actions():
    m = Mission.of([waypoint_item(0, [60, 0, 10]),
                    MissionItem(1, M.MAV_FRAME_MISSION, M.MAV_CMD_NAV_RETURN_TO_LAUNCH)])
    p = build_mission_plan(m, ENV, [0, 0, 0], 0.0, home=[0, 0, 0])
    home = p.reference.sample(p.items[1].t).xi
    assert np.linalg.norm(home - [0, 0, 0]) < 1e-3
    late = [p.reference.sample(p.items[1].t + k * 10.0).xi for k in range(1, 12)]
    assert max(np.linalg.norm(x[:2]) for x in late) < 2.2 * ENV.min_turn_radius_m
    surf = build_mission_plan(Mission.of([waypoint_item(0, [60, 0, 10])]), ENV, [0, 0, 0], 0.0,
                              end_action="surface")
    assert abs(surf.reference.sample(surf.items[0].t + 200).xi[2]) < 1e-9


def test_builders_are_smooth_and_keep_min_speed():
    pos, psi = np.array([5.0, -3.0, 6.0]), 0.7
    refs = {"loiter": loiter_at(pos, psi, ENV, radius=10, direction=-1),
            "surface": surface_from(pos, psi, ENV),
            "guided": guided_to(pos, psi, [-30, 20, 10], ENV),
            "velocity": guided_velocity(pos, psi, [0.0, -0.6, 0.05], ENV)}
    for name, ref in refs.items():
        ts, d = samples(ref, 150.0, 0.02)
        assert np.allclose(d["xi"][0], pos), name
        assert np.linalg.norm(d["v"], axis=1).min() >= ENV.min_speed - 1e-9, name
        fd = (d["v"][2:] - d["v"][:-2]) / 0.04
        assert np.abs(fd - d["a"][1:-1]).max() < 1e-3, name
    ts, d = samples(refs["loiter"], 300.0, 0.1)
    ah = d["a"][-600:, :2]
    centres = d["xi"][-600:, :2] + 10.0 * ah / np.linalg.norm(ah, axis=1)[:, None]
    assert np.ptp(centres, axis=0).max() < 1e-6, "a loiter is one fixed circle of the given radius"
    assert abs(np.linalg.norm(ah, axis=1).mean() - 0.8 ** 2 / 10) < 1e-9
    assert abs(refs["surface"].sample(200).xi[2]) < 1e-9
    g = refs["guided"]
    assert min(np.linalg.norm(g.sample(t).xi - [-30, 20, 10]) for t in np.arange(0, 200, 0.05)) < 0.05
    v = refs["velocity"].sample(120.0).v
    assert abs(math.atan2(v[1], v[0]) + math.pi / 2) < 1e-6


def test_the_leg_solvers_end_pose_is_the_paths_own():
    """_end_pose (cached transitions, closed-form straights and arcs) lands where the Segments
    the path is built of land, for turns of every size from any pose."""
    from autopilot.guidance.planner import _end_pose, _turn_pieces
    from autopilot.guidance.path import Segment
    rng = np.random.default_rng(3)
    for _ in range(300):
        x, y, psi = rng.uniform(-100, 100), rng.uniform(-100, 100), rng.uniform(-math.pi, math.pi)
        pieces = _turn_pieces(rng.uniform(-2 * math.pi, 2 * math.pi), 1 / rng.uniform(3, 20), rng.uniform(1, 8))
        pieces = pieces + [(rng.uniform(0, 50), 0.0, 0.0)]
        want = (x, y, psi)
        for L, ka, kb in pieces:
            want = Segment(0.0, L, *want, ka, kb).end() if L > 0 else want
        got = _end_pose(x, y, psi, pieces)
        assert np.allclose(got[:3], want, atol=1e-9), (pieces, got, want)
