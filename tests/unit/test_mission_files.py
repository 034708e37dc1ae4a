"""Mission files and generators of the `auv mission` commands (pure: no sockets)."""

from __future__ import annotations

import json
import math

import pytest

from auv_tools import missions as mf


def sample_items() -> list[dict]:
    """Every command we support, in both position frames, plus a raw command and NaN params."""
    items = [mf.speed_item(0.8)]
    items += mf.lawnmower_items(40, 60, 20, 30, mf.Anchor(lat=43.5, lon=-2.0), depth=3.0,
                                acceptance_radius=2.5)
    items += mf.circle_items(12.5, 0.7, mf.Anchor(10.25, -7.5), depth=4.0, turns=2)
    items += mf.circle_items(9, 0.6, mf.Anchor(lat=43.501, lon=-2.001), depth=1.5)
    items.append(mf.make_item(mf.NAV_RETURN_TO_LAUNCH, mf.FRAME_MISSION))
    items.append(mf.make_item(183, mf.FRAME_MISSION, (1.0, 1500.0, math.nan, 0.1)))
    items.append(mf.make_item(mf.NAV_WAYPOINT, mf.FRAME_LOCAL_NED, (0, 3, 0, 45.0), *mf.local_xy(-12.3456, 0.0001),
                              0.1, autocontinue=0))
    return mf.renumber(items)


@pytest.mark.parametrize("kind", ["plan", "waypoints", "toml"])
def test_each_format_round_trips_every_field(kind):
    items = sample_items()
    text = mf.format_mission(kind, items)
    back = {"plan": mf.parse_plan, "waypoints": mf.parse_waypoints, "toml": mf.parse_toml}[kind](text, f"x.{kind}")
    diffs = mf.item_differences(items, back)
    assert not diffs, f"{kind}: writing then reading changed the mission: {diffs}"


def test_write_and_read_by_suffix(tmp_path):
    items = sample_items()
    for suffix in (".plan", ".waypoints", ".toml"):
        path = tmp_path / f"m{suffix}"
        mf.write_mission(path, items)
        assert not mf.item_differences(items, mf.read_mission(path)), suffix


def test_plan_is_what_qgroundcontrol_writes():
    plan = json.loads(mf.format_plan(sample_items(), home=(43.5, -2.0, 0.0)))
    assert plan["fileType"] == "Plan" and plan["version"] == 1
    mission = plan["mission"]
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
    (item,) = mf.parse_plan(text, "q.plan")
    assert item["frame"] == mf.FRAME_GLOBAL_RELATIVE_ALT_INT
    assert (item["x"], item["y"], item["z"]) == (435001000, -20002000, -5.0)
    assert math.isnan(item["param4"])


def test_waypoints_local_frame_uses_metres_times_1e4():
    text = "QGC WPL 110\n0\t1\t1\t16\t0\t2\t0\t0\t12.5\t-3.25\t4\t1\n"
    (item,) = mf.parse_waypoints(text)
    assert (item["x"], item["y"], item["z"]) == (125000, -32500, 4.0)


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
    assert [i["command"] for i in items] == [178, 16, 16, 18, 20]
    assert [i["seq"] for i in items] == [0, 1, 2, 3, 4]
    assert items[0]["param2"] == pytest.approx(0.8) and items[0]["param1"] == mf.SPEED_TYPE_GROUND
    wp = items[1]
    assert (wp["frame"], wp["x"], wp["y"], wp["z"], wp["param2"]) == (mf.FRAME_LOCAL_NED, 300000, 0, 2.0, 3.0)
    assert (items[2]["frame"], items[2]["z"]) == (mf.FRAME_GLOBAL_RELATIVE_ALT_INT, -4.0)
    loiter = items[3]
    assert (loiter["param1"], loiter["param3"], loiter["z"]) == (1.5, 10.0, 2.0), "cw = positive radius"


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
        mf.parse_toml(text, "bad.toml")
    assert info.value.line == line, f"wanted line {line}, got {info.value}"
    assert str(info.value).startswith(f"bad.toml:{line}: ") and words in str(info.value), str(info.value)


def test_trajectory_mission_toml_is_recognised():
    text = '[mission]\nname = "paper_circle"\nkind = "circle"\nradius = 20.0\n'
    with pytest.raises(mf.MissionFileError, match="trajectory mission for `auv-autopilot --mission`"):
        mf.parse_toml(text, "paper_circle.toml")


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
        mf.parse_waypoints(text, "bad.waypoints")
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
        mf.parse_plan(text, "survey.plan")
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
        mf.parse_plan(text, "bad.plan")
    assert info.value.line == line and words in str(info.value), f"wanted line {line} '{words}', got {info.value}"


def test_unknown_suffix_and_missing_file(tmp_path):
    with pytest.raises(mf.MissionFileError, match="unknown mission file type '.json'"):
        mf.read_mission(tmp_path / "m.json")
    with pytest.raises(mf.MissionFileError, match="cannot read the mission file"):
        mf.read_mission(tmp_path / "missing.plan")


