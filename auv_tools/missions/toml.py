"""Our TOML mission files (docs/missions-cli.md): an optional [mission] table of defaults and one
[[items]] table per item, named (`command = "waypoint"`, north/east or lat/lon, depth) or raw
(`command = <MAV_CMD number>` with frame, params, x, y, z as on the wire).

Unknown keys are errors naming the item's line, so a misspelt key never passes silently. The
writer uses the named form wherever it reads back to exactly the same item.
"""

from __future__ import annotations

import json
import math
import re
import tomllib
from typing import Any, Iterable

from autopilot.mission.items import LATLON_SCALE, LOCAL_SCALE, Mission, MissionItem, command_name, mavlink2
from auv_tools.missions.common import (GLOBAL_FRAMES, INT32_MAX, LOCAL_FRAME, NO_POSITION_FRAME, WIRE_GLOBAL_FRAME,
                                       MissionFileError, as_float, checked, item_differences, make_item, numbered,
                                       short_f32, speed_item)

#: the named commands, in the order error messages list them.
COMMANDS = {"waypoint": mavlink2.MAV_CMD_NAV_WAYPOINT, "loiter_turns": mavlink2.MAV_CMD_NAV_LOITER_TURNS,
            "loiter_unlim": mavlink2.MAV_CMD_NAV_LOITER_UNLIM, "change_speed": mavlink2.MAV_CMD_DO_CHANGE_SPEED,
            "return_to_launch": mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH}
COMMAND_NAMES = {number: name for name, number in COMMANDS.items()}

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


class _Table:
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
        value = as_float(value)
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
            return WIRE_GLOBAL_FRAME, round(lat * LATLON_SCALE), round(lon * LATLON_SCALE), -depth
        north, east = self.number("north"), self.number("east")
        if math.isnan(north) or math.isnan(east):
            raise self.error(f"north {north} / east {east} must be numbers, not NaN")
        if max(abs(north), abs(east)) * LOCAL_SCALE > INT32_MAX:
            raise self.error("local position beyond ±214 km")
        return LOCAL_FRAME, round(north * LOCAL_SCALE), round(east * LOCAL_SCALE), depth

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


def _item(t: _Table) -> MissionItem:
    command = t.data.get("command")
    if isinstance(command, int) and not isinstance(command, bool):
        return _raw_item(t, command)
    if not isinstance(command, str) or command not in ITEM_KEYS:       # a list or table is not a name either
        raise t.error(f"command must be one of {', '.join(ITEM_KEYS)} (or a MAV_CMD number), got {command!r}")
    unknown = set(t.data) - ITEM_KEYS[command] - {"command"}
    if unknown:
        raise t.error(f"unknown key(s) {', '.join(sorted(unknown))} for {command}; "
                      f"expected {', '.join(sorted(ITEM_KEYS[command]))}")
    number, ac = COMMANDS[command], t.autocontinue()
    if command == "change_speed":
        return speed_item(t.number("speed", positive=True), ac)
    if command == "return_to_launch":
        return make_item(number, NO_POSITION_FRAME, autocontinue=ac)
    frame, x, y, z = t.position()
    if command == "waypoint":
        params = (t.number("hold", 0.0, nonneg=True), t.number("acceptance_radius", 0.0, nonneg=True),
                  t.number("pass_radius", 0.0), t.number("yaw_deg", math.nan))
    elif command == "loiter_turns":
        params = (t.number("turns", positive=True), 0.0,
                  t.direction_sign() * t.number("radius", positive=True), 0.0)
    else:
        params = (0.0, 0.0, t.direction_sign() * t.number("radius", positive=True), t.number("yaw_deg", math.nan))
    return make_item(number, frame, params, x, y, z, ac)


