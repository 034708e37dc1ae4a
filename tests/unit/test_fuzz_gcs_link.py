"""Fuzzing a GCS link's intake (autopilot/links/gcs/link.py): the bytes anyone who can reach
the port sends, through the link's own datagram reader or pymavlink's stream reader, and —
when the link signs — through the signing policy (autopilot/links/gcs/signing.py, docs/gcs.md
"Signing").

The link is built with its real constructor over a fake pymavlink connection (no socket): a
udpin/udpout connection whose socket hands over queued datagrams, or a stream (tcp, serial)
whose reads hand over queued chunks. What arrives: frames signed with the link's key, with
another key, unsigned (MAVLink 2 and 1), of any message the service handles and any field
values, from several streams whose signing timestamps start anywhere around the link's and go
back; datagrams of one to three frames, with bits flipped or cut short, replayed, or noise.

The properties on a signed link (not trusted): nothing but RADIO_STATUS gets through unless it
is a frame signed with the link's key, each such frame at most once and, per stream, in
strictly increasing timestamp order (no replay); an address whose datagrams never carried such a
frame never becomes a client that telemetry goes to. On an unsigned or trusted link every
intact frame gets through. On every link: receive never raises, and the counters add up."""

from __future__ import annotations

import os
from unittest import mock

from hypothesis import given
from hypothesis import strategies as st

from fuzzing import GCS, budget, guarded, messages, note

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.links.gcs import link as gcs_link  # noqa: E402
from autopilot.links.gcs.link import GcsLink  # noqa: E402
from autopilot.links.gcs.signing import BOOT_MARGIN, UNSIGNED_ALLOWED  # noqa: E402

KEY = bytes(range(32))
WRONG_KEY = bytes(range(1, 33))
T0 = 300_000 * 100_000          # the link's signing timestamp at start (10 µs units): a few days past 2015
VEHICLE = (1, 1)
ADDRESSES = [("10.0.0.1", 14550), ("10.0.0.2", 14550), ("10.0.0.3", 5760)]


# -- a pymavlink connection without a socket ------------------------------------------------------------
class _Port:
    """The socket of a UDP connection: recvfrom hands over queued (datagram, address) pairs."""

    def __init__(self):
        self.queue: list[tuple[bytes, tuple]] = []
        self.sent: list[tuple[bytes, tuple]] = []

    def recvfrom(self, n):
        if not self.queue:
            raise BlockingIOError
        data, addr = self.queue.pop(0)
        return data[:n], addr

    def sendto(self, buf, addr):
        self.sent.append((bytes(buf), addr))

    def fileno(self):
        return -1

    def close(self):
        pass


class _Udp(mavutil.mavudp):
    def __init__(self, server: bool, sysid: int, compid: int):
        self.port = _Port()
        self.udp_server, self.broadcast = server, False
        self.destination_addr = ("127.0.0.1", 14550)
        self.last_address, self.timeout, self.resolved_destination_addr = None, 0, None
        self.clients, self.clients_last_alive = set(), {}
        mavutil.mavfile.__init__(self, None, "fuzz", source_system=sysid, source_component=compid)


class _Stream(mavutil.mavfile):
    """A tcp or serial connection: each read hands over the next queued chunk."""

    def __init__(self, sysid: int, compid: int):
        self.chunks: list[bytes] = []
        self.written: list[bytes] = []
        mavutil.mavfile.__init__(self, None, "fuzz", source_system=sysid, source_component=compid)

    def recv(self, n=None):
        return self.chunks.pop(0) if self.chunks else b""

    def write(self, buf):
        self.written.append(bytes(buf))

    def close(self):
        pass


def make_link(kind: str, signing: str) -> tuple[GcsLink, mavutil.mavfile]:
    """kind: udpin, udpout or tcp; signing: none, key (the link signs) or trusted (--gcs-trusted)."""
    conn = _Udp(kind == "udpin", *VEHICLE) if kind != "tcp" else _Stream(*VEHICLE)
    with mock.patch.object(gcs_link.mavutil, "mavlink_connection", lambda *a, **k: conn):
        link = GcsLink(f"{kind}:127.0.0.1:14550", *VEHICLE, signing_key=None if signing == "none" else KEY,
                       signing_timestamp=T0, trusted=signing == "trusted")
    return link, conn


# -- what arrives ----------------------------------------------------------------------------------------
class _Sink:
    def write(self, buf):
        pass


