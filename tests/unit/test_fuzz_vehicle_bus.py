"""Fuzzing the vehicle bus: every byte the vehicle (or anyone on its link) sends reaches the
controller only as a sane frame, and what is dropped is counted by kind.

Both transports are built with their real constructors over fakes (no socket, no Zenoh
session): the MAVLink codec reads from a fake pymavlink connection, the Zenoh codec's
subscriber callback is fed payloads by hand. The state input then classifies what the codecs
let through."""

from __future__ import annotations

import math
from unittest import mock

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import budget, floats32, guarded, integers_of, note
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as M

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links import mavlink as mavlink_link
from autopilot.links import zenoh_link
from autopilot.links.mavlink import ESTIMATOR_TYPE_SIM_LOCKSTEP, STAT_KEYS, MavlinkTransport
from autopilot.links.zenoh_link import (ACTUATOR_STRUCT, CRC_STRUCT, STATE_STRUCT, VERSION, MalformedPayload,
                                        ZenohTransport, decode_actuators, decode_state, seal)
from autopilot.vehicle.state_input import QUAT_TOLERANCE, RESYNC_FRAMES, StateInput, Verdict

VEHICLE_ID = 1


# -- a MAVLink transport without a socket --------------------------------------------------------
class _Conn:
    """What MavlinkTransport uses of a pymavlink connection: recv, write, fd, close."""

    fd = None

    def __init__(self):
        self.chunks: list[bytes] = []
        self.written: list[bytes] = []

    def recv(self, n=None) -> bytes:
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, buf) -> None:
        self.written.append(bytes(buf))

    def close(self) -> None:
        pass


class _Datagrams(_Conn, mavutil.mavudp):
    """A UDP link: each recv is one datagram (a truncated frame is malformed, not a prefix)."""

    def __init__(self):
        _Conn.__init__(self)


def mavlink_end(role: str, datagrams: bool) -> tuple[MavlinkTransport, _Conn]:
    conn = _Datagrams() if datagrams else _Conn()
    with mock.patch.object(mavlink_link.mavutil, "mavlink_connection", lambda *a, **k: conn):
        end = MavlinkTransport("tcp:fuzz:0", role, vehicle_id=VEHICLE_ID)
    return end, conn


def drain(end: MavlinkTransport) -> list:
    """Every frame recv hands over now (recv(0) never waits)."""
    frames = []
    while (frame := end.recv(0.0)) is not None:
        frames.append(frame)
    return frames


def encoder(src: tuple[int, int]):
    return M.MAVLink(None, srcSystem=src[0], srcComponent=src[1])


def assert_sane_state(frame, mavlink: bool = True) -> None:
    """Finite, a unit quaternion; from MAVLink also a uint64 time and a uint8 epoch."""
    assert isinstance(frame, StateFrame), frame
    values = np.concatenate([frame.xi, frame.q, frame.V, frame.Omega])
    assert values.shape == (13,) and np.all(np.isfinite(values)), f"non-finite state reached the controller: {frame}"
    assert abs(float(np.linalg.norm(frame.q)) - 1.0) < 1e-9, f"|q| = {np.linalg.norm(frame.q)}"
    if mavlink:
        assert 0 <= frame.epoch <= 255 and 0 <= frame.time_usec < 2 ** 64


def assert_sane_actuators(frame) -> None:
    assert isinstance(frame, ActuatorFrame), frame
    values = np.array([frame.thrust, *frame.torque])
    assert values.shape == (4,) and np.all(np.isfinite(values)), f"non-finite actuator frame: {frame}"


