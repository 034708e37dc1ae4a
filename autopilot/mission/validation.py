"""Mission validation: an uploaded mission is accepted only if the vehicle can fly it.

`validate` returns `Ok(mission)` or the first `Rejection(result, seq, message)`, where
`result` is the MAV_MISSION_RESULT for the MISSION_ACK and `message` names the item and the
problem (sent as STATUSTEXT). The geometric rules are sufficient conditions for the planner
(autopilot.guidance) to join every pair of items whatever the vehicle's heading.

With the envelope's `fence` (the vehicle's depth limit and range fence around home, the
supervisor's), no item may lie deeper than FS_DEPTH_MAX or, with its loiter circle, farther
than FS_RANGE_MAX from home: refused before flight, at upload and again when AUTO starts
(`fence_problem`, `mission_fence_problem`), since home and the limits may change in between.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Sequence

import numpy as np

from autopilot.config.schema import PARAM
from autopilot.guidance.envelope import Envelope, Fence
from autopilot.mission.items import (GLOBAL_FRAMES, POSITION_FRAMES, SUPPORTED_COMMANDS,
                                     GeodeticOrigin, Mission, MissionItem, command_name, frame_name,
                                     item_position_ned, mavlink2)

R = mavlink2
class Ok(NamedTuple):
    mission: Mission


class Rejection(NamedTuple):
    result: int          # MAV_MISSION_RESULT
    seq: int             # offending item (-1: the mission as a whole)
    message: str

    @property
    def result_name(self) -> str:
        return mavlink2.enums["MAV_MISSION_RESULT"][self.result].name


class _Reject(Exception):
    def __init__(self, result: int, seq: int, message: str):
        self.rejection = Rejection(result, seq, f"item {seq}: {message}" if seq >= 0 else message)


def _finite(item: MissionItem, name: str, code: int, what: str) -> float:
    v = getattr(item, name)
    if not math.isfinite(v):
        raise _Reject(code, item.seq, f"{what} ({name}) is {v}, must be finite")
    return v


def _radius(item: MissionItem, env: Envelope) -> float:
    r = _finite(item, "param3", R.MAV_MISSION_INVALID_PARAM3, "loiter radius")
    if r != 0.0 and abs(r) < env.min_turn_radius_m:
        raise _Reject(R.MAV_MISSION_INVALID_PARAM3, item.seq,
                      f"loiter radius {abs(r):g} m is below the minimum turn radius {env.min_turn_radius_m:g} m")
    return abs(r) if r != 0.0 else env.min_turn_radius_m


def loiter_radius(item: MissionItem, env: Envelope) -> float:
    """|param3| of a loiter item, or the envelope's default (min turn radius) when 0."""
    return abs(item.param3) if item.param3 != 0.0 else env.min_turn_radius_m