#: what a ground station or anyone on the link may send: the service's messages, mission
#: traffic, SETUP_SIGNING, and RADIO_STATUS (the one message a signed link takes unsigned)
SENT_MESSAGES = [M.MAVLink_heartbeat_message, M.MAVLink_command_long_message, M.MAVLink_command_int_message,
                 M.MAVLink_set_mode_message, M.MAVLink_param_set_message, M.MAVLink_param_request_list_message,
                 M.MAVLink_mission_count_message, M.MAVLink_mission_item_int_message,
                 M.MAVLink_mission_clear_all_message, M.MAVLink_setup_signing_message,
                 M.MAVLink_set_position_target_local_ned_message, M.MAVLink_radio_status_message]
#: where a stream's signing timestamp starts against the link's: far behind, just beyond or within
#: the minute a new stream may lag, level, ahead
STARTS = [-10 * BOOT_MARGIN, -BOOT_MARGIN - 1, -BOOT_MARGIN + 1, -1, 0, 1, 10 ** 6]


@st.composite
def frames(draw, streams: dict):
    """(bytes, signer) of one frame: signer is "key", "wrong" (another key), "v2" or "v1" (unsigned)."""
    msg = draw(st.sampled_from(SENT_MESSAGES).flatmap(messages))
    v1 = ["v1"] if msg.id < 256 else []                     # MAVLink 1 frames carry 8-bit message ids
    signer = draw(st.sampled_from(["key", "key", "key", "wrong", "v2", *v1]))
    if signer == "v1":
        return bytes(msg.pack(M.MAVLink(_Sink(), srcSystem=GCS[0], srcComponent=GCS[1]), force_mavlink1=True)), signer
    stream = draw(st.sampled_from([(255, 190, 0), (255, 190, 1), (250, 1, 0)]))
    mav = streams.get((signer, stream))
    if mav is None:
        mav = streams[(signer, stream)] = M.MAVLink(_Sink(), srcSystem=stream[0], srcComponent=stream[1])
        if signer != "v2":
            mav.signing.secret_key = KEY if signer == "key" else WRONG_KEY
            mav.signing.sign_outgoing, mav.signing.link_id = True, stream[2]
            mav.signing.timestamp = T0 + draw(st.sampled_from(STARTS) | st.integers(-2 * BOOT_MARGIN, BOOT_MARGIN))
    if signer != "v2" and draw(st.integers(0, 9)) == 0:           # the sender's clock goes back (or a forger's)
        mav.signing.timestamp = max(0, mav.signing.timestamp - draw(st.sampled_from([1, 2, 100, BOOT_MARGIN])))
    return bytes(msg.pack(mav)), signer


