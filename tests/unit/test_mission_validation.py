"""Mission validation: each rule gives its MAV_MISSION_RESULT and names the item."""

import math
import os

import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.mission.items import GeodeticOrigin, MissionItem, item_position_ned, waypoint_item  # noqa: E402
from autopilot.guidance.envelope import Envelope  # noqa: E402
from autopilot.mission.validation import Ok, Rejection, validate  # noqa: E402

ORIGIN = GeodeticOrigin(43.1, 5.9, 0.0)
ENV = Envelope()


def wp(seq, ned, **kw):
    return waypoint_item(seq, ned, ORIGIN, **kw)


def check(items, code, seq, *words):
    r = validate(items, ENV, ORIGIN)
    assert isinstance(r, Rejection), f"expected {code}, got Ok"
    assert (r.result, r.seq) == (code, seq), r
    for w in words:
        assert w in r.message, r.message
    assert r.message.startswith(f"item {seq}:")


def test_good_mission_ok_and_geodetic_round_trip():
    items = [wp(0, [40, 0, 5]), wp(1, [40, 40, 8]), wp(2, [0, -40, 6], command=M.MAV_CMD_NAV_LOITER_TURNS,
                                                         param1=2, param3=-10)]
    assert isinstance(validate(items, ENV, ORIGIN), Ok)
    assert abs(item_position_ned(items[1], ORIGIN) - [40, 40, 8]).max() < 0.02   # degE7 ≈ 1 cm


def test_local_ned_is_metres_times_1e4():
    item = MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, x=123456, y=-10000, z=3.0)
    assert list(item_position_ned(item, ORIGIN)) == pytest.approx([12.3456, -1.0, 3.0])


def test_unsupported_command():
    check([MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_LAND)],
          M.MAV_MISSION_UNSUPPORTED, 0, "MAV_CMD_NAV_LAND")


def test_bad_frame_and_missing_origin():
    check([wp(0, [40, 0, 5]), MissionItem(1, M.MAV_FRAME_BODY_FRD, M.MAV_CMD_NAV_WAYPOINT)],
          M.MAV_MISSION_UNSUPPORTED_FRAME, 1, "MAV_FRAME_BODY_FRD")
    r = validate([wp(0, [40, 0, 5])], ENV, None)
    assert r.result == M.MAV_MISSION_UNSUPPORTED_FRAME and "origin" in r.message


def test_nan_params():
    check([wp(0, [40, 0, 5]).with_(z=math.nan)], M.MAV_MISSION_INVALID_PARAM7, 0, "nan")
    check([wp(0, [40, 0, 5]).with_(param2=math.nan)], M.MAV_MISSION_INVALID_PARAM2, 0, "acceptance")
    check([wp(0, [40, 0, 5], command=M.MAV_CMD_NAV_LOITER_TURNS, param1=math.nan, param3=10)],
          M.MAV_MISSION_INVALID_PARAM1, 0, "turns")
    check([wp(0, [40, 0, 5]).with_(x=2_000_000_000)], M.MAV_MISSION_INVALID_PARAM5_X, 0, "latitude")


def test_hold_time_rejected():
    check([wp(0, [40, 0, 5], param1=10)], M.MAV_MISSION_INVALID_PARAM1, 0, "hold")


def test_depth_envelope_and_range():
    check([wp(0, [40, 0, 60])], M.MAV_MISSION_INVALID_PARAM7, 0, "depth", "envelope")
    check([wp(0, [40, 0, -1])], M.MAV_MISSION_INVALID_PARAM7, 0, "depth")
    check([wp(0, [1200, 0, 5])], M.MAV_MISSION_INVALID_PARAM5_X, 0, "range")


def test_waypoints_too_close_for_turn_radius():
    check([wp(0, [40, 0, 5]), wp(1, [50, 0, 5])], M.MAV_MISSION_INVALID_PARAM5_X, 1, "turn radius", "item 0")
    assert isinstance(validate([wp(0, [40, 0, 5]), wp(1, [40 + ENV.min_leg_m + 0.1, 0, 5])], ENV, ORIGIN), Ok)


def test_loiter_radius_below_min_turn_radius():
    check([wp(0, [40, 0, 5], command=M.MAV_CMD_NAV_LOITER_UNLIM, param3=-3)],
          M.MAV_MISSION_INVALID_PARAM3, 0, "minimum turn radius")


def test_climb_angle():
    check([wp(0, [0, 0, 2]), wp(1, [30, 0, 40])], M.MAV_MISSION_INVALID_PARAM7, 1, "climb angle")
    # the same depth change spread over a helix is fine
    helix = wp(1, [0, 60, 40], command=M.MAV_CMD_NAV_LOITER_TURNS, param1=5, param3=15)
    assert isinstance(validate([wp(0, [0, 0, 2]), helix], ENV, ORIGIN), Ok)