def test_circle_generator():
    items = mf.circle_items(20, 0.8, mf.Anchor(5, 6), depth=3, turns=2)
    speed, loiter = items
    assert (speed["command"], speed["param2"]) == (mf.DO_CHANGE_SPEED, pytest.approx(0.8))
    assert loiter["command"] == mf.NAV_LOITER_TURNS and loiter["frame"] == mf.FRAME_LOCAL_NED
    assert (loiter["param1"], loiter["param3"]) == (2.0, -20.0), "counter-clockwise by default: negative radius"
    assert (loiter["x"], loiter["y"], loiter["z"]) == (50000, 60000, 3.0)
    (_, unlimited) = mf.circle_items(20, 0.8, mf.Anchor(lat=43.5, lon=-2.0), depth=3, clockwise=True)
    assert unlimited["command"] == mf.NAV_LOITER_UNLIM and unlimited["param3"] == 20.0
    assert (unlimited["frame"], unlimited["x"], unlimited["z"]) == (mf.FRAME_GLOBAL_RELATIVE_ALT_INT, 435000000, -3.0)


def test_helix_generator_changes_depth_by_turns_times_the_step():
    speed, entry, loiter = mf.helix_items(10, 0.8, 3, 1.5, mf.Anchor(0, 0), depth=2.0)
    assert entry["command"] == mf.NAV_WAYPOINT and entry["z"] == 2.0
    assert entry["x"] == round(50.0 * mf.LOCAL_SCALE), "entry 2R + 30 m north of the centre by default"
    assert loiter["command"] == mf.NAV_LOITER_TURNS and loiter["param1"] == 3.0
    assert loiter["z"] == pytest.approx(2.0 + 3 * 1.5)
    with pytest.raises(ValueError, match="whole number"):
        mf.helix_items(10, 0.8, 0, 1.0, mf.Anchor())


@pytest.mark.parametrize("heading", [0.0, 30.0, 90.0, 200.0])
def test_lawnmower_legs_are_parallel_and_spaced(heading):
    items = mf.lawnmower_items(60, 100, 20, heading, mf.Anchor(10, 20), depth=5)
    points = [(i["x"] / mf.LOCAL_SCALE - 10, i["y"] / mf.LOCAL_SCALE - 20) for i in items]
    assert len(points) == 8, f"60 m / 20 m spacing gives 4 legs of 2 ends, got {len(points)}"
    h = math.radians(heading)
    along = [p[0] * math.cos(h) + p[1] * math.sin(h) for p in points]
    across = [-p[0] * math.sin(h) + p[1] * math.cos(h) for p in points]
    assert along == pytest.approx([0, 100, 100, 0, 0, 100, 100, 0], abs=1e-3)
    assert across == pytest.approx([0, 0, 20, 20, 40, 40, 60, 60], abs=1e-3), "legs step to starboard"
    assert all(i["z"] == 5.0 and i["command"] == mf.NAV_WAYPOINT for i in items)


def test_lawnmower_in_lat_lon_is_metric_near_the_anchor():
    items = mf.lawnmower_items(20, 100, 20, 0.0, mf.Anchor(lat=43.5, lon=-2.0), speed=0.8)
    assert items[0]["command"] == mf.DO_CHANGE_SPEED
    end_of_first_leg, start_of_second = items[2], items[3]
    dlat = (end_of_first_leg["x"] - 435000000) / 1e7
    dlon = (start_of_second["y"] - (-20000000)) / 1e7
    assert math.radians(dlat) * mf.EARTH_RADIUS == pytest.approx(100.0, abs=0.02)
    assert math.radians(dlon) * mf.EARTH_RADIUS * math.cos(math.radians(43.5)) == pytest.approx(20.0, abs=0.02)


def test_generator_arguments_are_checked():
    with pytest.raises(ValueError, match="--radius must be a positive number"):
        mf.circle_items(0, 1.0, mf.Anchor())
    with pytest.raises(ValueError, match="wider than --width"):
        mf.lawnmower_items(10, 50, 20, 0, mf.Anchor())
    with pytest.raises(ValueError, match="both --lat and --lon"):
        mf.Anchor(lat=1.0)


def test_item_differences_names_the_field():
    a = sample_items()
    b = [dict(i) for i in a]
    b[2]["z"] = 7.0
    b[3]["current"] = 1                          # the vehicle's current item: not a difference
    diffs = mf.item_differences(a, b)
    assert len(diffs) == 1 and diffs[0].startswith("item 2: z"), diffs
    assert mf.item_differences(a, a[:-1])[0] == f"{len(a)} items expected, {len(a) - 1} found"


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
    assert [i["command"] for i in mf.read_mission(out)] == [mf.DO_CHANGE_SPEED, mf.NAV_LOITER_UNLIM]
    assert main(["mission", "lawnmower", "--width", "10", "--height", "50", "--spacing", "20"]) == 2
    assert "wider than --width" in capsys.readouterr().err
