"""Mission files and generators of the `auv mission` commands (pure: no sockets)."""

from __future__ import annotations

import json
import math

import pytest

from autopilot.mission.items import GeodeticOrigin, Mission, MissionItem, mavlink2
from auv_tools import missions as mf
from auv_tools.missions import plan, toml, waypoints
from auv_tools.missions.common import numbered, speed_item
from auv_tools.missions.generators import Anchor, circle, helix, lawnmower

FORMATS = {"plan": plan, "waypoints": waypoints, "toml": toml}
WAYPOINT, LOITER_TURNS, LOITER_UNLIM = (mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_CMD_NAV_LOITER_TURNS,
                                        mavlink2.MAV_CMD_NAV_LOITER_UNLIM)
CHANGE_SPEED, RTL = mavlink2.MAV_CMD_DO_CHANGE_SPEED, mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH
GLOBAL_INT, LOCAL_NED, NO_POSITION = (mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_FRAME_LOCAL_NED,
                                      mavlink2.MAV_FRAME_MISSION)


def sample_items() -> Mission:
    """Every command we support, in both position frames, plus a raw command and NaN params."""
    items = [speed_item(0.8)]
    items += lawnmower(40, 60, 20, 30, Anchor(lat=43.5, lon=-2.0), depth=3.0, acceptance_radius=2.5)
    items += circle(12.5, 0.7, Anchor(10.25, -7.5), depth=4.0, turns=2)
    items += circle(9, 0.6, Anchor(lat=43.501, lon=-2.001), depth=1.5)
    items.append(MissionItem(0, NO_POSITION, RTL))
    items.append(MissionItem(0, NO_POSITION, mavlink2.MAV_CMD_DO_SET_SERVO, param1=1.0, param2=1500.0,
                             param3=math.nan, param4=0.1))
    items.append(MissionItem(0, LOCAL_NED, WAYPOINT, autocontinue=0, param2=3, param4=45.0, x=-123456, y=1, z=0.1))
    return numbered(items)


@pytest.mark.parametrize("kind", ["plan", "waypoints", "toml"])
def test_each_format_round_trips_every_field(kind):
    items = sample_items()
    back = FORMATS[kind].loads(mf.format_mission(kind, items), f"x.{kind}")
    assert isinstance(back, Mission) and all(isinstance(i, MissionItem) for i in back)
    diffs = mf.item_differences(items, back)
    assert not diffs, f"{kind}: writing then reading changed the mission: {diffs}"
    assert back == items, f"{kind}: the float32 bits changed on the way"


def test_write_and_read_by_suffix(tmp_path):
    items = sample_items()
    for suffix in (".plan", ".waypoints", ".toml"):
        path = tmp_path / f"m{suffix}"
        mf.write_mission(path, items)
        assert not mf.item_differences(items, mf.read_mission(path)), suffix


#: what the writer made of sample_items() before the formats moved onto MissionItem
WAYPOINTS_BEFORE = """QGC WPL 110
0\t1\t2\t178\t1.0\t0.8\t-1.0\t0.0\t0.0\t0.0\t0.0\t1
1\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.5\t-2.0\t-3.0\t1
2\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.5004668\t-1.9996285\t-3.0\t1
3\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.5003769\t-1.999414\t-3.0\t1
4\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.4999102\t-1.9997855\t-3.0\t1
5\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.4998203\t-1.999571\t-3.0\t1
6\t0\t3\t16\t0.0\t2.5\t0.0\tnan\t43.5002871\t-1.9991995\t-3.0\t1
7\t0\t2\t178\t1.0\t0.7\t-1.0\t0.0\t0.0\t0.0\t0.0\t1
8\t0\t1\t18\t2.0\t0.0\t-12.5\t0.0\t10.25\t-7.5\t4.0\t1
9\t0\t2\t178\t1.0\t0.6\t-1.0\t0.0\t0.0\t0.0\t0.0\t1
10\t0\t3\t17\t0.0\t0.0\t-9.0\tnan\t43.501\t-2.001\t-1.5\t1
11\t0\t2\t20\t0.0\t0.0\t0.0\t0.0\t0.0\t0.0\t0.0\t1
12\t0\t2\t183\t1.0\t1500.0\tnan\t0.1\t0.0\t0.0\t0.0\t1
13\t0\t1\t16\t0.0\t3.0\t0.0\t45.0\t-12.3456\t0.0001\t0.1\t0
"""