def test_speed_limits():
    def speed(v):
        return MissionItem(1, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=v, param3=-1)
    check([wp(0, [40, 0, 5]), speed(1.5)], M.MAV_MISSION_INVALID_PARAM2, 1, "admissible")
    check([wp(0, [40, 0, 5]), speed(0.1)], M.MAV_MISSION_INVALID_PARAM2, 1, "min speed")
    for ok in (-1.0, -2.0, 0.5):
        assert isinstance(validate([wp(0, [40, 0, 5]), speed(ok)], ENV, ORIGIN), Ok)


def test_sequence_numbers():
    check([wp(0, [40, 0, 5]), wp(5, [80, 0, 5])], M.MAV_MISSION_INVALID_SEQUENCE, 5, "sequence")


def test_envelope_limited_by_gain_conditions():
    e = ENV.limited_by(0.6)
    assert e.max_speed == 0.6 and e.cruise_speed <= 0.6
    with pytest.raises(ValueError, match="cruise_speed"):
        Envelope(cruise_speed=2.0)


def test_envelope_cap_stops_at_the_least_speed_the_slowest_climb_needs():
    floor = ENV.min_speed / math.cos(math.radians(ENV.max_climb_angle_deg))
    assert ENV.least_max_speed == pytest.approx(floor, rel=1e-12)
    for admitted in (0.05, -1.0, math.nan):             # gains that admit less, or nothing
        e = ENV.limited_by(admitted)
        assert e.max_speed == ENV.least_max_speed and e.min_speed <= e.cruise_speed <= e.max_speed
    problem = ENV.speed_problem(0.05)
    assert "(38)" in problem and "0.05 m/s" in problem and "mission.min_speed" in problem, problem
    assert ENV.speed_problem(math.nan) is not None and ENV.speed_problem(ENV.least_max_speed) is None


def test_items_past_the_fence_around_home_are_refused_naming_item_and_limit():
    from dataclasses import replace

    from autopilot.guidance.envelope import Fence
    from autopilot.mission.validation import mission_fence_problem
    fenced = replace(ENV, fence=Fence(depth_max=30.0, range_max=100.0, home=(20.0, -10.0)))
    inside = [wp(0, [60, -10, 5]), wp(1, [100, -10, 8])]          # 80 m from home
    assert isinstance(validate(inside, fenced, ORIGIN), Ok)
    r = validate([wp(0, [60, -10, 5]), wp(1, [130, -10, 8])], fenced, ORIGIN)
    assert isinstance(r, Rejection) and (r.result, r.seq) == (M.MAV_MISSION_INVALID_PARAM5_X, 1), r
    assert r.message == "item 1: 110.0 m from home, beyond the range fence FS_RANGE_MAX 100 m", r.message
    loiter = [wp(0, [60, -10, 5]), wp(1, [100, -10, 8], command=M.MAV_CMD_NAV_LOITER_TURNS, param1=1, param3=25)]
    r = validate(loiter, fenced, ORIGIN)
    assert isinstance(r, Rejection) and "105.0 m from home with its 25 m circle" in r.message, r
    r = validate([wp(0, [60, -10, 5]), wp(1, [100, -10, 40])], fenced, ORIGIN)
    assert isinstance(r, Rejection) and (r.result, r.seq) == (M.MAV_MISSION_INVALID_PARAM7, 1), r
    assert "depth 40.00 m is deeper than the depth limit FS_DEPTH_MAX 30 m" in r.message, r.message
    no_home = replace(ENV, fence=Fence(depth_max=30.0, range_max=100.0, home=None))
    assert isinstance(validate([wp(0, [60, -10, 5]), wp(1, [130, -10, 8])], no_home, ORIGIN), Ok), \
        "before home is known the range is checked when AUTO starts"
    off = replace(ENV, fence=Fence(depth_max=0.0, range_max=0.0, home=(20.0, -10.0)))
    assert isinstance(validate([wp(0, [60, -10, 5]), wp(1, [530, -10, 45])], off, ORIGIN), Ok), "0 = off"
    assert mission_fence_problem(validate(inside, ENV, ORIGIN).mission, fenced, ORIGIN) is None
    moved = replace(ENV, fence=Fence(depth_max=30.0, range_max=100.0, home=(-30.0, -10.0)))
    assert mission_fence_problem(validate(inside, ENV, ORIGIN).mission, moved, ORIGIN) == \
        "item 1: 130.0 m from home, beyond the range fence FS_RANGE_MAX 100 m", "home moved since the upload"