def _raw_item(t: _Table, command: int) -> MissionItem:
    unknown = set(t.data) - RAW_KEYS - {"command"}
    if unknown:
        raise t.error(f"unknown key(s) {', '.join(sorted(unknown))} for a raw item; "
                      f"expected {', '.join(sorted(RAW_KEYS))}")
    params = t.data.get("params", [0.0] * 4)
    if not (isinstance(params, list) and len(params) == 4):
        raise t.error("params must be a list of 4 numbers (param1..param4)")
    for value in params:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise t.error(f"params must be numbers, got {value!r}")
    ints = []
    for key in ("frame", "x", "y"):
        value = t.data.get(key, NO_POSITION_FRAME if key == "frame" else 0)
        if not isinstance(value, int) or isinstance(value, bool):
            raise t.error(f"{key} must be an integer (as in MISSION_ITEM_INT), got {value!r}")
        ints.append(value)
    frame, x, y = ints
    return make_item(command, frame, params, x, y, t.number("z", 0.0), t.autocontinue())


def loads(text: str, source: str = "<toml>") -> Mission:
    """The mission of our TOML format's text; MissionFileError names `source` and the line."""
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
    if "speed" in mission:                    # a DO_CHANGE_SPEED first
        speed = _Table({"speed": mission["speed"]}, source, None, 0, {}).number("speed", positive=True)
        items.append(speed_item(speed))
    if not isinstance(data["items"], list) or not data["items"]:
        raise MissionFileError(source, None, "[[items]] must hold at least one item")
    for index, raw in enumerate(data["items"]):
        line = lines[index] if index < len(lines) else None
        t = _Table(raw, source, line, index, defaults)
        if not isinstance(raw, dict):
            raise t.error(f"must be a table (an [[items]] entry), got {raw!r}")
        if "command" not in raw:
            raise t.error("needs a command")
        items.append(checked(_item(t), source, line, f"items[{index}]"))
    return numbered(items)


def _value(value) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return str(value)
    if isinstance(value, float):
        return short_f32(value)
    if isinstance(value, str):
        return json.dumps(value, ensure_ascii=False)
    if isinstance(value, list):
        return "[" + ", ".join(_value(v) for v in value) + "]"
    raise TypeError(f"no TOML form for {value!r}")


def _named_form(item: MissionItem) -> dict[str, Any] | None:
    """The item as a named [[items]] table, or None when it has no named form."""
    command = COMMAND_NAMES.get(item.command)
    if command is None:
        return None
    out: dict[str, Any] = {"command": command}
    if item.has_position:
        if item.frame in GLOBAL_FRAMES:
            out.update(lat=item.x / LATLON_SCALE, lon=item.y / LATLON_SCALE, depth=-item.z)
        elif item.frame == LOCAL_FRAME:
            out.update(north=item.x / LOCAL_SCALE, east=item.y / LOCAL_SCALE, depth=item.z)
        else:
            return None
    p1, p2, p3, p4 = item.param1, item.param2, item.param3, item.param4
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
    if not item.autocontinue:
        out["autocontinue"] = False
    return out


def _exact_named_form(item: MissionItem) -> dict[str, Any] | None:
    """The named form if it reads back to exactly this item (`current` aside), else None."""
    named = _named_form(item)
    if named is None:
        return None
    try:
        back = checked(_item(_Table(named, "<check>", None, 0, {})), "<check>", None, "")
    except MissionFileError:
        return None
    return named if not item_differences([item], [back.with_(seq=item.seq)]) else None


def _raw_form(item: MissionItem) -> dict[str, Any]:
    return {"command": item.command, "frame": item.frame,
            "params": [item.param1, item.param2, item.param3, item.param4], "x": item.x, "y": item.y,
            "z": item.z, **({} if item.autocontinue else {"autocontinue": False})}


def dumps(items: Iterable[MissionItem], name: str = "mission") -> str:
    """Our TOML form of the items: named tables where they are exact, raw ones otherwise."""
    rows = ["# Mission for `auv mission upload` (docs/missions-cli.md).",
            "# Depths in metres (positive down); north/east in metres from the vehicle's origin.",
            "[mission]", f"name = {_value(name)}"]
    for item in numbered(items):
        form = _exact_named_form(item)
        rows += ["", "[[items]]"]
        if form is None:
            rows.append(f"# {command_name(item.command)} ({item.command}), exactly as on the wire")
            form = _raw_form(item)
        for key, value in form.items():
            text = repr(value) if key in ("lat", "lon", "north", "east") else _value(value)
            rows.append(f"{key} = {text}")
    return "\n".join(rows) + "\n"
