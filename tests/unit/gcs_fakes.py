"""Stand-ins for what the GCS service talks to (its links, the vehicle behind it), shared by the
unit tests of the service, the boot greeting and the mission-protocol fuzzing."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.links.gcs.telemetry import StreamSchedule  # noqa: E402
from autopilot.requests import Outcome  # noqa: E402

GCS = (255, 190)


def wire(msg, src=GCS):
    """`msg` as the service receives it: packed by a ground station `src`, decoded again."""
    buf = msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return M.MAVLink(None).decode(bytearray(buf))


class FakeLink:
    """A GCS link that keeps what is sent; `pack`: pack each message as a real link would, so
    a reply that cannot go on the wire fails the test."""

    def __init__(self, pack: bool = False):
        self.sent: list = []
        self.schedule = StreamSchedule()
        self.last_gcs_heartbeat = None
        self._pack = pack

    def send(self, msg) -> None:
        if self._pack:
            msg.pack(M.MAVLink(None, srcSystem=1, srcComponent=1))
        self.sent.append(msg)

    def of(self, kind: str) -> list:
        return [m for m in self.sent if m.get_type() == kind]

    def texts(self) -> list[str]:
        """STATUSTEXTs, their MAVLink 2 chunks (same id) joined."""
        out: list[str] = []
        last_id = 0
        for m in self.of("STATUSTEXT"):
            if m.id and m.id == last_id:
                out[-1] += m.text
            else:
                out.append(m.text)
            last_id = m.id
        return out


class QuietVehicle:
    """A disarmed vehicle that accepts every request and has no speed limit to report."""

    armed = False

    def handle(self, request):
        return Outcome.ok()

    def max_ref_speed(self):
        return None

    def gain_problem(self, config):
        return None

    def gcs_lost(self, why):
        pass

    def gcs_regained(self):
        pass
