"""Vehicle side of the MAVLink mission protocol as a transport-free state machine.

`handle(msg, now)` takes one received message and returns the replies; `poll(now)` returns
the re-sent requests and cancellations due at wall-clock time `now` (s). Every reply is
addressed to the requester (target_system/component = its source), and the caller sends it
on the link the request came on. Sequences follow mavlink.io "Mission Protocol":

upload    MISSION_COUNT → MISSION_REQUEST_INT(0..n−1) ⇄ MISSION_ITEM_INT → MISSION_ACK(result)
download  MISSION_REQUEST_LIST → MISSION_COUNT; MISSION_REQUEST_INT/REQUEST(i) → MISSION_ITEM_INT; ← MISSION_ACK
clear     MISSION_CLEAR_ALL → MISSION_ACK;  set current  MISSION_SET_CURRENT → MISSION_CURRENT (or STATUSTEXT)

An upload is validated as a whole once its last item arrives; only then does the mission
in force change (atomic upload). Any failure (rejection, timeout, cancel) leaves it as it was.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field
from typing import Callable, Sequence

from autopilot.mission.items import MISSION_TYPE_MISSION, Mission, MissionItem, mavlink2
from autopilot.mission.validation import Ok, Rejection

M = mavlink2
Validator = Callable[[Sequence[MissionItem]], "Ok | Rejection"]
#: called with the newly accepted mission (already validated); return None to install it or a
#: sentence to refuse it (→ MAV_MISSION_DENIED), e.g. when the store cannot be written.
AcceptHook = Callable[[Mission], "str | None"]
#: called with a new current seq; return None if done or a sentence why not.
SetCurrentHook = Callable[[int], "str | None"]

STATUSTEXT_LEN = 50


@dataclass(frozen=True)
class ProtocolSettings:
    """Timeouts (wall clock, s) and retries; mavlink.io recommends 1.5 s, 0.25 s for items, 5 retries.
    The vehicle re-requests an item after `item_timeout_s` (generous: a slow client must succeed)."""

    item_timeout_s: float = 1.0
    download_timeout_s: float = 5.0       # idle time after which a download is forgotten
    max_retries: int = 5
    max_items: int = 500


class TransferState(enum.Enum):
    IDLE = "idle"
    RECEIVING = "receiving"     # upload in progress
    SENDING = "sending"         # download in progress


@dataclass
class _Upload:
    peer: tuple[int, int]
    count: int
    items: list[MissionItem] = field(default_factory=list)
    deadline: float = 0.0
    retries: int = 0


def statustext(severity: int, text: str) -> list:
    """STATUSTEXT messages for `text`, split in 50-character chunks (MAVLink 2 id/chunk_seq)."""
    if len(text) <= STATUSTEXT_LEN:
        return [M.MAVLink_statustext_message(severity, text.encode(), 0, 0)]
    chunks = [text[i:i + STATUSTEXT_LEN] for i in range(0, len(text), STATUSTEXT_LEN)]
    ident = (hash(text) & 0xFFFE) + 1
    return [M.MAVLink_statustext_message(severity, c.encode(), ident, k) for k, c in enumerate(chunks)]


class MissionProtocol:
    """One instance per vehicle (all GCS links share it: one upload at a time)."""

    def __init__(self, validator: Validator, mission: Mission | None = None,
                 on_accept: AcceptHook | None = None, on_set_current: SetCurrentHook | None = None,
                 system_id: int = 1, component_id: int = 1, settings: ProtocolSettings = ProtocolSettings()):
        self.validator = validator
        self.mission = mission or Mission()
        self.on_accept = on_accept
        self.on_set_current = on_set_current
        self.system_id = system_id
        self.component_id = component_id
        self.settings = settings
        self.current_seq = 0
        self.last_rejection: Rejection | None = None
        self._upload: _Upload | None = None
        self._download: tuple[tuple[int, int], float] | None = None   # (peer, deadline)
        self._last_upload: tuple[tuple[int, int], int, int, bytes] | None = None  # (peer, last seq, result, its key)

    # -- state ---------------------------------------------------------------------------
    @property
    def state(self) -> TransferState:
        if self._upload is not None:
            return TransferState.RECEIVING
        if self._download is not None:
            return TransferState.SENDING
        return TransferState.IDLE

    def current_message(self, mission_state: int | None = None):
        """MISSION_CURRENT for the mission in force (also what telemetry streams)."""
        if mission_state is None:
            mission_state = M.MISSION_STATE_NO_MISSION if not self.mission else M.MISSION_STATE_NOT_STARTED
        return M.MAVLink_mission_current_message(self.current_seq, len(self.mission), mission_state, 0)

    # -- helpers ---------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.system_id) and tc in (0, self.component_id)

    @staticmethod
    def _peer(msg, source) -> tuple[int, int]:
        if source is not None:
            return source
        return msg.get_srcSystem(), msg.get_srcComponent()

    @staticmethod
    def _ack(peer, result: int, mission_type: int = MISSION_TYPE_MISSION):
        return M.MAVLink_mission_ack_message(peer[0], peer[1], result, mission_type)

    def _request(self, up: _Upload, now: float):
        up.deadline = now + self.settings.item_timeout_s
        return M.MAVLink_mission_request_int_message(up.peer[0], up.peer[1], len(up.items), MISSION_TYPE_MISSION)

    def _install(self, peer, items: Sequence[MissionItem], cleared: bool = False) -> list:
        """Validate and install; the MISSION_ACK (and a STATUSTEXT on failure)."""
        verdict = self.validator(items)
        if isinstance(verdict, Rejection):
            self.last_rejection = verdict
            return [self._ack(peer, verdict.result)] + statustext(M.MAV_SEVERITY_WARNING,
                                                                  f"Mission rejected: {verdict.message}")
        reason = self.on_accept(verdict.mission) if self.on_accept is not None else None
        if reason is not None:
            return [self._ack(peer, M.MAV_MISSION_DENIED)] + statustext(M.MAV_SEVERITY_WARNING,
                                                                        f"Mission refused: {reason}")
        self.mission = verdict.mission
        self.current_seq = 0
        self.last_rejection = None
        self._last_upload = None     # a repeated final ACK may only confirm the mission in force
        text = "Mission cleared" if cleared or not items else f"Mission accepted: {len(items)} items"
        return [self._ack(peer, M.MAV_MISSION_ACCEPTED)] + statustext(M.MAV_SEVERITY_INFO, text)

    # -- entry points ----------------------------------------------------------------------
    def handle(self, msg, now: float, source: tuple[int, int] | None = None) -> list:
        """Replies to one received message (empty for messages that are not ours)."""
        kind = msg.get_type()
        handler = _HANDLERS.get(kind)
        if handler is None or not self._for_us(msg):
            return []
        return handler(self, msg, now, self._peer(msg, source))

    def poll(self, now: float) -> list:
        """Re-requests and cancellations due at `now`."""
        out = []
        up = self._upload
        if up is not None and now >= up.deadline:
            if up.retries < self.settings.max_retries:
                up.retries += 1
                out.append(self._request(up, now))
            else:
                self._upload = None
                out.append(self._ack(up.peer, M.MAV_MISSION_OPERATION_CANCELLED))
                out += statustext(M.MAV_SEVERITY_WARNING,
                                  f"Mission upload timed out at item {len(up.items)} of {up.count}; "
                                  f"previous mission kept")
        if self._download is not None and now >= self._download[1]:
            self._download = None
        return out

    # -- upload ----------------------------------------------------------------------------
    def _on_count(self, msg, now, peer):
        mt = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mt != MISSION_TYPE_MISSION:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)]
        if self._last_upload is not None and self._last_upload[0] == peer:
            self._last_upload = None     # the station has moved on: its items now belong to this transfer
        up = self._upload
        if up is not None and up.peer != peer:
            return [self._ack(peer, M.MAV_MISSION_DENIED)] + statustext(
                M.MAV_SEVERITY_WARNING, "Mission upload refused: another upload is in progress")
        if up is not None and up.count == msg.count and not up.items:
            return [self._request(up, now)]          # our first request was lost: the GCS retries
        self._upload = None
        if msg.count == 0:
            return self._install(peer, [], cleared=True)
        if msg.count > self.settings.max_items:
            return [self._ack(peer, M.MAV_MISSION_NO_SPACE)] + statustext(
                M.MAV_SEVERITY_WARNING, f"Mission of {msg.count} items exceeds {self.settings.max_items}")
        self._upload = _Upload(peer, msg.count)
        return [self._request(self._upload, now)]

    def _on_item(self, msg, now, peer):
        up = self._upload
        if up is None:
            last = self._last_upload
            if last is not None and last[0] == peer and last[1] == msg.seq and \
                    MissionItem.from_message(msg).key() == last[3]:
                return [self._ack(peer, last[2])]    # our final ACK was lost: repeat it
            return [self._ack(peer, M.MAV_MISSION_ERROR, getattr(msg, "mission_type", MISSION_TYPE_MISSION))]
        if up.peer != peer:
            return [self._ack(peer, M.MAV_MISSION_DENIED)]
        if msg.seq != len(up.items):
            return [self._request(up, now)]          # out of sequence: dropped, re-request the expected one
        up.items.append(MissionItem.from_message(msg))
        up.retries = 0
        if len(up.items) < up.count:
            return [self._request(up, now)]
        self._upload = None
        out = self._install(peer, up.items)
        self._last_upload = (peer, up.count - 1, out[0].type, up.items[-1].key())   # the same last item again
        return out

    # -- download --------------------------------------------------------------------------
    def _on_request_list(self, msg, now, peer):
        mt = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mt in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            return [M.MAVLink_mission_count_message(peer[0], peer[1], 0, mt)]
        if mt != MISSION_TYPE_MISSION:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)]
        n = len(self.mission)
        self._download = (peer, now + self.settings.download_timeout_s) if n else None
        return [M.MAVLink_mission_count_message(peer[0], peer[1], n, MISSION_TYPE_MISSION)]

    def _on_request(self, msg, now, peer):
        mt = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mt != MISSION_TYPE_MISSION:
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)]
        if not 0 <= msg.seq < len(self.mission):
            return [self._ack(peer, M.MAV_MISSION_INVALID_SEQUENCE)]
        self._download = (peer, now + self.settings.download_timeout_s)
        return [self.mission[msg.seq].to_message(peer[0], peer[1])]

    def _on_ack(self, msg, now, peer):
        if self._download is not None and self._download[0] == peer:
            self._download = None
        elif self._upload is not None and self._upload.peer == peer:
            self._upload = None                      # the GCS cancelled its upload
        return []

    # -- clear / set current ---------------------------------------------------------------
    def _on_clear(self, msg, now, peer):
        mt = getattr(msg, "mission_type", MISSION_TYPE_MISSION)
        if mt in (M.MAV_MISSION_TYPE_FENCE, M.MAV_MISSION_TYPE_RALLY):
            return [self._ack(peer, M.MAV_MISSION_ACCEPTED, mt)]     # nothing stored for these
        if mt not in (MISSION_TYPE_MISSION, M.MAV_MISSION_TYPE_ALL):
            return [self._ack(peer, M.MAV_MISSION_UNSUPPORTED, mt)]
        if self._upload is not None and self._upload.peer != peer:
            return [self._ack(peer, M.MAV_MISSION_DENIED, mt)]
        self._upload = None
        out = self._install(peer, [], cleared=True)
        if mt != MISSION_TYPE_MISSION:
            out[0] = self._ack(peer, out[0].type, mt)
        return out

    def _on_set_current(self, msg, now, peer):
        seq = msg.seq
        if not 0 <= seq < len(self.mission):
            return statustext(M.MAV_SEVERITY_WARNING,
                              f"Set current item {seq} failed: the mission has {len(self.mission)} items")
        reason = self.on_set_current(seq) if self.on_set_current is not None else None
        if reason is not None:
            return statustext(M.MAV_SEVERITY_WARNING, f"Set current item {seq} failed: {reason}")
        self.current_seq = seq
        return [self.current_message()]


_HANDLERS = {
    "MISSION_COUNT": MissionProtocol._on_count,
    "MISSION_ITEM_INT": MissionProtocol._on_item,
    "MISSION_ITEM": MissionProtocol._on_item,
    "MISSION_REQUEST_LIST": MissionProtocol._on_request_list,
    "MISSION_REQUEST_INT": MissionProtocol._on_request,
    "MISSION_REQUEST": MissionProtocol._on_request,
    "MISSION_ACK": MissionProtocol._on_ack,
    "MISSION_CLEAR_ALL": MissionProtocol._on_clear,
    "MISSION_SET_CURRENT": MissionProtocol._on_set_current,
}