def test_a_file_written_before_reads_back_and_is_written_again_to_the_letter():
    back = waypoints.loads(WAYPOINTS_BEFORE)
    assert waypoints.dumps(back) == WAYPOINTS_BEFORE
    assert [(i.command, i.x, i.y) for i in back][1:3] == [(WAYPOINT, 435000000, -20000000),
                                                          (WAYPOINT, 435004668, -19996285)]


def test_toml_writes_raw_items_with_their_mavlink_name():
    text = toml.dumps(sample_items())
    assert "# MAV_CMD_DO_SET_SERVO (183), exactly as on the wire\ncommand = 183\nframe = 2\n" in text, text
    assert "params = [1.0, 1500.0, nan, 0.1]" in text


@pytest.mark.parametrize("text, words", [
    ("[[items]]\ncommand = 183\nparams = [1e39, 0, 0, 0]\n", "parameters must be finite or NaN"),
    ("[[items]]\ncommand = 183\nx = 4294967296\n", "x and y must fit MISSION_ITEM_INT's int32"),
    ("[[items]]\ncommand = 16\nframe = 5\nz = 1.0\n", "frame 5 (MAV_FRAME_GLOBAL_INT) is not supported for "
                                                      "MAV_CMD_NAV_WAYPOINT"),
])
def test_what_the_wire_cannot_carry_is_refused_with_the_line(text, words):
    with pytest.raises(mf.MissionFileError) as info:
        toml.loads(text, "raw.toml")
    assert info.value.line == 1 and words in str(info.value), str(info.value)


def test_describe_lists_an_item_on_one_line():
    items = sample_items()
    assert mf.describe(items[0]) == "0: change_speed 0.8 m/s"
    assert mf.describe(items[2]) == "2: waypoint at 43.5004677, -1.9996291, depth 3.0 m"
    assert mf.describe(items[8]) == "8: loiter_turns (2.0 turns, radius 12.5 m ccw) at N 10.25 m, E -7.5 m, depth 4.0 m"
    assert mf.describe(items[12]) == "12: MAV_CMD_DO_SET_SERVO"


def test_plan_is_what_qgroundcontrol_writes():
    text = json.loads(plan.dumps(sample_items(), home=(43.5, -2.0, 0.0)))
    assert text["fileType"] == "Plan" and text["version"] == 1
    mission = text["mission"]
    assert mission["version"] == 2 and mission["firmwareType"] == 0 and mission["vehicleType"] == 12
    assert mission["plannedHomePosition"] == [43.5, -2.0, 0.0]
    first_wp = mission["items"][1]
    assert first_wp["type"] == "SimpleItem" and first_wp["command"] == 16 and first_wp["doJumpId"] == 2
    assert first_wp["frame"] == 3, "global items are written in QGC's relative-altitude frame 3"
    assert first_wp["params"][4:] == [43.5, -2.0, -3.0], "lat, lon in degrees and altitude = −depth"
    assert first_wp["params"][3] is None, "NaN (yaw unchanged) is written as null, as QGC does"


def test_qgc_plan_frame_3_is_read_as_frame_6_and_depth_as_minus_altitude():
    text = json.dumps({"fileType": "Plan", "version": 1, "mission": {"version": 2, "items": [
        {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": True,
         "params": [0, 0, 0, None, 43.5001, -2.0002, -5]}]}})
    (item,) = plan.loads(text, "q.plan")
    assert item.frame == GLOBAL_INT
    assert (item.x, item.y, item.z) == (435001000, -20002000, -5.0)
    assert math.isnan(item.param4)


def test_waypoints_local_frame_uses_metres_times_1e4():
    text = "QGC WPL 110\n0\t1\t1\t16\t0\t2\t0\t0\t12.5\t-3.25\t4\t1\n"
    (item,) = waypoints.loads(text)
    assert (item.frame, item.x, item.y, item.z) == (LOCAL_NED, 125000, -32500, 4.0)


