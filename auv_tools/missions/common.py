"""What the mission file formats share: the error they raise, how a file's row becomes the
vehicle's `MissionItem`, the checks of what the vehicle contract can carry, and float32 text.

The contract (docs/missions-cli.md): position items are sent in MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
(x/y = degrees · 1e7, z = altitude = −depth) or MAV_FRAME_LOCAL_NED (x/y = metres · 1e4,
z = depth); QGroundControl and Mission Planner files say MAV_FRAME_GLOBAL_RELATIVE_ALT for the
first, which is read as the INT frame and written back as it was. Items without a position use
MAV_FRAME_MISSION.
"""

from __future__ import annotations

import math
from dataclasses import fields
from typing import Iterable, Sequence

import numpy as np

from autopilot.mission.items import (LATLON_SCALE, LOCAL_SCALE, POSITION_COMMANDS, Mission, MissionItem, command_name,
                                     f32, frame_name, mavlink2)

FILE_GLOBAL_FRAME = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT
WIRE_GLOBAL_FRAME = mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
GLOBAL_FRAMES = (FILE_GLOBAL_FRAME, WIRE_GLOBAL_FRAME)
LOCAL_FRAME = mavlink2.MAV_FRAME_LOCAL_NED
NO_POSITION_FRAME = mavlink2.MAV_FRAME_MISSION
INT32_MAX = 2**31 - 1
UINT16_MAX, UINT8_MAX = 2**16 - 1, 2**8 - 1


class MissionFileError(ValueError):
    """A mission file is unreadable or holds something the vehicle contract cannot carry."""

    def __init__(self, source: str, line: int | None, message: str):
        self.source, self.line, self.message = source, line, message
        super().__init__(f"{source}:{line}: {message}" if line else f"{source}: {message}")


def as_float(value: int | float) -> float:
    """A file's number as a float; an integer beyond the float range becomes ±inf, as a float
    literal beyond it does, for the checks that refuse inf to name."""
    try:
        return float(value)
    except OverflowError:
        return math.inf if value > 0 else -math.inf


def make_item(command: int, frame: int, params=(0.0, 0.0, 0.0, 0.0), x: int = 0, y: int = 0, z: float = 0.0,
              autocontinue: int | bool = 1) -> MissionItem:
    """An item with seq 0 (`numbered` sets it). A float beyond float32 becomes ±inf, quietly:
    `checked` then rejects it with the file position."""
    p1, p2, p3, p4 = (as_float(v) for v in params)
    with np.errstate(over="ignore"):
        return MissionItem(0, frame, command, autocontinue=int(bool(autocontinue)), param1=p1, param2=p2,
                           param3=p3, param4=p4, x=x, y=y, z=as_float(z))


def speed_item(speed: float, autocontinue: int | bool = 1) -> MissionItem:
    """DO_CHANGE_SPEED to `speed` m/s over ground (what the vehicle tracks); param3 −1 = no throttle change."""
    return make_item(mavlink2.MAV_CMD_DO_CHANGE_SPEED, NO_POSITION_FRAME,
                     (mavlink2.SPEED_TYPE_GROUNDSPEED, speed, -1.0, 0.0), autocontinue=autocontinue)


def numbered(items: Iterable[MissionItem]) -> Mission:
    """The items with seq = 0, 1, 2, … in order, as the mission protocol requires."""
    return Mission.of(item if item.seq == seq else item.with_(seq=seq) for seq, item in enumerate(items))


_COMPARED_FIELDS = tuple(f.name for f in fields(MissionItem) if f.name != "current")


def item_differences(expected: Sequence[MissionItem], got: Sequence[MissionItem]) -> list[str]:
    """Sentences naming every field where two missions differ, NaN equal to NaN (`current` is
    not compared: it is the vehicle's current item, not part of the plan). Empty when equal."""
    out = [f"{len(expected)} items expected, {len(got)} found"] if len(expected) != len(got) else []
    for a, b in zip(expected, got):
        for name in _COMPARED_FIELDS:
            va, vb = getattr(a, name), getattr(b, name)
            if va != vb and not (isinstance(va, float) and math.isnan(va) and math.isnan(vb)):
                out.append(f"item {a.seq}: {name} {va!r} expected, {vb!r} found")
    return out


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


