"""QGC WPL 110 `.waypoints` files: a header line, then one item per line with 12 tab- (or
space-) separated fields INDEX CURRENT FRAME COMMAND P1 P2 P3 P4 X/LAT Y/LON Z/ALT AUTOCONTINUE.

Every line is a mission item: our vehicle is MAV_AUTOPILOT_GENERIC, so there is no ArduPilot
home on line 0 (docs/missions-cli.md).
"""

from __future__ import annotations

from typing import Iterable

from autopilot.mission.items import Mission, MissionItem
from auv_tools.missions.common import (MissionFileError, checked, file_frame, file_position, make_item, numbered,
                                       short_f32, wire_xy)

HEADER = "QGC WPL 110"


def _item(line: str, number: int, expected_index: int, source: str) -> MissionItem:
    fields = line.split()
    if len(fields) != 12:
        raise MissionFileError(source, number, f"a waypoint line has 12 fields, this one has {len(fields)}")
    try:
        index, _current, frame, command = (int(f) for f in fields[:4])
        autocontinue = int(fields[11])
    except ValueError:
        raise MissionFileError(source, number,
                               "INDEX, CURRENT, FRAME, COMMAND and AUTOCONTINUE must be integers") from None
    try:
        p = [float(f) for f in fields[4:11]]
    except ValueError as exc:
        raise MissionFileError(source, number, f"parameters must be numbers ({exc})") from None
    if index != expected_index:
        raise MissionFileError(source, number, f"index {index} out of sequence; expected {expected_index}")
    try:
        x, y = wire_xy(command, frame, p[4], p[5])
    except ValueError as exc:
        raise MissionFileError(source, number, f"item {index}: {exc}") from None
    return checked(make_item(command, frame, p[:4], x, y, p[6], autocontinue), source, number, f"item {index}")


def loads(text: str, source: str = "<waypoints>") -> Mission:
    """The mission of a .waypoints file's text; `#` and blank lines are skipped."""
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        got = lines[0].strip() if lines else "an empty file"
        raise MissionFileError(source, 1, f"the first line must be {HEADER!r}, got {got!r}")
    items: list[MissionItem] = []
    for number, line in enumerate(lines[1:], start=2):
        if line.strip() and not line.lstrip().startswith("#"):
            items.append(_item(line, number, len(items), source))
    if not items:
        raise MissionFileError(source, 1, "the file holds no mission items")
    return numbered(items)


def dumps(items: Iterable[MissionItem]) -> str:
    """Tab-separated QGC WPL 110 text (CURRENT is 1 on the first line, by convention)."""
    rows = [HEADER]
    for item in numbered(items):
        p5, p6 = file_position(item)
        fields = [str(item.seq), "1" if item.seq == 0 else "0", str(file_frame(item)), str(item.command)]
        fields += [short_f32(v) for v in (item.param1, item.param2, item.param3, item.param4)]
        fields += [repr(p5), repr(p6), short_f32(item.z), str(item.autocontinue)]
        rows.append("\t".join(fields))
    return "\n".join(rows) + "\n"
