"""Standard missions from a few numbers, for `auv mission circle|helix|lawnmower`.

Each starts or centres on an `Anchor`: a local NED point, or a latitude/longitude from which
offsets in metres become degrees on WGS-84 (pymap3d, through the vehicle's own
`GeodeticOrigin`), so the vehicle, converting back, finds the metres it was given. Argument
errors are ValueErrors whose sentence names the command-line option.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from autopilot.mission.items import GeodeticOrigin, Mission, MissionItem, mavlink2, waypoint_item
from auv_tools.missions.common import numbered, speed_item


@dataclass(frozen=True)
class Anchor:
    """Where a generated pattern sits: a local NED point, or a lat/lon at the sea surface."""

    north: float = 0.0
    east: float = 0.0
    lat: float | None = None
    lon: float | None = None

    def __post_init__(self):
        if (self.lat is None) != (self.lon is None):
            raise ValueError("give both --lat and --lon, or neither")
        if self.lat is not None and not (abs(self.lat) < 90 and abs(self.lon) <= 180):
            raise ValueError(f"latitude {self.lat} / longitude {self.lon} out of range")

    def item(self, command: int, dn: float, de: float, depth: float, params) -> MissionItem:
        """A position item `dn` m north and `de` m east of the anchor, at `depth` m."""
        p1, p2, p3, p4 = params
        if self.lat is None:
            return waypoint_item(0, (self.north + dn, self.east + de, depth), None, command, p1, p2, p3, p4)
        return waypoint_item(0, (dn, de, depth), GeodeticOrigin(self.lat, self.lon), command, p1, p2, p3, p4)


def _positive(name: str, value: float) -> float:
    if not (math.isfinite(value) and value > 0):
        raise ValueError(f"{name} must be a positive number, got {value}")
    return value


def _speed(speed: float) -> MissionItem:
    return speed_item(_positive("--speed", speed))


def circle(radius: float, speed: float, anchor: Anchor, depth: float = 0.0, turns: float | None = None,
           clockwise: bool = False) -> Mission:
    """A horizontal circle at constant speed: DO_CHANGE_SPEED, then NAV_LOITER_TURNS (N turns)
    or, without `turns`, NAV_LOITER_UNLIM (circle until told otherwise). Counter-clockwise by
    default, as the paper's circle."""
    r = _positive("--radius", radius) * (1.0 if clockwise else -1.0)
    if turns is None:
        loiter = anchor.item(mavlink2.MAV_CMD_NAV_LOITER_UNLIM, 0.0, 0.0, depth, (0.0, 0.0, r, math.nan))
    else:
        loiter = anchor.item(mavlink2.MAV_CMD_NAV_LOITER_TURNS, 0.0, 0.0, depth,
                             (_positive("--turns", turns), 0.0, r, 0.0))
    return numbered([_speed(speed), loiter])


def helix(radius: float, speed: float, turns: int, depth_per_turn: float, anchor: Anchor,
          depth: float = 0.0, clockwise: bool = False, entry: float | None = None) -> Mission:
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
    return numbered([_speed(speed),
                     anchor.item(mavlink2.MAV_CMD_NAV_WAYPOINT, entry, 0.0, depth, (0.0, 0.0, 0.0, math.nan)),
                     anchor.item(mavlink2.MAV_CMD_NAV_LOITER_TURNS, 0.0, 0.0, depth + turns * depth_per_turn,
                                 (float(turns), 0.0, r, 0.0))])


def lawnmower(width: float, height: float, spacing: float, heading_deg: float, anchor: Anchor,
              depth: float = 0.0, speed: float | None = None, acceptance_radius: float = 0.0) -> Mission:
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
    items = [_speed(speed)] if speed is not None else []
    for leg in range(legs):
        offset = leg * spacing
        for s in ((0.0, height) if leg % 2 == 0 else (height, 0.0)):
            items.append(anchor.item(mavlink2.MAV_CMD_NAV_WAYPOINT, s * along[0] + offset * across[0],
                                     s * along[1] + offset * across[1], depth,
                                     (0.0, acceptance_radius, 0.0, math.nan)))
    return numbered(items)
