"""Mission files for the `auv mission` commands: QGroundControl `.plan`, QGC WPL 110 `.waypoints`
and our own TOML (docs/missions-cli.md), all read into and written from one form, a list of
MISSION_ITEM_INT field dicts, so a mission uploaded from any of them and downloaded back
compares equal field by field. Also the generators (circle, helix, lawnmower).

Pure: no sockets, no clocks. Errors are `MissionFileError` with ``file:line: sentence``.

Conventions (the vehicle contract): global items use MAV_FRAME_GLOBAL_RELATIVE_ALT_INT with
z = altitude = −depth and x/y = degrees · 1e7; local items use MAV_FRAME_LOCAL_NED with
x/y = metres · 1e4 (as MISSION_ITEM_INT specifies) and z = depth (down). Commands without a
position use MAV_FRAME_MISSION. Float fields are stored as the float32 the wire carries, so
a round trip through the vehicle is exact.
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
import re
import struct
import tomllib
from bisect import bisect_right
from pathlib import Path
from typing import Any, Iterable

# MAV_FRAME
FRAME_GLOBAL_RELATIVE_ALT = 3        # what QGC and Mission Planner write into files
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT_INT = 6    # what we send (the vehicle contract)
FRAME_NAMES = {0: "MAV_FRAME_GLOBAL", 1: "MAV_FRAME_LOCAL_NED", 2: "MAV_FRAME_MISSION",
               3: "MAV_FRAME_GLOBAL_RELATIVE_ALT", 6: "MAV_FRAME_GLOBAL_RELATIVE_ALT_INT"}
GLOBAL_FRAMES = (FRAME_GLOBAL_RELATIVE_ALT, FRAME_GLOBAL_RELATIVE_ALT_INT)

# MAV_CMD
NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_RETURN_TO_LAUNCH = 20
DO_CHANGE_SPEED = 178
COMMAND_IDS = {"waypoint": NAV_WAYPOINT, "loiter_unlim": NAV_LOITER_UNLIM, "loiter_turns": NAV_LOITER_TURNS,
               "return_to_launch": NAV_RETURN_TO_LAUNCH, "change_speed": DO_CHANGE_SPEED}
COMMAND_NAMES = {v: k for k, v in COMMAND_IDS.items()}
POSITIONAL = (NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS)
SPEED_TYPE_GROUND = 1                # DO_CHANGE_SPEED param1: speed over ground (NED), what we track

FIELDS = ("seq", "frame", "command", "current", "autocontinue",
          "param1", "param2", "param3", "param4", "x", "y", "z", "mission_type")
LATLON_SCALE = 1e7                   # MISSION_ITEM_INT x/y for global frames: degrees · 1e7
LOCAL_SCALE = 1e4                    # MISSION_ITEM_INT x/y for local frames: metres · 1e4
EARTH_RADIUS = 6378137.0             # m, WGS-84 equatorial radius, for generator offsets only
INT32_MAX = 2**31 - 1

SUFFIXES = {".plan": "plan", ".waypoints": "waypoints", ".txt": "waypoints", ".toml": "toml"}


class MissionFileError(ValueError):
    """A mission file is unreadable or holds something the vehicle contract cannot carry."""

    def __init__(self, source: str, line: int | None, message: str):
        self.source, self.line, self.message = source, line, message
        super().__init__(f"{source}:{line}: {message}" if line else f"{source}: {message}")


def f32(value: float) -> float:
    """The float32 that MISSION_ITEM_INT carries for `value`."""
    return struct.unpack("<f", struct.pack("<f", value))[0]


def short_f32(value: float) -> str:
    """Shortest decimal text that reads back to the same float32 (so files stay readable)."""
    if math.isnan(value):
        return "nan"
    if math.isinf(value):
        return "inf" if value > 0 else "-inf"
    for digits in range(1, 18):
        text = repr(float(f"{value:.{digits}g}"))
        if f32(float(text)) == value:
            return text
    return repr(value)


def make_item(command: int, frame: int, params=(0.0, 0.0, 0.0, 0.0), x: int = 0, y: int = 0, z: float = 0.0,
              autocontinue: int = 1) -> dict[str, Any]:
    """One MISSION_ITEM_INT as a dict of its fields (seq is set by `renumber`)."""
    p = [f32(float(v)) for v in params]
    return {"seq": 0, "frame": int(frame), "command": int(command), "current": 0,
            "autocontinue": int(bool(autocontinue)), "param1": p[0], "param2": p[1], "param3": p[2],
            "param4": p[3], "x": int(x), "y": int(y), "z": f32(float(z)), "mission_type": 0}


def renumber(items: Iterable[dict]) -> list[dict]:
    """The items with seq = 0, 1, 2, … in order, as the mission protocol requires."""
    out = []
    for seq, item in enumerate(items):
        item = dict(item)
        item["seq"] = seq
        out.append(item)
    return out


def global_xy(lat_deg: float, lon_deg: float) -> tuple[int, int]:
    return round(lat_deg * LATLON_SCALE), round(lon_deg * LATLON_SCALE)


def local_xy(north: float, east: float) -> tuple[int, int]:
    return round(north * LOCAL_SCALE), round(east * LOCAL_SCALE)


def _same_number(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def item_differences(expected: list[dict], got: list[dict]) -> list[str]:
    """Sentences naming every field where two missions differ (`current` is not compared:
    it is the vehicle's current item, not part of the plan). Empty when they are identical."""
    out = []
    if len(expected) != len(got):
        out.append(f"{len(expected)} items expected, {len(got)} found")
    for a, b in zip(expected, got):
        for field in FIELDS:
            if field == "current":
                continue
            if not _same_number(a.get(field, 0), b.get(field, 0)):
                out.append(f"item {a.get('seq')}: {field} {a.get(field)!r} expected, {b.get(field)!r} found")
    return out


def describe(item: dict) -> str:
    """One line for an item, for listings and progress messages."""
    name = COMMAND_NAMES.get(item["command"], f"MAV_CMD {item['command']}")
    frame = item["frame"]
    if item["command"] in POSITIONAL and frame in GLOBAL_FRAMES:
        where = f" at {item['x'] / LATLON_SCALE:.7f}, {item['y'] / LATLON_SCALE:.7f}, depth {short_f32(-item['z'])} m"
    elif item["command"] in POSITIONAL and frame == FRAME_LOCAL_NED:
        where = (f" at N {item['x'] / LOCAL_SCALE:g} m, E {item['y'] / LOCAL_SCALE:g} m, "
                 f"depth {short_f32(item['z'])} m")
    else:
        where = ""
    extra = ""
    if item["command"] == DO_CHANGE_SPEED:
        extra = f" {short_f32(item['param2'])} m/s"
    elif item["command"] in (NAV_LOITER_TURNS, NAV_LOITER_UNLIM):
        turns = f"{short_f32(item['param1'])} turns, " if item["command"] == NAV_LOITER_TURNS else ""
        extra = f" ({turns}radius {short_f32(abs(item['param3']))} m {'cw' if item['param3'] >= 0 else 'ccw'})"
    return f"{item['seq']}: {name}{extra}{where}"


# ---------------------------------------------------------------------------------------------
# Checks shared by the readers
# ---------------------------------------------------------------------------------------------

def _check_item(item: dict, source: str, line: int | None, what: str) -> dict:
    """Reject what the vehicle contract cannot carry, with the file position; returns the item."""
    frame, command = item["frame"], item["command"]
    values = [item[f"param{i}"] for i in range(1, 5)] + [item["z"]]
    if any(math.isinf(v) for v in values):
        raise MissionFileError(source, line, f"{what}: parameters must be finite or NaN")
    if command in POSITIONAL:
        if frame == 0:
            raise MissionFileError(source, line, f"{what}: frame 0 (MAV_FRAME_GLOBAL, altitude above mean sea "
                                   "level) is not supported; use 3 (relative altitude, = −depth) or 1 (local NED)")
        if frame not in (*GLOBAL_FRAMES, FRAME_LOCAL_NED):
            raise MissionFileError(source, line, f"{what}: frame {frame} is not supported for "
                                   f"{COMMAND_NAMES[command]}; use 3/6 (global, relative altitude) or 1 (local NED)")
        if math.isnan(item["z"]):
            raise MissionFileError(source, line, f"{what}: the depth/altitude must be a number, not NaN")
        if frame in GLOBAL_FRAMES:
            if not (abs(item["x"]) <= 90 * LATLON_SCALE and abs(item["y"]) <= 180 * LATLON_SCALE):
                raise MissionFileError(source, line, f"{what}: latitude/longitude out of range")
            item["frame"] = FRAME_GLOBAL_RELATIVE_ALT_INT
        elif not (abs(item["x"]) <= INT32_MAX and abs(item["y"]) <= INT32_MAX):
            raise MissionFileError(source, line, f"{what}: local position beyond ±214 km")
    return item


def _number(value, source, line, what) -> float:
    if value is None:                     # QGC writes NaN as null
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionFileError(source, line, f"{what} must be a number, got {value!r}")
    return float(value)


def _position_to_xy(frame: int, p5: float, p6: float, command: int) -> tuple[int, int]:
    """File coordinates (degrees, or metres for local frames) → MISSION_ITEM_INT x, y."""
    if command not in POSITIONAL and frame not in (*GLOBAL_FRAMES, FRAME_LOCAL_NED):
        return (0 if math.isnan(p5) else round(p5)), (0 if math.isnan(p6) else round(p6))
    if math.isnan(p5) or math.isnan(p6):
        raise ValueError("the position must be numbers, not NaN/null (\"here\" is not supported)")
    if frame == FRAME_LOCAL_NED:
        return local_xy(p5, p6)
    return global_xy(p5, p6)


def _xy_to_position(item: dict) -> tuple[float, float]:
    frame = item["frame"]
    if frame in GLOBAL_FRAMES:
        return item["x"] / LATLON_SCALE, item["y"] / LATLON_SCALE
    if frame == FRAME_LOCAL_NED:
        return item["x"] / LOCAL_SCALE, item["y"] / LOCAL_SCALE
    return float(item["x"]), float(item["y"])


def _file_frame(frame: int) -> int:
    """Frame written into .plan/.waypoints: QGC's relative-altitude frame 3 for our frame 6."""
    return FRAME_GLOBAL_RELATIVE_ALT if frame == FRAME_GLOBAL_RELATIVE_ALT_INT else frame


# ---------------------------------------------------------------------------------------------
# QGroundControl .plan (JSON)
# ---------------------------------------------------------------------------------------------

class _Obj(dict):
    """A JSON object that remembers the line it starts on."""
    line: int = 0


class _LineDecoder(json.JSONDecoder):
    """json with line numbers on objects (through the pure-Python scanner, fine for plans)."""

    def __init__(self, text: str):
        super().__init__()
        newlines = [m.start() for m in re.finditer("\n", text)]

        def parse_object(s_and_end, *args):
            obj, end = json.decoder.JSONObject(s_and_end, *args)
            wrapped = _Obj(obj)
            wrapped.line = bisect_right(newlines, s_and_end[1] - 1) + 1
            return wrapped, end

        self.parse_object = parse_object
        self.scan_once = json.scanner.py_make_scanner(self)


def parse_plan(text: str, source: str = "<plan>") -> list[dict]:
    """Mission items of a QGroundControl .plan file (SimpleItem only; the geofence and rally
    points are not part of a mission and are ignored)."""
    try:
        root = _LineDecoder(text).decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(source, exc.lineno, f"invalid JSON: {exc.msg} (column {exc.colno})") from None
    if not isinstance(root, dict) or root.get("fileType") != "Plan":
        raise MissionFileError(source, getattr(root, "line", 1), 'not a QGroundControl plan: "fileType" must be "Plan"')
    mission = root.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionFileError(source, getattr(mission, "line", root.line), 'the plan has no "mission" with an "items" list')
    items = []
    for index, raw in enumerate(mission["items"]):
        line = getattr(raw, "line", mission.line)
        what = f"mission item {index + 1}"
        if not isinstance(raw, dict):
            raise MissionFileError(source, mission.line, f"{what} is not a JSON object")
        kind = raw.get("type")
        if kind == "ComplexItem":
            raise MissionFileError(source, line, f"{what} is a ComplexItem ({raw.get('complexItemType', '?')}): "
                                   "only SimpleItem is supported; replace it by its waypoints "
                                   "(or use `auv mission lawnmower` for a survey)")
        if kind != "SimpleItem":
            raise MissionFileError(source, line, f'{what}: "type" must be "SimpleItem", got {kind!r}')
        for key in ("command", "frame", "params"):
            if key not in raw:
                raise MissionFileError(source, line, f'{what} has no "{key}"')
        params = raw["params"]
        if not isinstance(params, list) or len(params) != 7:
            raise MissionFileError(source, line, f'{what}: "params" must be a list of 7 numbers')
        command, frame = raw["command"], raw["frame"]
        if not (isinstance(command, int) and isinstance(frame, int)) or isinstance(command, bool):
            raise MissionFileError(source, line, f'{what}: "command" and "frame" must be integers')
        p = [_number(v, source, line, f"{what} params[{i}]") for i, v in enumerate(params)]
        autocontinue = raw.get("autoContinue", True)
        if not isinstance(autocontinue, bool):
            raise MissionFileError(source, line, f'{what}: "autoContinue" must be true or false')
        try:
            x, y = _position_to_xy(frame, p[4], p[5], command)
        except ValueError as exc:
            raise MissionFileError(source, line, f"{what}: {exc}") from None
        z = 0.0 if math.isnan(p[6]) and command not in POSITIONAL else p[6]
        item = make_item(command, frame, p[:4], x, y, z, autocontinue)
        items.append(_check_item(item, source, line, what))
    if not items:
        raise MissionFileError(source, mission.line, "the plan's mission has no items")
    return renumber(items)


def _json_number(value: float):
    return None if math.isnan(value) else (float(short_f32(value)) if isinstance(value, float) else value)


def format_plan(items: list[dict], home: tuple[float, float, float] | None = None) -> str:
    """A QGroundControl .plan (version 1, mission version 2) holding the items as SimpleItems.
    `home` (lat, lon, alt) is QGC's plannedHomePosition; without it, the first global item."""
    if home is None:
        first = next((i for i in items if i["frame"] in GLOBAL_FRAMES and i["command"] in POSITIONAL), None)
        home = (first["x"] / LATLON_SCALE, first["y"] / LATLON_SCALE, 0.0) if first else (0.0, 0.0, 0.0)
    speed = next((i["param2"] for i in items if i["command"] == DO_CHANGE_SPEED), 1.0)
    out = []
    for item in renumber(items):
        p5, p6 = _xy_to_position(item)
        params = [item["param1"], item["param2"], item["param3"], item["param4"]]
        out.append({"autoContinue": bool(item["autocontinue"]), "command": item["command"],
                    "doJumpId": item["seq"] + 1, "frame": _file_frame(item["frame"]),
                    "params": [_json_number(v) for v in params] + [p5, p6, _json_number(item["z"])],
                    "type": "SimpleItem"})
    plan = {"fileType": "Plan", "groundStation": "auv", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": 0, "vehicleType": 12,      # GENERIC, SUBMARINE
                        "cruiseSpeed": _json_number(speed), "hoverSpeed": _json_number(speed),
                        "plannedHomePosition": list(home), "items": out}}
    return json.dumps(plan, indent=4, allow_nan=False) + "\n"


