"""The ground-station service: what the vehicle answers on its GCS links, and when.

It owns the GCS links' protocol work — heartbeat, telemetry streams and their intervals,
commands with COMMAND_ACK, the parameter protocol, PING, the MAVLink FTP NAK, STATUSTEXT,
GCS heartbeat-loss detection and the mission protocol's routing — and nothing about flying:
it decodes what a ground station asks into the typed requests of autopilot.requests and hands
them to a `VehicleControl` (the supervisor), whose `Outcome` it turns into COMMAND_ACK and
STATUSTEXT; it knows no modes. Every reading comes through the `Snapshot` the process builds.
All times here are wall-clock seconds (time.monotonic), whatever clock the control loops run on.

A reply goes back on the link its request came on; PARAM_VALUE after a PARAM_SET and
STATUSTEXT go to every link (MAVLink parameter protocol: "broadcast" so every GCS stays in step).

A command the vehicle answers later (one that plans a mission: `Outcome.pending`) follows the
MAVLink command protocol for long-running commands: COMMAND_ACK MAV_RESULT_IN_PROGRESS at once
and again every IN_PROGRESS_REPEAT s or PROGRESS_PERIOD s after the progress changed (the
percentage of the items planned; 255 before the planner said), then one final COMMAND_ACK,
ACCEPTED or FAILED with the STATUSTEXT saying why (docs/autopilot.md, "Commands that plan").
"""

from __future__ import annotations

import logging
import math
import struct
import unicodedata
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from autopilot.mav import mavlink2

from autopilot.config import AutopilotConfig
from autopilot.links.gcs import telemetry
from autopilot.links.gcs.link import GcsLink
from autopilot.links.gcs.signing import is_disable_key
from autopilot.links.gcs.params import BY_NAME, PARAMS, ParamTable, save_overrides
from autopilot.links.gcs.telemetry import STREAM_BY_ID, STREAM_IDS, Snapshot
from autopilot.mission.progress import ProgressEvent, ProgressKind
from autopilot.requests import (Arm, ChangeSpeed, Disarm, Event, GuidedPosition, GuidedVelocity, Outcome,
                                Request, ReturnToLaunch, SetMode, Severity, StartMission)

M = mavlink2
log = logging.getLogger("auv.gcs")
STATUSTEXT_LEN = 50
FTP_HEADER = struct.Struct("<HBBBBBBI")   # seq, session, opcode, size, req_opcode, burst_complete, padding, offset
FTP_OPEN_OPCODES = {M.MAV_FTP_OPCODE_OPENFILERO, M.MAV_FTP_OPCODE_OPENFILEWO, M.MAV_FTP_OPCODE_LISTDIRECTORY,
                    M.MAV_FTP_OPCODE_CREATEFILE, M.MAV_FTP_OPCODE_CALCFILECRC, M.MAV_FTP_OPCODE_BURSTREADFILE}
HEARTBEAT_PERIOD = 1.0     # s wall
INT32_MAX = 2 ** 31 - 1    # MESSAGE_INTERVAL.interval_us is an int32 (about 36 minutes)
IN_PROGRESS_REPEAT = 1.0   # s wall between COMMAND_ACK IN_PROGRESS of a command still running
PROGRESS_PERIOD = 0.2      # s wall at least between two IN_PROGRESS telling a new progress
PROGRESS_UNKNOWN = 255     # COMMAND_ACK.progress when the percentage is not known (MAVLink)


_POS_IGNORE = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_VEL_IGNORE = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE


class VehicleControl(Protocol):
    """What the service may ask of the vehicle (docs/gcs.md, "Commands"): the supervisor."""

    @property
    def armed(self) -> bool: ...
    def handle(self, request: Request) -> Outcome: ...
    def max_ref_speed(self) -> float | None: ...
    def gain_problem(self, config: AutopilotConfig) -> str | None: ...
    def gcs_lost(self, why: str) -> None: ...
    def gcs_regained(self) -> None: ...