def _check_item(item: MissionItem, env: Envelope, origin: GeodeticOrigin | None):
    """Per-item checks; returns the item's NED position (or None)."""
    if item.mission_type != mavlink2.MAV_MISSION_TYPE_MISSION:
        raise _Reject(R.MAV_MISSION_UNSUPPORTED, item.seq, f"mission type {item.mission_type} is not supported")
    if item.command not in SUPPORTED_COMMANDS:
        names = ", ".join(sorted(command_name(c).removeprefix("MAV_CMD_") for c in SUPPORTED_COMMANDS))
        raise _Reject(R.MAV_MISSION_UNSUPPORTED, item.seq,
                      f"{command_name(item.command)} is not supported (supported: {names})")
    c = item.command
    if c == R.MAV_CMD_DO_CHANGE_SPEED:
        for name in ("param1", "param2", "param3"):
            _finite(item, name, getattr(R, f"MAV_MISSION_INVALID_{name.upper()}"), "speed change value")
        s = item.param2
        if s not in (-1.0, -2.0) and not env.min_speed <= s <= env.max_speed + 1e-6:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM2, item.seq,
                          f"speed {s:g} m/s is outside [{env.min_speed:g}, {env.max_speed:.3g}] m/s "
                          f"(min speed; the largest admissible |v_r|: climbs are flown slower)")
        return None
    if c == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return None
    # position commands
    if item.frame not in POSITION_FRAMES:
        raise _Reject(R.MAV_MISSION_UNSUPPORTED_FRAME, item.seq,
                      f"{frame_name(item.frame)} is not supported for {command_name(c)} "
                      f"(use MAV_FRAME_GLOBAL_RELATIVE_ALT_INT or MAV_FRAME_LOCAL_NED)")
    if item.frame in GLOBAL_FRAMES:
        if origin is None:
            raise _Reject(R.MAV_MISSION_UNSUPPORTED_FRAME, item.seq,
                          "global frame but no geodetic origin is configured")
        if not -900_000_000 <= item.x <= 900_000_000:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM5_X, item.seq, f"latitude {item.x * 1e-7:g}° is invalid")
        if not -1_800_000_000 <= item.y <= 1_800_000_000:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM6_Y, item.seq, f"longitude {item.y * 1e-7:g}° is invalid")
    _finite(item, "z", R.MAV_MISSION_INVALID_PARAM7, "altitude/depth")
    if c == R.MAV_CMD_NAV_WAYPOINT:
        hold = _finite(item, "param1", R.MAV_MISSION_INVALID_PARAM1, "hold time")
        if hold != 0.0:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM1, item.seq,
                          f"hold time {hold:g} s: a torpedo cannot hold position (use NAV_LOITER_TURNS)")
        acc = _finite(item, "param2", R.MAV_MISSION_INVALID_PARAM2, "acceptance radius")
        if acc < 0:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM2, item.seq, f"acceptance radius {acc:g} m is negative")
        if not math.isfinite(item.param3) or item.param3 != 0.0:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM3, item.seq,
                          f"pass radius {item.param3:g} m: only 0 (pass through) is supported")
    elif c == R.MAV_CMD_NAV_LOITER_TURNS:
        turns = _finite(item, "param1", R.MAV_MISSION_INVALID_PARAM1, "number of turns")
        if not turns > 0:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM1, item.seq, f"number of turns {turns:g} must be > 0")
        _radius(item, env)
    elif c == R.MAV_CMD_NAV_LOITER_UNLIM:
        _radius(item, env)
    p = item_position_ned(item, origin)
    depth = p[2]
    if not env.min_depth_m <= depth <= env.max_depth_m:
        raise _Reject(R.MAV_MISSION_INVALID_PARAM7, item.seq,
                      f"depth {depth:.2f} m is outside the envelope [{env.min_depth_m:g}, {env.max_depth_m:g}] m")
    circle = loiter_radius(item, env) if c != R.MAV_CMD_NAV_WAYPOINT else 0.0
    reach = math.hypot(p[0], p[1]) + circle
    if reach > env.max_range_m:
        raise _Reject(R.MAV_MISSION_INVALID_PARAM5_X, item.seq,
                      f"{reach:.1f} m from the origin, beyond the maximum range {env.max_range_m:g} m")
    if env.fence is not None:
        problem = _fence(p, env.fence, circle)
        if problem is not None:
            code, text = problem
            raise _Reject(code, item.seq, text)
    return p


_DEPTH_MAX, _RANGE_MAX = PARAM["failsafe.depth_max"].mavlink, PARAM["failsafe.range_max"].mavlink


def _fence(p, fence: Fence, reach: float = 0.0) -> tuple[int, str] | None:
    """(MAV_MISSION_RESULT, sentence) when NED point `p`, with a circle of `reach` m around it,
    leaves the fence; None inside."""
    if fence.depth_max > 0 and p[2] > fence.depth_max:
        return (R.MAV_MISSION_INVALID_PARAM7,
                f"depth {p[2]:.2f} m is deeper than the depth limit {_DEPTH_MAX} {fence.depth_max:g} m")
    distance = fence.range_of(p)
    if fence.range_max > 0 and distance is not None and distance + reach > fence.range_max:
        what = f"{distance + reach:.1f} m from home" + (f" with its {reach:g} m circle" if reach else "")
        return R.MAV_MISSION_INVALID_PARAM5_X, f"{what}, beyond the range fence {_RANGE_MAX} {fence.range_max:g} m"
    return None


