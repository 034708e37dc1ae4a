"""Vehicle bus over MAVLink 2 (the written contract is docs/sim-link.md).

    vehicle → autopilot   ODOMETRY               the StateFrame, as a navigation system sends it
    autopilot → vehicle   HIL_ACTUATOR_CONTROLS  the ActuatorFrame, as an actuator bus takes it

ODOMETRY: frame_id MAV_FRAME_LOCAL_NED, child_frame_id MAV_FRAME_BODY_FRD, time_usec = the
vehicle clock (simulation time in SITL), x/y/z = ξ (m, NED), q = body→NED scalar first,
vx/vy/vz = V (m/s, body FRD, over ground), roll/pitch/yawspeed = Ω (rad/s, body FRD),
covariances unknown (NaN first), reset_counter = StateFrame.epoch, quality 100 (truth).
estimator_type = MAV_ESTIMATOR_TYPE_NAIVE (1) from a free-running vehicle, and the value
ESTIMATOR_TYPE_SIM_LOCKSTEP (0xF0, outside the standard enum) from a simulator that waits for
the answer to each frame before it advances.

HIL_ACTUATOR_CONTROLS: time_usec = the ODOMETRY.time_usec it answers, controls[0] = T/T_max,
controls[1..3] = Γ_i/Γ_max,i (body FRD), controls[4..15] = 0, mode has MAV_MODE_FLAG_SAFETY_ARMED
when armed, flags bit 0 (HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP) set when it answers a lockstep frame.

Both ends use system id = vehicle_id; the vehicle side sends as component
MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY (197), the autopilot side as MAV_COMP_ID_AUTOPILOT1 (1).
Frames from another system id, malformed frames (pymavlink BAD_DATA: CRC, length, unknown
id) and frames with the wrong frames or non-finite values are dropped and counted in `stats`.
"""

from __future__ import annotations

import errno
import math
import os
import select
import socket
import struct
import time
from typing import NamedTuple


import numpy as np
from autopilot.mav import mavlink2, mavutil

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.faults import FaultSpec, FaultyWire
from autopilot.links.vehicle_bus import PollWindow, Transport

ESTIMATOR_TYPE_SIM_LOCKSTEP = 0xF0
ESTIMATOR_TYPE_REALTIME = mavlink2.MAV_ESTIMATOR_TYPE_NAIVE
HIL_FLAG_LOCKSTEP = mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP
VEHICLE_COMPONENT = mavlink2.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY
AUTOPILOT_COMPONENT = mavlink2.MAV_COMP_ID_AUTOPILOT1
_NAN21 = [float("nan")] + [0.0] * 20
_ZERO12 = [0.0] * 12
_READ_SIZE = 65536
HEARTBEAT_INTERVAL = 1.0  # s, autopilot end only

STAT_KEYS = ("tx", "rx", "malformed", "foreign", "invalid", "ignored", "send_errors")

# The two vehicle-bus messages' payloads (MAVLink 2 wire order, fields sorted by size), packed
# and unpacked by precompiled structs: pymavlink's generic per-field path costs tens of µs per
# frame. Framing (parse_char), CRC and header stay pymavlink's.
_ODOMETRY = mavlink2.MAVLink_odometry_message
_HIL = mavlink2.MAVLink_hil_actuator_controls_message
_ODOMETRY_HEAD = struct.Struct("<Q13f")   # time_usec, x y z, q[4], vx vy vz, roll/pitch/yawspeed
_ODOMETRY_TAIL = struct.Struct("<4Bb")    # frame_id, child_frame_id, reset_counter, estimator_type, quality
_ODOMETRY_TAIL_AT = _ODOMETRY_HEAD.size + 42 * 4          # after the two 21-float covariances
_ODOMETRY_COVARIANCES = struct.pack("<42f", *_NAN21, *_NAN21)
_HIL_PAYLOAD = struct.Struct("<QQ16fB")   # time_usec, flags, controls[16], mode
assert _ODOMETRY_TAIL_AT + _ODOMETRY_TAIL.size == _ODOMETRY.unpacker.size
assert _HIL_PAYLOAD.format == _HIL.unpacker.format
# One message object per kind, whose pymavlink framing (_pack: header, CRC, trailing-zero trim)
# frames each payload; _pack returns the bytes at once, so sharing them costs nothing.
_ODOMETRY_OUT = _ODOMETRY(0, 0, 0, 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                          _NAN21, _NAN21, 0, 0, 0)
_HIL_OUT = _HIL(0, [0.0] * 16, 0, 0)


class _Wanted(NamedTuple):
    """A frame of the message this end takes, checked by pymavlink's framing and CRC, its
    payload zero-padded to full length (MAVLink 2 trims trailing zeros)."""

    src: int           # system id of the sender
    payload: bytes


