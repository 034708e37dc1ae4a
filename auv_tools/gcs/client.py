"""A small synchronous ground-station client on pymavlink, for the `auv` commands and the tests.

It speaks to one vehicle (system 1, component 1 = MAV_COMP_ID_AUTOPILOT1 by default) as any
ground station does: it sends its own HEARTBEAT (MAV_TYPE_GCS) at 1 Hz while it waits, so the
vehicle's GCS-loss detection sees it; every request waits with a wall-clock timeout and a few
retries; a refusal is a typed exception naming the MAV_RESULT / MAV_MISSION_RESULT and the
STATUSTEXT the vehicle sent with it. Every message received on the way updates `telemetry`.

The default connection, udpin:127.0.0.1:14550, listens where the autopilot's default GCS link
(udpout:127.0.0.1:14550) sends, as QGroundControl and MAVProxy do.
"""

from __future__ import annotations

import math
import socket
import time
from collections import deque
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable, Iterable, Sequence

from autopilot.mav import mavlink2, mavutil

from autopilot.links.gcs.signing import now_timestamp
from auv_tools.gcs import DEFAULT_URL, MODE_NAMES, MODES  # noqa: F401  (re-exported)

if TYPE_CHECKING:      # the mission types bring numpy: imported where a mission or a value is read
    from autopilot.mission.items import Mission, MissionItem

GCS_SYSTEM_ID = 255                  # the usual ground-station system id
GCS_COMPONENT_ID = mavlink2.MAV_COMP_ID_MISSIONPLANNER
MISSION_TYPE = mavlink2.MAV_MISSION_TYPE_MISSION
PARAM_REAL32 = mavlink2.MAV_PARAM_TYPE_REAL32
STATUSTEXT_CHUNK = 50                # characters of STATUSTEXT.text
QUIET_WAIT = 0.3                     # s of waiting for the vehicle before a spinner is worth showing
RECV_BUFFER = 4 * 1024 * 1024        # bytes asked for a UDP link's receive buffer (see GcsClient)

Progress = Callable[[int, int], None]     # (done, total)


def enum_name(enum: str, value: int) -> str:
    entry = mavlink2.enums.get(enum, {}).get(value)
    return entry.name if entry is not None else f"{enum} {value}"


class GcsError(Exception):
    """The vehicle did not do what was asked (timeout, refusal, protocol failure)."""


class LinkError(GcsError):
    """The connection itself could not be opened (bad URL, port in use)."""


class GcsTimeout(GcsError):
    """Nothing (or not the expected answer) came from the vehicle in time."""


class Refused(GcsError):
    """The vehicle answered with a failure code: `result` is the code, `result_name` its name."""

    def __init__(self, what: str, result: int, result_name: str, reasons: Iterable[str] = ()):
        self.what, self.result, self.result_name = what, result, result_name
        self.reasons = list(reasons)
        why = f" ({'; '.join(self.reasons)})" if self.reasons else ""
        super().__init__(f"{what} refused: {result_name}{why}")


