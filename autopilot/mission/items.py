"""Mission items as the vehicle stores them, and their MAVLink and NED forms.

A `MissionItem` mirrors MISSION_ITEM_INT field for field, with the float fields rounded to
float32 on construction, so an item survives upload → store → download bit for bit (a GCS
compares what it downloads with what it sent). NaN is a legal value for some params (e.g.
yaw "use the system default"), so equality compares the float32 bit patterns, not values.

Positions: in global frames x/y are degrees·1e7; in MAV_FRAME_LOCAL_NED x/y are metres·1e4
and z is metres down (mavlink.io, Mission Protocol, "Frames & Positional Information").
Altitude is −depth: in the relative-altitude frames z = −depth; in the absolute frames
z = origin altitude − depth.
"""

from __future__ import annotations

import hashlib
import math
import struct
from dataclasses import dataclass, field, fields
from typing import Any, Iterable

import numpy as np

from autopilot.mav import mavlink2

MISSION_TYPE_MISSION = mavlink2.MAV_MISSION_TYPE_MISSION

#: frames whose x/y are lat/lon in degE7 and z altitude relative to the origin (home) in m.
#: MAV_FRAME_GLOBAL_RELATIVE_ALT (3) is included because MAVProxy sends its items as
#: MISSION_ITEM_INT with x/y scaled by 1e7 but the frame left as 3 (as ArduPilot accepts).
RELATIVE_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT})
#: frames whose z is altitude above mean sea level.
ABSOLUTE_FRAMES = frozenset({mavlink2.MAV_FRAME_GLOBAL_INT, mavlink2.MAV_FRAME_GLOBAL})
GLOBAL_FRAMES = RELATIVE_FRAMES | ABSOLUTE_FRAMES
LOCAL_FRAMES = frozenset({mavlink2.MAV_FRAME_LOCAL_NED})
POSITION_FRAMES = GLOBAL_FRAMES | LOCAL_FRAMES

#: commands whose x, y, z are a position.
POSITION_COMMANDS = frozenset({mavlink2.MAV_CMD_NAV_WAYPOINT, mavlink2.MAV_CMD_NAV_LOITER_TURNS,
                               mavlink2.MAV_CMD_NAV_LOITER_UNLIM})
SUPPORTED_COMMANDS = POSITION_COMMANDS | {mavlink2.MAV_CMD_DO_CHANGE_SPEED,
                                          mavlink2.MAV_CMD_NAV_RETURN_TO_LAUNCH}

#: MISSION_ITEM_INT x/y: degrees · 1e7 in the global frames, metres · 1e4 in MAV_FRAME_LOCAL_NED.
LATLON_SCALE = 1e7
LOCAL_SCALE = 1e4

_FLOAT_FIELDS = ("param1", "param2", "param3", "param4", "z")


def f32(value: float) -> float:
    """The float32 a MAVLink float field carries for `value` (the tree's one rounding helper)."""
    return float(np.float32(value))


def command_name(command: int) -> str:
    entry = mavlink2.enums["MAV_CMD"].get(command)
    return entry.name if entry is not None else f"command {command}"


def frame_name(frame: int) -> str:
    entry = mavlink2.enums["MAV_FRAME"].get(frame)
    return entry.name if entry is not None else f"frame {frame}"


@dataclass(frozen=True, eq=False)
class MissionItem:
    """One MISSION_ITEM_INT, without the addressing fields (they belong to the transfer)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0
    y: int = 0
    z: float = 0.0
    mission_type: int = MISSION_TYPE_MISSION

    def __post_init__(self):
        for name in _FLOAT_FIELDS:
            object.__setattr__(self, name, f32(getattr(self, name)))
        for name in ("seq", "frame", "command", "current", "autocontinue", "x", "y", "mission_type"):
            object.__setattr__(self, name, int(getattr(self, name)))

    # -- identity --------------------------------------------------------------------------
    def key(self) -> bytes:
        """The item's wire content (float32 bits), for equality, hashing and the mission id."""
        return struct.pack("<HBHBB4fiifB", self.seq, self.frame, self.command, self.current,
                           self.autocontinue, self.param1, self.param2, self.param3, self.param4,
                           self.x, self.y, self.z, self.mission_type)

    def __eq__(self, other: object) -> bool:
        return isinstance(other, MissionItem) and self.key() == other.key()

    def __hash__(self) -> int:
        return hash(self.key())

    def with_(self, **changes) -> "MissionItem":
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values.update(changes)
        return MissionItem(**values)

    @property
    def has_position(self) -> bool:
        return self.command in POSITION_COMMANDS

    # -- MAVLink ---------------------------------------------------------------------------
    def to_message(self, target_system: int, target_component: int) -> mavlink2.MAVLink_mission_item_int_message:
        return mavlink2.MAVLink_mission_item_int_message(
            target_system, target_component, self.seq, self.frame, self.command, self.current,
            self.autocontinue, self.param1, self.param2, self.param3, self.param4,
            self.x, self.y, self.z, self.mission_type)

    @classmethod
    def from_message(cls, msg) -> "MissionItem":
        """From MISSION_ITEM_INT, or the legacy MISSION_ITEM (float x/y scaled like the INT form)."""
        mission_type = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if msg.get_type() == "MISSION_ITEM":
            x, y = _scale_legacy(msg.frame, msg.command, msg.x, msg.y)
        else:
            x, y = msg.x, msg.y
        return cls(seq=msg.seq, frame=msg.frame, command=msg.command, current=msg.current,
                   autocontinue=msg.autocontinue, param1=msg.param1, param2=msg.param2,
                   param3=msg.param3, param4=msg.param4, x=x, y=y, z=msg.z, mission_type=mission_type)

    # -- JSON (store.py) -------------------------------------------------------------------
    def to_json(self) -> dict[str, Any]:
        """Plain dict; NaN floats become null (JSON has no NaN)."""
        out: dict[str, Any] = {}
        for f in fields(self):
            v = getattr(self, f.name)
            out[f.name] = None if isinstance(v, float) and math.isnan(v) else v
        return out

    @classmethod
    def from_json(cls, data: dict[str, Any]) -> "MissionItem":
        names = {f.name for f in fields(cls)}
        unknown = set(data) - names
        if unknown:
            raise ValueError(f"unknown mission item field(s) {sorted(unknown)}")
        missing = {"seq", "frame", "command"} - set(data)
        if missing:
            raise ValueError(f"mission item lacks field(s) {sorted(missing)}")
        values = {k: (math.nan if v is None and k in _FLOAT_FIELDS else v) for k, v in data.items()}
        for k, v in values.items():
            if not isinstance(v, (int, float)) or isinstance(v, bool):
                raise ValueError(f"mission item field {k} must be a number, got {v!r}")
        return cls(**values)


