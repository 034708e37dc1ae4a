"""One ground-station link: a pymavlink connection with non-blocking reads and a .tlog.

The connection string is pymavlink's (udpout:HOST:PORT — where QGroundControl and MAVProxy
listen —, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, a serial device). pymavlink does
all framing and CRC; the link only hands messages in and out, remembers when it last saw a
GCS HEARTBEAT (wall clock) and keeps its own telemetry schedule and message intervals:
MAV_CMD_SET_MESSAGE_INTERVAL applies to the link it came on (MAVLink message-rates guide).

A link may sign (MAVLink 2 signing, autopilot.links.gcs.signing): then only signed frames (and
RADIO_STATUS) get through, and on a udpin link only a sender whose frames got through becomes
a client that telemetry goes to. A trusted link (`--gcs-trusted`) signs what it sends but
takes unsigned frames, as ArduPilot's USB link does.

UDP datagrams are read here, at most MAX_DATAGRAMS per wake-up, so a flooded link can neither
hold up the event loop nor starve the other links; a datagram that does not start with a
MAVLink magic byte is dropped before any parsing.

The tlog is pymavlink's format — each frame prefixed by its time as a big-endian 64-bit count
of microseconds since the Unix epoch — for traffic in both directions on every link, so
`mavlogdump.py FILE.tlog` reads it. Its clock is the owner's: the autopilot stamps frames with
the vehicle's time (docs/gcs.md, "Time base"), so a log of a fast lockstep run plots in
simulated time.
"""

from __future__ import annotations

import struct
import time
from pathlib import Path
from typing import Callable


from autopilot.mav import mavlink2, mavutil

from autopilot.links.gcs.signing import UNSIGNED_ALLOWED, SignedMAVLink, allow_unsigned
from autopilot.links.gcs.telemetry import StreamSchedule

_TLOG_STAMP = struct.Struct(">Q")
MAX_DATAGRAMS = 64          # per wake-up and link
MAX_MESSAGES = 256          # per wake-up on a stream link (tcp, serial)
MAVLINK_MAGIC = frozenset({0xFD, 0xFE})
UDP_MAX = 65535
DEFAULT_GCS_URL = "udpout:127.0.0.1:14550"
"""Where QGroundControl and MAVProxy listen by default."""


class Tlog:
    """Append-only .tlog shared by all links (one writer per process); `clock()`: s since the
    Unix epoch for each frame's stamp."""

    def __init__(self, path: Path, clock: Callable[[], float] = time.time):
        self._f = open(path, "wb")
        self._clock = clock

    def write(self, buf: bytes) -> None:
        self._f.write(_TLOG_STAMP.pack(int(self._clock() * 1e6)) + buf)

    def flush(self) -> None:
        self._f.flush()

    def close(self) -> None:
        self._f.close()


class GcsLink:
    """A MAVLink 2 connection toward one or more ground stations."""

    def __init__(self, url: str, sysid: int, compid: int, tlog: Tlog | None = None, *,
                 signing_key: bytes | None = None, signing_timestamp: int | None = None, link_id: int = 0,
                 trusted: bool = False):
        self.url = url
        self.trusted = trusted
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                               dialect="common", autoreconnect=True)
        # MAVLink 2 framing on the wire whatever the peer speaks first.
        self.conn.mav = SignedMAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self.link_id = link_id
        self.tlog = tlog
        self.schedule = StreamSchedule()           # its telemetry streams and their intervals
        self.last_gcs_heartbeat: float | None = None   # time.monotonic()
        self.gcs_lost = False
        self.stats = {"rx": 0, "tx": 0, "bad": 0, "garbage": 0, "send_errors": 0}
        self._udp = self.conn if isinstance(self.conn, mavutil.mavudp) else None
        if signing_key is not None:
            self.set_signing(signing_key, signing_timestamp)

    # -- signing -------------------------------------------------------------------------
    def set_signing(self, key: bytes | None, timestamp: int | None = None) -> None:
        """Sign with `key` from now on (None: stop signing, take everything)."""
        if key is None:
            self.mav.signing.secret_key = None
            self.mav.signing.sign_outgoing = False
            return
        accept = (lambda mav, msg_id: True) if self.trusted else allow_unsigned
        self.conn.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=accept,
                                initial_timestamp=timestamp, link_id=self.link_id)

    @property
    def signing(self) -> bool:
        return self.mav.signing.secret_key is not None

    @property
    def signing_timestamp(self) -> int:
        return self.mav.signing.timestamp

    def signing_counts(self) -> dict[str, int]:
        s = self.mav.signing
        return {"good": s.goodsig_count, "bad_signature": s.badsig_count, "unsigned_allowed": s.unsigned_count,
                "rejected": s.reject_count}

    # -- receiving -----------------------------------------------------------------------
    def fileno(self) -> int | None:
        try:
            return self.conn.fd if self.conn.fd is not None else self.conn.port.fileno()
        except (AttributeError, OSError):
            return None

    def receive(self):
        """The messages readable now, at most MAX_DATAGRAMS datagrams (UDP) or MAX_MESSAGES
        messages per call (never blocks); BAD_DATA and garbage are counted, not returned."""
        if self._udp is not None:
            return self._receive_datagrams()
        out = []
        for _ in range(MAX_MESSAGES):
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            self._take(msg, out)
        return out

    def _receive_datagrams(self) -> list:
        udp, out = self._udp, []
        for _ in range(MAX_DATAGRAMS):
            try:
                data, addr = udp.port.recvfrom(UDP_MAX)
            except (BlockingIOError, InterruptedError):
                break
            except OSError:
                break
            if not data or data[0] not in MAVLINK_MAGIC:
                self.stats["garbage"] += 1
                continue
            msgs = self.mav.parse_buffer(data) or []
            if self.mav.buf_len() > 0:             # a datagram holds whole frames: drop a truncated one
                self.stats["bad"] += 1
                self.mav.buf = bytearray()
                self.mav.buf_index = 0
                self.mav.expected_length = mavlink2.HEADER_LEN_V1 + 2
            before = len(out)
            for msg in msgs:
                self._take(msg, out)
            if any(self._admits(m) for m in out[before:]):   # it sent something that got through: answer it
                if udp.udp_server:
                    udp.clients.add(addr)
                    udp.clients_last_alive[addr] = time.time()
                elif udp.broadcast:
                    udp.last_address = addr
        return out

    def _admits(self, msg) -> bool:
        """Whether a message makes its sender a client: anything on an unsigned or trusted link,
        a signed frame (not an unsigned RADIO_STATUS) on a signed one."""
        return (not self.signing or self.trusted or getattr(msg, "_signed", False)
                or msg.get_msgId() not in UNSIGNED_ALLOWED)

    def _take(self, msg, out: list) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA" or kind.startswith("UNKNOWN_"):
            # pymavlink cannot check the CRC of an id it does not know: noise that parses as one
            self.stats["bad"] += 1
            return
        self.stats["rx"] += 1
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())
        out.append(msg)

    def send(self, msg) -> None:
        """Pack (sequence, system and component ids from this link; signed if it signs) and send."""
        try:
            self.mav.send(msg)
        except OSError:
            self.stats["send_errors"] += 1
            return
        self.stats["tx"] += 1
        if self.tlog is not None:
            self.tlog.write(msg.get_msgbuf())

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass
