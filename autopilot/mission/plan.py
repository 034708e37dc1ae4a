"""A validated mission turned into one smooth reference that starts at the vehicle (the plan),
with where and when each item is accomplished on it (for MissionProgress).

Geometry and the leg solver are autopilot.guidance.planner's: the path passes *through* each
waypoint, joins loiter circles tangentially, and changes depth within the climb angle.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import numpy as np

from autopilot.guidance.envelope import Envelope
from autopilot.guidance.path import PathReference
from autopilot.guidance.planner import PathBuilder, PlanError, clamp_speed
from autopilot.mission.items import GeodeticOrigin, Mission, item_position_ned, mavlink2
from autopilot.mission.validation import loiter_radius

M = mavlink2


@dataclass(frozen=True)
class PlanItem:
    """Where and when (on the reference) an item is accomplished, for MissionProgress."""

    seq: int
    command: int
    point: np.ndarray | None     # NED where it counts as reached (None: DO items, reached with the previous)
    s: float                     # path arc length of that point, m
    t: float                     # plan time the reference passes it, s
    acceptance_radius: float


@dataclass(frozen=True)
class MissionPlan:
    reference: PathReference
    items: tuple[PlanItem, ...]  # the items the plan flies through, in order
    start_seq: int
    end_action: str


def build_mission_plan(mission: Mission, envelope: Envelope, position, heading: float,
                       origin: GeodeticOrigin | None = None, home=None, t0: float = 0.0,
                       start_seq: int = 0, speed: float | None = None,
                       end_action: str | None = None,
                       progress: Callable[[float], None] | None = None) -> MissionPlan:
    """The reference that flies `mission` (already validated) from `start_seq`, starting at the
    vehicle's NED `position` and `heading` (rad from north) at vehicle time t0. `home` (NED) is
    where RTL goes (default: the origin at the surface). `speed`: the operator's speed, flown
    until a DO_CHANGE_SPEED item (default: the speed the items before `start_seq` set, else cruise).
    `progress(fraction)`: told after each item, the fraction of the items planned (for COMMAND_ACK)."""
    env = envelope
    end_action = end_action or env.end_action
    home = np.zeros(3) if home is None else np.asarray(home, dtype=float)
    if not 0 <= start_seq <= max(len(mission) - 1, 0):
        raise PlanError(f"start item {start_seq} is not in the mission of {len(mission)} items")
    u = env.cruise_speed
    for item in mission.items[:start_seq]:
        if item.command == M.MAV_CMD_DO_CHANGE_SPEED and item.param2 != -1.0:
            u = env.cruise_speed if item.param2 == -2.0 else item.param2
    # An operator's speed (DO_CHANGE_SPEED) holds until the mission's next DO_CHANGE_SPEED item.
    b = PathBuilder(position, heading, env, clamp_speed(speed if speed is not None else u, env))
    marks: list[tuple[int, int, str, float, float]] = []   # (seq, command, kind, s, acceptance)
    open_ended = False
    todo = mission.items[start_seq:]
    try:
        for k, item in enumerate(todo):
            if progress is not None:
                progress(k / len(todo))
            c = item.command
            if c == M.MAV_CMD_DO_CHANGE_SPEED:
                if item.param2 != -1.0:
                    b.speed_from(b.s, clamp_speed(env.cruise_speed if item.param2 == -2.0 else item.param2, env))
                marks.append((item.seq, c, "do", b.s, 0.0))
                continue
            if c == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                b.to_point(home, come_around=True)
                b.depth_to(home[2], b.s)
                marks.append((item.seq, c, "point", b.s, env.acceptance_radius_m))
                b.circle_here(env.min_turn_radius_m, 1.0)
                open_ended = True
                break
            p = item_position_ned(item, origin)
            if c == M.MAV_CMD_NAV_WAYPOINT:
                b.to_point(p, come_around=True)
                b.depth_to(p[2], b.s)
                marks.append((item.seq, c, "point", b.s, item.param2 or env.acceptance_radius_m))
                continue
            radius = loiter_radius(item, env)
            sgn = -1.0 if item.param3 < 0 else 1.0
            b.to_circle(p, radius, sgn)
            turns = item.param1 if c == M.MAV_CMD_NAV_LOITER_TURNS else 1.0
            arc = 2.0 * math.pi * radius * turns
            b.depth_to(p[2], b.s + arc)
            if c == M.MAV_CMD_NAV_LOITER_TURNS:
                b.path.add(arc)
                marks.append((item.seq, c, "point", b.s, env.acceptance_radius_m))
            else:
                marks.append((item.seq, c, "point", b.s + arc, env.acceptance_radius_m))
                open_ended = True
                break
        if not open_ended:
            if end_action == "rtl":
                b.to_point(home, come_around=True)
                b.depth_to(home[2], b.s)
            elif end_action == "surface":
                b.depth_to(0.0, b.s)
    except PlanError as exc:
        raise PlanError(f"item {item.seq}: {exc}") from None
    b.forever()
    ref = b.reference(t0)
    items = []
    for seq, c, kind, s, acc in marks:
        point = ref.position_at_s(s) if kind == "point" else None
        items.append(PlanItem(seq, c, point, s, ref.speed.time_at(s), float(acc)))
    return MissionPlan(ref, tuple(items), start_seq, end_action)
