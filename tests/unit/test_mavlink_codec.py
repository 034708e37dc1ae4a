"""The vehicle bus's MAVLink fast path (autopilot/links/mavlink.py) against pymavlink's generic
one: the bytes sent are those pymavlink's encode + pack make, and what pymavlink's generic
decode reads from a frame the fast decode reads too (trimmed trailing zeros, signed frames,
bad CRCs included)."""

from __future__ import annotations

import itertools
import math
import socket
from unittest import mock

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as M

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links import mavlink as mavlink_link
from autopilot.links.mavlink import ESTIMATOR_TYPE_REALTIME, ESTIMATOR_TYPE_SIM_LOCKSTEP, HIL_FLAG_LOCKSTEP, MavlinkTransport
from autopilot.links.vehicle_bus import PollWindow

NAN21 = [math.nan] + [0.0] * 20


class _Conn:
    fd = None

    def __init__(self):
        self.chunks: list[bytes] = []

    def recv(self, n=None) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, buf) -> None:
        pass

    def close(self) -> None:
        pass


def end(role: str, **options) -> tuple[MavlinkTransport, _Conn]:
    conn = _Conn()
    with mock.patch.object(mavlink_link.mavutil, "mavlink_connection", lambda *a, **k: conn):
        return MavlinkTransport("tcp:codec:0", role, vehicle_id=3, **options), conn


def states(rng):
    for k in range(50):
        q = rng.normal(size=4)
        yield StateFrame(time_usec=int(rng.integers(0, 2 ** 63)), epoch=int(rng.integers(0, 256)),
                         xi=rng.normal(size=3) * 100, q=q / np.linalg.norm(q), V=rng.normal(size=3),
                         Omega=rng.normal(size=3) if k % 5 else np.zeros(3), lockstep=bool(k % 2))


def actuators(rng):
    for k in range(50):
        outputs = rng.uniform(-1, 1, size=int(rng.integers(1, 17))) if k % 3 == 0 else None
        torque = rng.uniform(-1, 1, size=3) if k % 4 else np.zeros(3)
        yield ActuatorFrame(time_usec=int(rng.integers(0, 2 ** 63)), thrust=float(rng.uniform(-1, 1)) if k % 4 else 0.0,
                            torque=torque, armed=bool(k % 2), outputs=outputs)


def test_odometry_bytes_are_pymavlinks():
    vehicle, _ = end("vehicle")
    mav = M.MAVLink(None, srcSystem=3, srcComponent=M.MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY)
    for f in states(np.random.default_rng(1)):
        expected = mav.odometry_encode(
            f.time_usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *map(float, f.xi), [float(v) for v in f.q],
            *map(float, f.V), *map(float, f.Omega), NAN21, NAN21, f.epoch,
            ESTIMATOR_TYPE_SIM_LOCKSTEP if f.lockstep else ESTIMATOR_TYPE_REALTIME, 100).pack(mav)
        assert vehicle.encode_state(f) == expected


@pytest.mark.parametrize("peer_lockstep", [False, True])
def test_hil_actuator_controls_bytes_are_pymavlinks(peer_lockstep):
    autopilot, _ = end("autopilot")
    autopilot._peer_lockstep = peer_lockstep
    mav = M.MAVLink(None, srcSystem=3, srcComponent=M.MAV_COMP_ID_AUTOPILOT1)
    for f in actuators(np.random.default_rng(2)):
        expected = mav.hil_actuator_controls_encode(
            f.time_usec, [float(c) for c in f.channels], M.MAV_MODE_FLAG_SAFETY_ARMED if f.armed else 0,
            HIL_FLAG_LOCKSTEP if peer_lockstep else 0).pack(mav)
        assert autopilot.encode_actuators(f) == expected


def _generic(role: str, buf: bytes):
    """What the transport's pymavlink-message path makes of `buf`."""
    t, _ = end(role)
    msgs = M.MAVLink(None).parse_buffer(buf)
    return t._decode(msgs[0]), t.stats


