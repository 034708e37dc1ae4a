"""Fuzzing the mission files of `auv mission` (.plan JSON, QGC WPL 110 .waypoints, our TOML):
arbitrary text, and near-valid documents — a valid mission written by our writer, then one
value, field or line changed to anything.

The property for every input: either a `MissionFileError` whose message starts with the file
name (and whose line, when it gives one, is a line of the file), or a mission the vehicle
contract can carry (each item packs into MISSION_ITEM_INT) that round-trips: written again
and read back, it is the same, item for item and bit for bit."""

from __future__ import annotations

import json
import math
import tempfile
from pathlib import Path

from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import budget, guarded, note
from pymavlink.dialects.v20 import common as M

from autopilot.mission.items import Mission, MissionItem
from auv_tools import missions as mf
from auv_tools.missions import plan, toml, waypoints
from auv_tools.missions.common import LOCAL_FRAME, NO_POSITION_FRAME, WIRE_GLOBAL_FRAME, numbered, speed_item

FORMATS = {"plan": plan, "waypoints": waypoints, "toml": toml}
SOURCE = {kind: f"fuzz.{kind}" for kind in FORMATS}


def check_outcome(kind: str, text: str):
    """Parse `text` as a `kind` file: a MissionFileError naming the file (and a line of it), or
    a mission that packs and round-trips through the same format. Returns the mission or None."""
    source = SOURCE[kind]
    try:
        mission = FORMATS[kind].loads(text, source)
    except mf.MissionFileError as exc:
        note(f"{kind}: MissionFileError")
        assert str(exc).startswith(f"{source}:") or str(exc).startswith(f"{source} "), str(exc)
        # lines as "\n" counts them or as str.splitlines does (which also splits at \r, \x1c, ...); an
        # error at the very end is on the line after the last newline
        lines = max(text.count("\n"), len(text.splitlines())) + 1
        assert exc.line is None or 1 <= exc.line <= lines, f"line {exc.line} of a {lines}-line file: {exc}"
        return None
    note(f"{kind}: a mission")
    assert isinstance(mission, Mission) and len(mission) > 0
    mav = M.MAVLink(None, srcSystem=255, srcComponent=190)
    for seq, item in enumerate(mission):
        assert isinstance(item, MissionItem) and item.seq == seq
        item.to_message(1, 1).pack(mav)             # what the vehicle contract can carry
    assert_round_trips(kind, mission)
    return mission


def assert_round_trips(kind: str, mission: Mission) -> None:
    text = mf.format_mission(kind, mission)
    back = FORMATS[kind].loads(text, SOURCE[kind])
    diffs = mf.item_differences(mission, back)
    assert not diffs, f"{kind}: written and read back, the mission changed: {diffs}\n{text}"
    assert [i.key() for i in back] == [i.key() for i in mission], f"{kind}: the float32 bits changed"


# -- arbitrary text ---------------------------------------------------------------------------------
WORDS = ["QGC WPL 110", "\t", "\n", " ", "nan", "inf", "-inf", "1e400", "9" * 30, "-1", "0", "1", "16", "3",
         "178", "{", "}", "[", "]", ",", ":", '"fileType"', '"Plan"', '"mission"', '"items"', '"SimpleItem"',
         '"type"', '"command"', '"frame"', '"params"', "null", "true", "[[items]]", "[mission]", "command = ",
         '"waypoint"', "north = ", "east = ", "depth = ", "lat = ", "lon = ", "=", "#", "\x00", "é", "1.5"]
texts = st.one_of(st.text(max_size=300), st.lists(st.sampled_from(WORDS), max_size=60).map("".join))


@budget(ci=300)
@given(kind=st.sampled_from(sorted(FORMATS)), text=texts)
@example(kind="waypoints", text="QGC WPL 110\n0\t0\t3\t16\t0\t0\t0\t0\t1e305\t0\t5\t1\n")
@example(kind="waypoints", text="QGC WPL 110\n0\t0\t2\t9999999999999999999999999\t0\t0\t0\t0\t0\t0\t0\t1\n")
@example(kind="toml", text="[[items]]\ncommand = 70000\n")
@example(kind="toml", text='[[items]]\ncommand = "waypoint"\nnorth = 0\neast = 0\ndepth = ' + "9" * 400 + "\n")
@example(kind="toml", text="[[items]]\ncommand = 183\nparams = [" + "9" * 400 + ", 0, 0, 0]\n")
@example(kind="plan", text='{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, '
                           '"frame": 3, "params": [0, 0, 0, 0, ' + "9" * 400 + ', 2, 3]}]}}')
@example(kind="plan", text='{"fileType": "Plan", "mission": {"items": [{"type": "SimpleItem", "command": 16, '
                           '"frame": 300, "params": [0, 0, 0, 0, 1, 2, 3]}]}}')