def _scale_legacy(frame: int, command: int, x: float, y: float) -> tuple[int, int]:
    """MISSION_ITEM carries x/y as floats: degrees (global) or metres (local)."""
    if frame in GLOBAL_FRAMES:
        scale = LATLON_SCALE
    elif frame in LOCAL_FRAMES:
        scale = LOCAL_SCALE
    else:
        scale = 1.0
    def conv(v: float) -> int:
        if not math.isfinite(v):
            return 2 ** 31 - 1   # out of range on purpose: validation rejects it as PARAM5/6
        return int(max(-2 ** 31, min(2 ** 31 - 1, round(v * scale))))
    return conv(x), conv(y)


@dataclass(frozen=True)
class Mission:
    """An ordered tuple of items (seq = index) and the id a GCS can compare."""

    items: tuple[MissionItem, ...] = field(default_factory=tuple)

    def __len__(self) -> int:
        return len(self.items)

    def __iter__(self):
        return iter(self.items)

    def __getitem__(self, i: int) -> MissionItem:
        return self.items[i]

    @classmethod
    def of(cls, items: Iterable[MissionItem]) -> "Mission":
        return cls(tuple(items))

    @property
    def content_hash(self) -> str:
        """sha256 of the items' wire content: equal missions have equal hashes."""
        h = hashlib.sha256()
        for item in self.items:
            h.update(item.key())
        return h.hexdigest()

    @property
    def opaque_id(self) -> int:
        """A 32-bit id for MISSION_CURRENT.mission_id / MISSION_ACK.opaque_id (0 = no mission)."""
        return 0 if not self.items else (int(self.content_hash[:8], 16) or 1)


@dataclass(frozen=True)
class GeodeticOrigin:
    """Geodetic origin of the local NED frame (WGS-84), at the sea surface of the operating area."""

    lat_deg: float
    lon_deg: float
    alt_m: float = 0.0

    def to_ned(self, lat_deg: float, lon_deg: float, depth: float) -> np.ndarray:
        """NED of a point; depth is taken as given (no Earth-curvature term on z: the depth
        envelope and the depth sensor both measure from the local surface)."""
        import pymap3d
        n, e, _ = pymap3d.geodetic2ned(lat_deg, lon_deg, self.alt_m, self.lat_deg, self.lon_deg, self.alt_m)
        return np.array([float(n), float(e), float(depth)])

    def to_geodetic(self, ned) -> tuple[float, float, float]:
        """(lat_deg, lon_deg, depth) of an NED point (inverse of to_ned)."""
        import pymap3d
        lat, lon, _ = pymap3d.ned2geodetic(float(ned[0]), float(ned[1]), 0.0,
                                           self.lat_deg, self.lon_deg, self.alt_m)
        return float(lat), float(lon), float(ned[2])


def item_position_ned(item: MissionItem, origin: GeodeticOrigin) -> np.ndarray:
    """The item's position in the local NED frame (m); ValueError for a non-position frame."""
    if item.frame in LOCAL_FRAMES:
        return np.array([item.x * 1e-4, item.y * 1e-4, float(item.z)])
    if item.frame in RELATIVE_FRAMES:
        depth = -float(item.z)
    elif item.frame in ABSOLUTE_FRAMES:
        depth = origin.alt_m - float(item.z)
    else:
        raise ValueError(f"item {item.seq}: {frame_name(item.frame)} carries no position")
    return origin.to_ned(item.x * 1e-7, item.y * 1e-7, depth)


def waypoint_item(seq: int, ned, origin: GeodeticOrigin | None = None, command: int = mavlink2.MAV_CMD_NAV_WAYPOINT,
                  param1: float = 0.0, param2: float = 0.0, param3: float = 0.0, param4: float = math.nan,
                  ) -> MissionItem:
    """A position item at an NED point: global relative-altitude frame when an origin is
    given (what QGC and MAVProxy show on a map), otherwise MAV_FRAME_LOCAL_NED."""
    if origin is None:
        return MissionItem(seq, mavlink2.MAV_FRAME_LOCAL_NED, command, param1=param1, param2=param2,
                           param3=param3, param4=param4, x=round(ned[0] * LOCAL_SCALE),
                           y=round(ned[1] * LOCAL_SCALE), z=float(ned[2]))
    lat, lon, depth = origin.to_geodetic(ned)
    return MissionItem(seq, mavlink2.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, param1=param1,
                       param2=param2, param3=param3, param4=param4, x=round(lat * LATLON_SCALE),
                       y=round(lon * LATLON_SCALE), z=-depth)