class MissionPort(Protocol):
    """The mission developer's MissionProtocol, as this service uses it."""

    def handle(self, msg, now: float, source=None) -> list: ...
    def poll(self, now: float) -> list: ...


MISSION_MESSAGES = frozenset({"MISSION_COUNT", "MISSION_ITEM_INT", "MISSION_ITEM", "MISSION_REQUEST_LIST",
                              "MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK", "MISSION_CLEAR_ALL",
                              "MISSION_SET_CURRENT"})


_ASCII = str.maketrans({"°": " deg", "·": "*", "×": "x", "≤": "<=", "≥": ">=", "≠": "!=", "≈": "~", "—": "-",
                        "–": "-", "−": "-", "→": "->", "←": "<-", "…": "...", "±": "+/-", "µ": "u", "²": "^2",
                        "³": "^3", "√": "sqrt", "‖": "|", "ξ": "xi", "Ω": "Omega", "ω": "omega", "Γ": "Gamma",
                        "γ": "gamma", "θ": "theta", "ψ": "psi", "φ": "phi", "α": "alpha", "β": "beta",
                        "δ": "delta", "Δ": "Delta", "σ": "sigma", "τ": "tau", "λ": "lambda", "ε": "eps",
                        "κ": "kappa", "π": "pi"})


def ascii_text(text: str) -> str:
    """STATUSTEXT's text is ASCII to pymavlink (it decodes it as ASCII: "15°" shows as "15��")
    and to most ground tools: symbols spelt out, accents and combining marks dropped, "?" for
    anything else. Also no chunk boundary can then split a character."""
    spelt = unicodedata.normalize("NFKD", text.translate(_ASCII))
    return "".join(c for c in spelt if not unicodedata.combining(c)).encode("ascii", "replace").decode("ascii")


def statustext_messages(severity: int, text: str) -> list:
    """One STATUSTEXT, or MAVLink 2 chunks (id, chunk_seq) for text longer than 50 characters."""
    data = ascii_text(text).encode("ascii")
    if len(data) <= STATUSTEXT_LEN:
        return [M.MAVLink_statustext_message(severity, data, 0, 0)]
    ident = (hash(text) & 0xFFFE) + 1
    return [M.MAVLink_statustext_message(severity, data[i:i + STATUSTEXT_LEN], ident, k)
            for k, i in enumerate(range(0, len(data), STATUSTEXT_LEN))]