@example(kind="plan", text='{"fileType": "Plan", "mission": {"items": [' + "[" * 5000 + "]" * 5000 + "]}}")
@example(kind="plan", text='{"fileType": "Plan", "mission": {"items": [' + "9" * 5000 + "]}}")
@example(kind="toml", text='[[items]]\ncommand = "waypoint"\nnorth = nan\neast = 0\ndepth = 1\n')
@example(kind="toml", text="items = [1, 2]\n")
@example(kind="waypoints", text="QGC WPL 110\r1\r2\r")
@example(kind="plan", text="\n")
@example(kind="toml", text='items = [["command"]]\n')
@example(kind="toml", text="[[items]]\ncommand = [[1]]\nnorth = 0\neast = 0\ndepth = 1\n")
@example(kind="toml", text="[[items]]\ncommand = {a = 1}\n")
@guarded
def test_fuzz_any_text_is_an_error_with_its_line_or_a_mission_that_round_trips(kind, text):
    """Arbitrary text in each format: MissionFileError (file:line) or a mission that round-trips."""
    check_outcome(kind, text)


@budget(ci=100)
@given(data=st.binary(max_size=200), suffix=st.sampled_from([".plan", ".waypoints", ".toml", ".txt", ".json", ""]))
@guarded
def test_fuzz_any_file_read_by_suffix_is_an_error_or_a_mission(data, suffix):
    """Any bytes in a file of any suffix (not UTF-8 included): read_mission raises only
    MissionFileError, naming the file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / f"m{suffix}"
        path.write_bytes(data)
        try:
            mission = mf.read_mission(path)
        except mf.MissionFileError as exc:
            assert str(exc).startswith(str(path)), str(exc)
            return
        assert len(mission) > 0 and suffix in (".plan", ".waypoints", ".toml", ".txt")


# -- valid missions, then near-valid documents ------------------------------------------------------------
f32s = st.floats(-1e6, 1e6)
depths = st.floats(-100, 100)


@st.composite
def mission_items(draw):
    """One item of each kind a mission file holds: named commands in both frames, and raw ones."""
    kind = draw(st.sampled_from(["waypoint", "loiter_turns", "loiter_unlim", "speed", "rtl", "raw"]))
    if kind == "speed":
        return speed_item(draw(st.floats(0.01, 5.0)), draw(st.booleans()))
    if kind == "rtl":
        return MissionItem(0, NO_POSITION_FRAME, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, autocontinue=draw(st.integers(0, 1)))
    if kind == "raw":
        params = draw(st.lists(f32s | st.just(math.nan), min_size=4, max_size=4))
        return MissionItem(0, draw(st.sampled_from([NO_POSITION_FRAME, 0, 1, 6])),
                           draw(st.sampled_from([183, 184, 206, 2000, 31000])), param1=params[0], param2=params[1],
                           param3=params[2], param4=params[3], x=draw(st.integers(-2 ** 31 + 1, 2 ** 31 - 1)),
                           y=draw(st.integers(-2 ** 31 + 1, 2 ** 31 - 1)), z=draw(f32s),
                           autocontinue=draw(st.integers(0, 1)))
    command = {"waypoint": M.MAV_CMD_NAV_WAYPOINT, "loiter_turns": M.MAV_CMD_NAV_LOITER_TURNS,
               "loiter_unlim": M.MAV_CMD_NAV_LOITER_UNLIM}[kind]
    if draw(st.booleans()):
        frame = WIRE_GLOBAL_FRAME
        x, y = draw(st.integers(-90 * 10 ** 7, 90 * 10 ** 7)), draw(st.integers(-180 * 10 ** 7, 180 * 10 ** 7))
    else:
        frame = LOCAL_FRAME
        x, y = draw(st.integers(-2 ** 31 + 1, 2 ** 31 - 1)), draw(st.integers(-2 ** 31 + 1, 2 ** 31 - 1))
    radius = draw(st.floats(0.5, 500)) * draw(st.sampled_from([1.0, -1.0]))
    if kind == "waypoint":
        params = (0.0, draw(st.floats(0, 50)), 0.0, draw(st.just(math.nan) | st.floats(-180, 180)))
    elif kind == "loiter_turns":
        params = (draw(st.floats(0.1, 20)), 0.0, radius, 0.0)
    else:
        params = (0.0, 0.0, radius, draw(st.just(math.nan) | st.floats(-180, 180)))
    return MissionItem(0, frame, command, autocontinue=draw(st.integers(0, 1)), param1=params[0], param2=params[1],
                       param3=params[2], param4=params[3], x=x, y=y, z=draw(depths))


missions = st.lists(mission_items(), min_size=1, max_size=6).map(numbered)


@budget(ci=150)
@given(kind=st.sampled_from(sorted(FORMATS)), mission=missions)
@example(kind="plan", mission=Mission.of([MissionItem(0, WIRE_GLOBAL_FRAME, M.MAV_CMD_DO_SET_SERVO, x=1, y=2)]))
@example(kind="waypoints", mission=Mission.of([MissionItem(0, WIRE_GLOBAL_FRAME, M.MAV_CMD_DO_SET_SERVO)]))
@guarded
def test_fuzz_every_valid_mission_round_trips_through_every_format(kind, mission):
    """Any mission of supported items, written by our writer, reads back identical."""
    assert_round_trips(kind, mission)


#: a replacement value for a JSON document: any type, huge and non-finite numbers
json_values = st.recursive(
    st.one_of(st.none(), st.booleans(), st.integers(), st.sampled_from([10 ** 30, -10 ** 30, 10 ** 400, 2 ** 63]),
              st.floats(), st.text(max_size=10)),
    lambda children: st.lists(children, max_size=8) | st.dictionaries(st.text(max_size=8), children, max_size=4),
    max_leaves=12)


def _paths(node, prefix=()):
    """Every path (keys and indices) into a JSON document."""
    yield prefix
    if isinstance(node, dict):
        for k, v in node.items():
            yield from _paths(v, (*prefix, k))
    elif isinstance(node, list):
        for i, v in enumerate(node):
            yield from _paths(v, (*prefix, i))


def _replace(node, path, value):
    if not path:
        return value
    node[path[0]] = _replace(node[path[0]], path[1:], value)
    return node


@budget(ci=150)
@given(mission=missions, data=st.data())
@guarded
def test_fuzz_near_valid_plans(mission, data):
    """A .plan of our writer with one value anywhere in the document replaced by anything (a
    huge integer, NaN, a string, a list, an object, null)."""
    doc = json.loads(plan.dumps(mission))
    path = data.draw(st.sampled_from(list(_paths(doc))), label="path")
    doc = _replace(doc, path, data.draw(json_values, label="value"))
    check_outcome("plan", json.dumps(doc, indent=2))


#: a replacement token for a line of a .waypoints file
tokens = st.one_of(st.sampled_from(["nan", "inf", "-inf", "1e400", "1e305", "-1e305", "9" * 25, "-1", "65536", "256",
                                    "4294967296", "0x10", "1_0", "", "a", "1.5", "+3"]),
                   st.integers().map(str), st.floats().map(repr))


@budget(ci=150)
@given(mission=missions, data=st.data())
@guarded
def test_fuzz_near_valid_waypoints(mission, data):
    """A .waypoints of our writer with one field of one line replaced by anything, or a line
    dropped or repeated."""
    lines = waypoints.dumps(mission).splitlines()
    i = data.draw(st.integers(0, len(lines) - 1), label="line")
    how = data.draw(st.sampled_from(["field", "field", "drop", "repeat"]), label="how")
    if how == "field":
        fields = lines[i].split("\t")
        j = data.draw(st.integers(0, len(fields) - 1), label="field")
        fields[j] = data.draw(tokens, label="token")
        lines[i] = "\t".join(fields)
    elif how == "drop":
        del lines[i]
    else:
        lines.insert(i, lines[i])
    check_outcome("waypoints", "\n".join(lines) + "\n")


#: a replacement value for a `key = value` line of our TOML
toml_values = st.one_of(
    st.sampled_from(["nan", "inf", "-inf", "1e400", "1e305", "9" * 25, "-1", "0", "true", '"cw"', '"ccw"', '"x"',
                     "[]", "[1, 2, 3, 4]", "[1e400, 0, 0, 0]", "{a = 1}", '"waypoint"', "183", "70000", "4294967296",
                     "1979-05-27", "[[1]]", '"loiter_turns"']),
    st.integers(-2 ** 63, 2 ** 63 - 1).map(str), st.floats().map(lambda v: repr(v) if math.isfinite(v) else "nan"))
NOT_TABLES = ["[1, 2]", "[[1]]", '[["command"]]', '"x"', "[]", "[{command = 1}, 2]"]
toml_keys = st.sampled_from(["north", "east", "lat", "lon", "depth", "speed", "radius", "turns", "hold",
                             "acceptance_radius", "pass_radius", "yaw_deg", "direction", "autocontinue", "command",
                             "frame", "params", "x", "y", "z", "name", "bogus"])


@budget(ci=150)
@given(mission=missions, data=st.data())
@guarded
def test_fuzz_near_valid_toml(mission, data):
    """A TOML mission of our writer with one value replaced by anything, a key added, a line
    dropped, or a table turned into something else."""
    lines = toml.dumps(mission, "fuzz").splitlines()
    how = data.draw(st.sampled_from(["value", "value", "add", "drop", "table"]), label="how")
    assigns = [n for n, line in enumerate(lines) if " = " in line and not line.startswith("#")]
    i = data.draw(st.sampled_from(assigns), label="line")
    if how == "value":
        key = lines[i].split(" = ", 1)[0]
        lines[i] = f"{key} = {data.draw(toml_values, label='value')}"
    elif how == "add":
        lines.insert(i + 1, f"{data.draw(toml_keys, label='key')} = {data.draw(toml_values, label='value')}")
    elif how == "drop":
        del lines[i]
    else:
        lines = [line for line in lines if line.strip() != "[[items]]" or data.draw(st.booleans(), label="keep")]
        lines.append("items = " + data.draw(st.sampled_from(NOT_TABLES), label="items"))
    check_outcome("toml", "\n".join(lines) + "\n")