# ---------------------------------------------------------------------------------------------
# QGC WPL 110 (.waypoints)
# ---------------------------------------------------------------------------------------------

WPL_HEADER = "QGC WPL 110"


def parse_waypoints(text: str, source: str = "<waypoints>") -> list[dict]:
    """Items of a QGC WPL 110 file: one line per item, 12 tab- (or space-) separated fields
    INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X/LAT Y/LON Z/ALT AUTOCONTINUE. Every line is a
    mission item (our vehicle is MAV_AUTOPILOT_GENERIC: no ArduPilot home line 0)."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != WPL_HEADER:
        got = lines[0].strip() if lines else "an empty file"
        raise MissionFileError(source, 1, f"the first line must be {WPL_HEADER!r}, got {got!r}")
    items = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip() or line.lstrip().startswith("#"):
            continue
        fields = line.split()
        if len(fields) != 12:
            raise MissionFileError(source, number, f"a waypoint line has 12 fields, this one has {len(fields)}")
        try:
            index, _current, frame, command = (int(f) for f in fields[:4])
            autocontinue = int(fields[11])
        except ValueError:
            raise MissionFileError(source, number, "INDEX, CURRENT, FRAME, COMMAND and AUTOCONTINUE must be integers") from None
        try:
            p = [float(f) for f in fields[4:11]]
        except ValueError as exc:
            raise MissionFileError(source, number, f"parameters must be numbers ({exc})") from None
        if index != len(items):
            raise MissionFileError(source, number, f"index {index} out of sequence; expected {len(items)}")
        try:
            x, y = _position_to_xy(frame, p[4], p[5], command)
        except ValueError as exc:
            raise MissionFileError(source, number, f"item {index}: {exc}") from None
        item = make_item(command, frame, p[:4], x, y, p[6], autocontinue)
        items.append(_check_item(item, source, number, f"item {index}"))
    if not items:
        raise MissionFileError(source, 1, "the file holds no mission items")
    return renumber(items)


def _wpl_number(value: float) -> str:
    return short_f32(value) if isinstance(value, float) else str(value)


def format_waypoints(items: list[dict]) -> str:
    """QGC WPL 110 text (tab separated; CURRENT is 1 on the first line by convention)."""
    rows = [WPL_HEADER]
    for item in renumber(items):
        p5, p6 = _xy_to_position(item)
        fields = [str(item["seq"]), "1" if item["seq"] == 0 else "0", str(_file_frame(item["frame"])),
                  str(item["command"])]
        fields += [_wpl_number(item[f"param{i}"]) for i in range(1, 5)]
        fields += [repr(p5), repr(p6), _wpl_number(item["z"]), str(item["autocontinue"])]
        rows.append("\t".join(fields))
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------------------
# Our TOML format (docs/missions-cli.md)
# ---------------------------------------------------------------------------------------------

MISSION_KEYS = {"name", "depth", "speed", "acceptance_radius"}
POSITION_KEYS = {"north", "east", "lat", "lon", "depth"}
ITEM_KEYS = {
    "waypoint": POSITION_KEYS | {"hold", "acceptance_radius", "pass_radius", "yaw_deg", "autocontinue"},
    "loiter_turns": POSITION_KEYS | {"turns", "radius", "direction", "autocontinue"},
    "loiter_unlim": POSITION_KEYS | {"radius", "direction", "yaw_deg", "autocontinue"},
    "change_speed": {"speed", "autocontinue"},
    "return_to_launch": {"autocontinue"},
}
RAW_KEYS = {"frame", "params", "x", "y", "z", "autocontinue"}


class _TomlItem:
    """One [[items]] table with typed getters that fail with the item's line."""

    def __init__(self, data: dict, source: str, line: int | None, index: int, defaults: dict):
        self.data, self.source, self.line, self.index, self.defaults = data, source, line, index, defaults

    def error(self, message: str) -> MissionFileError:
        return MissionFileError(self.source, self.line, f"items[{self.index}]: {message}")

    def number(self, key: str, default=None, positive=False, nonneg=False) -> float:
        value = self.data.get(key, self.defaults.get(key, default))
        if value is None:
            raise self.error(f"needs {key!r}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise self.error(f"{key} must be a number, got {value!r}")
        value = float(value)
        if math.isinf(value) or (math.isnan(value) and (positive or nonneg)):
            raise self.error(f"{key} must be finite, got {value}")
        if positive and not value > 0:
            raise self.error(f"{key} must be > 0, got {value:g}")
        if nonneg and value < 0:
            raise self.error(f"{key} must be ≥ 0, got {value:g}")
        return value

    def position(self) -> tuple[int, int, int, float]:
        """(frame, x, y, z) from north/east or lat/lon, and depth (m, positive down)."""
        has_ne = "north" in self.data or "east" in self.data
        has_ll = "lat" in self.data or "lon" in self.data
        if has_ne and has_ll:
            raise self.error("give either north/east (local NED) or lat/lon (global), not both")
        if not (has_ne or has_ll):
            raise self.error("needs a position: north and east (m) or lat and lon (deg)")
        depth = self.number("depth")
        if has_ll:
            lat, lon = self.number("lat"), self.number("lon")
            if not (abs(lat) <= 90 and abs(lon) <= 180):
                raise self.error(f"lat {lat} / lon {lon} out of range")
            return (FRAME_GLOBAL_RELATIVE_ALT_INT, *global_xy(lat, lon), -depth)
        north, east = self.number("north"), self.number("east")
        if max(abs(north), abs(east)) * LOCAL_SCALE > INT32_MAX:
            raise self.error("local position beyond ±214 km")
        return (FRAME_LOCAL_NED, *local_xy(north, east), depth)

    def direction_sign(self) -> float:
        direction = self.data.get("direction", "cw")
        if direction not in ("cw", "ccw"):
            raise self.error(f"direction must be \"cw\" or \"ccw\" (seen from above), got {direction!r}")
        return 1.0 if direction == "cw" else -1.0

    def autocontinue(self) -> int:
        value = self.data.get("autocontinue", True)
        if not isinstance(value, bool):
            raise self.error("autocontinue must be true or false")
        return int(value)


def _toml_item(t: _TomlItem) -> dict:
    command = t.data.get("command")
    if isinstance(command, int) and not isinstance(command, bool):
        return _toml_raw_item(t, command)
    if command not in ITEM_KEYS:
        raise t.error(f"command must be one of {', '.join(ITEM_KEYS)} (or a MAV_CMD number), got {command!r}")
    unknown = set(t.data) - ITEM_KEYS[command] - {"command"}
    if unknown:
        raise t.error(f"unknown key(s) {', '.join(sorted(unknown))} for {command}; "
                      f"expected {', '.join(sorted(ITEM_KEYS[command]))}")
    cid, ac = COMMAND_IDS[command], t.autocontinue()
    if command == "waypoint":
        frame, x, y, z = t.position()
        params = (t.number("hold", 0.0, nonneg=True), t.number("acceptance_radius", 0.0, nonneg=True),
                  t.number("pass_radius", 0.0), t.number("yaw_deg", math.nan))
        return make_item(cid, frame, params, x, y, z, ac)
    if command == "loiter_turns":
        frame, x, y, z = t.position()
        params = (t.number("turns", positive=True), 0.0,
                  t.direction_sign() * t.number("radius", positive=True), 0.0)
        return make_item(cid, frame, params, x, y, z, ac)
    if command == "loiter_unlim":
        frame, x, y, z = t.position()
        params = (0.0, 0.0, t.direction_sign() * t.number("radius", positive=True), t.number("yaw_deg", math.nan))
        return make_item(cid, frame, params, x, y, z, ac)
    if command == "change_speed":
        return make_item(cid, FRAME_MISSION, (SPEED_TYPE_GROUND, t.number("speed", positive=True), -1.0, 0.0),
                         autocontinue=ac)
    return make_item(cid, FRAME_MISSION, autocontinue=ac)


def _toml_raw_item(t: _TomlItem, command: int) -> dict:
    """`command = <MAV_CMD number>` with frame, params (4), x, y, z as on the wire."""
    unknown = set(t.data) - RAW_KEYS - {"command"}
    if unknown:
        raise t.error(f"unknown key(s) {', '.join(sorted(unknown))} for a raw item; "
                      f"expected {', '.join(sorted(RAW_KEYS))}")
    params = t.data.get("params", [0.0] * 4)
    if not (isinstance(params, list) and len(params) == 4):
        raise t.error("params must be a list of 4 numbers (param1..param4)")
    p = [_number(v, t.source, t.line, f"items[{t.index}].params") for v in params]
    ints = []
    for key in ("frame", "x", "y"):
        value = t.data.get(key, FRAME_MISSION if key == "frame" else 0)
        if not isinstance(value, int) or isinstance(value, bool):
            raise t.error(f"{key} must be an integer (as in MISSION_ITEM_INT), got {value!r}")
        ints.append(value)
    return make_item(command, ints[0], p, ints[1], ints[2], t.number("z", 0.0), t.autocontinue())


def parse_toml(text: str, source: str = "<toml>") -> list[dict]:
    """Items of our TOML mission format: an optional [mission] table of defaults and one
    [[items]] table per item (docs/missions-cli.md)."""
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        m = re.search(r"line (\d+)", str(exc))
        raise MissionFileError(source, int(m.group(1)) if m else None, f"invalid TOML: {exc}") from None
    lines = [n for n, line in enumerate(text.splitlines(), start=1) if re.match(r"^\s*\[\[\s*items\s*\]\]", line)]
    mission = data.get("mission", {})
    if "items" not in data:
        hint = (" (this looks like a trajectory mission for `auv-autopilot --mission`)"
                if isinstance(mission, dict) and "kind" in mission else "")
        raise MissionFileError(source, None, f"no [[items]] tables{hint}")
    unknown = set(data) - {"mission", "items"}
    if unknown:
        raise MissionFileError(source, None, f"unknown top-level key(s) {', '.join(sorted(unknown))}; "
                               "expected [mission] and [[items]]")
    if not isinstance(mission, dict) or set(mission) - MISSION_KEYS:
        bad = sorted(set(mission) - MISSION_KEYS) if isinstance(mission, dict) else ["mission"]
        mline = next((n for n, line in enumerate(text.splitlines(), 1) if line.strip() == "[mission]"), None)
        raise MissionFileError(source, mline, f"unknown key(s) {', '.join(bad)} in [mission]; "
                               f"expected {', '.join(sorted(MISSION_KEYS))}")
    defaults = {k: mission[k] for k in ("depth", "acceptance_radius") if k in mission}
    items = []
    if "speed" in mission:
        head = _TomlItem({"speed": mission["speed"]}, source, None, 0, {})
        items.append(make_item(DO_CHANGE_SPEED, FRAME_MISSION,
                               (SPEED_TYPE_GROUND, head.number("speed", positive=True), -1.0, 0.0)))
    if not isinstance(data["items"], list) or not data["items"]:
        raise MissionFileError(source, None, "[[items]] must hold at least one item")
    for index, raw in enumerate(data["items"]):
        line = lines[index] if index < len(lines) else None
        t = _TomlItem(raw, source, line, index, defaults)
        if "command" not in raw:
            raise t.error("needs a command")
        item = _toml_item(t)
        items.append(_check_item(item, source, line, f"items[{index}]"))
    return renumber(items)


def _toml_value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return short_f32(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_toml_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _named_form(item: dict) -> dict | None:
    """The item as a named [[items]] table, or None when only the raw form is exact."""
    command = COMMAND_NAMES.get(item["command"])
    if command is None:
        return None
    out: dict[str, Any] = {"command": command}
    if item["command"] in POSITIONAL:
        if item["frame"] in GLOBAL_FRAMES:
            out["lat"], out["lon"] = item["x"] / LATLON_SCALE, item["y"] / LATLON_SCALE
            out["depth"] = -item["z"]
        elif item["frame"] == FRAME_LOCAL_NED:
            out["north"], out["east"] = item["x"] / LOCAL_SCALE, item["y"] / LOCAL_SCALE
            out["depth"] = item["z"]
        else:
            return None
    p1, p2, p3, p4 = (item[f"param{i}"] for i in range(1, 5))
    if command == "waypoint":
        out.update(hold=p1, acceptance_radius=p2, pass_radius=p3)
        if not math.isnan(p4):
            out["yaw_deg"] = p4
    elif command == "loiter_turns":
        out.update(turns=p1, radius=abs(p3), direction="cw" if p3 >= 0 else "ccw")
    elif command == "loiter_unlim":
        out.update(radius=abs(p3), direction="cw" if p3 >= 0 else "ccw")
        if not math.isnan(p4):
            out["yaw_deg"] = p4
    elif command == "change_speed":
        out["speed"] = p2
    if not item["autocontinue"]:
        out["autocontinue"] = False
    return out


def _raw_form(item: dict) -> dict:
    return {"command": item["command"], "frame": item["frame"],
            "params": [item[f"param{i}"] for i in range(1, 5)], "x": item["x"], "y": item["y"],
            "z": item["z"], **({} if item["autocontinue"] else {"autocontinue": False})}


def _exact_named_form(item: dict) -> dict | None:
    """The named form if it reads back to exactly this item, else None."""
    named = _named_form(item)
    if named is None:
        return None
    try:
        back = _toml_item(_TomlItem(named, "<check>", None, 0, {}))
        back = _check_item(back, "<check>", None, "")
    except MissionFileError:
        return None
    back["seq"] = item["seq"]
    return named if not item_differences([item], [back]) else None


def format_toml(items: list[dict], name: str = "mission") -> str:
    """Our TOML form of the items: named tables where they are exact, raw ones otherwise."""
    rows = ["# Mission for `auv mission upload` (docs/missions-cli.md).",
            "# Depths in metres (positive down); north/east in metres from the vehicle's origin.",
            "[mission]", f"name = {_toml_value(name)}"]
    for item in renumber(items):
        form = _exact_named_form(item)
        rows += ["", "[[items]]"]
        if form is None:
            rows.append(f"# MAV_CMD {item['command']}, exactly as on the wire")
            form = _raw_form(item)
        for key, value in form.items():
            if key in ("lat", "lon"):
                rows.append(f"{key} = {value!r}")
            elif key in ("north", "east"):
                rows.append(f"{key} = {value!r}")
            else:
                rows.append(f"{key} = {_toml_value(value)}")
    return "\n".join(rows) + "\n"


# ---------------------------------------------------------------------------------------------
# Files by suffix
# ---------------------------------------------------------------------------------------------

def file_kind(path: str | Path) -> str:
    kind = SUFFIXES.get(Path(path).suffix.lower())
    if kind is None:
        raise MissionFileError(str(path), None, f"unknown mission file type {Path(path).suffix or '(none)'!r}; "
                               "use .plan (QGroundControl), .waypoints (QGC WPL 110) or .toml")
    return kind


def read_mission(path: str | Path) -> list[dict]:
    """Items of a mission file, chosen by its suffix."""
    kind = file_kind(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(str(path), None, f"cannot read the mission file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MissionFileError(str(path), None, "not a text file (UTF-8)") from None
    parse = {"plan": parse_plan, "waypoints": parse_waypoints, "toml": parse_toml}[kind]
    return parse(text, str(path))


def format_mission(kind: str, items: list[dict], home=None, name: str = "mission") -> str:
    if kind == "plan":
        return format_plan(items, home)
    if kind == "waypoints":
        return format_waypoints(items)
    return format_toml(items, name)


def write_mission(path: str | Path, items: list[dict], home=None) -> None:
    """Write the items in the format of the path's suffix (OSError if it cannot be written)."""
    kind = file_kind(path)
    Path(path).write_text(format_mission(kind, items, home, Path(path).stem), encoding="utf-8")


# ---------------------------------------------------------------------------------------------
# Generators
# ---------------------------------------------------------------------------------------------

class Anchor:
    """Where a generated pattern sits: a local NED point, or a lat/lon (offsets are turned into
    degrees on a sphere of radius EARTH_RADIUS, good to centimetres over a few kilometres)."""

    def __init__(self, north: float = 0.0, east: float = 0.0, lat: float | None = None, lon: float | None = None):
        if (lat is None) != (lon is None):
            raise ValueError("give both --lat and --lon, or neither")
        if lat is not None and not (abs(lat) < 90 and abs(lon) <= 180):
            raise ValueError(f"latitude {lat} / longitude {lon} out of range")
        self.north, self.east, self.lat, self.lon = north, east, lat, lon

    def item(self, command: int, dn: float, de: float, depth: float, params) -> dict:
        if self.lat is None:
            return make_item(command, FRAME_LOCAL_NED, params, *local_xy(self.north + dn, self.east + de), depth)
        lat = self.lat + math.degrees(dn / EARTH_RADIUS)
        lon = self.lon + math.degrees(de / (EARTH_RADIUS * math.cos(math.radians(self.lat))))
        return make_item(command, FRAME_GLOBAL_RELATIVE_ALT_INT, params, *global_xy(lat, lon), -depth)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value}")
    return value


def speed_item(speed: float) -> dict:
    return make_item(DO_CHANGE_SPEED, FRAME_MISSION, (SPEED_TYPE_GROUND, _positive("--speed", speed), -1.0, 0.0))


def circle_items(radius: float, speed: float, anchor: Anchor, depth: float = 0.0, turns: float | None = None,
                 clockwise: bool = False) -> list[dict]:
    """A horizontal circle at constant speed: DO_CHANGE_SPEED, then NAV_LOITER_TURNS (N turns)
    or, without `turns`, NAV_LOITER_UNLIM (circle until told otherwise). Counter-clockwise by
    default, as the paper's circle."""
    r = _positive("--radius", radius) * (1.0 if clockwise else -1.0)
    if turns is None:
        loiter = anchor.item(NAV_LOITER_UNLIM, 0.0, 0.0, depth, (0.0, 0.0, r, math.nan))
    else:
        loiter = anchor.item(NAV_LOITER_TURNS, 0.0, 0.0, depth, (_positive("--turns", turns), 0.0, r, 0.0))
    return renumber([speed_item(speed), loiter])


def helix_items(radius: float, speed: float, turns: int, depth_per_turn: float, anchor: Anchor,
                depth: float = 0.0, clockwise: bool = False, entry: float | None = None) -> list[dict]:
    """A helix: DO_CHANGE_SPEED, an entry waypoint at the start depth `entry` m north of the
    centre (default 2R + 30 m, far enough to join the circle tangentially), then one
    NAV_LOITER_TURNS of `turns` turns whose depth is `turns · depth_per_turn` from the start:
    the vehicle spreads that depth change along the path, about `depth_per_turn` per turn."""
    if not (isinstance(turns, int) and turns >= 1):
        raise ValueError(f"--turns must be a whole number ≥ 1, got {turns}")
    if not math.isfinite(depth_per_turn) or depth_per_turn == 0:
        raise ValueError("--depth-change must be a non-zero number of metres per turn")
    r = _positive("--radius", radius) * (1.0 if clockwise else -1.0)
    entry = 2.0 * abs(r) + 30.0 if entry is None else _positive("--entry", entry)
    return renumber([speed_item(speed),
                     anchor.item(NAV_WAYPOINT, entry, 0.0, depth, (0.0, 0.0, 0.0, math.nan)),
                     anchor.item(NAV_LOITER_TURNS, 0.0, 0.0, depth + turns * depth_per_turn,
                                 (float(turns), 0.0, r, 0.0))])


def lawnmower_items(width: float, height: float, spacing: float, heading_deg: float, anchor: Anchor,
                    depth: float = 0.0, speed: float | None = None, acceptance_radius: float = 0.0) -> list[dict]:
    """A boustrophedon survey: legs of length `height` along `heading_deg`, stepping `spacing`
    to starboard across `width`, starting at the anchor; NAV_WAYPOINTs at the leg ends."""
    _positive("--width", width), _positive("--height", height), _positive("--spacing", spacing)
    if spacing > width:
        raise ValueError(f"--spacing {spacing:g} m is wider than --width {width:g} m")
    if not math.isfinite(heading_deg):
        raise ValueError("--heading must be a number of degrees")
    h = math.radians(heading_deg)
    along, across = (math.cos(h), math.sin(h)), (-math.sin(h), math.cos(h))
    legs = int(math.floor(width / spacing + 1e-9)) + 1
    items = [speed_item(speed)] if speed is not None else []
    for leg in range(legs):
        offset = leg * spacing
        ends = (0.0, height) if leg % 2 == 0 else (height, 0.0)
        for s in ends:
            dn = s * along[0] + offset * across[0]
            de = s * along[1] + offset * across[1]
            items.append(anchor.item(NAV_WAYPOINT, dn, de, depth, (0.0, acceptance_radius, 0.0, math.nan)))
    return renumber(items)
