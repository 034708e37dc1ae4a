"""Telemetry toward the ground station: a snapshot of the vehicle in, MAVLink messages out.

Pure functions (no sockets, no clocks): the autopilot process fills a `Snapshot` from one
control tick when a telemetry cycle is due (docs/gcs.md, "Time base"), and
`build(stream, snapshot, geodetic)` turns it into pymavlink message objects; every message of
a cycle carries the tick's vehicle time (`time_boot_ms`, `time_usec`). Units and frames follow the MAVLink definitions: positions NED
in m (LOCAL_POSITION_NED), degE7 / mm (GLOBAL_POSITION_INT, altitude = origin altitude − depth,
relative_alt = −depth), velocities in the NED frame, angles in rad, heading in cdeg.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np
import pymap3d

from autopilot.mav import mavlink2

from autopilot.config import Geodetic
from autopilot.geometry import quat_to_euler, quat_to_rot
from autopilot.links.gcs.outputs import servo_output_raw

M = mavlink2

#: stream name → MAVLink message id (the names are those of [gcs.rates] in the config).
STREAM_IDS = {
    "sys_status": M.MAVLINK_MSG_ID_SYS_STATUS,
    "attitude": M.MAVLINK_MSG_ID_ATTITUDE,
    "attitude_quaternion": M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    "local_position_ned": M.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
    "global_position_int": M.MAVLINK_MSG_ID_GLOBAL_POSITION_INT,
    "gps_global_origin": M.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN,
    "home_position": M.MAVLINK_MSG_ID_HOME_POSITION,
    "position_target_local_ned": M.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED,
    "actuator_output_status": M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,
    "named_value_float": M.MAVLINK_MSG_ID_NAMED_VALUE_FLOAT,
    "mission_current": M.MAVLINK_MSG_ID_MISSION_CURRENT,
    "extended_sys_state": M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,
    "nav_controller_output": M.MAVLINK_MSG_ID_NAV_CONTROLLER_OUTPUT,
    "servo_output_raw": M.MAVLINK_MSG_ID_SERVO_OUTPUT_RAW,
}
STREAM_BY_ID = {v: k for k, v in STREAM_IDS.items()}

_CONTROL_SENSORS = (M.MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL | M.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
                    | M.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | M.MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
                    | M.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS)
_TARGET_MASK = M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


@dataclass
class Snapshot:
    """What telemetry reports, read from the autopilot when a stream is due."""

    time_boot_ms: int
    custom_mode: int                     # HEARTBEAT.custom_mode (the vehicle's mode number)
    armed: bool
    critical: bool                       # a failsafe is active
    flying: bool = False                 # a mode with a reference (not STANDBY)
    auto: bool = False                   # MAV_MODE_FLAG_AUTO_ENABLED: flying a mission
    guided: bool = False                 # MAV_MODE_FLAG_GUIDED_ENABLED: following setpoints
    xi: np.ndarray | None = None         # m, NED (None before the first state)
    q: np.ndarray | None = None          # body→NED, scalar first
    V: np.ndarray | None = None          # m/s, body
    Omega: np.ndarray | None = None      # rad/s, body
    time_usec: int = 0                   # vehicle time of the state
    ref_xi: np.ndarray | None = None     # current reference, NED
    ref_v: np.ndarray | None = None
    ref_a: np.ndarray | None = None
    actuators: np.ndarray = field(default_factory=lambda: np.zeros(4))   # T/T_max, Γ/Γ_max; a finned
                                         # vehicle's output channels (docs/sim-link.md)
    named: dict[str, float] = field(default_factory=dict)                # NAMED_VALUE_FLOAT
    home_ned: np.ndarray | None = None
    mission_seq: int = 0
    mission_total: int = 0
    mission_state: int = M.MISSION_STATE_NO_MISSION
    drop_rate: float = 0.0               # fraction of vehicle frames lost
    errors_comm: int = 0
    load: float = 0.0                    # fraction of the control period used


@dataclass
class StreamSchedule:
    """When each telemetry stream is next due on one link, on the link's time base (the vehicle's
    clock; the wall clock since start before the first state), and the link's own intervals
    (MAV_CMD_SET_MESSAGE_INTERVAL applies to the link it came on). A stream of interval T is
    due on the grid k·T, so streams of equal rate are due together; after a stall it is sent
    once, not in a burst."""

    intervals: dict[int, float] = field(default_factory=dict)   # message id → s (−1: off)
    next_due: dict[str, float] = field(default_factory=dict)    # stream → time it is due
    clock: float | None = None          # the time base of the last cycle check
    wall_clock: bool = False            # that base is the wall clock (no vehicle state yet)
    next_cycle: float = 0.0             # wall time before which no cycle is sent (the cap)

    def advance(self, t: float, wall_clock: bool) -> None:
        """The time base reads t now; a new base (the first state, a restarted vehicle) restarts the grid."""
        if self.clock is None or t < self.clock - 1.0 or wall_clock != self.wall_clock:
            self.next_due.clear()
            self.wall_clock = wall_clock
        self.clock = t

    def due(self, stream: str, interval: float, t: float) -> bool:
        """Whether `stream` (every `interval` s) is due at t; if so, its next grid point is set."""
        due = self.next_due.get(stream)
        if due is None:
            due = self.next_due[stream] = math.ceil(t / interval - 1e-9) * interval
        if t < due - 1e-9:
            return False
        self.next_due[stream] = (math.floor(t / interval + 1e-9) + 1) * interval
        return True


def heartbeat(s: Snapshot) -> M.MAVLink_heartbeat_message:
    base = M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if s.armed:
        base |= M.MAV_MODE_FLAG_SAFETY_ARMED
    if s.auto:
        base |= M.MAV_MODE_FLAG_AUTO_ENABLED
    elif s.guided:
        base |= M.MAV_MODE_FLAG_GUIDED_ENABLED
    status = M.MAV_STATE_CRITICAL if s.critical else M.MAV_STATE_ACTIVE if s.armed else M.MAV_STATE_STANDBY
    return M.MAVLink_heartbeat_message(M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC, base, s.custom_mode, status, 3)


def capabilities() -> int:
    return (M.MAV_PROTOCOL_CAPABILITY_MISSION_INT | M.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
            | M.MAV_PROTOCOL_CAPABILITY_COMMAND_INT | M.MAV_PROTOCOL_CAPABILITY_MAVLINK2
            | M.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED)


def autopilot_version(sysid: int, version: tuple[int, int, int] = (0, 1, 0)) -> M.MAVLink_autopilot_version_message:
    """flight_sw_version packs major.minor.patch and FIRMWARE_VERSION_TYPE_DEV in the low byte."""
    major, minor, patch = version
    sw = (major << 24) | (minor << 16) | (patch << 8) | M.FIRMWARE_VERSION_TYPE_DEV
    return M.MAVLink_autopilot_version_message(capabilities(), sw, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8,
                                               0, 0, sysid, [0] * 18)


def _geo(g: Geodetic, ned) -> tuple[int, int, int]:
    """(degE7, degE7, mm): horizontal position through the origin, altitude = origin altitude − depth
    (depth is measured from the local surface, as the mission items' altitudes are)."""
    lat, lon, _ = pymap3d.ned2geodetic(float(ned[0]), float(ned[1]), 0.0, g.lat_deg, g.lon_deg, g.alt_m)
    return int(round(lat * 1e7)), int(round(lon * 1e7)), int(round((g.alt_m - float(ned[2])) * 1e3))


def home_position(s: Snapshot, g: Geodetic) -> M.MAVLink_home_position_message | None:
    if s.home_ned is None:
        return None
    lat, lon, alt = _geo(g, s.home_ned)
    h = s.home_ned
    return M.MAVLink_home_position_message(lat, lon, alt, float(h[0]), float(h[1]), float(h[2]),
                                           [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, s.time_usec)


def gps_global_origin(g: Geodetic, time_usec: int = 0) -> M.MAVLink_gps_global_origin_message:
    return M.MAVLink_gps_global_origin_message(int(round(g.lat_deg * 1e7)), int(round(g.lon_deg * 1e7)),
                                               int(round(g.alt_m * 1e3)), time_usec)


def mission_current(s: Snapshot) -> M.MAVLink_mission_current_message:
    return M.MAVLink_mission_current_message(s.mission_seq, s.mission_total, s.mission_state, 0)


def tracking_errors(s: Snapshot) -> tuple[float, float, float, float] | None:
    """(cross-track m, positive to starboard of the reference's course; along-track m, positive
    ahead of the reference point; depth error m, positive deeper; course of the reference, rad)
    of ξ̃ = ξ − ξ_r; None without a reference."""
    if s.ref_xi is None or s.xi is None:
        return None
    e = np.asarray(s.xi, dtype=float) - np.asarray(s.ref_xi, dtype=float)
    v = np.asarray(s.ref_v, dtype=float)
    course = math.atan2(v[1], v[0]) if math.hypot(v[0], v[1]) > 1e-9 else 0.0
    c, sn = math.cos(course), math.sin(course)
    return -e[0] * sn + e[1] * c, e[0] * c + e[1] * sn, float(e[2]), course


def nav_controller_output(s: Snapshot) -> M.MAVLink_nav_controller_output_message | None:
    """The tracking error as ArduPilot reports its navigation error: xtrack_error (m, to starboard of
    the reference's course), wp_dist (m to the reference point, rounded), alt_error (m, the
    reference's altitude minus the vehicle's = depth error), aspd_error (|v_r| − |v|, m/s),
    nav_bearing (the reference's course), target_bearing (the bearing to the reference point),
    nav_pitch (the reference's path angle); nav_roll 0 (a torpedo flies level)."""
    errors = tracking_errors(s)
    if errors is None:
        return None
    xtrack, _along, depth_error, course = errors
    e = np.asarray(s.xi, dtype=float) - np.asarray(s.ref_xi, dtype=float)
    v_r = np.asarray(s.ref_v, dtype=float)
    v = quat_to_rot(np.asarray(s.q, dtype=float)) @ np.asarray(s.V, dtype=float)
    path_angle = math.degrees(math.atan2(-v_r[2], math.hypot(v_r[0], v_r[1])))
    bearing = math.degrees(math.atan2(-e[1], -e[0]))
    return M.MAVLink_nav_controller_output_message(
        0.0, path_angle, int(round(math.degrees(course))), int(round(bearing)),
        min(65535, int(round(float(np.linalg.norm(e))))), depth_error,
        float(np.linalg.norm(v_r) - np.linalg.norm(v)), xtrack)


def build(stream: str, s: Snapshot, g: Geodetic) -> list:
    """The messages of one stream for this snapshot ([] when there is nothing to say yet)."""
    t = s.time_boot_ms
    if stream == "sys_status":
        health = 0 if s.critical else _CONTROL_SENSORS
        enabled = _CONTROL_SENSORS if s.armed and s.flying else 0
        return [M.MAVLink_sys_status_message(_CONTROL_SENSORS, enabled, health, int(min(1000, s.load * 1000)),
                                             65535, -1, -1, int(min(10000, s.drop_rate * 10000)),
                                             min(65535, s.errors_comm), 0, 0, 0, 0, 0, 0, 0)]
    if stream == "gps_global_origin":
        return [gps_global_origin(g, s.time_usec)]
    if stream == "home_position":
        msg = home_position(s, g)
        return [msg] if msg is not None else []
    if stream == "mission_current":
        return [mission_current(s)]
    if stream == "extended_sys_state":
        landed = M.MAV_LANDED_STATE_IN_AIR if s.armed and s.flying else M.MAV_LANDED_STATE_ON_GROUND
        return [M.MAVLink_extended_sys_state_message(M.MAV_VTOL_STATE_UNDEFINED, landed)]
    if stream == "named_value_float":
        return [M.MAVLink_named_value_float_message(t, name.encode()[:10], float(v)) for name, v in s.named.items()
                if v is not None and math.isfinite(v)]
    if stream == "actuator_output_status":
        out = [float(v) for v in s.actuators] + [0.0] * (32 - len(s.actuators))
        return [M.MAVLink_actuator_output_status_message(s.time_usec, (1 << len(s.actuators)) - 1, out)]
    if stream == "servo_output_raw":
        return [servo_output_raw(s.actuators, s.time_usec)]
    if stream == "nav_controller_output":
        msg = nav_controller_output(s)
        return [msg] if msg is not None else []
    if stream == "position_target_local_ned":
        if s.ref_xi is None:
            return []
        x, v, a = s.ref_xi, s.ref_v, s.ref_a
        return [M.MAVLink_position_target_local_ned_message(t, M.MAV_FRAME_LOCAL_NED, _TARGET_MASK,
                                                            *map(float, x), *map(float, v), *map(float, a), 0.0, 0.0)]
    if s.xi is None:
        return []
    R = quat_to_rot(np.asarray(s.q, dtype=float))
    v_ned = R @ np.asarray(s.V, dtype=float)
    if stream == "attitude":
        roll, pitch, yaw = quat_to_euler(np.asarray(s.q, dtype=float))
        return [M.MAVLink_attitude_message(t, float(roll), float(pitch), float(yaw), *map(float, s.Omega))]
    if stream == "attitude_quaternion":
        return [M.MAVLink_attitude_quaternion_message(t, *map(float, s.q), *map(float, s.Omega), [0.0] * 4)]
    if stream == "local_position_ned":
        return [M.MAVLink_local_position_ned_message(t, *map(float, s.xi), *map(float, v_ned))]
    if stream == "global_position_int":
        lat, lon, alt = _geo(g, s.xi)
        yaw = float(quat_to_euler(np.asarray(s.q, dtype=float))[2])
        hdg = int(round(math.degrees(yaw) * 100)) % 36000
        vel = [int(round(max(-32768, min(32767, c * 100)))) for c in v_ned]
        return [M.MAVLink_global_position_int_message(t, lat, lon, alt, int(round(-s.xi[2] * 1e3)), *vel, hdg)]
    raise KeyError(f"unknown telemetry stream {stream!r}")
