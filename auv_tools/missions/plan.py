"""QGroundControl `.plan` files (JSON, plan version 1, mission version 2; docs/missions-cli.md).

Only SimpleItems: a ComplexItem (survey, corridor scan) becomes waypoints only when QGC uploads
it. The geofence and rally points are not part of a mission and are ignored. QGC writes NaN as
null, and so do we.
"""

from __future__ import annotations

import json
import json.decoder
import json.scanner
import math
import re
from bisect import bisect_right
from typing import Iterable

from autopilot.mission.items import Mission, MissionItem, mavlink2
from auv_tools.missions.common import (GLOBAL_FRAMES, MissionFileError, as_float, checked, file_frame,
                                       file_position, make_item, numbered, short_f32, wire_xy)

FIRMWARE_GENERIC = mavlink2.MAV_AUTOPILOT_GENERIC
VEHICLE_SUBMARINE = mavlink2.MAV_TYPE_SUBMARINE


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


def _number(value, source: str, line: int, what: str) -> float:
    if value is None:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise MissionFileError(source, line, f"{what} must be a number, got {value!r}")
    return as_float(value)


def _item(raw, index: int, source: str, parent_line: int) -> MissionItem:
    line = getattr(raw, "line", parent_line)
    what = f"mission item {index + 1}"
    if not isinstance(raw, dict):
        raise MissionFileError(source, parent_line, f"{what} is not a JSON object")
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
        x, y = wire_xy(command, frame, p[4], p[5])
    except ValueError as exc:
        raise MissionFileError(source, line, f"{what}: {exc}") from None
    item = make_item(command, frame, p[:4], x, y, p[6], autocontinue)
    if math.isnan(item.z) and not item.has_position:      # QGC's null for an unused altitude
        item = item.with_(z=0.0)
    return checked(item, source, line, what)


def loads(text: str, source: str = "<plan>") -> Mission:
    """The mission of a .plan file's text; MissionFileError names `source` and the line."""
    try:
        root = _LineDecoder(text).decode(text)
    except json.JSONDecodeError as exc:
        raise MissionFileError(source, exc.lineno, f"invalid JSON: {exc.msg} (column {exc.colno})") from None
    except (ValueError, RecursionError) as exc:      # an integer of more than 4300 digits, nesting too deep
        raise MissionFileError(source, None, f"JSON beyond what a plan can hold: {str(exc).split(';')[0]}") from None
    if not isinstance(root, dict) or root.get("fileType") != "Plan":
        raise MissionFileError(source, getattr(root, "line", 1),
                               'not a QGroundControl plan: "fileType" must be "Plan"')
    mission = root.get("mission")
    if not isinstance(mission, dict) or not isinstance(mission.get("items"), list):
        raise MissionFileError(source, getattr(mission, "line", root.line),
                               'the plan has no "mission" with an "items" list')
    if not mission["items"]:
        raise MissionFileError(source, mission.line, "the plan's mission has no items")
    return numbered(_item(raw, index, source, mission.line) for index, raw in enumerate(mission["items"]))


def _json_number(value: float) -> float | None:
    return None if math.isnan(value) else float(short_f32(value))


def dumps(items: Iterable[MissionItem], home: tuple[float, float, float] | None = None) -> str:
    """A .plan holding the items as SimpleItems. `home` (lat, lon, alt) is QGC's
    plannedHomePosition; without it, the first global position item."""
    mission = numbered(items)
    if home is None:
        first = next((i for i in mission if i.frame in GLOBAL_FRAMES and i.has_position), None)
        home = (*file_position(first), 0.0) if first else (0.0, 0.0, 0.0)
    speed = next((i.param2 for i in mission if i.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED), 1.0)
    out = []
    for item in mission:
        params = [item.param1, item.param2, item.param3, item.param4]
        out.append({"autoContinue": bool(item.autocontinue), "command": item.command,
                    "doJumpId": item.seq + 1, "frame": file_frame(item),
                    "params": [_json_number(v) for v in params] + [*file_position(item), _json_number(item.z)],
                    "type": "SimpleItem"})
    plan = {"fileType": "Plan", "groundStation": "auv", "version": 1,
            "geoFence": {"circles": [], "polygons": [], "version": 2},
            "rallyPoints": {"points": [], "version": 2},
            "mission": {"version": 2, "firmwareType": FIRMWARE_GENERIC, "vehicleType": VEHICLE_SUBMARINE,
                        "cruiseSpeed": _json_number(speed), "hoverSpeed": _json_number(speed),
                        "plannedHomePosition": list(home), "items": out}}
    return json.dumps(plan, indent=4, allow_nan=False) + "\n"