def fence_problem(p, fence: Fence | None, reach: float = 0.0) -> str | None:
    """Why NED point `p` (a GUIDED target, with `reach` m around it) leaves the fence, or None."""
    problem = _fence(p, fence, reach) if fence is not None else None
    return problem[1] if problem is not None else None


def mission_fence_problem(mission: Sequence[MissionItem], env: Envelope,
                          origin: GeodeticOrigin | None = None) -> str | None:
    """The first item of an accepted mission that leaves `env.fence` (home or the limits may
    have moved since it was accepted), as "item N: ..."; None when all are inside."""
    if env.fence is None:
        return None
    for item in mission:
        if not item.has_position:
            continue
        circle = loiter_radius(item, env) if item.command != R.MAV_CMD_NAV_WAYPOINT else 0.0
        problem = _fence(item_position_ned(item, origin), env.fence, circle)
        if problem is not None:
            return f"item {item.seq}: {problem[1]}"
    return None


def _check_pair(prev: MissionItem, p0: np.ndarray, item: MissionItem, p1: np.ndarray, env: Envelope):
    """Geometry between consecutive position items (prev → item)."""
    d = float(math.hypot(p1[0] - p0[0], p1[1] - p0[1]))
    r0 = loiter_radius(prev, env) if prev.command != R.MAV_CMD_NAV_WAYPOINT else 0.0
    seq = item.seq
    if item.command == R.MAV_CMD_NAV_WAYPOINT:
        need = r0 + env.min_leg_m
        if d < need:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM5_X, seq,
                          f"{d:.1f} m from item {prev.seq}; the turn radius {env.min_turn_radius_m:g} m needs "
                          f"at least {need:.1f} m to pass both whatever the heading")
        run = d
    else:
        r1 = loiter_radius(item, env)
        need = r0 + r1 + env.min_leg_m
        if d < need:
            raise _Reject(R.MAV_MISSION_INVALID_PARAM5_X, seq,
                          f"loiter centre {d:.1f} m from item {prev.seq}; joining it tangentially with "
                          f"radius {r1:g} m needs at least {need:.1f} m")
        turns = item.param1 if item.command == R.MAV_CMD_NAV_LOITER_TURNS else 1.0
        run = d - r1 - r0 + 2.0 * math.pi * r1 * turns
    dz = float(p1[2] - p0[2])
    if env.depth_run(dz) > run + 1e-9:
        raise _Reject(R.MAV_MISSION_INVALID_PARAM7, seq,
                      f"depth change of {dz:+.1f} m from item {prev.seq} over {run:.1f} m of path exceeds "
                      f"the maximum climb angle {env.max_climb_angle_deg:g}° (needs {env.depth_run(dz):.1f} m)")


def validate(items: Sequence[MissionItem], envelope: Envelope,
             origin: GeodeticOrigin | None = None) -> Ok | Rejection:
    """Ok(Mission) if every item is supported and the whole mission is flyable, else the first problem."""
    if len(items) > envelope.max_items:
        return Rejection(R.MAV_MISSION_NO_SPACE, -1,
                         f"{len(items)} items exceed the capacity of {envelope.max_items}")
    try:
        prev: tuple[MissionItem, np.ndarray] | None = None
        for index, item in enumerate(items):
            if item.seq != index:
                raise _Reject(R.MAV_MISSION_INVALID_SEQUENCE, item.seq,
                              f"sequence number {item.seq} at position {index}")
            p = _check_item(item, envelope, origin)
            if item.command == R.MAV_CMD_NAV_RETURN_TO_LAUNCH:
                prev = None        # home is placed at run time; RTL legs are planned from there
                continue
            if p is None:
                continue
            if prev is not None:
                _check_pair(prev[0], prev[1], item, p, envelope)
            prev = (item, p)
    except _Reject as exc:
        return exc.rejection
    return Ok(Mission.of(items))