class _BusCodec(mavlink2.MAVLink):
    """pymavlink's MAVLink 2 codec; an unsigned frame of `want` (ODOMETRY or HIL_ACTUATOR_CONTROLS)
    comes out of parse_buffer as a _Wanted (its CRC checked here with pymavlink's x25crc and CRC
    extra), everything else as pymavlink's own message objects."""

    def __init__(self, file, want: int, **kwargs):
        super().__init__(file, **kwargs)
        msgtype = mavlink2.mavlink_map[want]
        self._want = want
        self._want_size = msgtype.unpacker.size
        self._want_crc_extra = bytes((msgtype.crc_extra,))

    def decode(self, msgbuf: bytearray):
        if (msgbuf[0] != mavlink2.PROTOCOL_MARKER_V2 or msgbuf[2] != 0 or self.signing.secret_key is not None
                or (msgbuf[7] | msgbuf[8] << 8 | msgbuf[9] << 16) != self._want or len(msgbuf) != msgbuf[1] + 12):
            return super().decode(msgbuf)
        crc = mavlink2.x25crc(msgbuf[1:-2] + self._want_crc_extra)
        if crc.crc != (msgbuf[-2] | msgbuf[-1] << 8) and not mavlink2.MAVLINK_IGNORE_CRC:
            raise mavlink2.MAVError(f"invalid MAVLink CRC in msgID {self._want}")
        payload = bytes(msgbuf[10:-2])
        size = self._want_size
        if len(payload) != size:
            payload = (payload + bytes(size))[:size]
        return _Wanted(msgbuf[5], payload)


def _floats(v) -> list:
    """A vector's values as Python floats (what struct packs fastest)."""
    return v.tolist() if isinstance(v, np.ndarray) else [float(x) for x in v]


class LinkError(OSError):
    """The link could not be opened; the message names the URL (and port when it is taken)."""


def _check_port_free(url: str) -> None:
    """pymavlink binds udpin with SO_REUSEADDR, which on Linux lets a second process bind the
    same UDP port silently and steal half the datagrams. Probe with a plain socket first."""
    if not url.startswith("udpin:") and not url.startswith("udp:"):
        return
    host, _, port = url.split(":", 1)[1].rpartition(":")
    try:
        port_number = int(port)
    except ValueError:
        raise LinkError(errno.EINVAL, f"{url}: the port must be a number, got {port!r}") from None
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind((host or "0.0.0.0", port_number))
    except OSError as exc:
        if exc.errno == errno.EADDRINUSE:
            raise LinkError(exc.errno, f"{url}: UDP port {port_number} is already in use on {host}") from None
        raise LinkError(exc.errno, f"{url}: cannot bind UDP port {port_number} ({exc.strerror})") from None
    finally:
        probe.close()