def file_position(item: MissionItem) -> tuple[float, float]:
    """x, y as .plan and .waypoints files give them: degrees, metres (local) or as on the wire."""
    if item.frame in GLOBAL_FRAMES:
        return item.x / LATLON_SCALE, item.y / LATLON_SCALE
    if item.frame == LOCAL_FRAME:
        return item.x / LOCAL_SCALE, item.y / LOCAL_SCALE
    return float(item.x), float(item.y)


def file_frame(item: MissionItem) -> int:
    """The frame a .plan/.waypoints file gives: QGC's relative-altitude frame for the INT one of a
    position item (`checked` reads it back as the INT frame); any other item keeps its own."""
    return FILE_GLOBAL_FRAME if item.frame == WIRE_GLOBAL_FRAME and item.has_position else item.frame


def wire_xy(command: int, frame: int, p5: float, p6: float) -> tuple[int, int]:
    """A file's x, y (degrees, or metres in the local frame) → MISSION_ITEM_INT x, y;
    ValueError for a position that is not a finite number."""
    scaled = command in POSITION_COMMANDS or frame in GLOBAL_FRAMES or frame == LOCAL_FRAME
    if not scaled:                           # two plain parameters, NaN meaning "unused"
        p5, p6 = (0.0 if math.isnan(v) else v for v in (p5, p6))
    elif math.isnan(p5) or math.isnan(p6):
        raise ValueError("the position must be numbers, not NaN/null (\"here\" is not supported)")
    if math.isinf(p5) or math.isinf(p6):
        raise ValueError("the position must be finite")
    scale = LOCAL_SCALE if frame == LOCAL_FRAME else (LATLON_SCALE if scaled else 1.0)
    if math.isinf(p5 * scale) or math.isinf(p6 * scale):
        raise ValueError("the position is beyond any range (it overflows once scaled)")
    return round(p5 * scale), round(p6 * scale)


def checked(item: MissionItem, source: str, line: int | None, what: str) -> MissionItem:
    """The item if the vehicle contract can carry it (a global position item in the INT frame),
    else MissionFileError naming the file position and `what`."""
    def error(message: str) -> MissionFileError:
        return MissionFileError(source, line, f"{what}: {message}")

    if not (0 <= item.command <= UINT16_MAX and 0 <= item.frame <= UINT8_MAX):
        raise error(f"command {item.command} / frame {item.frame} do not fit MISSION_ITEM_INT "
                    f"(command 0..{UINT16_MAX}, frame 0..{UINT8_MAX})")
    if any(math.isinf(v) for v in (item.param1, item.param2, item.param3, item.param4, item.z)):
        raise error("parameters must be finite or NaN")
    in_int32 = abs(item.x) <= INT32_MAX and abs(item.y) <= INT32_MAX
    if not item.has_position:
        if not in_int32:
            raise error("x and y must fit MISSION_ITEM_INT's int32")
        return item
    if item.frame == mavlink2.MAV_FRAME_GLOBAL:
        raise error(f"frame {item.frame} ({frame_name(item.frame)}, altitude above mean sea level) is not "
                    f"supported; use {FILE_GLOBAL_FRAME} (relative altitude, = −depth) or {LOCAL_FRAME} (local NED)")
    if item.frame not in (*GLOBAL_FRAMES, LOCAL_FRAME):
        raise error(f"frame {item.frame} ({frame_name(item.frame)}) is not supported for "
                    f"{command_name(item.command)}; use {FILE_GLOBAL_FRAME}/{WIRE_GLOBAL_FRAME} "
                    f"(global, relative altitude) or {LOCAL_FRAME} (local NED)")
    if math.isnan(item.z):
        raise error("the depth/altitude must be a number, not NaN")
    if item.frame == LOCAL_FRAME:
        if not in_int32:
            raise error("local position beyond ±214 km")
        return item
    if not (abs(item.x) <= 90 * LATLON_SCALE and abs(item.y) <= 180 * LATLON_SCALE):
        raise error("latitude/longitude out of range")
    return item.with_(frame=WIRE_GLOBAL_FRAME)
