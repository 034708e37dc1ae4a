"""One ground-station link: a pymavlink connection with non-blocking reads and a .tlog.

The connection string is pymavlink's (udpout:HOST:PORT — where QGroundControl and MAVProxy
listen —, udpin:HOST:PORT, tcp:HOST:PORT, tcpin:HOST:PORT, a serial device). pymavlink does
all framing and CRC; the link only hands messages in and out, remembers when it last saw a
GCS HEARTBEAT (wall clock) and keeps its own telemetry schedule and message intervals:
MAV_CMD_SET_MESSAGE_INTERVAL applies to the link it came on (MAVLink message-rates guide).

The tlog is pymavlink's format — each frame prefixed by its time as a big-endian 64-bit count
of microseconds since the Unix epoch — for traffic in both directions on every link, so
`mavlogdump.py FILE.tlog` reads it. Its clock is the owner's: the autopilot stamps frames with
the vehicle's time (docs/gcs.md, "Time base"), so a log of a fast lockstep run plots in
simulated time.
"""

from __future__ import annotations

import os
import struct
import time
from pathlib import Path
from typing import Callable

os.environ.setdefault("MAVLINK20", "1")

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from autopilot.links.gcs.telemetry import StreamSchedule  # noqa: E402

_TLOG_STAMP = struct.Struct(">Q")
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

    def __init__(self, url: str, sysid: int, compid: int, tlog: Tlog | None = None):
        self.url = url
        self.conn = mavutil.mavlink_connection(url, source_system=sysid, source_component=compid,
                                               dialect="common", autoreconnect=True)
        # MAVLink 2 framing on the wire whatever the peer speaks first.
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=sysid, srcComponent=compid)
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self.tlog = tlog
        self.schedule = StreamSchedule()           # its telemetry streams and their intervals
        self.last_gcs_heartbeat: float | None = None   # time.monotonic()
        self.gcs_lost = False
        self.stats = {"rx": 0, "tx": 0, "bad": 0, "send_errors": 0}

    def fileno(self) -> int | None:
        try:
            return self.conn.fd if self.conn.fd is not None else self.conn.port.fileno()
        except (AttributeError, OSError):
            return None

    def receive(self):
        """Every complete message readable now (never blocks); BAD_DATA is counted, not returned."""
        out = []
        while True:
            try:
                msg = self.conn.recv_msg()
            except (OSError, ValueError):
                break
            if msg is None:
                break
            if msg.get_type() == "BAD_DATA":
                self.stats["bad"] += 1
                continue
            self.stats["rx"] += 1
            if self.tlog is not None:
                self.tlog.write(msg.get_msgbuf())
            out.append(msg)
        return out

    def send(self, msg) -> None:
        """Pack (sequence, system and component ids from this link) and send one message."""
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