@dataclass
class Telemetry:
    """What the client has heard from the vehicle (wall-clock times from time.monotonic())."""

    latest: dict[str, object] = field(default_factory=dict)          # message type → last message
    received_at: dict[str, float] = field(default_factory=dict)      # message type → when
    named: dict[str, float] = field(default_factory=dict)            # NAMED_VALUE_FLOAT name → value
    statustext: deque = field(default_factory=lambda: deque(maxlen=50))   # (time, severity, text)
    reached: list[int] = field(default_factory=list)                 # MISSION_ITEM_REACHED seqs, in order
    heartbeats: int = 0
    started: float = field(default_factory=time.monotonic)
    _chunks: dict = field(default_factory=dict, repr=False)       # STATUSTEXT id → {chunk_seq: text}

    def update(self, msg) -> None:
        kind = msg.get_type()
        now = time.monotonic()
        self.latest[kind] = msg
        self.received_at[kind] = now
        if kind == "HEARTBEAT":
            self.heartbeats += 1
        elif kind == "NAMED_VALUE_FLOAT":
            self.named[msg.name] = msg.value
        elif kind == "STATUSTEXT":
            self._statustext(now, msg)
        elif kind == "MISSION_ITEM_REACHED":
            self.reached.append(msg.seq)

    def _statustext(self, now: float, msg) -> None:
        """Whole texts: MAVLink 2 splits a long one into 50-character chunks sharing an `id`."""
        text, chunk_id = msg.text, getattr(msg, "id", 0)
        if chunk_id == 0:
            self.statustext.append((now, msg.severity, text))
            return
        parts = self._chunks.setdefault(chunk_id, {})
        parts[getattr(msg, "chunk_seq", 0)] = text
        if len(text) < STATUSTEXT_CHUNK:
            del self._chunks[chunk_id]
            self.statustext.append((now, msg.severity, "".join(parts[k] for k in sorted(parts))))

    def age(self, kind: str) -> float | None:
        t = self.received_at.get(kind)
        return None if t is None else time.monotonic() - t

    def texts_since(self, t0: float) -> list[str]:
        return [text for t, _sev, text in self.statustext if t >= t0]

    # -- derived values for displays -----------------------------------------------------
    def mode(self) -> str | None:
        hb = self.latest.get("HEARTBEAT")
        if hb is None:
            return None
        return MODE_NAMES.get(hb.custom_mode, f"mode {hb.custom_mode}")

    def armed(self) -> bool | None:
        hb = self.latest.get("HEARTBEAT")
        return None if hb is None else bool(hb.base_mode & mavlink2.MAV_MODE_FLAG_SAFETY_ARMED)

    def actuators(self) -> list[float] | None:
        """Normalised actuator outputs [T, Γx, Γy, Γz] in [-1, 1] (ACTUATOR_OUTPUT_STATUS, else
        SERVO_OUTPUT_RAW read as 1500 ± 500 µs)."""
        msg = self.latest.get("ACTUATOR_OUTPUT_STATUS")
        if msg is not None:
            return [float(v) for v in msg.actuator[:4]]
        msg = self.latest.get("SERVO_OUTPUT_RAW")
        if msg is not None:
            return [(getattr(msg, f"servo{i}_raw") - 1500) / 500.0 for i in range(1, 5)]
        return None

    def snapshot(self) -> dict:
        """A JSON-ready summary: mode, armed, position, depth, errors, actuators, mission, link."""
        out: dict = {"mode": self.mode(), "armed": self.armed(), "heartbeat_age_s": self.age("HEARTBEAT"),
                     "heartbeats": self.heartbeats}
        hb = self.latest.get("HEARTBEAT")
        out["system_status"] = enum_name("MAV_STATE", hb.system_status) if hb is not None else None
        pos = self.latest.get("LOCAL_POSITION_NED")
        out["position_ned"] = [pos.x, pos.y, pos.z] if pos is not None else None
        out["velocity_ned"] = [pos.vx, pos.vy, pos.vz] if pos is not None else None
        out["depth_m"] = pos.z if pos is not None else None
        gp = self.latest.get("GLOBAL_POSITION_INT")
        out["lat_lon_deg"] = [gp.lat / 1e7, gp.lon / 1e7] if gp is not None else None
        att = self.latest.get("ATTITUDE")
        out["attitude_deg"] = ([math.degrees(att.roll), math.degrees(att.pitch), math.degrees(att.yaw)]
                               if att is not None else None)
        tgt = self.latest.get("POSITION_TARGET_LOCAL_NED")
        out["reference_ned"] = [tgt.x, tgt.y, tgt.z] if tgt is not None else None
        nav = self.latest.get("NAV_CONTROLLER_OUTPUT")
        out["cross_track_m"] = nav.xtrack_error if nav is not None else None
        out["depth_error_m"] = nav.alt_error if nav is not None else None
        out["named"] = dict(self.named)
        act = self.actuators()
        out["actuators"] = act
        out["saturated"] = [abs(v) >= 0.999 for v in act] if act is not None else None
        cur = self.latest.get("MISSION_CURRENT")
        out["mission_current"] = cur.seq if cur is not None else None
        out["mission_count"] = getattr(cur, "total", None) if cur is not None else None
        out["reached"] = list(self.reached)
        sys_status = self.latest.get("SYS_STATUS")
        out["drop_rate_comm"] = sys_status.drop_rate_comm / 100.0 if sys_status is not None else None
        out["statustext"] = [text for _t, _s, text in self.statustext]
        return out