def _mutate(data: bytes, flips: list[int], cut: int | None) -> bytes:
    out = bytearray(data)
    for bit in flips:
        out[(bit // 8) % len(out)] ^= 1 << (bit % 8)
    return bytes(out[:cut] if cut is not None else out)


@st.composite
def traffic(draw):
    """(datagrams, the frames signed with the link's key): each datagram is (bytes, address,
    the frames it holds intact and their signers); a mutated datagram or noise holds none said
    intact (though a frame its mutation missed may still be whole)."""
    streams: dict = {}
    out, signed = [], set()
    for _ in range(draw(st.integers(1, 12))):
        how = draw(st.sampled_from(["frames", "frames", "frames", "mutated", "replay", "noise"]))
        addr = draw(st.sampled_from(ADDRESSES))
        if how == "replay" and out:
            data, _, held = draw(st.sampled_from(out))
            out.append((data, addr, held))
            continue
        if how == "noise" or how == "replay":
            data = draw(st.binary(max_size=300) | st.binary(max_size=300).map(lambda b: b"\xfd" + b))
            out.append((data, addr, []))
            continue
        held = draw(st.lists(frames(streams), min_size=1, max_size=3))
        signed |= {f for f, signer in held if signer == "key"}
        data = b"".join(f for f, _ in held)
        if how == "mutated":
            data = _mutate(data, draw(st.lists(st.integers(0, 8 * len(data) - 1), min_size=1, max_size=4)),
                           draw(st.none() | st.integers(0, len(data) - 1)))
            held = []
        out.append((data, addr, held))
    return out, signed


def signature_timestamp(buf: bytes) -> tuple[tuple[int, int, int], int]:
    """The stream (link id, system, component) and timestamp of a signed frame."""
    return (buf[-13], buf[5], buf[6]), int.from_bytes(buf[-12:-6], "little")


def msg_id(buf: bytes) -> int:
    return int.from_bytes(buf[7:10], "little") if buf[0] == 0xFD else buf[5]


class SignedModel:
    """What a signed link must do with each frame (docs/gcs.md, "Signing"): a frame signed with
    its key is taken if its timestamp is past the last taken on its stream (link id, system,
    component) or, for a new stream, no more than a minute behind the link's own timestamp,
    which follows the latest taken; RADIO_STATUS is taken whatever its signature; nothing else."""

    def __init__(self, key_frames: set[bytes]):
        self.key_frames = key_frames
        self.last: dict = {}
        self.timestamp = T0
        self.delivered: set[bytes] = set()

    def took(self, got: list) -> None:
        """Check what the link took (safety, whatever the datagram held) and follow its state."""
        for msg in got:
            buf = bytes(msg.get_msgbuf())
            if msg.get_msgId() in UNSIGNED_ALLOWED and not getattr(msg, "_signed", False):
                note("signed link: RADIO_STATUS unsigned")
                continue
            assert getattr(msg, "_signed", False), f"an unsigned {msg.get_type()} got through a signed link"
            assert buf in self.key_frames, f"a {msg.get_type()} not signed with the link's key got through"
            assert buf not in self.delivered, f"a replayed signed {msg.get_type()} got through"
            stream, ts = signature_timestamp(buf)
            assert ts > self.last.get(stream, -1), f"stream {stream}: timestamp {ts} after {self.last.get(stream)}"
            assert stream in self.last or ts + BOOT_MARGIN >= self.timestamp, \
                "a new stream more than a minute behind got through"
            self.last[stream] = ts
            self.timestamp = max(self.timestamp, ts)
            self.delivered.add(buf)
            note(f"signed link: signed {msg.get_type()}")

    def expect(self, held: list) -> list[bytes]:
        """The frames of an intact datagram the link must take, in order (liveness: a fresh
        signed frame is not refused); the state is followed by `took`."""
        last, timestamp, out = dict(self.last), self.timestamp, []
        for buf, signer in held:
            fresh = False
            if signer == "key":
                stream, ts = signature_timestamp(buf)
                fresh = ts > last[stream] if stream in last else ts + BOOT_MARGIN >= timestamp
                if fresh:
                    last[stream], timestamp = ts, max(timestamp, ts)
            if fresh or msg_id(buf) in UNSIGNED_ALLOWED:
                out.append(buf)
        return out


@budget(ci=40)
@given(kind=st.sampled_from(["udpin", "udpout"]), signing=st.sampled_from(["key", "key", "trusted", "none"]),
       sent=traffic())
@guarded
def test_fuzz_udp_link_takes_only_what_its_signing_policy_admits(kind, signing, sent):
    """Datagrams from several addresses, one receive per datagram: on a signed link only
    RADIO_STATUS and fresh frames signed with its key get through, and only an address that sent
    one of those becomes a udpin client; on an unsigned or trusted link every intact frame does."""
    link, conn = make_link(kind, signing)
    datagrams, key_frames = sent
    model = SignedModel(key_frames)
    admitted_from: set = set()
    total = 0
    for data, addr, held in datagrams:
        conn.port.queue.append((data, addr))
        expected = model.expect(held) if signing == "key" else [f for f, _ in held]
        got = link.receive()
        total += len(got)
        assert not conn.port.queue, "one datagram, one receive: it was read"
        bufs = [bytes(m.get_msgbuf()) for m in got]
        if held:
            assert bufs == expected, f"{signing} link: took {len(bufs)} frames of an intact datagram, " \
                                     f"not the {len(expected)} it should"
        if signing == "key":
            model.took(got)
            if any(getattr(m, "_signed", False) for m in got):
                admitted_from.add(addr)
        elif got:
            admitted_from.add(addr)
    assert link.stats["rx"] == total and all(v >= 0 for v in link.stats.values()), link.stats
    if kind == "udpin":
        assert conn.clients <= admitted_from, f"clients {conn.clients}, admitted from {admitted_from}"
    if signing == "key":
        assert link.signing_counts()["good"] == len(model.delivered)


@budget(ci=40)
@given(signing=st.sampled_from(["key", "key", "trusted", "none"]), sent=traffic(), data=st.data())
@guarded
def test_fuzz_stream_link_takes_only_what_its_signing_policy_admits(signing, sent, data):
    """The same traffic as one byte stream (tcp, serial) cut into arbitrary chunks, read by
    pymavlink's stream reader: the same policy on a signed link, never an exception."""
    link, conn = make_link("tcp", signing)
    datagrams, key_frames = sent
    stream = b"".join(d for d, _, _ in datagrams)
    cuts = sorted(data.draw(st.lists(st.integers(0, len(stream)), max_size=8), label="cuts"))
    conn.chunks = [stream[a:b] for a, b in zip([0, *cuts], [*cuts, len(stream)]) if b > a]
    model = SignedModel(key_frames)
    got, total = [], 0
    for _ in range(len(conn.chunks) + len(stream) // 8 + 2):       # enough receives to drain it all
        batch = link.receive()
        total += len(batch)
        got += batch
        if not conn.chunks and not batch:
            break
    if signing == "key":
        model.took(got)
    assert link.stats["rx"] == total and all(v >= 0 for v in link.stats.values()), link.stats