def valid_odometry(src=(VEHICLE_ID, 197)) -> bytes:
    return M.MAVLink_odometry_message(
        123_456, M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD, 1.0, 2.0, 3.0, [1.0, 0.0, 0.0, 0.0],
        0.5, 0.0, 0.0, 0.0, 0.0, 0.1, [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20, 3,
        ESTIMATOR_TYPE_SIM_LOCKSTEP, 100).pack(encoder(src))


def valid_hil(src=(VEHICLE_ID, 1)) -> bytes:
    return M.MAVLink_hil_actuator_controls_message(
        123_456, [0.3, -0.1, 0.2, 0.0] + [0.0] * 12, M.MAV_MODE_FLAG_SAFETY_ARMED, 1).pack(encoder(src))


def _mutate(data: bytes, flips: list[int], cut: int | None) -> bytes:
    out = bytearray(data)
    for bit in flips:
        out[(bit // 8) % len(out)] ^= 1 << (bit % 8)
    return bytes(out[:cut] if cut is not None else out)


#: byte strings a link may carry: noise, valid frames, valid frames with flipped bits or cut short, spliced.
link_bytes = st.one_of(
    st.binary(max_size=300),
    st.builds(_mutate, st.sampled_from([valid_odometry(), valid_hil(), valid_odometry((7, 197))]),
              st.lists(st.integers(0, 8 * 300), max_size=4), st.none() | st.integers(0, 300)),
    st.lists(st.sampled_from([valid_odometry(), valid_hil(), b"\xfd", b"\xfe", b"\x00"]), max_size=4).map(b"".join),
)


@budget(ci=200)
@given(role=st.sampled_from(["autopilot", "vehicle"]), datagrams=st.booleans(),
       chunks=st.lists(link_bytes, max_size=6))
@guarded
def test_fuzz_mavlink_any_bytes_never_raise_and_only_sane_frames_get_through(role, datagrams, chunks):
    """Whatever arrives on the vehicle link, recv never raises and returns only frames of this
    end's kind with finite values (a unit quaternion); every frame handed over is counted in rx."""
    end, conn = mavlink_end(role, datagrams)
    frames = []
    for chunk in chunks:
        conn.chunks.append(chunk)
        frames += drain(end)
    for frame in frames:
        (assert_sane_state if role == "autopilot" else assert_sane_actuators)(frame)
    assert end.stats["rx"] == len(frames), end.stats
    assert set(end.stats) == set(STAT_KEYS) and all(v >= 0 for v in end.stats.values()), end.stats


ODOMETRY_NOMINAL = {"time_usec": 1_000_000, "frame_id": M.MAV_FRAME_LOCAL_NED, "child_frame_id": M.MAV_FRAME_BODY_FRD,
                    "xyz": [1.0, 2.0, 3.0], "q": [1.0, 0.0, 0.0, 0.0], "velocity": [0.5, 0.0, 0.0],
                    "rates": [0.0, 0.0, 0.1], "reset_counter": 0, "estimator_type": ESTIMATOR_TYPE_SIM_LOCKSTEP,
                    "quality": 100, "src": (VEHICLE_ID, 197)}
small = st.floats(-1e4, 1e4, width=32)


def _unit(q) -> list[float]:
    q = np.array(q, dtype=float)
    n = np.linalg.norm(q)
    return [float(c) for c in q / n] if n > 0.1 else [1.0, 0.0, 0.0, 0.0]


unit_q = st.lists(st.floats(-1, 1, width=32), min_size=4, max_size=4).map(_unit)
#: an arbitrary value for each ODOMETRY field
ODOMETRY_ANY = {
    "time_usec": integers_of("uint64_t"), "frame_id": integers_of("uint8_t"), "child_frame_id": integers_of("uint8_t"),
    "xyz": st.lists(floats32, min_size=3, max_size=3),
    "q": st.one_of(st.lists(floats32, min_size=4, max_size=4), st.lists(st.floats(-1, 1, width=32), min_size=4,
                                                                          max_size=4), st.just([0.0] * 4)),
    "velocity": st.lists(floats32, min_size=3, max_size=3), "rates": st.lists(floats32, min_size=3, max_size=3),
    "reset_counter": integers_of("uint8_t"), "estimator_type": integers_of("uint8_t"),
    "quality": integers_of("int8_t"), "src": st.tuples(integers_of("uint8_t"), integers_of("uint8_t")),
}


@st.composite
def odometry_fields(draw, foreign: bool = True):
    """A plausible ODOMETRY (any finite small values, a unit quaternion) with any subset of its
    fields replaced by arbitrary ones; `foreign` False keeps the vehicle's system id."""
    f = dict(ODOMETRY_NOMINAL, xyz=draw(st.lists(small, min_size=3, max_size=3)), q=draw(unit_q),
             velocity=draw(st.lists(small, min_size=3, max_size=3)), rates=draw(st.lists(small, min_size=3, max_size=3)),
             time_usec=draw(integers_of("uint64_t")), reset_counter=draw(integers_of("uint8_t")))
    keys = [k for k in ODOMETRY_ANY if foreign or k != "src"]
    for key in draw(st.lists(st.sampled_from(keys), unique=True, max_size=4)):
        f[key] = draw(ODOMETRY_ANY[key])
    return f


@budget(ci=200)
@given(f=odometry_fields())
@example(f={"time_usec": 2 ** 64 - 1, "frame_id": M.MAV_FRAME_LOCAL_NED, "child_frame_id": M.MAV_FRAME_BODY_FRD,
            "xyz": [3.4e38, -3.4e38, 0.0], "q": [0.0, 0.0, 0.0, 1.0], "velocity": [0.0] * 3, "rates": [0.0] * 3,
            "reset_counter": 255, "estimator_type": 255, "quality": -1, "src": (VEHICLE_ID, 197)})
@guarded
def test_fuzz_odometry_any_field_values_decode_exactly_or_are_dropped_and_counted(f):
    """ODOMETRY with any field values, packed by pymavlink: a frame from another system is
    'foreign', wrong frames, a non-finite value or |q| far from 1 are 'invalid'; otherwise the
    StateFrame holds exactly the float32 values sent (q renormalised)."""
    end, conn = mavlink_end("autopilot", datagrams=True)
    msg = M.MAVLink_odometry_message(f["time_usec"], f["frame_id"], f["child_frame_id"], *f["xyz"], f["q"],
                                     *f["velocity"], *f["rates"], [math.nan] + [0.0] * 20, [math.nan] + [0.0] * 20,
                                     f["reset_counter"], f["estimator_type"], f["quality"])
    conn.chunks.append(msg.pack(encoder(f["src"])))
    frames = drain(end)
    values = np.array([*f["xyz"], *f["q"], *f["velocity"], *f["rates"]], dtype=np.float32).astype(float)
    nq = float(np.linalg.norm(values[3:7])) if np.all(np.isfinite(values[3:7])) else math.nan
    if f["src"][0] != VEHICLE_ID:
        expected = "foreign"
    elif (f["frame_id"], f["child_frame_id"]) != (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_BODY_FRD):
        expected = "invalid"
    elif not np.all(np.isfinite(values)) or not 0.9 < nq < 1.1:
        expected = "invalid"
    else:
        expected = "rx"
    note(f"odometry: {expected}")
    counted = {k: v for k, v in end.stats.items() if k != "tx" and v}
    assert counted == {expected: 1}, f"expected one {expected!r}, counters {end.stats}"
    if expected != "rx":
        assert frames == []
        return
    (frame,) = frames
    assert_sane_state(frame)
    assert frame.time_usec == f["time_usec"] and frame.epoch == f["reset_counter"]
    assert frame.lockstep == (f["estimator_type"] == ESTIMATOR_TYPE_SIM_LOCKSTEP)
    assert np.array_equal(frame.xi, values[0:3]) and np.array_equal(frame.V, values[7:10])
    assert np.array_equal(frame.Omega, values[10:13])
    assert np.allclose(frame.q, values[3:7] / nq, rtol=0, atol=1e-15)


hil_fields = st.fixed_dictionaries({
    "time_usec": integers_of("uint64_t"),
    "controls": st.lists(floats32, min_size=16, max_size=16),
    "mode": integers_of("uint8_t"),
    "flags": integers_of("uint64_t"),
    "src": st.sampled_from([(VEHICLE_ID, 1)]) | st.tuples(integers_of("uint8_t"), integers_of("uint8_t")),
})


@budget(ci=200)
@given(f=hil_fields)
@guarded
def test_fuzz_hil_actuator_controls_decode_exactly_or_are_dropped_and_counted(f):
    """HIL_ACTUATOR_CONTROLS with any field values (the simulator's side of the link): foreign
    systems and non-finite controls (any of the 16: a finned vehicle reads its output channels
    from all of them) are dropped and counted, the rest decoded exactly."""
    end, conn = mavlink_end("vehicle", datagrams=False)
    msg = M.MAVLink_hil_actuator_controls_message(f["time_usec"], f["controls"], f["mode"], f["flags"])
    conn.chunks.append(msg.pack(encoder(f["src"])))
    frames = drain(end)
    c = np.array(f["controls"], dtype=np.float32).astype(float)
    expected = "foreign" if f["src"][0] != VEHICLE_ID else "rx" if np.all(np.isfinite(c)) else "invalid"
    note(f"hil: {expected}")
    counted = {k: v for k, v in end.stats.items() if k != "tx" and v}
    assert counted == {expected: 1}, f"expected one {expected!r}, counters {end.stats}"
    if expected != "rx":
        assert frames == []
        return
    (frame,) = frames
    assert_sane_actuators(frame)
    assert frame.time_usec == f["time_usec"] and frame.thrust == c[0] and np.array_equal(frame.torque, c[1:4])
    assert np.array_equal(frame.outputs, c)
    assert frame.armed == bool(f["mode"] & M.MAV_MODE_FLAG_SAFETY_ARMED)


# -- Zenoh payloads ------------------------------------------------------------------------------------
REASONS = ("malformed_size", "malformed_crc", "malformed_version", "malformed_flags", "malformed_nonfinite")
doubles = st.one_of(st.sampled_from([math.nan, math.inf, -math.inf, 0.0, 1.0, 1e308, -1e308, 5e-324]), st.floats())
STATE_SIZE, ACTUATOR_SIZE = STATE_STRUCT.size + CRC_STRUCT.size, ACTUATOR_STRUCT.size + CRC_STRUCT.size


@st.composite
def zenoh_layout(draw, layout):
    """A payload of `layout` (version 2) with plausible fields, any subset of them replaced by
    arbitrary values; sealed by its CRC-32, or (sometimes) with the CRC of other bytes or bits
    flipped after sealing."""
    n = 13 if layout is STATE_STRUCT else 4
    header = [VERSION, 0, 0, 0] if layout is STATE_STRUCT else [VERSION, 1, 0]   # version, (epoch,) flags, time
    header[-1] = draw(integers_of("int64_t"))
    floats = draw(st.lists(st.floats(-1e4, 1e4), min_size=n, max_size=n))
    for i in draw(st.lists(st.integers(0, len(header) + n - 1), unique=True, max_size=3)):
        if i < len(header):
            header[i] = draw(integers_of("int64_t" if i == len(header) - 1 else "uint8_t"))
        else:
            floats[i - len(header)] = draw(doubles)
    body = layout.pack(*header, *floats)
    seal_as = draw(st.sampled_from(["sealed", "sealed", "sealed", "crc", "flipped"]))
    if seal_as == "crc":
        return body + CRC_STRUCT.pack(draw(integers_of("uint32_t")))
    payload = seal(body)
    if seal_as == "flipped":
        payload = _mutate(payload, draw(st.lists(st.integers(0, 8 * len(payload) - 1), min_size=1, max_size=3)),
                          None)
    return payload


#: a sealed payload of arbitrary bytes: it passes the CRC, so the checks behind it are reached
sealed_noise = st.one_of(st.binary(min_size=STATE_STRUCT.size, max_size=STATE_STRUCT.size),
                         st.binary(min_size=ACTUATOR_STRUCT.size, max_size=ACTUATOR_STRUCT.size)).map(seal)

zenoh_payloads = st.one_of(
    st.binary(max_size=200),
    st.binary(min_size=STATE_SIZE, max_size=STATE_SIZE),
    st.binary(min_size=ACTUATOR_SIZE, max_size=ACTUATOR_SIZE),
    sealed_noise,
    zenoh_layout(STATE_STRUCT),
    zenoh_layout(ACTUATOR_STRUCT),
)


@budget(ci=400)
@given(payload=zenoh_payloads)
@example(payload=seal(STATE_STRUCT.pack(VERSION, 0, 0, -1, *([0.0] * 13))))
@example(payload=STATE_STRUCT.pack(1, 0, 0, 0, *([0.0] * 13)))       # version 1 (no CRC): a size error
@guarded
def test_fuzz_zenoh_payloads_decode_to_finite_frames_or_a_named_reason(payload):
    """Any payload: decode_state/decode_actuators either return a frame whose every float is
    finite, matching the layout of docs/zenoh-link.md (version 2, CRC-32 of the bytes before
    it), or raise MalformedPayload naming a counter, checked in the order size, CRC, version,
    flags, values; never another exception."""
    for decode, layout, version_at, flags_at in ((decode_state, STATE_STRUCT, 0, 2),
                                                 (decode_actuators, ACTUATOR_STRUCT, 0, 1)):
        size = layout.size + CRC_STRUCT.size
        crc_ok = len(payload) == size and seal(payload[:layout.size]) == payload
        try:
            frame = decode(payload)
        except MalformedPayload as exc:
            note(f"{decode.__name__}: {exc.reason}")
            assert exc.reason in REASONS, exc.reason
            if len(payload) != size:
                assert exc.reason == "malformed_size"
            elif not crc_ok:
                assert exc.reason == "malformed_crc"
            elif payload[version_at] != VERSION:
                assert exc.reason == "malformed_version"
            continue
        note(f"{decode.__name__}: decoded")
        assert crc_ok and payload[version_at] == VERSION and payload[flags_at] & ~1 == 0
        fields = layout.unpack(payload[:layout.size])
        if decode is decode_state:
            assert np.all(np.isfinite(np.concatenate([frame.xi, frame.q, frame.V, frame.Omega])))
            assert (frame.epoch, frame.time_usec, frame.lockstep) == (fields[1], fields[3], bool(fields[2] & 1))
            assert np.array_equal(np.concatenate([frame.xi, frame.q, frame.V, frame.Omega]), fields[4:])
        else:
            assert_sane_actuators(frame)
            assert (frame.time_usec, frame.armed) == (fields[2], bool(fields[1] & 1))
            assert [frame.thrust, *frame.torque] == list(fields[3:])


class _Sample:
    def __init__(self, payload: bytes):
        self.payload = mock.Mock(to_bytes=lambda: payload)


class _Session:
    def __init__(self):
        self.callback = None

    def declare_publisher(self, *args, **kwargs):
        return mock.Mock()

    def declare_subscriber(self, key, callback):
        self.callback = callback
        return mock.Mock()

    def close(self):
        pass


class _Sock:
    """One end of the wake-up socket pair, in memory."""

    def __init__(self, buffer: bytearray):
        self.buffer = buffer

    def setblocking(self, flag):
        pass

    def send(self, data):
        self.buffer.extend(data)

    def recv(self, n):
        out = bytes(self.buffer[:n])
        del self.buffer[:n]
        return out

    def fileno(self):
        return -1

    def close(self):
        pass


def zenoh_end(role: str) -> tuple[ZenohTransport, _Session, bytearray]:
    session, wake = _Session(), bytearray()
    with mock.patch.object(zenoh_link.zenoh, "open", lambda config: session), \
            mock.patch.object(zenoh_link.socket, "socketpair", lambda: (_Sock(wake), _Sock(wake))):
        end = ZenohTransport("tcp/127.0.0.1:7447", role, vehicle_id=VEHICLE_ID)
    return end, session, wake


@budget(ci=150)
@given(role=st.sampled_from(["autopilot", "vehicle"]), payloads=st.lists(zenoh_payloads, max_size=300))
@guarded
def test_fuzz_zenoh_link_counts_every_dropped_payload_by_reason(role, payloads):
    """Payloads through the real subscriber callback: each is either queued (rx) or counted as
    malformed with its reason; the queue keeps the newest 256 with one wake-up byte each, and
    recv hands them over in order, all sane."""
    end, session, wake = zenoh_end(role)
    decode = decode_state if role == "autopilot" else decode_actuators
    good = []
    for p in payloads:
        session.callback(_Sample(p))
        try:
            good.append(decode(p))
        except MalformedPayload:
            pass
    s = end.stats
    assert s["rx"] == len(good) and s["malformed"] == len(payloads) - len(good), s
    assert s["malformed"] == sum(s[r] for r in REASONS), s
    assert s["queue_overflow"] == max(0, len(good) - zenoh_link.QUEUE_LENGTH), s
    kept = good[-zenoh_link.QUEUE_LENGTH:]
    assert len(wake) == len(kept), "one wake-up byte per queued frame"
    got = []
    while (frame := end.recv(0.0)) is not None:
        got.append(frame)
    assert len(got) == len(kept) and not wake
    for frame, want in zip(got, kept):
        assert frame.time_usec == want.time_usec
        (assert_sane_actuators if role == "vehicle" else lambda fr: None)(frame)
    end.close()


# -- the state input ----------------------------------------------------------------------------------
vec3 = st.lists(doubles, min_size=3, max_size=3)
near_unit_q = st.lists(st.floats(-1, 1), min_size=4, max_size=4).map(_unit)
times = st.one_of(st.sampled_from([0, 10_000, 20_000, 40_000, 5_000_000]), st.integers(0, 10 ** 7),
                  integers_of("int64_t"), integers_of("uint64_t"))
#: an arbitrary value for each StateFrame field
STATE_ANY = {"epoch": integers_of("uint8_t"), "xi": vec3, "V": vec3, "Omega": vec3,
             "q": st.one_of(st.lists(doubles, min_size=4, max_size=4),
                            near_unit_q.map(lambda q: [c * (1 + 5e-4) for c in q]),
                            near_unit_q.map(lambda q: [c * (1 + 2e-3) for c in q]))}


@st.composite
def state_frames(draw):
    """A plausible frame (small finite values, unit quaternion, epoch 0 or 1, time stamps that
    repeat and go back) with any subset of its fields replaced by arbitrary values."""
    f = {"epoch": draw(st.sampled_from([0, 1])), "q": draw(near_unit_q),
         **{k: draw(st.lists(st.floats(-1e3, 1e3), min_size=3, max_size=3)) for k in ("xi", "V", "Omega")}}
    for key in draw(st.lists(st.sampled_from(sorted(STATE_ANY)), unique=True, max_size=3)):
        f[key] = draw(STATE_ANY[key])
    return StateFrame(draw(times), f["epoch"], np.array(f["xi"]), np.array(f["q"]), np.array(f["V"]),
                      np.array(f["Omega"]), draw(st.booleans()))


#: wall clocks of arrival: none (a replay), or monotonic times with steps from 0 to minutes
walls = st.one_of(st.none(), st.lists(st.sampled_from([0.0, 1e-3, 0.01, 0.5, 2.0, 100.0]) | st.floats(0, 1e3),
                                      min_size=30, max_size=30).map(lambda steps: list(np.cumsum(steps))))


def still(time_usec: int, lockstep: bool, value: float = 0.0) -> StateFrame:
    """A frame of the vehicle at rest at the origin, its velocities `value`."""
    return StateFrame(time_usec, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.full(3, value),
                      np.full(3, value), lockstep)


@budget(ci=80)
@given(period=st.sampled_from([0.01, 0.1, 1e-4]), frames=st.lists(state_frames(), max_size=30), wall=walls)
# found by the campaign: a frame stamped -2^63 (then taken for a restart), the frames after it far
# ahead of it, got in by the resync, which the property had not been told of
@example(period=0.01, wall=None, frames=[still(0, False), still(-2 ** 63, False), still(0, False, math.nan),
                                         still(0, True), still(1, True), still(10_000, True)])
# a restart that keeps its epoch: the lockstep vehicle re-sends its first state until answered
@example(period=0.01, wall=None, frames=[still(0, True), still(10_000, True), still(5_000_000, True),
                                         still(-2_000_000, True), still(-2_000_000, True), still(-2_000_000, True),
                                         still(-1_990_000, True)])
# a run of future frames does not carry over a restart (here one that kept its epoch)
@example(period=0.01, wall=None, frames=[still(0, True), still(5_000_000, True), still(5_010_000, True),
                                         *[still(-2_000_000, True)] * 3, still(5_020_000, True)])
@guarded
def test_fuzz_state_input_classifies_any_frames_and_counts_every_one(period, frames, wall):
    """Any sequence of frames (NaN, inf, huge, any time stamps and epochs, lockstep or not,
    arriving at any wall times): classify never raises, a non-finite or non-unit frame is
    INVALID and dropped, one stamped later than the vehicle can have run is FUTURE and dropped,
    what is kept is sane, and every frame lands in exactly one counter. A frame further ahead of
    the last kept one than the vehicle can have run is kept only as the RESYNC_FRAMES-th of a
    run of future frames since that one, each within reach of the one before (the vehicle really
    is that far ahead); never alone. Likewise a clock gone back in the same epoch is a restart
    only as the last of such a run of frames gone back (lockstep re-sends counting)."""
    state = StateInput(period=period)
    last_kept, last_wall = None, None
    futures: list[tuple[StateFrame, float | None]] = []      # FUTURE verdicts since the last kept frame
    behind: list[tuple[StateFrame, float | None]] = []       # frames dropped as gone back that far

    def agree(run, resends):
        for (a, a_wall), (b, b_wall) in zip(run, run[1:]):
            later = a.time_usec < b.time_usec or (resends and b.lockstep and a.time_usec == b.time_usec)
            assert a.epoch == b.epoch and later and not beyond(b, a, a_wall, b_wall), \
                ("kept after a run of frames that do not follow one another", run)

    def beyond(frame, ref, ref_wall, now):
        ahead = (frame.time_usec - ref.time_usec) * 1e-6
        if frame.lockstep:
            return ahead > state.restart_jump
        return now is not None and ref_wall is not None and ahead > now - ref_wall + state.restart_jump

    for k, frame in enumerate(frames):
        now = None if wall is None else float(wall[k])
        verdict, kept = state.classify(frame, now)
        note(f"state input: {verdict.value}")
        values = np.concatenate([frame.xi, frame.q, frame.V, frame.Omega])
        finite = bool(np.all(np.isfinite(values)))
        with np.errstate(over="ignore"):
            unit = finite and abs(math.sqrt(float(np.dot(frame.q, frame.q))) - 1.0) <= QUAT_TOLERANCE
        assert (verdict is Verdict.INVALID) == (not unit), (verdict, frame)
        assert (kept is None) == (verdict in (Verdict.INVALID, Verdict.OUT_OF_ORDER, Verdict.FUTURE)), verdict
        gone_back = last_kept is not None and frame.epoch == last_kept.epoch \
            and frame.time_usec < last_kept.time_usec - state.restart_jump * 1e6
        if verdict is Verdict.FUTURE:
            futures.append((frame, now))
        if verdict is Verdict.OUT_OF_ORDER and gone_back:
            behind.append((frame, now))
        if verdict is Verdict.ACCEPTED and last_kept is not None and beyond(frame, last_kept, last_wall, now):
            run = [*futures[-(RESYNC_FRAMES - 1):], (frame, now)]
            assert len(run) == RESYNC_FRAMES, f"a lone frame {frame.time_usec - last_kept.time_usec} µs ahead kept"
            agree(run, resends=False)
        if verdict is Verdict.NEW_EPOCH and frame.epoch == last_kept.epoch:
            run = [*behind[-(RESYNC_FRAMES - 1):], (frame, now)]
            assert gone_back and len(run) == RESYNC_FRAMES, f"a lone frame {frame.time_usec} µs reset the vehicle"
            agree(run, resends=True)
        if kept is not None and verdict is not Verdict.DUPLICATE:
            last_kept, last_wall = kept, now
            futures.clear()
            behind.clear()
        if kept is not None:
            assert_sane_state(kept, mavlink=False)
        c = state.counters
        assert c.accepted + c.duplicate + c.out_of_order + c.future + c.invalid == k + 1, c
        assert c.lost >= 0 and c.epochs <= c.accepted


@budget(ci=60)
@given(fields=st.lists(odometry_fields(foreign=False), max_size=8))
@guarded
def test_fuzz_decoded_odometry_then_state_input_keeps_only_sane_frames(fields):
    """The chain the autopilot runs: ODOMETRY bytes → MAVLink codec → state input. Whatever
    the field values, a frame the state input keeps is finite with a unit quaternion."""
    end, conn = mavlink_end("autopilot", datagrams=True)
    state = StateInput(period=0.01)
    for f in fields:
        msg = M.MAVLink_odometry_message(f["time_usec"], f["frame_id"], f["child_frame_id"], *f["xyz"], f["q"],
                                         *f["velocity"], *f["rates"], [math.nan] * 21, [math.nan] * 21,
                                         f["reset_counter"], f["estimator_type"], f["quality"])
        conn.chunks.append(msg.pack(encoder(f["src"])))
        for frame in drain(end):
            verdict, kept = state.classify(frame)
            if kept is not None:
                assert_sane_state(kept)
    c = state.counters
    assert c.accepted + c.duplicate + c.out_of_order + c.future + c.invalid == end.stats["rx"], (c, end.stats)