class GcsClient:
    """One ground-station connection to one vehicle. Use as a context manager."""

    def __init__(self, url: str = DEFAULT_URL, *, target_system: int = 1,
                 target_component: int = mavlink2.MAV_COMP_ID_AUTOPILOT1, timeout: float = 5.0,
                 source_system: int = GCS_SYSTEM_ID, source_component: int = GCS_COMPONENT_ID,
                 signing_key: bytes | None = None):
        """`signing_key`: sign what we send and take only signed frames (MAVLink 2 signing)."""
        self.url, self.timeout = url, timeout
        self.target_system, self.target_component = target_system, target_component
        try:
            self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                                   source_component=source_component, dialect="common")
        except OSError as exc:
            reason = "address in use (is another ground station listening there?)" \
                if getattr(exc, "errno", None) == 98 else (exc.strerror or str(exc))
            raise LinkError(f"cannot open {url}: {reason}") from None
        except Exception as exc:                     # pymavlink raises bare ones for bad URLs
            raise LinkError(f"cannot open {url}: {exc}") from None
        port = getattr(self.conn, "port", None)
        if isinstance(port, socket.socket) and port.type == socket.SOCK_DGRAM:
            # A vehicle in lockstep faster than real time streams its telemetry on its own clock:
            # at x20 some 2000 datagrams a wall second, which the default 208 KiB buffer holds
            # for ~0.1 s. A command process starved that long lost what came next, a one-off
            # MISSION_ITEM_REACHED with it. The kernel caps the size at net.core.rmem_max.
            port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER)
        self.conn.mav = mavlink2.MAVLink(self.conn, srcSystem=source_system, srcComponent=source_component)
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        if signing_key is not None:
            self.conn.setup_signing(signing_key, sign_outgoing=True, initial_timestamp=now_timestamp())
        self.telemetry = Telemetry()
        self._last_own_heartbeat = 0.0
        self._confirmation = 0

    def __enter__(self) -> "GcsClient":
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        try:
            self.conn.close()
        except OSError:
            pass

    # -- receiving -----------------------------------------------------------------------
    def _heartbeat_tick(self) -> None:
        """Our HEARTBEAT at 1 Hz from the first wait on, as QGroundControl and MAVProxy send theirs:
        toward an autopilot that listens (udpin) it is what tells the vehicle where we are. (On a
        udpin connection of ours, pymavlink sends nothing until the vehicle has spoken.)"""
        now = time.monotonic()
        if now - self._last_own_heartbeat >= 1.0:
            self._last_own_heartbeat = now
            self.mav.heartbeat_send(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0,
                                    mavlink2.MAV_STATE_ACTIVE)

    def _from_vehicle(self, msg) -> bool:
        return (msg.get_srcSystem() == self.target_system and msg.get_srcComponent() == self.target_component)

    def poll(self, timeout: float):
        """One message from the vehicle within `timeout` s (None if none); updates telemetry."""
        deadline = time.monotonic() + timeout
        while True:
            self._heartbeat_tick()
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return None
            try:
                msg = self.conn.recv_match(blocking=True, timeout=min(remaining, 0.25))
            except (OSError, ValueError):
                msg = None
            if msg is None or msg.get_type() == "BAD_DATA" or not self._from_vehicle(msg):
                continue
            self.telemetry.update(msg)
            return msg

    def wait_for(self, types: str | tuple[str, ...], timeout: float, what: str,
                 condition: Callable[[object], bool] | None = None, hint: str = "", since: float | None = None):
        """The first message of `types` (that meets `condition`) within `timeout` s, or GcsTimeout.
        `since`: the monotonic time the wait began, when it began before this call."""
        types = (types,) if isinstance(types, str) else types
        deadline = (time.monotonic() if since is None else since) + timeout
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise GcsTimeout(f"no {what} from system {self.target_system} within {timeout:g} s "
                                 f"on {self.url}{hint}")
            msg = self.poll(remaining)
            if msg is not None and msg.get_type() in types and (condition is None or condition(msg)):
                return msg

    def listen(self, duration: float) -> None:
        """Take in telemetry for `duration` s."""
        deadline = time.monotonic() + duration
        while (remaining := deadline - time.monotonic()) > 0:
            self.poll(remaining)

    def wait_heartbeat(self, timeout: float | None = None, *, while_slow=None):
        """The vehicle's HEARTBEAT (proof that it is there and where to answer). `while_slow`: makes
        a context manager (a spinner), made and entered only if none came in the first QUIET_WAIT s."""
        timeout = self.timeout if timeout is None else timeout
        hint = " (is the autopilot running, and its --gcs link sending there?)"
        if while_slow is None or timeout <= QUIET_WAIT:
            return self.wait_for("HEARTBEAT", timeout, "HEARTBEAT", hint=hint)
        t0 = time.monotonic()
        try:
            return self.wait_for("HEARTBEAT", QUIET_WAIT, "HEARTBEAT")
        except GcsTimeout:
            pass
        with while_slow():
            return self.wait_for("HEARTBEAT", timeout, "HEARTBEAT", hint=hint, since=t0)

    # -- commands ------------------------------------------------------------------------
    def command(self, command: int, params=(0, 0, 0, 0, 0, 0, 0), *, timeout: float | None = None,
                retries: int = 3):
        """COMMAND_LONG, resent up to `retries` times, until its COMMAND_ACK; Refused unless ACCEPTED."""
        timeout = self.timeout if timeout is None else timeout
        name = enum_name("MAV_CMD", command)
        p = list(params) + [0.0] * (7 - len(params))
        t0 = time.monotonic()
        per_try = timeout / max(1, retries)
        deadline = t0 + timeout
        for attempt in range(retries):
            self.mav.command_long_send(self.target_system, self.target_component, command, attempt, *p)
            try_end = min(deadline, time.monotonic() + per_try)
            while True:
                remaining = try_end - time.monotonic()
                if remaining <= 0:
                    break
                msg = self.poll(remaining)
                if msg is None or msg.get_type() != "COMMAND_ACK" or msg.command != command:
                    continue
                if msg.result == mavlink2.MAV_RESULT_IN_PROGRESS:
                    # still running (a mission being planned): the vehicle repeats this every
                    # second, so each one gives it another `timeout` (MAVLink command protocol)
                    deadline = try_end = max(deadline, time.monotonic() + timeout)
                    continue
                if msg.result != mavlink2.MAV_RESULT_ACCEPTED:
                    self.listen(0.1)            # the STATUSTEXT saying why may trail the ACK
                    raise Refused(name, msg.result, enum_name("MAV_RESULT", msg.result),
                                  self.telemetry.texts_since(t0))
                return msg
        raise GcsTimeout(f"no COMMAND_ACK for {name} within {timeout:g} s ({retries} tries) on {self.url}")

    def _wait_heartbeat_state(self, check: Callable[[object], bool], what: str, timeout: float) -> None:
        hb = self.telemetry.latest.get("HEARTBEAT")
        if hb is not None and check(hb) and self.telemetry.age("HEARTBEAT") < 0.05:
            return
        self.wait_for("HEARTBEAT", timeout, f"HEARTBEAT showing {what}", check)

    def arm(self, arm: bool = True, *, timeout: float | None = None) -> None:
        """MAV_CMD_COMPONENT_ARM_DISARM, then wait until HEARTBEAT shows the new state."""
        timeout = self.timeout if timeout is None else timeout
        self.command(mavlink2.MAV_CMD_COMPONENT_ARM_DISARM, (1.0 if arm else 0.0,), timeout=timeout)
        flag = mavlink2.MAV_MODE_FLAG_SAFETY_ARMED
        self._wait_heartbeat_state(lambda hb: bool(hb.base_mode & flag) == arm,
                                   "armed" if arm else "disarmed", timeout)

    def set_mode(self, mode: str | int, *, timeout: float | None = None) -> None:
        """MAV_CMD_DO_SET_MODE with our custom mode, then wait until HEARTBEAT shows it."""
        timeout = self.timeout if timeout is None else timeout
        number = MODES[mode] if isinstance(mode, str) else int(mode)
        self.command(mavlink2.MAV_CMD_DO_SET_MODE,
                     (mavlink2.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, number), timeout=timeout)
        self._wait_heartbeat_state(lambda hb: hb.custom_mode == number,
                                   f"mode {MODE_NAMES.get(number, number)}", timeout)

    def mission_start(self, first: int = 0, last: int = 0, *, timeout: float | None = None) -> None:
        self.command(mavlink2.MAV_CMD_MISSION_START, (first, last), timeout=timeout)

    # -- mission protocol ----------------------------------------------------------------
    def _mission_ack(self, msg, what: str, t0: float) -> None:
        if msg.type != mavlink2.MAV_MISSION_ACCEPTED:
            self.listen(0.1)
            raise Refused(what, msg.type, enum_name("MAV_MISSION_RESULT", msg.type), self.telemetry.texts_since(t0))

    def mission_upload(self, items: Sequence[MissionItem], *, progress: Progress | None = None,
                       timeout: float | None = None, item_timeout: float = 1.5) -> None:
        """Upload (MISSION_COUNT, answer each MISSION_REQUEST_INT / MISSION_REQUEST with the item
        as MISSION_ITEM_INT, final MISSION_ACK); item i goes as seq i. A silence of `item_timeout` s
        resends the last message; the whole transfer fails after `timeout` s of silence. Refused
        carries the MAV_MISSION_RESULT."""
        timeout = self.timeout if timeout is None else timeout
        ts, tc = self.target_system, self.target_component
        messages = [item.with_(seq=seq).to_message(ts, tc) for seq, item in enumerate(items)]
        total = len(messages)
        t0 = time.monotonic()
        sent: set[int] = set()

        def send_count():
            self.mav.mission_count_send(ts, tc, total, MISSION_TYPE)

        def send_item(seq):
            self.mav.send(messages[seq])

        last_sent: Callable[[], None] = send_count
        send_count()
        silent_since = time.monotonic()
        last_resend = silent_since
        while True:
            msg = self.poll(0.1)
            now = time.monotonic()
            if msg is not None and msg.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST") \
                    and getattr(msg, "mission_type", MISSION_TYPE) == MISSION_TYPE:
                seq = msg.seq
                if not 0 <= seq < total:
                    raise GcsError(f"mission upload: the vehicle asked for item {seq} of {total}")
                send_item(seq)
                last_sent = lambda seq=seq: send_item(seq)   # noqa: E731
                silent_since = last_resend = now
                if seq not in sent:
                    sent.add(seq)
                    if progress:
                        progress(len(sent), total)
                continue
            if msg is not None and msg.get_type() == "MISSION_ACK" \
                    and getattr(msg, "mission_type", MISSION_TYPE) == MISSION_TYPE:
                self._mission_ack(msg, "mission upload", t0)
                if len(sent) != total:
                    raise GcsError(f"mission upload: accepted after {len(sent)} of {total} items")
                return
            if now - silent_since > timeout:
                what = "MISSION_REQUEST_INT" if len(sent) < total else "MISSION_ACK"
                raise GcsTimeout(f"mission upload: no {what} within {timeout:g} s "
                                 f"({len(sent)} of {total} items sent) on {self.url}")
            if now - last_resend > item_timeout:
                last_sent()
                last_resend = now

    def mission_download(self, *, progress: Progress | None = None, timeout: float | None = None,
                         item_timeout: float = 1.0) -> Mission:
        """Download (MISSION_REQUEST_LIST → MISSION_COUNT, MISSION_REQUEST_INT per item, final
        MISSION_ACK), re-requesting on silence."""
        from autopilot.mission.items import Mission, MissionItem

        timeout = self.timeout if timeout is None else timeout
        ts, tc = self.target_system, self.target_component

        def request(send, accept, what):
            t_end = time.monotonic() + timeout
            while True:
                send()
                try_end = min(t_end, time.monotonic() + item_timeout)
                while (remaining := try_end - time.monotonic()) > 0:
                    msg = self.poll(remaining)
                    if msg is not None and accept(msg):
                        return msg
                if time.monotonic() >= t_end:
                    raise GcsTimeout(f"mission download: no {what} within {timeout:g} s on {self.url}")

        def is_type(kind, **want):
            return lambda m: (m.get_type() == kind and getattr(m, "mission_type", MISSION_TYPE) == MISSION_TYPE
                              and all(getattr(m, k) == v for k, v in want.items()))

        count = request(lambda: self.mav.mission_request_list_send(ts, tc, MISSION_TYPE),
                        is_type("MISSION_COUNT"), "MISSION_COUNT").count
        if progress:
            progress(0, count)
        items = []
        for seq in range(count):
            msg = request(lambda seq=seq: self.mav.mission_request_int_send(ts, tc, seq, MISSION_TYPE),
                          is_type("MISSION_ITEM_INT", seq=seq), f"MISSION_ITEM_INT {seq}")
            items.append(MissionItem.from_message(msg))
            if progress:
                progress(seq + 1, count)
        self.mav.mission_ack_send(ts, tc, mavlink2.MAV_MISSION_ACCEPTED, MISSION_TYPE)
        return Mission.of(items)

    def mission_clear(self, *, timeout: float | None = None) -> None:
        """MISSION_CLEAR_ALL until its MISSION_ACK (Refused unless accepted)."""
        timeout = self.timeout if timeout is None else timeout
        t0 = time.monotonic()
        deadline = t0 + timeout
        while time.monotonic() < deadline:
            self.mav.mission_clear_all_send(self.target_system, self.target_component, MISSION_TYPE)
            try:
                msg = self.wait_for("MISSION_ACK", min(1.0, max(0.01, deadline - time.monotonic())), "MISSION_ACK")
            except GcsTimeout:
                continue
            self._mission_ack(msg, "mission clear", t0)
            return
        raise GcsTimeout(f"mission clear: no MISSION_ACK within {timeout:g} s on {self.url}")

    # -- parameters ----------------------------------------------------------------------
    def param_list(self, *, progress: Progress | None = None, timeout: float | None = None,
                   quiet: float = 1.0) -> dict[str, float]:
        """Every parameter (PARAM_REQUEST_LIST, then PARAM_REQUEST_READ by index for any that
        did not arrive); name → value."""
        timeout = self.timeout if timeout is None else timeout
        ts, tc = self.target_system, self.target_component
        values: dict[int, tuple[str, float]] = {}
        total = None
        deadline = time.monotonic() + timeout
        self.mav.param_request_list_send(ts, tc)
        last_rx = time.monotonic()
        while True:
            msg = self.poll(0.1)
            now = time.monotonic()
            if msg is not None and msg.get_type() == "PARAM_VALUE":
                total = msg.param_count
                if 0 <= msg.param_index < total and msg.param_index not in values:
                    values[msg.param_index] = (msg.param_id, msg.param_value)
                    if progress:
                        progress(len(values), total)
                last_rx = now
                if len(values) == total:
                    break
            if now > deadline:
                got = f"{len(values)} of {total}" if total is not None else "none"
                raise GcsTimeout(f"parameter list: {got} received within {timeout:g} s on {self.url}")
            if total is not None and now - last_rx > quiet:
                for index in range(total):            # fill the gaps, as the parameter protocol says
                    if index not in values:
                        self.mav.param_request_read_send(ts, tc, b"", index)
                last_rx = now
            elif total is None and now - last_rx > quiet:
                self.mav.param_request_list_send(ts, tc)
                last_rx = now
        return {name: value for _i, (name, value) in sorted(values.items())}

    def param_get(self, name: str, *, timeout: float | None = None) -> float:
        """One parameter by name (PARAM_REQUEST_READ, index −1)."""
        timeout = self.timeout if timeout is None else timeout
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
            try:
                msg = self.wait_for("PARAM_VALUE", min(1.0, max(0.01, deadline - time.monotonic())),
                                    f"PARAM_VALUE {name}", lambda m: m.param_id == name)
            except GcsTimeout:
                continue
            return msg.param_value
        raise GcsTimeout(f"no PARAM_VALUE for {name} within {timeout:g} s on {self.url} "
                         "(is the name right? `auv param list` shows them)")

    def param_set(self, name: str, value: float, *, timeout: float | None = None) -> float:
        """PARAM_SET (REAL32) until the PARAM_VALUE echo; Refused if the vehicle kept another value."""
        from autopilot.mission.items import f32

        timeout = self.timeout if timeout is None else timeout
        t0 = time.monotonic()
        deadline = t0 + timeout
        while time.monotonic() < deadline:
            self.mav.param_set_send(self.target_system, self.target_component, name.encode(), value, PARAM_REAL32)
            try:
                msg = self.wait_for("PARAM_VALUE", min(1.0, max(0.01, deadline - time.monotonic())),
                                    f"PARAM_VALUE {name}", lambda m: m.param_id == name)
            except GcsTimeout:
                continue
            wanted = f32(value)              # what REAL32 can hold of the requested value
            if msg.param_value != wanted and not (math.isnan(wanted) and math.isnan(msg.param_value)):
                self.listen(0.1)
                raise Refused(f"setting {name} to {value:g}", 0,
                              f"kept {msg.param_value:g}", self.telemetry.texts_since(t0))
            return msg.param_value
        raise GcsTimeout(f"no PARAM_VALUE for {name} within {timeout:g} s on {self.url} "
                         "(is the name right? `auv param list` shows them)")

