"""Mission files of the `auv mission` commands, read into and written from the vehicle's own
`autopilot.mission.items.Mission`, so a mission uploaded from any format and downloaded back
compares equal item by item.

One module per format, each with `loads(text, source)` and `dumps(items, ...)`: `plan`
(QGroundControl), `waypoints` (QGC WPL 110), `toml` (ours, docs/missions-cli.md); `generators`
builds the circle, helix and lawnmower; `common` holds what they share. Pure: no sockets, no
clocks. Errors are `MissionFileError` with ``file:line: sentence``.
"""

from __future__ import annotations

from pathlib import Path
from typing import Iterable

from autopilot.mission.items import LATLON_SCALE, LOCAL_SCALE, Mission, MissionItem, command_name, mavlink2
from auv_tools.missions import plan, toml, waypoints
from auv_tools.missions.common import GLOBAL_FRAMES, LOCAL_FRAME, MissionFileError, item_differences, short_f32

__all__ = ["MissionFileError", "describe", "file_kind", "format_mission", "item_differences", "read_mission",
           "write_mission"]

SUFFIXES = {".plan": "plan", ".waypoints": "waypoints", ".txt": "waypoints", ".toml": "toml"}
_LOADS = {"plan": plan.loads, "waypoints": waypoints.loads, "toml": toml.loads}


def file_kind(path: str | Path) -> str:
    """"plan", "waypoints" or "toml", from the path's suffix (MissionFileError for another)."""
    kind = SUFFIXES.get(Path(path).suffix.lower())
    if kind is None:
        raise MissionFileError(str(path), None, f"unknown mission file type {Path(path).suffix or '(none)'!r}; "
                               "use .plan (QGroundControl), .waypoints (QGC WPL 110) or .toml")
    return kind


def read_mission(path: str | Path) -> Mission:
    """The mission in a file, in the format of its suffix."""
    kind = file_kind(path)
    try:
        text = Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise MissionFileError(str(path), None, f"cannot read the mission file ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise MissionFileError(str(path), None, "not a text file (UTF-8)") from None
    return _LOADS[kind](text, str(path))


def format_mission(kind: str, items: Iterable[MissionItem], home=None, name: str = "mission") -> str:
    """The items as the text of a `kind` file; `home` (lat, lon, alt) is used by .plan only,
    `name` by .toml only."""
    if kind == "plan":
        return plan.dumps(items, home)
    if kind == "waypoints":
        return waypoints.dumps(items)
    return toml.dumps(items, name)


def write_mission(path: str | Path, items: Iterable[MissionItem], home=None) -> None:
    """Write the items in the format of the path's suffix (OSError if it cannot be written)."""
    kind = file_kind(path)
    Path(path).write_text(format_mission(kind, items, home, Path(path).stem), encoding="utf-8")


def describe(item: MissionItem) -> str:
    """One line for an item, for listings and progress messages."""
    name = toml.COMMAND_NAMES.get(item.command) or command_name(item.command)
    where = ""
    if item.has_position and item.frame in GLOBAL_FRAMES:
        where = (f" at {item.x / LATLON_SCALE:.7f}, {item.y / LATLON_SCALE:.7f}, "
                 f"depth {short_f32(-item.z)} m")
    elif item.has_position and item.frame == LOCAL_FRAME:
        where = (f" at N {item.x / LOCAL_SCALE:g} m, E {item.y / LOCAL_SCALE:g} m, "
                 f"depth {short_f32(item.z)} m")
    extra = ""
    if item.command == mavlink2.MAV_CMD_DO_CHANGE_SPEED:
        extra = f" {short_f32(item.param2)} m/s"
    elif item.command in (mavlink2.MAV_CMD_NAV_LOITER_TURNS, mavlink2.MAV_CMD_NAV_LOITER_UNLIM):
        turns = f"{short_f32(item.param1)} turns, " if item.command == mavlink2.MAV_CMD_NAV_LOITER_TURNS else ""
        extra = f" ({turns}radius {short_f32(abs(item.param3))} m {'cw' if item.param3 >= 0 else 'ccw'})"
    return f"{item.seq}: {name}{extra}{where}"