def _fast(role: str, buf: bytes):
    t, conn = end(role)
    conn.chunks.append(buf)
    frame = t.recv(0.0)
    return frame, t.stats


def _same(a, b) -> bool:
    if a is None or b is None:
        return a is b
    return all(np.array_equal(np.asarray(getattr(a, k)), np.asarray(getattr(b, k)))
               for k in a.__dataclass_fields__)


def test_decoded_states_match_pymavlinks_generic_decode():
    vehicle, _ = end("vehicle")
    for f in states(np.random.default_rng(3)):
        buf = vehicle.encode_state(f)
        fast, fast_stats = _fast("autopilot", buf)
        generic, generic_stats = _generic("autopilot", buf)
        assert fast is not None and _same(fast, generic) and fast_stats == generic_stats


def test_decoded_actuators_match_pymavlinks_generic_decode_trimmed_frames_included():
    autopilot, _ = end("autopilot")
    lengths = set()
    for f in actuators(np.random.default_rng(4)):
        buf = autopilot.encode_actuators(f)
        lengths.add(len(buf))
        fast, fast_stats = _fast("vehicle", buf)
        generic, generic_stats = _generic("vehicle", buf)
        assert fast is not None and _same(fast, generic) and fast_stats == generic_stats
    assert len(lengths) > 2        # MAVLink 2 trimmed the trailing zeros of some


def test_a_flipped_bit_is_malformed_and_another_system_foreign():
    vehicle, _ = end("vehicle")
    buf = bytearray(vehicle.encode_state(next(states(np.random.default_rng(5)))))
    buf[20] ^= 0x10
    frame, stats = _fast("autopilot", bytes(buf))
    assert frame is None and stats["malformed"] == 1 and stats["rx"] == 0
    other = M.MAVLink(None, srcSystem=4, srcComponent=197)
    foreign = other.odometry_encode(1, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, 0, 0, 0, [1, 0, 0, 0], 0, 0, 0,
                                    0, 0, 0, NAN21, NAN21, 0, 0, 100).pack(other)
    frame, stats = _fast("autopilot", foreign)
    assert frame is None and stats["foreign"] == 1


def test_a_signed_frame_takes_pymavlinks_path_to_the_same_frame():
    f = next(states(np.random.default_rng(6)))
    vehicle, _ = end("vehicle")
    signer = M.MAVLink(None, srcSystem=3, srcComponent=197)
    signer.signing.secret_key, signer.signing.sign_outgoing, signer.signing.link_id = bytes(range(32)), True, 1
    signed = signer.odometry_encode(f.time_usec, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, *map(float, f.xi),
                                    [float(v) for v in f.q], *map(float, f.V), *map(float, f.Omega), NAN21, NAN21,
                                    f.epoch, ESTIMATOR_TYPE_SIM_LOCKSTEP if f.lockstep else ESTIMATOR_TYPE_REALTIME,
                                    100).pack(signer)
    assert signed[2] & M.MAVLINK_IFLAG_SIGNED
    frame, stats = _fast("autopilot", signed)
    unsigned, _ = _fast("autopilot", vehicle.encode_state(f))
    assert stats["rx"] == 1 and _same(frame, unsigned)


def test_a_poll_window_reads_until_the_frame_comes_before_any_sleep():
    """recv polls for the window before it would sleep in select (here on a socket that never
    becomes readable, so a sleep would end in recv's timeout, without the frame)."""
    vehicle, _ = end("vehicle")
    autopilot, conn = end("autopilot")
    ticks = itertools.count(0.0, 5e-6)
    autopilot._window = PollWindow(1.0, clock=lambda: next(ticks))   # 5 µs a poll: never preempted
    frame = next(states(np.random.default_rng(5)))
    conn.chunks = [b""] * 5 + [vehicle.encode_state(frame)]
    quiet, _other = socket.socketpair()
    conn.fd = quiet.fileno()
    try:
        got = autopilot.recv(0.2)
    finally:
        quiet.close()
        _other.close()
    assert got is not None and got.time_usec == frame.time_usec
    assert not conn.chunks