class GcsService:
    """`snapshot()` reads the vehicle for telemetry; `on_params(config)` applies an accepted
    PARAM_SET (after this service has made its decision and before PARAM_VALUE goes out)."""

    def __init__(self, links: list[GcsLink], config: AutopilotConfig, params: ParamTable,
                 control: VehicleControl, snapshot: Callable[[], Snapshot],
                 on_params: Callable[[AutopilotConfig], None], *, sysid: int, compid: int,
                 params_path: Path | None, mission: MissionPort | None = None,
                 on_signing: Callable[[bytes | None, int], str | None] | None = None):
        self.links = links
        self.config = config
        self.params = params
        self.control = control
        self.snapshot = snapshot
        self.on_params = on_params
        self.sysid, self.compid = sysid, compid
        self.params_path = params_path
        self.mission = mission
        self._mission_links: dict[tuple[int, int], GcsLink] = {}   # the link each station's mission traffic came on
        self.on_signing = on_signing
        self._boot: float | None = None
        self._next_heartbeat = 0.0
        self._last_gcs_heartbeat: float | None = None
        self._gcs_lost = False
        self.counters = {"commands": 0, "params_set": 0, "params_rejected": 0}
        #: the boot report (runtime/boot.py): sent to a link at its first GCS HEARTBEAT and on
        #: each PARAM_REQUEST_LIST (where ArduPilot re-sends its banner), so a late GCS sees it
        self.greeting: tuple[Event, ...] = ()
        self._greeted: set[int] = set()
        #: commands answered IN_PROGRESS, not yet finished: [link, command id, requester, pending,
        #: next repeat, earliest progress update, progress last told]
        self._running: list[list] = []

    # -- outgoing -----------------------------------------------------------------------------
    def broadcast(self, msgs) -> None:
        for link in self.links:
            for m in msgs:
                link.send(m)

    def statustext(self, text: str, severity: int = M.MAV_SEVERITY_INFO) -> None:
        self.broadcast(statustext_messages(int(severity), text))

    def event(self, event: Event) -> None:
        """An operator-visible event from the vehicle → STATUSTEXT on every link."""
        self.statustext(event.text, event.severity)

    def mission_event(self, event: ProgressEvent) -> None:
        """Mission progress → MISSION_ITEM_REACHED, or MISSION_CURRENT when the current item changed."""
        if event.kind is ProgressKind.REACHED:
            self.broadcast([M.MAVLink_mission_item_reached_message(event.seq)])
        elif event.kind in (ProgressKind.CURRENT, ProgressKind.COMPLETE):
            self.broadcast([telemetry.mission_current(self.snapshot())])

    # -- incoming -----------------------------------------------------------------------------
    def _for_us(self, msg) -> bool:
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def handle(self, link: GcsLink, msg, now: float) -> None:
        """Act on one message received on `link` at wall time `now`."""
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            if msg.type == M.MAV_TYPE_GCS and msg.get_srcSystem() != self.sysid:
                self._on_gcs_heartbeat(link, now)
            return
        if kind in MISSION_MESSAGES:
            if self.mission is not None:
                peer = (msg.get_srcSystem(), msg.get_srcComponent())
                replies = self.mission.handle(msg, now, peer)
                if replies:
                    self._mission_links[peer] = link
                    self._send_all(link, replies)
            return
        if not self._for_us(msg):
            return
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            self._on_command(link, msg, now)
        elif kind == "SET_MODE":
            self._on_set_mode_message(link, msg, now)
        elif kind == "PARAM_REQUEST_LIST":
            self.greet(link)
            self._send_all(link, [self._param_value(i) for i in range(len(PARAMS))])
        elif kind == "PARAM_REQUEST_READ":
            self._on_param_read(link, msg)
        elif kind == "PARAM_SET":
            self._on_param_set(msg)
        elif kind == "PING":
            if msg.target_system == 0:     # a request (a reply names its requester)
                link.send(M.MAVLink_ping_message(msg.time_usec, msg.seq, msg.get_srcSystem(), msg.get_srcComponent()))
        elif kind == "FILE_TRANSFER_PROTOCOL":
            link.send(self._ftp_nak(msg))
        elif kind == "SETUP_SIGNING":
            self._on_setup_signing(link, msg)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            request = self._guided_request(msg)
            outcome = self.control.handle(request) if not isinstance(request, str) else Outcome.refused(request)
            if outcome.reason:
                self.statustext(outcome.reason, Severity.WARNING)

    @staticmethod
    def _send_all(link: GcsLink, msgs) -> None:
        for m in msgs:
            link.send(m)

    # -- heartbeat and GCS loss ------------------------------------------------------------------
    def greet(self, link: GcsLink) -> None:
        """The boot report as STATUSTEXT on `link`."""
        self._greeted.add(id(link))
        for event in self.greeting:
            self._send_all(link, statustext_messages(int(event.severity), event.text))

    def _on_gcs_heartbeat(self, link: GcsLink, now: float) -> None:
        if id(link) not in self._greeted:
            self.greet(link)
        link.last_gcs_heartbeat = now
        self._last_gcs_heartbeat = now
        if self._gcs_lost:
            self._gcs_lost = False
            self.control.gcs_regained()

    def _check_gcs(self, now: float) -> None:
        last = self._last_gcs_heartbeat
        timeout = self.config.gcs.heartbeat_timeout
        if last is not None and not self._gcs_lost and now - last > timeout:
            self._gcs_lost = True
            self.control.gcs_lost(f"no GCS heartbeat for {now - last:.1f} s")

    # -- periodic work ----------------------------------------------------------------------------
    def poll(self, now: float, vehicle_time: float | None = None) -> None:
        """Heartbeat, GCS loss and the mission protocol's re-requests at wall time `now`; the
        telemetry due at `vehicle_time` (s of the vehicle's clock, that of the latest control
        tick; None before the first state: time since start). A stream at rate f is due on the
        grid k/f of vehicle time, so streams of equal rate fall in the same cycle: one snapshot,
        one stamp. A link gets at most `gcs.max_cycle_hz` cycles per wall second: a due stream
        waits for the next cycle (faster than that, whole cycles are skipped, never split)."""
        if self._boot is None:
            self._boot = now
        self._check_gcs(now)
        for entry in self._running:
            link, command, requester, pending, due, earliest, told = entry
            progress = _percent(pending.progress)
            if now >= due or (progress != told and now >= earliest):
                entry[4:] = [now + IN_PROGRESS_REPEAT, now + PROGRESS_PERIOD, progress]
                link.send(M.MAVLink_command_ack_message(command, M.MAV_RESULT_IN_PROGRESS, progress, 0, *requester))
        snap: Snapshot | None = None
        if now >= self._next_heartbeat:
            self._next_heartbeat = now + HEARTBEAT_PERIOD
            snap = self.snapshot()
            self.broadcast([telemetry.heartbeat(snap)])
        t = vehicle_time if vehicle_time is not None else now - self._boot
        cycle_period = 1.0 / self.config.gcs.max_cycle_hz
        for link in self.links:
            schedule = link.schedule
            schedule.advance(t, wall_clock=vehicle_time is None)
            if now < schedule.next_cycle:
                continue
            due = [stream for stream in STREAM_IDS
                   if (interval := self._interval(link, stream)) is not None and schedule.due(stream, interval, t)]
            if not due:
                continue
            schedule.next_cycle = now + cycle_period
            snap = snap or self.snapshot()
            for stream in due:
                self._send_all(link, telemetry.build(stream, snap, self.config.geodetic))
        if self.mission is not None:
            out = self.mission.poll(now)
            if out:        # re-requests and cancellations: to the uploading station, on its link
                targets = {self._mission_links.get((m.target_system, m.target_component))
                           for m in out if hasattr(m, "target_system")}
                if len(targets) == 1 and None not in targets:
                    self._send_all(targets.pop(), out)
                else:
                    self.broadcast(out)

    def _interval(self, link: GcsLink, stream: str) -> float | None:
        """Seconds between messages of `stream` on `link`, None when off."""
        msg_id = STREAM_IDS[stream]
        if msg_id in link.schedule.intervals:
            value = link.schedule.intervals[msg_id]
            return None if value <= 0 else value
        rate = self.config.gcs.rates.get(stream, 0.0)
        return 1.0 / rate if rate > 0 else None

    # -- commands -------------------------------------------------------------------------------
    def _ack(self, link: GcsLink, msg, result: int, param2: int = 0, progress: int = 0) -> None:
        link.send(M.MAVLink_command_ack_message(msg.command, result, progress, param2,
                                                msg.get_srcSystem(), msg.get_srcComponent()))

    def _follow(self, link: GcsLink, command: int, msg, pending, now: float) -> None:
        """A command answered IN_PROGRESS: repeat that until `pending` finishes, then the final ACK."""
        requester = (msg.get_srcSystem(), msg.get_srcComponent())
        entry = [link, command, requester, pending, now + IN_PROGRESS_REPEAT, now + PROGRESS_PERIOD, PROGRESS_UNKNOWN]
        self._running.append(entry)

        def finished(outcome: Outcome) -> None:
            self._running = [e for e in self._running if e is not entry]
            result = M.MAV_RESULT_ACCEPTED if outcome.accepted else M.MAV_RESULT_FAILED
            link.send(M.MAVLink_command_ack_message(command, result, 0, 0, *requester))
            if outcome.reason and not outcome.accepted:
                self.statustext(outcome.reason, Severity.WARNING)

        pending.then(finished)

    def _on_command(self, link: GcsLink, msg, now: float = 0.0) -> None:
        self.counters["commands"] += 1
        if msg.get_type() == "COMMAND_INT":
            p = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
        else:
            p = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
        cmd = msg.command
        follow_up: list = []
        reason = ""
        request = _vehicle_request(cmd, p)
        if request is not None:
            if isinstance(request, str):
                result, reason = M.MAV_RESULT_DENIED, request
            else:
                outcome = self.control.handle(request)
                if outcome.pending is not None:
                    self._ack(link, msg, M.MAV_RESULT_IN_PROGRESS, progress=PROGRESS_UNKNOWN)
                    self._follow(link, cmd, msg, outcome.pending, now)
                    return
                result, reason = _mav_result(outcome)
        elif cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION):
            wanted = {M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                      M.MAV_CMD_GET_HOME_POSITION: M.MAVLINK_MSG_ID_HOME_POSITION}.get(cmd)
            msg_id = wanted if wanted is not None else int(p[0]) if math.isfinite(p[0]) else -1
            follow_up = self._requested(link, msg_id, p[1])
            result = M.MAV_RESULT_ACCEPTED if follow_up else M.MAV_RESULT_DENIED
        elif cmd == M.MAV_CMD_SET_MESSAGE_INTERVAL:
            result = self._set_interval(link, int(p[0]) if math.isfinite(p[0]) else -1, p[1])
        elif cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL:
            follow_up = self._requested(link, M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, p[0])
            result = M.MAV_RESULT_ACCEPTED
        else:
            result = M.MAV_RESULT_UNSUPPORTED
        self._ack(link, msg, result)
        self._send_all(link, follow_up)
        if reason and result != M.MAV_RESULT_ACCEPTED:
            self.statustext(reason, Severity.WARNING)

    def _on_set_mode_message(self, link: GcsLink, msg, now: float = 0.0) -> None:
        """The deprecated SET_MODE message, answered as ArduPilot does (COMMAND_ACK for id 11)."""
        request = _set_mode_request(msg.base_mode, float(msg.custom_mode))
        if isinstance(request, str):
            result, reason = M.MAV_RESULT_DENIED, request
        else:
            outcome = self.control.handle(request)
            if outcome.pending is not None:
                link.send(M.MAVLink_command_ack_message(M.MAVLINK_MSG_ID_SET_MODE, M.MAV_RESULT_IN_PROGRESS,
                                                        PROGRESS_UNKNOWN, 0, msg.get_srcSystem(),
                                                        msg.get_srcComponent()))
                self._follow(link, M.MAVLINK_MSG_ID_SET_MODE, msg, outcome.pending, now)
                return
            result, reason = _mav_result(outcome)
        link.send(M.MAVLink_command_ack_message(M.MAVLINK_MSG_ID_SET_MODE, result, 0, 0,
                                                msg.get_srcSystem(), msg.get_srcComponent()))
        if reason and result != M.MAV_RESULT_ACCEPTED:
            self.statustext(reason, Severity.WARNING)

    @staticmethod
    def _guided_request(msg) -> GuidedPosition | GuidedVelocity | str:
        """SET_POSITION_TARGET_LOCAL_NED as a request: a position (LOCAL_NED, or LOCAL_OFFSET_NED
        from the vehicle) or else a velocity; the acceleration fields are not used. A sentence
        when it is neither."""
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            return f"GUIDED target ignored: frame {msg.coordinate_frame} (use LOCAL_NED)"
        if not msg.type_mask & _POS_IGNORE:
            return GuidedPosition(np.array([msg.x, msg.y, msg.z], dtype=float),
                                  relative=msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED)
        if not msg.type_mask & _VEL_IGNORE:
            return GuidedVelocity(np.array([msg.vx, msg.vy, msg.vz], dtype=float))
        return "GUIDED target ignored: neither position nor velocity given"

    def _requested(self, link: GcsLink, msg_id: int, param2: float) -> list:
        """The message(s) a REQUEST_MESSAGE asks for; [] when we cannot produce it."""
        if msg_id == M.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return [telemetry.autopilot_version(self.sysid)]
        if msg_id == M.MAVLINK_MSG_ID_HEARTBEAT:
            return [telemetry.heartbeat(self.snapshot())]
        if msg_id == M.MAVLINK_MSG_ID_MESSAGE_INTERVAL:
            asked = int(param2) if math.isfinite(param2) else -1
            if asked == M.MAVLINK_MSG_ID_HEARTBEAT:
                return [M.MAVLink_message_interval_message(asked, int(HEARTBEAT_PERIOD * 1e6))]
            stream = STREAM_BY_ID.get(asked)
            if stream is None:
                return [M.MAVLink_message_interval_message(max(0, min(asked, 65535)), 0)]
            interval = self._interval(link, stream)
            return [M.MAVLink_message_interval_message(asked, -1 if interval is None else int(interval * 1e6))]
        stream = STREAM_BY_ID.get(msg_id)
        if stream is None:
            return []
        return telemetry.build(stream, self.snapshot(), self.config.geodetic)

    def _set_interval(self, link: GcsLink, msg_id: int, interval_us: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on this link: −1 off, 0 the configured rate, > 0 µs."""
        if msg_id not in STREAM_BY_ID or not math.isfinite(interval_us) or not -1 <= interval_us <= INT32_MAX:
            return M.MAV_RESULT_DENIED      # not a stream of ours, or an interval MESSAGE_INTERVAL cannot report
        if interval_us == 0:
            link.schedule.intervals.pop(msg_id, None)
        elif interval_us < 0:
            link.schedule.intervals[msg_id] = -1.0
        else:
            link.schedule.intervals[msg_id] = max(interval_us * 1e-6, 0.02)    # at most 50 Hz toward a GCS
        link.schedule.next_due.pop(STREAM_BY_ID[msg_id], None)
        return M.MAV_RESULT_ACCEPTED

    # -- parameters -------------------------------------------------------------------------------
    def _param_value(self, index: int):
        spec = PARAMS[index]
        return M.MAVLink_param_value_message(spec.name.encode(), self.params.value(spec.name),
                                             M.MAV_PARAM_TYPE_REAL32, len(PARAMS), index)

    def _on_param_read(self, link: GcsLink, msg) -> None:
        if 0 <= msg.param_index < len(PARAMS):
            link.send(self._param_value(msg.param_index))
            return
        name = _param_id(msg.param_id)
        for i, spec in enumerate(PARAMS):
            if spec.name == name:
                link.send(self._param_value(i))
                return
        self.statustext(f"no parameter {name!r}", M.MAV_SEVERITY_WARNING)

    def _on_param_set(self, msg) -> None:
        """PARAM_SET → PARAM_VALUE to every link (the new value, or the old one when rejected),
        then a STATUSTEXT saying why a value was rejected or what an accepted one implies."""
        name = _param_id(msg.param_id)
        result = self.params.propose(name, float(msg.param_value), armed=self.control.armed,
                                     max_ref_speed=self.control.max_ref_speed(),
                                     gain_problem=self.control.gain_problem)
        if not result.accepted:
            self.counters["params_rejected"] += 1
            if name in BY_NAME:                       # an unknown name has no value to echo
                self.broadcast([self._param_value(self.params.index(name))])
            self.statustext(result.reason, M.MAV_SEVERITY_WARNING)
            return
        self.counters["params_set"] += 1
        self.config = result.config
        self.on_params(result.config)
        if self.params_path is not None:     # saved before the echo: an echoed value survives a crash
            try:
                save_overrides(self.params_path, self.params.overrides())
            except OSError as exc:
                self.statustext(f"WARNING parameters not saved to {self.params_path}: {exc.strerror}",
                                Severity.WARNING)
        self.broadcast([self._param_value(self.params.index(name))])
        if result.reason:
            self.statustext(f"WARNING {result.reason}", Severity.WARNING)

    # -- signing ------------------------------------------------------------------------------------
    def _on_setup_signing(self, link: GcsLink, msg) -> None:
        """A new signing key for every link (an all-zero key and timestamp: signing off), only
        from a link that signs — so the request was signed with the key in force — or one marked
        trusted, and never while armed (ArduPilot's rule). MAVLink has no ACK for it: the answer
        is a STATUSTEXT."""
        if not (link.signing or link.trusted):
            self.statustext(f"SETUP_SIGNING refused on {link.url}: only over a signed link or one given "
                            "with --gcs-trusted", Severity.WARNING)
            return
        if self.control.armed:
            self.statustext("SETUP_SIGNING refused: disarm first", Severity.WARNING)
            return
        if self.on_signing is None:
            self.statustext("SETUP_SIGNING refused: signing is not available here", Severity.WARNING)
            return
        key, timestamp = bytes(msg.secret_key), int(msg.initial_timestamp)
        error = self.on_signing(None if is_disable_key(key, timestamp) else key, timestamp)
        if error:
            self.statustext(f"SETUP_SIGNING failed: {error}", Severity.WARNING)
        elif is_disable_key(key, timestamp):
            self.statustext("Signing off: unsigned messages are accepted", Severity.WARNING)
        else:
            self.statustext("Signing key set: unsigned messages are refused", Severity.NOTICE)

    # -- FTP ---------------------------------------------------------------------------------------
    def _ftp_nak(self, msg):
        """A NAK for any FTP request: no file system is offered, so MAVProxy's parameter download
        falls back to PARAM_REQUEST_LIST at once instead of after its ~10 s FTP timeout."""
        payload = bytes(msg.payload)
        seq, session, opcode = (FTP_HEADER.unpack_from(payload)[:3] if len(payload) >= FTP_HEADER.size
                                else (0, 0, 0))
        error = M.MAV_FTP_ERR_FILENOTFOUND if opcode in FTP_OPEN_OPCODES else M.MAV_FTP_ERR_FAIL
        header = FTP_HEADER.pack((seq + 1) & 0xFFFF, session, M.MAV_FTP_OPCODE_NAK, 1, opcode, 0, 0, 0)
        body = (header + bytes([error])).ljust(251, b"\x00")
        return M.MAVLink_file_transfer_protocol_message(0, msg.get_srcSystem(), msg.get_srcComponent(), list(body))


def _percent(fraction: float | None) -> int:
    """COMMAND_ACK.progress: 0–99 while running (100 is the final ACK's), 255 when unknown."""
    if fraction is None or not math.isfinite(fraction):
        return PROGRESS_UNKNOWN
    return int(min(99.0, max(0.0, fraction * 100.0)))


def _param_id(raw) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return raw.split("\x00", 1)[0].strip()


def _mav_result(outcome: Outcome) -> tuple[int, str]:
    return (M.MAV_RESULT_ACCEPTED if outcome.accepted else M.MAV_RESULT_DENIED), outcome.reason


def _set_mode_request(base_mode: int, custom: float) -> SetMode | str:
    if not base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return "Mode refused: set MAV_MODE_FLAG_CUSTOM_MODE_ENABLED and a custom mode"
    if not math.isfinite(custom) or custom != int(custom):
        return f"Mode refused: custom mode {custom:g} is not a whole number"
    return SetMode(int(custom))


def _vehicle_request(cmd: int, p: tuple) -> Request | str | None:
    """The operator request a COMMAND_LONG/COMMAND_INT carries (a sentence when it cannot be
    one; None when the command is not about flying)."""
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM:     # param1 exactly 1 or 0: a garbled value must not disarm
        if p[0] == 1.0 or p[0] == 0.0:
            return Arm() if p[0] == 1.0 else Disarm()
        return f"Arm/disarm refused: param1 {p[0]:g} must be 1 (arm) or 0 (disarm)"
    if cmd == M.MAV_CMD_DO_SET_MODE:
        return _set_mode_request(int(p[0]) if math.isfinite(p[0]) else 0, p[1])
    if cmd == M.MAV_CMD_MISSION_START:
        return StartMission(int(p[0]) if math.isfinite(p[0]) else 0)
    if cmd == M.MAV_CMD_DO_CHANGE_SPEED:
        return ChangeSpeed(float(p[1]))
    if cmd == M.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return ReturnToLaunch()
    return None