def test_toml_format_with_defaults(tmp_path):
    path = tmp_path / "square.toml"
    path.write_text("""
[mission]
name = "square"
depth = 2.0
speed = 0.8
acceptance_radius = 3.0

[[items]]
command = "waypoint"
north = 30.0
east = 0.0

[[items]]
command = "waypoint"
lat = 43.5003
lon = -2.0
depth = 4.0

[[items]]
command = "loiter_turns"
north = 0.0
east = 40.0
radius = 10.0
turns = 1.5
direction = "cw"

[[items]]
command = "return_to_launch"
""")
    items = mf.read_mission(path)
    assert [i.command for i in items] == [CHANGE_SPEED, WAYPOINT, WAYPOINT, LOITER_TURNS, RTL]
    assert [i.seq for i in items] == [0, 1, 2, 3, 4]
    assert items[0].param2 == pytest.approx(0.8) and items[0].param1 == mavlink2.SPEED_TYPE_GROUNDSPEED
    wp = items[1]
    assert (wp.frame, wp.x, wp.y, wp.z, wp.param2) == (LOCAL_NED, 300000, 0, 2.0, 3.0)
    assert (items[2].frame, items[2].x, items[2].z) == (GLOBAL_INT, 435003000, -4.0)
    loiter = items[3]
    assert (loiter.param1, loiter.param3, loiter.z) == (1.5, 10.0, 2.0), "cw = positive radius"


@pytest.mark.parametrize("text, line, words", [
    ("[mission]\ndepth = 2\n\n[[items]]\ncommand = \"waypoint\"\nnroth = 3\neast = 1\n", 4, "unknown key(s) nroth"),
    ("[[items]]\ncommand = \"waypoint\"\nnorth = 1\neast = 2\ndepth = 1\n\n[[items]]\ncommand = \"fly\"\n",
     7, "command must be one of"),
    ("[[items]]\ncommand = \"waypoint\"\nnorth = 1\neast = 2\n", 1, "needs 'depth'"),
    ("[[items]]\ncommand = \"loiter_turns\"\nnorth = 1\neast = 2\ndepth = 1\nradius = 10\nturns = 0\n", 1,
     "turns must be > 0"),
    ("[[items]]\ncommand = \"waypoint\"\nnorth = 1\nlat = 2\ndepth = 1\n", 1, "not both"),
    ("[[items]]\ncommand = \"loiter_unlim\"\nnorth = 1\neast = 2\ndepth = 1\nradius = 9\ndirection = \"left\"\n",
     1, "direction must be"),
    ("[[items]\ncommand = 1\n", 1, "invalid TOML"),
])
def test_bad_toml_names_the_line(text, line, words):
    with pytest.raises(mf.MissionFileError) as info:
        toml.loads(text, "bad.toml")
    assert info.value.line == line, f"wanted line {line}, got {info.value}"
    assert str(info.value).startswith(f"bad.toml:{line}: ") and words in str(info.value), str(info.value)


def test_trajectory_mission_toml_is_recognised():
    text = '[mission]\nname = "paper_circle"\nkind = "circle"\nradius = 20.0\n'
    with pytest.raises(mf.MissionFileError, match="trajectory mission for `auv-autopilot --mission`"):
        toml.loads(text, "paper_circle.toml")