class MavlinkTransport(Transport):
    """One end of the vehicle bus on a pymavlink connection string (udpin:, udpout:, tcp:,
    tcpin:, or a serial device). With udpin the other side must speak first; the autopilot
    role therefore sends one HEARTBEAT on opening so a udpin vehicle learns its address."""

    def __init__(self, url: str, role: str, vehicle_id: int = 1, faults: FaultSpec | None = None,
                 busy_poll: bool = False, poll_window: float = 0.0):
        """`busy_poll`: recv waits by polling the non-blocking socket in a spin (one core) that
        yields the CPU between reads, instead of sleeping in select: no wake-up latency, for the
        fastest lockstep. `poll_window` (s): recv polls so for at most this long, then sleeps."""
        if role not in ("vehicle", "autopilot"):
            raise ValueError(f"role must be 'vehicle' or 'autopilot', got {role!r}")
        if not 1 <= vehicle_id <= 255:
            raise ValueError(f"vehicle_id must be in 1..255, got {vehicle_id}")
        self.url = url
        self.role = role
        self.vehicle_id = vehicle_id
        self.busy_poll = busy_poll
        self._window = PollWindow(poll_window) if poll_window > 0.0 and not busy_poll else None
        self.stats = {key: 0 for key in STAT_KEYS}
        component = VEHICLE_COMPONENT if role == "vehicle" else AUTOPILOT_COMPONENT
        _check_port_free(url)
        try:
            self._conn = mavutil.mavlink_connection(url, source_system=vehicle_id,
                                                    source_component=component, autoreconnect=True)
        except OSError as exc:
            if exc.errno == errno.EADDRINUSE:
                raise LinkError(exc.errno, f"{url}: port is already in use") from None
            raise LinkError(exc.errno, f"{url}: cannot open link ({exc.strerror or exc})") from None
        self._want = mavlink2.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS if role == "vehicle" \
            else mavlink2.MAVLINK_MSG_ID_ODOMETRY
        # A MAVLink 2 codec of our own (pymavlink's), whatever dialect mavutil was imported with elsewhere.
        self._mav = _BusCodec(self._conn, self._want, srcSystem=vehicle_id, srcComponent=component)
        self._mav.robust_parsing = True
        self._component = component
        self._datagrams = isinstance(self._conn, mavutil.mavudp)
        self._pending: list = []
        self._closed = False
        self._heartbeat_due = time.monotonic() if role == "autopilot" else math.inf
        self._faults = FaultyWire(faults, self._write, self.stats) if faults is not None and faults.active else None
        self._heartbeat()

    # -- sending -----------------------------------------------------------------------
    def _heartbeat(self) -> None:
        """Autopilot end: a HEARTBEAT at 1 Hz, from within send/recv, so a udpin vehicle that
        starts later than the autopilot still learns its address."""
        now = time.monotonic()
        if now >= self._heartbeat_due:
            self._heartbeat_due = now + HEARTBEAT_INTERVAL
            self._write(self._mav.heartbeat_encode(
                mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0,
                mavlink2.MAV_STATE_ACTIVE).pack(self._mav))

    def _write(self, buf: bytes) -> None:
        try:
            self._conn.write(buf)
            self.stats["tx"] += 1
        except OSError:
            self.stats["send_errors"] += 1

    def send(self, frame: StateFrame | ActuatorFrame) -> None:
        if isinstance(frame, StateFrame):
            if self.role != "vehicle":
                raise TypeError("the autopilot end sends ActuatorFrame, not StateFrame")
            buf = self.encode_state(frame)
        elif isinstance(frame, ActuatorFrame):
            if self.role != "autopilot":
                raise TypeError("the vehicle end sends StateFrame, not ActuatorFrame")
            buf = self.encode_actuators(frame)
        else:
            raise TypeError(f"cannot send {type(frame).__name__} on the vehicle bus")
        if self._faults is not None:
            self._faults.send(frame.time_usec, buf)
        else:
            self._write(buf)

    def encode_state(self, f: StateFrame) -> bytes:
        """StateFrame → ODOMETRY bytes (floats narrow to float32 on the wire)."""
        payload = _ODOMETRY_HEAD.pack(int(f.time_usec), *_floats(f.xi), *_floats(f.q), *_floats(f.V),
                                      *_floats(f.Omega)) + _ODOMETRY_COVARIANCES + _ODOMETRY_TAIL.pack(
            mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, int(f.epoch) & 0xFF,
            ESTIMATOR_TYPE_SIM_LOCKSTEP if f.lockstep else ESTIMATOR_TYPE_REALTIME, 100)
        return _ODOMETRY_OUT._pack(self._mav, _ODOMETRY.crc_extra, payload)

    def encode_actuators(self, f: ActuatorFrame) -> bytes:
        """ActuatorFrame → HIL_ACTUATOR_CONTROLS bytes. The lockstep flag echoes the state
        frame being answered; the autopilot end remembers it from the last ODOMETRY."""
        if f.outputs is None:       # a torque vehicle: (T, Γ) on channels 0–3
            controls = (float(f.thrust), *_floats(f.torque), *_ZERO12)
        else:                       # a finned vehicle: its output channels (docs/sim-link.md)
            controls = f.channels.tolist()
        payload = _HIL_PAYLOAD.pack(int(f.time_usec), HIL_FLAG_LOCKSTEP if self._peer_lockstep else 0, *controls,
                                    mavlink2.MAV_MODE_FLAG_SAFETY_ARMED if f.armed else 0)
        return _HIL_OUT._pack(self._mav, _HIL.crc_extra, payload)

    _peer_lockstep = False

    # -- receiving ---------------------------------------------------------------------
    def fileno(self) -> int | None:
        """The current socket or device fd (for tcpin it changes from the listening socket to
        the accepted connection after the first read)."""
        return self._conn.fd

    def recv(self, timeout: float) -> StateFrame | ActuatorFrame | None:
        """The next valid frame for this end, waiting at most `timeout` s; None on timeout."""
        self._heartbeat()
        frame = self._take()
        if frame is not None or timeout <= 0.0:
            return frame
        deadline = time.monotonic() + timeout
        if self._window is not None:
            frame = self._window.wait(self._take, deadline)
            if frame is not None:
                return frame
        while (remaining := deadline - time.monotonic()) > 0.0:
            self._heartbeat()
            if self.busy_poll:
                os.sched_yield()    # an idle core returns at once; a loaded one runs the other end meanwhile
            else:
                try:
                    select.select([self._conn.fd], [], [],
                                  min(remaining, max(0.0, self._heartbeat_due - time.monotonic())))
                except (OSError, ValueError):
                    if self._closed:
                        return None
                    raise
            frame = self._take()
            if frame is not None:
                return frame
        return None

    def _take(self) -> StateFrame | ActuatorFrame | None:
        """The next valid frame already received or readable now, without waiting."""
        while True:
            while self._pending:
                frame = self._decode(self._pending.pop(0))
                if frame is not None:
                    return frame
            if not self._read_available():
                return None

    def _read_available(self) -> bool:
        """Read what the OS has now (non-blocking) into the pending list; True if any bytes."""
        try:
            data = self._conn.recv(_READ_SIZE)
        except OSError:
            return False
        if not data:
            return False
        if isinstance(data, str):
            data = data.encode("latin-1")
        msgs = self._mav.parse_buffer(data)
        if msgs:
            self._pending.extend(msgs)
        if self._datagrams and self._mav.buf_len() > 0:
            # a datagram holds whole frames: a truncated one is malformed, not a prefix to wait on
            self.stats["malformed"] += 1
            self._mav.buf = bytearray()
            self._mav.buf_index = 0
            self._mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
        return True

    def _decode(self, msg) -> StateFrame | ActuatorFrame | None:
        """A parsed message → frame, or None (counted in stats)."""
        if type(msg) is _Wanted:
            if msg.src != self.vehicle_id:
                self.stats["foreign"] += 1
                return None
            if self.role == "autopilot":
                p = msg.payload
                frame = self._state_from(_ODOMETRY_HEAD.unpack_from(p), _ODOMETRY_TAIL.unpack_from(p, _ODOMETRY_TAIL_AT))
            else:
                frame = self._actuators_from(_HIL_PAYLOAD.unpack(msg.payload))
        else:
            if msg.get_msgId() < 0:  # BAD_DATA: CRC or length error, bad signature
                self.stats["malformed"] += 1
                return None
            if msg.get_srcSystem() != self.vehicle_id:
                self.stats["foreign"] += 1
                return None
            if msg.get_msgId() != self._want:
                self.stats["ignored"] += 1
                return None
            frame = self._to_state(msg) if self.role == "autopilot" else self._to_actuators(msg)
        if frame is None:
            self.stats["invalid"] += 1
        else:
            self.stats["rx"] += 1
        return frame

    def _to_state(self, m) -> StateFrame | None:
        """A pymavlink ODOMETRY message (a signed frame) → StateFrame, as _state_from."""
        return self._state_from((m.time_usec, m.x, m.y, m.z, *m.q, m.vx, m.vy, m.vz, m.rollspeed, m.pitchspeed,
                                 m.yawspeed), (m.frame_id, m.child_frame_id, m.reset_counter, m.estimator_type))

    def _to_actuators(self, m) -> ActuatorFrame | None:
        """A pymavlink HIL_ACTUATOR_CONTROLS message (a signed frame) → ActuatorFrame, as _actuators_from."""
        return self._actuators_from((m.time_usec, m.flags, *m.controls, m.mode))

    def _state_from(self, head: tuple, tail: tuple) -> StateFrame | None:
        """ODOMETRY (head: time_usec and the 13 state values, tail: frame_id, child_frame_id,
        reset_counter, estimator_type) → StateFrame; None if its frames or values are wrong."""
        if tail[0] != mavlink2.MAV_FRAME_LOCAL_NED or tail[1] != mavlink2.MAV_FRAME_BODY_FRD:
            return None
        values = head[1:14]
        if not all(map(math.isfinite, values)):
            return None
        qw, qx, qy, qz = values[3:7]
        nq = math.sqrt(qw * qw + qx * qx + qy * qy + qz * qz)
        if not 0.9 < nq < 1.1:  # float32 rounding leaves |q| within 1e-6 of 1
            return None
        lockstep = tail[3] == ESTIMATOR_TYPE_SIM_LOCKSTEP
        self._peer_lockstep = lockstep
        return StateFrame(time_usec=head[0], epoch=tail[2], xi=np.array(values[0:3]),
                          q=np.array((qw / nq, qx / nq, qy / nq, qz / nq)), V=np.array(values[7:10]),
                          Omega=np.array(values[10:13]), lockstep=lockstep)

    def _actuators_from(self, v: tuple) -> ActuatorFrame | None:
        """HIL_ACTUATOR_CONTROLS (time_usec, flags, controls[16], mode) → ActuatorFrame (thrust
        and torque from channels 0–3, every channel in `outputs`: the vehicle reads what its
        actuators take); None if non-finite."""
        controls = v[2:18]
        if not all(map(math.isfinite, controls)):
            return None
        return ActuatorFrame(time_usec=v[0], thrust=controls[0], torque=np.array(controls[1:4]),
                             armed=bool(v[18] & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED),
                             outputs=np.array(controls, dtype=float))

    def close(self) -> None:
        if self._faults is not None:
            self._faults.close()
        if not self._closed:
            self._closed = True
            self._conn.close()