@pytest.mark.parametrize("text, line, words", [
    ("QGC WPL 120\n", 1, "first line must be 'QGC WPL 110'"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t43.5\t-2\t-1\t1\n1\t0\t3\t16\t0\t0\t0\t0\t43.5\t-2\n", 3,
     "has 10"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t43.5\t-2\t-1\t1\n# comment\n2\t0\t3\t16\t0\t0\t0\t0\t43.5\t-2\t-1\t1\n",
     4, "index 2 out of sequence; expected 1"),
    ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t43.5\t-2\t10\t1\n", 2, "frame 0 (MAV_FRAME_GLOBAL"),
    ("QGC WPL 110\n0\t1\t3\t16\tx\t0\t0\t0\t43.5\t-2\t10\t1\n", 2, "must be numbers"),
    ("QGC WPL 110\n0\t1\t3\t16\t0\t0\t0\t0\t143.5\t-2\t10\t1\n", 2, "latitude/longitude out of range"),
])
def test_bad_waypoints_name_the_line(text, line, words):
    with pytest.raises(mf.MissionFileError) as info:
        waypoints.loads(text, "bad.waypoints")
    assert info.value.line == line and words in str(info.value), f"wanted line {line} '{words}', got {info.value}"


def test_plan_complex_item_is_rejected_with_its_line_and_kind():
    text = """{
    "fileType": "Plan",
    "version": 1,
    "mission": {
        "version": 2,
        "items": [
            {"type": "SimpleItem", "command": 16, "frame": 3, "autoContinue": true,
             "params": [0, 0, 0, null, 43.5, -2.0, -2]},
            {
                "type": "ComplexItem",
                "complexItemType": "survey",
                "version": 5
            }
        ]
    }
}
"""
    with pytest.raises(mf.MissionFileError) as info:
        plan.loads(text, "survey.plan")
    message = str(info.value)
    assert info.value.line == 9, message
    assert "mission item 2 is a ComplexItem (survey)" in message and "only SimpleItem" in message, message


@pytest.mark.parametrize("text, line, words", [
    ('{"fileType": "Plan",\n "mission": {"items": [\n  {"type": "SimpleItem", "command": 16}\n]}}', 3,
     'has no "frame"'),
    ('{"fileType": "Plan",\n "mission": {"items": [\n  {"type": "SimpleItem", "command": 16, "frame": 3,\n'
     '   "params": [0, 0, 0]}\n]}}', 3, "list of 7 numbers"),
    ('{"fileType": "Plan",\n "mission": {"items": [\n  {"type": "SimpleItem", "command": 16, "frame": 3,\n'
     '   "params": [0, 0, 0, 0, null, null, -1]}\n]}}', 3, "not NaN/null"),
    ('{"fileType": "Plan",\n "mission": {"items": [,]}}', 2, "invalid JSON"),
    ('{"fileType": "Mission"}', 1, '"fileType" must be "Plan"'),
])
def test_bad_plans_name_the_line(text, line, words):
    with pytest.raises(mf.MissionFileError) as info:
        plan.loads(text, "bad.plan")
    assert info.value.line == line and words in str(info.value), f"wanted line {line} '{words}', got {info.value}"


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(mf.MissionFileError, match="unknown mission file type '.json'"):
        mf.read_mission(tmp_path / "m.json")
    with pytest.raises(mf.MissionFileError, match="cannot read the mission file"):
        mf.read_mission(tmp_path / "missing.plan")


def test_circle_generator():
    speed, loiter = circle(20, 0.8, Anchor(5, 6), depth=3, turns=2)
    assert (speed.command, speed.param2) == (CHANGE_SPEED, pytest.approx(0.8))
    assert loiter.command == LOITER_TURNS and loiter.frame == LOCAL_NED
    assert (loiter.param1, loiter.param3) == (2.0, -20.0), "counter-clockwise by default: negative radius"
    assert (loiter.x, loiter.y, loiter.z) == (50000, 60000, 3.0)
    (_, unlimited) = circle(20, 0.8, Anchor(lat=43.5, lon=-2.0), depth=3, clockwise=True)
    assert unlimited.command == LOITER_UNLIM and unlimited.param3 == 20.0
    assert (unlimited.frame, unlimited.x, unlimited.z) == (GLOBAL_INT, 435000000, -3.0)


def test_helix_generator_changes_depth_by_turns_times_the_step():
    speed, entry, loiter = helix(10, 0.8, 3, 1.5, Anchor(0, 0), depth=2.0)
    assert entry.command == WAYPOINT and entry.z == 2.0
    assert entry.x == 500000, "entry 2R + 30 m north of the centre by default"
    assert loiter.command == LOITER_TURNS and loiter.param1 == 3.0
    assert loiter.z == pytest.approx(2.0 + 3 * 1.5)
    with pytest.raises(ValueError, match="whole number"):
        helix(10, 0.8, 0, 1.0, Anchor())


@pytest.mark.parametrize("heading", [0.0, 30.0, 90.0, 200.0])
def test_lawnmower_legs_are_parallel_and_spaced(heading):
    items = lawnmower(60, 100, 20, heading, Anchor(10, 20), depth=5)
    points = [(i.x / 1e4 - 10, i.y / 1e4 - 20) for i in items]
    assert len(points) == 8, f"60 m / 20 m spacing gives 4 legs of 2 ends, got {len(points)}"
    h = math.radians(heading)
    along = [p[0] * math.cos(h) + p[1] * math.sin(h) for p in points]
    across = [-p[0] * math.sin(h) + p[1] * math.cos(h) for p in points]
    assert along == pytest.approx([0, 100, 100, 0, 0, 100, 100, 0], abs=1e-3)
    assert across == pytest.approx([0, 0, 20, 20, 40, 40, 60, 60], abs=1e-3), "legs step to starboard"
    assert all(i.z == 5.0 and i.command == WAYPOINT for i in items)


@pytest.mark.parametrize("lat, lon", [(43.5, -2.0), (0.0, 120.0), (-62.0, -58.5), (78.2, 15.6)])
@pytest.mark.parametrize("heading", [0.0, 75.0, 210.0])
def test_lawnmower_in_lat_lon_lands_on_its_metres_when_the_vehicle_converts_back(lat, lon, heading):
    """The vehicle turns lat/lon into NED with WGS-84 (GeodeticOrigin.to_ned): it must find the
    planned offsets, to the 1e-7° rounding of MISSION_ITEM_INT (< 0.8 cm)."""
    items = lawnmower(200, 300, 50, heading, Anchor(lat=lat, lon=lon), depth=4.0, speed=0.8)
    assert items[0].command == CHANGE_SPEED
    origin = GeodeticOrigin(lat, lon)
    got = [origin.to_ned(i.x / 1e7, i.y / 1e7, -i.z) for i in items[1:]]
    h = math.radians(heading)
    legs = [(0.0, 0.0), (300.0, 0.0), (300.0, 50.0), (0.0, 50.0), (0.0, 100.0), (300.0, 100.0)]
    wanted = [(a * math.cos(h) - c * math.sin(h), a * math.sin(h) + c * math.cos(h)) for a, c in legs]
    for (n, e, depth), (wn, we) in zip(got, wanted):
        assert math.hypot(n - wn, e - we) < 0.008, f"at {lat}°, {lon}°: ({n:.3f}, {e:.3f}) for ({wn:.3f}, {we:.3f})"
        assert depth == 4.0


def test_generator_arguments_are_checked():
    with pytest.raises(ValueError, match="--radius must be a positive number"):
        circle(0, 1.0, Anchor())
    with pytest.raises(ValueError, match="wider than --width"):
        lawnmower(10, 50, 20, 0, Anchor())
    with pytest.raises(ValueError, match="both --lat and --lon"):
        Anchor(lat=1.0)


def test_item_differences_names_every_field():
    a = sample_items()
    b = list(a)
    b[2] = b[2].with_(z=7.0, param2=1.0)
    b[3] = b[3].with_(current=1)                 # the vehicle's current item: not a difference
    diffs = mf.item_differences(a, b)
    assert [d.split(" ")[2] for d in diffs] == ["param2", "z"], diffs
    assert diffs[1] == "item 2: z -3.0 expected, 7.0 found", diffs
    assert mf.item_differences(a, a[:-1])[0] == f"{len(a)} items expected, {len(a) - 1} found"
    assert not mf.item_differences(a, Mission.of(a)), "NaN params equal NaN"


def test_cli_bad_file_and_arguments_exit_2_before_any_connection(tmp_path, capsys):
    from auv_tools.cli import main
    bad = tmp_path / "bad.toml"
    bad.write_text('[[items]]\ncommand = "waypoint"\nnorth = 1\n')
    assert main(["mission", "upload", str(bad), "--timeout", "0.2"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}:1: items[0]" in err and "Traceback" not in err, err
    assert main(["mission", "download", "-o", str(tmp_path / "m.kml"), "--timeout", "0.2"]) == 2
    assert "unknown mission file type '.kml'" in capsys.readouterr().err
    out = tmp_path / "c.waypoints"
    assert main(["mission", "circle", "--radius", "10", "--speed", "0.5", "-o", str(out)]) == 0
    assert [i.command for i in mf.read_mission(out)] == [CHANGE_SPEED, LOITER_UNLIM]
    assert main(["mission", "lawnmower", "--width", "10", "--height", "50", "--spacing", "20"]) == 2
    assert "wider than --width" in capsys.readouterr().err
