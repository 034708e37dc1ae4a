"""Fuzzing every GCS handler: any field values a ground station (or anyone who reaches a GCS
port) can put in a message, through a real MAVLink encode and decode, into `GcsService.handle`
with fake links and a fake vehicle, then against the real supervisor.

Every reply is packed as a link would pack it, so a value that cannot go back on the wire
fails here. The properties: never an exception; one COMMAND_ACK per command, with a valid
MAV_RESULT, on the link it came from; a refused PARAM_SET changes nothing; what the service
hands the vehicle is what the message said; nothing non-finite reaches the references flown."""

from __future__ import annotations

import math

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import GCS, budget, floats32, guarded, integers_of, messages, note, packs, sources, targets, wire
from pymavlink.dialects.v20 import common as M

from autopilot.config import load_autopilot_config
from autopilot.control.controller import TrackingController
from autopilot.frames import StateFrame
from autopilot.links.gcs.params import BY_NAME, PARAMS, ParamTable
from autopilot.links.gcs.service import GcsService
from autopilot.links.gcs.telemetry import STREAM_BY_ID, Snapshot, StreamSchedule
from autopilot.mission.items import GeodeticOrigin, Mission, waypoint_item
from autopilot.mission.runner import MissionRunner
from autopilot.requests import (Arm, ChangeSpeed, Disarm, GuidedPosition, GuidedVelocity, Outcome, ReturnToLaunch,
                                SetMode, StartMission)
from autopilot.vehicle.core import ControlCore
from autopilot.vehicle.modes import Mode
from autopilot.vehicle.supervisor import Supervisor

CONFIG = load_autopilot_config()
VALID_RESULTS = {k for k, v in M.enums["MAV_RESULT"].items() if not v.name.endswith("ENUM_END")}
#: every command the service decodes, and a few it does not
COMMANDS = [M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_MISSION_START,
            M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_RETURN_TO_LAUNCH, M.MAV_CMD_REQUEST_MESSAGE,
            M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, M.MAV_CMD_GET_HOME_POSITION, M.MAV_CMD_SET_MESSAGE_INTERVAL,
            M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_DO_SET_SERVO, M.MAV_CMD_NAV_WAYPOINT]
VEHICLE_COMMANDS = {M.MAV_CMD_COMPONENT_ARM_DISARM, M.MAV_CMD_DO_SET_MODE, M.MAV_CMD_MISSION_START,
                    M.MAV_CMD_DO_CHANGE_SPEED, M.MAV_CMD_NAV_RETURN_TO_LAUNCH}
MESSAGE_IDS = sorted(STREAM_BY_ID) + [M.MAVLINK_MSG_ID_HEARTBEAT, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION,
                                      M.MAVLINK_MSG_ID_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_HOME_POSITION]


class Link:
    """A GCS link that packs every message it is given, as GcsLink.send does."""

    def __init__(self, signing: bool = False, trusted: bool = False):
        self.sent: list = []
        self.schedule = StreamSchedule()
        self.last_gcs_heartbeat = None
        self.url, self.signing, self.trusted = "fuzz", signing, trusted

    def send(self, msg) -> None:
        packs(msg)
        self.sent.append(msg)

    def of(self, kind: str) -> list:
        return [m for m in self.sent if m.get_type() == kind]


class Vehicle:
    """Records the requests; accepts or refuses each as `answers` says (cycled)."""

    def __init__(self, answers=(True,), armed=False, max_ref_speed=None):
        self.requests: list = []
        self.answers = list(answers) or [True]
        self.armed = armed
        self._speed = max_ref_speed

    def handle(self, request):
        ok = self.answers[len(self.requests) % len(self.answers)]
        self.requests.append(request)
        return Outcome.ok() if ok else Outcome.refused(f"refused {type(request).__name__}")

    def max_ref_speed(self):
        return self._speed

    def gain_problem(self, config):
        return None

    def gcs_lost(self, why):
        pass

    def gcs_regained(self):
        pass


def snapshot() -> Snapshot:
    return Snapshot(time_boot_ms=1, custom_mode=1, armed=True, critical=False, flying=True, auto=True,
                    xi=np.array([1.0, 2.0, 5.0]), q=np.array([1.0, 0.0, 0.0, 0.0]), V=np.array([1.0, 0.0, 0.0]),
                    Omega=np.zeros(3), time_usec=1000, ref_xi=np.array([1.0, 2.1, 5.0]),
                    ref_v=np.array([1.0, 0.0, 0.0]), ref_a=np.zeros(3), home_ned=np.zeros(3),
                    mission_seq=0, mission_total=2, mission_state=M.MISSION_STATE_ACTIVE)


def make(vehicle=None, config=CONFIG, links=None, on_signing=None):
    vehicle = vehicle or Vehicle()
    links = links or [Link(), Link()]
    applied: list = []
    service = GcsService(links, config, ParamTable(config), vehicle, snapshot, applied.append,
                         sysid=1, compid=1, params_path=None, on_signing=on_signing)
    return service, vehicle, links, applied


def for_us(target) -> bool:
    return target[0] in (0, 1) and target[1] in (0, 1)


# -- COMMAND_LONG / COMMAND_INT ----------------------------------------------------------------------
params7 = st.lists(floats32, min_size=7, max_size=7)
command_ids = st.sampled_from(COMMANDS) | integers_of("uint16_t")


@st.composite
def commands(draw):
    """A COMMAND_LONG or COMMAND_INT (x, y as int32) with any params, from anyone, to anyone."""
    cmd, p, target, src = draw(command_ids), draw(params7), draw(targets), draw(sources)
    if cmd in (M.MAV_CMD_REQUEST_MESSAGE, M.MAV_CMD_SET_MESSAGE_INTERVAL) and draw(st.booleans()):
        p[0] = float(draw(st.sampled_from(MESSAGE_IDS)))
    if cmd == M.MAV_CMD_GET_MESSAGE_INTERVAL and draw(st.booleans()):
        p[0] = float(draw(st.sampled_from(MESSAGE_IDS)))
    if cmd == M.MAV_CMD_DO_SET_MODE and draw(st.booleans()):
        p[0] = float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED)
    if cmd == M.MAV_CMD_COMPONENT_ARM_DISARM and draw(st.booleans()):
        p[0] = draw(st.sampled_from([0.0, 1.0]))
    if draw(st.booleans()):
        msg = M.MAVLink_command_long_message(*target, cmd, draw(integers_of("uint8_t")), *p)
    else:
        x, y = draw(integers_of("int32_t")), draw(integers_of("int32_t"))
        msg = M.MAVLink_command_int_message(*target, draw(integers_of("uint8_t")), cmd, 0, 0, *p[:4], x, y, p[6])
    return wire(msg, src), target, src


def _params_of(msg) -> tuple:
    if msg.get_type() == "COMMAND_INT":
        return (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
    return (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)


@budget(ci=200)
@given(c=commands(), answers=st.lists(st.booleans(), min_size=1, max_size=3))
@example(c=(wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0)),
            (1, 1), GCS), answers=[True])
@guarded
def test_fuzz_every_command_gets_one_valid_ack_on_its_link(c, answers):
    """Any COMMAND_LONG/COMMAND_INT: for us, exactly one COMMAND_ACK for that command, with a
    valid MAV_RESULT, to the sender on its own link; ACCEPTED/DENIED follow the vehicle's
    answer; an unknown command is UNSUPPORTED and the vehicle is not asked; not for us, nothing."""
    msg, target, src = c
    service, vehicle, (a, b), _ = make(Vehicle(answers))
    service.handle(a, msg, 0.0)
    acks = a.of("COMMAND_ACK")
    assert not b.of("COMMAND_ACK"), "a command's ACK goes back on the link it came on"
    if not for_us(target):
        assert not a.sent and not vehicle.requests, "a command for another vehicle is ignored"
        return
    assert len(acks) == 1, f"{len(acks)} COMMAND_ACKs for {msg}"
    ack = acks[0]
    note(f"{M.enums['MAV_CMD'].get(msg.command).name if msg.command in M.enums['MAV_CMD'] else 'other'}: "
          f"{M.enums['MAV_RESULT'][ack.result].name}")
    assert ack.command == msg.command and ack.result in VALID_RESULTS, ack
    assert (ack.target_system, ack.target_component) == src
    assert len(vehicle.requests) <= 1
    if msg.command not in VEHICLE_COMMANDS and msg.command not in COMMANDS[5:10]:
        assert ack.result == M.MAV_RESULT_UNSUPPORTED and not vehicle.requests
    if vehicle.requests:
        expected = M.MAV_RESULT_ACCEPTED if answers[0] else M.MAV_RESULT_DENIED
        assert ack.result == expected, (ack, vehicle.requests)
    if ack.result == M.MAV_RESULT_DENIED:
        assert any(m.get_type() == "STATUSTEXT" for m in a.sent) or not vehicle.requests


@budget(ci=80)
@given(c=commands().filter(lambda c: c[0].command in VEHICLE_COMMANDS and for_us(c[1])))
@example(c=(wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, math.nan, 0, 0, 0, 0, 0, 0)),
            (1, 1), GCS))
@example(c=(wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 0.25, 0, 0, 0, 0, 0, 0)),
            (1, 1), GCS))
@guarded
def test_fuzz_a_command_asks_the_vehicle_exactly_what_it_says(c):
    """The request handed to the vehicle is the command's documented meaning (docs/gcs.md,
    "Commands"): ARM_DISARM param1 1 arms and 0 disarms — any other value (NaN included) is
    denied without asking the vehicle; DO_SET_MODE asks a whole custom mode; DO_CHANGE_SPEED
    the speed sent."""
    msg, _, _ = c
    service, vehicle, (a, _), _ = make()
    service.handle(a, msg, 0.0)
    (ack,) = a.of("COMMAND_ACK")
    p = _params_of(msg)
    requests = vehicle.requests
    if msg.command == M.MAV_CMD_COMPONENT_ARM_DISARM:
        if p[0] == 1.0:
            assert requests == [Arm()]
        elif p[0] == 0.0:
            assert requests == [Disarm()]
        else:
            assert not requests and ack.result == M.MAV_RESULT_DENIED, \
                f"ARM_DISARM param1 {p[0]} asked the vehicle {requests}"
    elif msg.command == M.MAV_CMD_DO_SET_MODE:
        custom_flag = math.isfinite(p[0]) and int(p[0]) & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        if requests:
            (r,) = requests
            assert isinstance(r, SetMode) and custom_flag and r.custom_mode == p[1], (r, p)
        else:
            assert ack.result == M.MAV_RESULT_DENIED
    elif msg.command == M.MAV_CMD_DO_CHANGE_SPEED:
        (r,) = requests
        assert isinstance(r, ChangeSpeed) and (r.speed == p[1] or (math.isnan(r.speed) and math.isnan(p[1])))
    elif msg.command == M.MAV_CMD_MISSION_START:
        (r,) = requests
        assert isinstance(r, StartMission) and isinstance(r.first, int)
    else:
        assert requests == [ReturnToLaunch()]


interval_commands = st.builds(
    lambda cmd, msg_id, p1, target: wire(M.MAVLink_command_long_message(*target, cmd, 0, msg_id, p1, 0, 0, 0, 0, 0)),
    st.sampled_from([M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAV_CMD_GET_MESSAGE_INTERVAL, M.MAV_CMD_REQUEST_MESSAGE]),
    st.sampled_from([float(i) for i in MESSAGE_IDS]) | floats32,
    floats32, st.just((1, 1)))


@budget(ci=200)
@given(cmds=st.lists(st.tuples(interval_commands, st.booleans()), min_size=1, max_size=8),
       polls=st.lists(st.floats(0.0, 1e6), max_size=4))
@example(cmds=[(wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                                    M.MAVLINK_MSG_ID_ATTITUDE, 3.4e38, 0, 0, 0, 0, 0)), True),
               (wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_GET_MESSAGE_INTERVAL, 0,
                                                    M.MAVLINK_MSG_ID_ATTITUDE, 0, 0, 0, 0, 0, 0)), True)],
         polls=[0.0])
@guarded
def test_fuzz_message_intervals_stay_sane_and_every_answer_packs(cmds, polls):
    """SET/GET_MESSAGE_INTERVAL and REQUEST_MESSAGE with any message id and interval, then
    telemetry polls: each link's intervals are off (−1) or at least 20 ms and finite, and every
    reply (MESSAGE_INTERVAL included) can go on the wire."""
    service, _, links, _ = make()
    for msg, first in cmds:
        link = links[0] if first else links[1]
        service.handle(link, msg, 0.0)
    for k, t in enumerate(sorted(polls)):
        service.poll(100.0 + k, t)
    for link in links:
        for msg_id, interval in link.schedule.intervals.items():
            assert msg_id in STREAM_BY_ID and math.isfinite(interval) and (interval == -1.0 or interval >= 0.02), \
                link.schedule.intervals
        for reply in link.of("MESSAGE_INTERVAL"):
            assert reply.interval_us == -1 or reply.interval_us >= 0, reply


# -- SET_MODE ----------------------------------------------------------------------------------------
@budget(ci=200)
@given(msg=messages(M.MAVLink_set_mode_message), src=sources)
@guarded
def test_fuzz_set_mode_message_gets_one_ack_and_asks_only_a_custom_mode(msg, src):
    """The deprecated SET_MODE, any fields: for us, one COMMAND_ACK (command 11) to the sender,
    the vehicle asked a SetMode only when the custom-mode flag is set, with that exact number."""
    msg = wire(msg, src)
    service, vehicle, (a, _), _ = make()
    service.handle(a, msg, 0.0)
    if msg.target_system not in (0, 1):
        assert not a.sent and not vehicle.requests
        return
    (ack,) = a.of("COMMAND_ACK")
    assert ack.command == M.MAVLINK_MSG_ID_SET_MODE and ack.result in VALID_RESULTS
    if msg.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        assert vehicle.requests == [SetMode(msg.custom_mode)]
    else:
        assert not vehicle.requests and ack.result == M.MAV_RESULT_DENIED


# -- parameters ----------------------------------------------------------------------------------------
NAMES = [p.name for p in PARAMS]
param_ids = st.one_of(st.sampled_from(NAMES).map(str.encode), st.binary(max_size=16),
                      st.sampled_from(NAMES).map(lambda n: n.lower().encode()))


def param_values(name: bytes) -> st.SearchStrategy[float]:
    spec = BY_NAME.get(name.decode("ascii", "replace"))
    near = [] if spec is None else [spec.min, spec.max, (spec.min + spec.max) / 2, spec.min - 1, spec.max + 1]
    return st.one_of(st.sampled_from(near) if near else floats32, floats32,
                     st.floats(spec.min, spec.max).map(lambda v: float(np.float32(v))) if spec else floats32)


@st.composite
def param_sets(draw):
    pid = draw(param_ids)
    return wire(M.MAVLink_param_set_message(*draw(st.sampled_from([(1, 1), (0, 0)]) | targets), pid,
                                            draw(param_values(pid)), draw(integers_of("uint8_t"))), draw(sources))


@budget(ci=200)
@given(msgs=st.lists(param_sets(), min_size=1, max_size=5), armed=st.booleans(),
       speed=st.none() | st.sampled_from([0.5, 1.0, 2.0, 50.0]))
@guarded
def test_fuzz_param_set_changes_exactly_the_value_accepted_and_nothing_when_refused(msgs, armed, speed):
    """PARAM_SETs with any id and value, armed or not: a refused one leaves every parameter as
    it was (and its PARAM_VALUE echoes the old value); an accepted one changes that parameter
    to exactly the value sent — finite and within its [min, max] — and nothing else; each
    known name is echoed on every link."""
    service, _, links, applied = make(Vehicle(armed=armed, max_ref_speed=speed))
    for msg in msgs:
        before = {n: service.params.value(n) for n in NAMES}
        rejected, n_applied = service.counters["params_rejected"], len(applied)
        sent_before = [len(link.sent) for link in links]
        service.handle(links[0], msg, 0.0)
        after = {n: service.params.value(n) for n in NAMES}
        name = msg.param_id.split("\x00", 1)[0].strip()
        if not for_us((msg.target_system, msg.target_component)):
            assert after == before and [len(link.sent) for link in links] == sent_before
            continue
        refused = service.counters["params_rejected"] == rejected + 1
        note("param set: refused" if refused else "param set: accepted")
        if refused:
            assert after == before and len(applied) == n_applied, f"a refused {name}={msg.param_value} changed values"
        else:
            spec = BY_NAME[name]
            assert math.isfinite(msg.param_value) and spec.min <= msg.param_value <= spec.max
            assert after[name] == msg.param_value, (name, after[name], msg.param_value)
            assert {n: v for n, v in after.items() if n != name} == {n: v for n, v in before.items() if n != name}
            assert len(applied) == n_applied + 1 and applied[-1] is service.config
        if name in BY_NAME:
            for link, n in zip(links, sent_before):
                echo = [m for m in link.sent[n:] if m.get_type() == "PARAM_VALUE"]
                assert len(echo) == 1 and echo[0].param_id == name and echo[0].param_value == after[name], echo
                assert echo[0].param_index == service.params.index(name) and echo[0].param_count == len(PARAMS)


@budget(ci=200)
@given(pid=param_ids, index=integers_of("int16_t") | st.integers(-1, len(PARAMS)), target=targets)
@guarded
def test_fuzz_param_request_read_answers_one_value_or_says_why(pid, index, target):
    """PARAM_REQUEST_READ with any id and index: for us, one PARAM_VALUE on the asking link
    (by index when it is valid, else by name) with the value in force, or a STATUSTEXT naming
    the unknown parameter."""
    service, _, (a, b), _ = make()
    service.handle(a, wire(M.MAVLink_param_request_read_message(*target, pid, index)), 0.0)
    if not for_us(target):
        assert not a.sent and not b.sent
        return
    values = a.of("PARAM_VALUE")
    name = pid.decode("ascii", "replace").split("\x00", 1)[0].strip()
    if 0 <= index < len(PARAMS) or name in BY_NAME:
        (v,) = values
        want = PARAMS[index].name if 0 <= index < len(PARAMS) else name
        assert v.param_id == want and v.param_value == service.params.value(want) and not b.of("PARAM_VALUE")
    else:
        assert not values and a.of("STATUSTEXT")


# -- guided targets, FTP, PING, anything -----------------------------------------------------------------
@budget(ci=100)
@given(msg=messages(M.MAVLink_set_position_target_local_ned_message,
                    coordinate_frame=M.MAV_FRAME_LOCAL_NED), frame=st.sampled_from([M.MAV_FRAME_LOCAL_NED,
                                                                                    M.MAV_FRAME_LOCAL_OFFSET_NED])
       | integers_of("uint8_t"), target=targets)
@guarded
def test_fuzz_position_targets_ask_the_vehicle_what_the_message_says(msg, frame, target):
    """SET_POSITION_TARGET_LOCAL_NED with any fields: in a local frame the vehicle is asked a
    position (the x, y, z sent) or else a velocity (vx, vy, vz), as the type mask says; in
    another frame, or with neither, it is not asked and a STATUSTEXT says why."""
    msg.coordinate_frame, msg.target_system, msg.target_component = frame, *target
    msg = wire(msg)
    service, vehicle, (a, _), _ = make()
    service.handle(a, msg, 0.0)
    if not for_us(target):
        assert not vehicle.requests and not a.sent
        return
    pos_ignored = msg.type_mask & 0b111
    vel_ignored = msg.type_mask & 0b111000
    if frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED) or (pos_ignored and vel_ignored):
        assert not vehicle.requests and a.of("STATUSTEXT")
        return
    (r,) = vehicle.requests
    if not pos_ignored:
        assert isinstance(r, GuidedPosition) and r.relative == (frame == M.MAV_FRAME_LOCAL_OFFSET_NED)
        np.testing.assert_array_equal(r.target, [msg.x, msg.y, msg.z])
    else:
        assert isinstance(r, GuidedVelocity)
        np.testing.assert_array_equal(r.velocity, [msg.vx, msg.vy, msg.vz])


@budget(ci=60)
@given(msg=messages(M.MAVLink_file_transfer_protocol_message), src=sources)
@guarded
def test_fuzz_ftp_any_payload_gets_one_nak_to_its_sender(msg, src):
    """FILE_TRANSFER_PROTOCOL with any payload: for us, exactly one NAK (opcode 129) addressed
    to the sender, answering the request's sequence number + 1 and opcode."""
    msg = wire(msg, src)
    service, _, (a, _), _ = make()
    service.handle(a, msg, 0.0)
    replies = a.of("FILE_TRANSFER_PROTOCOL")
    if not for_us((msg.target_system, msg.target_component)):
        assert not replies
        return
    (nak,) = replies
    payload = bytes(nak.payload)
    assert (nak.target_system, nak.target_component) == src and payload[3] == M.MAV_FTP_OPCODE_NAK
    assert int.from_bytes(payload[0:2], "little") == (int.from_bytes(bytes(msg.payload[0:2]), "little") + 1) & 0xFFFF
    assert payload[5] == msg.payload[3], "req_opcode echoes the request's opcode"


@budget(ci=200)
@given(msg=messages(M.MAVLink_ping_message), src=sources)
@guarded
def test_fuzz_ping_is_answered_only_when_it_is_a_request_for_us(msg, src):
    """PING with any fields: answered once, to the sender with its time and sequence, only
    when it is a request (target_system 0) for us."""
    msg = wire(msg, src)
    service, _, (a, _), _ = make()
    service.handle(a, msg, 0.0)
    replies = a.of("PING")
    if msg.target_system == 0 and msg.target_component in (0, 1):
        (reply,) = replies
        assert (reply.time_usec, reply.seq, reply.target_system, reply.target_component) == \
            (msg.time_usec, msg.seq, *src)
    else:
        assert not replies


ANY_MESSAGES = [M.MAVLink_heartbeat_message, M.MAVLink_command_long_message, M.MAVLink_command_int_message,
                M.MAVLink_set_mode_message, M.MAVLink_param_request_list_message, M.MAVLink_param_request_read_message,
                M.MAVLink_param_set_message, M.MAVLink_ping_message, M.MAVLink_file_transfer_protocol_message,
                M.MAVLink_set_position_target_local_ned_message, M.MAVLink_statustext_message,
                M.MAVLink_request_data_stream_message, M.MAVLink_radio_status_message, M.MAVLink_setup_signing_message]


@budget(ci=60)
@given(stream=st.lists(st.tuples(st.sampled_from(ANY_MESSAGES).flatmap(messages), sources, st.booleans(),
                                 st.floats(0, 1e4)), max_size=12))
@guarded
def test_fuzz_any_message_stream_never_raises_and_every_reply_packs(stream):
    """Any mix of messages, any fields, any source, on either link (one signs), at any time,
    with polls in between: the service never raises and every reply can go on the wire."""
    service, _, links, _ = make(Vehicle(answers=[True, False]), links=[Link(signing=True), Link()],
                                on_signing=lambda key, ts: None)
    for k, (msg, src, first, now) in enumerate(stream):
        service.handle(links[0] if first else links[1], wire(msg, src), now)
        service.poll(now + 0.5, None if k % 2 else now)


# -- SETUP_SIGNING ---------------------------------------------------------------------------------------
@budget(ci=150)
@given(msg=st.builds(lambda target, key, ts: M.MAVLink_setup_signing_message(*target, key, ts), targets,
                    st.lists(integers_of("uint8_t"), min_size=32, max_size=32) | st.just([0] * 32),
                    st.sampled_from([0, 1]) | integers_of("uint64_t")),
       src=sources, link=st.sampled_from(["plain", "signed", "trusted"]), armed=st.booleans(),
       answer=st.sampled_from(["none", None, "the disk is full"]))
@guarded
def test_fuzz_setup_signing_takes_a_key_only_over_a_signed_or_trusted_link_while_disarmed(msg, src, link, armed,
                                                                                         answer):
    """SETUP_SIGNING with any key, timestamp and target, on a plain, signed or trusted link,
    armed or not, where signing can or cannot be set: the key is handed on (an all-zero key and
    timestamp as None: signing off) exactly when the message is for us, came over a signed or
    trusted link and the vehicle is disarmed; otherwise nothing changes. Always one STATUSTEXT
    saying which, on every link, and it packs."""
    msg = wire(msg, src)
    calls: list = []

    def on_signing(key, ts):
        calls.append((key, ts))
        return answer

    service, _, links, _ = make(Vehicle(armed=armed), links=[Link(signing=link == "signed",
                                                                  trusted=link == "trusted"), Link()],
                                on_signing=None if answer == "none" else on_signing)
    service.handle(links[0], msg, 0.0)
    if not for_us((msg.target_system, msg.target_component)):
        assert not calls and not links[0].sent and not links[1].sent
        return
    may = link != "plain" and not armed and answer != "none"
    note(f"SETUP_SIGNING: {'taken' if may else 'refused'}")
    key = bytes(msg.secret_key)
    assert calls == ([(None if not any(key) and msg.initial_timestamp == 0 else key, msg.initial_timestamp)]
                     if may else []), calls
    for lk in links:
        texts = lk.of("STATUSTEXT")
        assert len(texts) >= 1 and len(texts) == len(lk.sent), lk.sent


# -- against the real supervisor ----------------------------------------------------------------------------
ORIGIN = GeodeticOrigin(CONFIG.geodetic.lat_deg, CONFIG.geodetic.lon_deg, CONFIG.geodetic.alt_m)


class View:
    """The supervisor's VehicleView: the latest state, fresh."""

    lockstep = False

    def __init__(self):
        self.frame: StateFrame | None = None

    def link_age(self) -> float:
        return 0.0 if self.frame is not None else math.inf

    def state_age(self) -> float:
        return 0.0 if self.frame is not None else math.inf


def flying_vehicle():
    """A supervisor as the process builds it (tests/unit/test_supervisor.py), a mission loaded."""
    controller_for = lambda c: TrackingController(c.controller)  # noqa: E731
    core = ControlCore(controller_for(CONFIG), None, CONFIG.controller.limits)
    view = View()
    runner = MissionRunner(None, lambda: sup.envelope(), ORIGIN)
    sup = Supervisor(core, view, CONFIG, runner, controller_for, lambda e: None)
    runner.items = Mission.of([waypoint_item(0, [40.0, 0.0, 5.0], ORIGIN), waypoint_item(1, [40.0, 40.0, 5.0], ORIGIN)])
    return sup, view


def state_at(t: float, xi, yaw: float) -> StateFrame:
    return StateFrame(int(t * 1e6), 0, np.array(xi, dtype=float),
                      np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)]), np.array([1.0, 0.0, 0.0]), np.zeros(3))


MODE_NUMBERS = [int(m) for m in Mode]
vehicle_commands = st.one_of(
    st.builds(lambda p1: (M.MAV_CMD_COMPONENT_ARM_DISARM, [p1]), st.sampled_from([1.0, 1.0, 0.0]) | floats32),
    st.builds(lambda m: (M.MAV_CMD_DO_SET_MODE, [float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), m]),
              st.sampled_from([float(m) for m in MODE_NUMBERS]) | floats32),
    st.builds(lambda first: (M.MAV_CMD_MISSION_START, [first]), st.sampled_from([0.0, 1.0]) | floats32),
    st.builds(lambda s: (M.MAV_CMD_DO_CHANGE_SPEED, [1.0, s]), st.floats(0.1, 3.0).map(lambda v: float(np.float32(v))) | floats32),
    st.just((M.MAV_CMD_NAV_RETURN_TO_LAUNCH, [])),
)
guided = st.builds(
    lambda frame, pos, xyz, v: M.MAVLink_set_position_target_local_ned_message(
        0, 1, 1, frame, 0b111111000000 | (0b111000 if pos else 0b111), *xyz, *v, 0, 0, 0, 0, 0),
    st.sampled_from([M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED]), st.booleans(),
    st.lists(st.floats(-300, 300, width=32) | floats32, min_size=3, max_size=3),
    st.lists(st.floats(-3, 3, width=32) | floats32, min_size=3, max_size=3))
states = st.builds(lambda dt, xi, yaw: ("state", dt, xi, yaw), st.floats(0.0, 30.0),
                   st.lists(st.floats(-200, 200), min_size=3, max_size=3).map(lambda v: [v[0], v[1], abs(v[2]) % 20]),
                   st.floats(-math.pi, math.pi))
param_steps = st.builds(lambda pid, value: ("param", M.MAVLink_param_set_message(1, 1, pid, value, M.MAV_PARAM_TYPE_REAL32)),
                        st.sampled_from(NAMES).map(str.encode), floats32)
steps = st.one_of(vehicle_commands.map(lambda c: ("command", *c)), guided.map(lambda m: ("guided", m)), states,
                  param_steps)
#: arm, then a mode (GUIDED often), so the steps after it act on a flying vehicle
prefix = st.tuples(st.just(("command", M.MAV_CMD_COMPONENT_ARM_DISARM, [1.0])),
                   st.sampled_from([int(Mode.GUIDED), int(Mode.GUIDED), int(Mode.AUTO), int(Mode.LOITER),
                                    int(Mode.SURFACE)]).map(
                       lambda m: ("command", M.MAV_CMD_DO_SET_MODE, [float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), m])))


def assert_references_finite(sup, t: float) -> None:
    """Sample the reference the core flies now and far ahead: every value finite."""
    ref = sup.core.reference
    if ref is None:
        return
    for dt in (0.0, 0.01, 1.0, 10.0, 100.0, 1e3, 1e4):
        s = ref.sample(t + dt)
        for name in ("xi", "v", "a"):
            value = np.asarray(getattr(s, name), dtype=float)
            assert np.all(np.isfinite(value)), f"reference {name} at t+{dt:g} s is {value} ({type(ref).__name__})"
    speed = sup.max_ref_speed()
    assert speed is None or math.isfinite(speed), speed


@budget(ci=40)
@given(start=prefix, script=st.lists(steps, min_size=1, max_size=10))
# The 10^5 campaign's find: gains that admit less than the envelope's least speed, set armed in
# STANDBY (no reference speed to check them against), then RTL: the envelope raised ValueError.
@example(start=(("command", M.MAV_CMD_COMPONENT_ARM_DISARM, [1.0]),
                ("command", M.MAV_CMD_DO_SET_MODE, [float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 2])),
         script=[("command", M.MAV_CMD_DO_SET_MODE, [float(M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 0.0]),
                 ("param", M.MAVLink_param_set_message(1, 1, b"CTL_KP1", 1.0, M.MAV_PARAM_TYPE_REAL32)),
                 ("command", M.MAV_CMD_NAV_RETURN_TO_LAUNCH, [])])
@guarded
def test_fuzz_supervisor_behind_the_service_never_flies_a_non_finite_reference(start, script):
    """Arm, modes, mission start, speed changes, RTL, GUIDED targets and parameters with any
    values, between vehicle states anywhere, through the service into the real supervisor:
    never an exception, one valid ACK per command, a parameter set is the one the supervisor
    flies, and every reference flown samples finite."""
    sup, view = flying_vehicle()
    link = Link()
    service = GcsService([link], CONFIG, ParamTable(CONFIG), sup, snapshot, sup.apply_config,
                         sysid=1, compid=1, params_path=None)
    t = 0.0
    view.frame = state_at(t, [0.0, 0.0, 5.0], 0.0)
    sup.on_state(view.frame, new_epoch=False, gap=None)
    for step in [*start, *script]:
        if step[0] == "state":
            _, dt, xi, yaw = step
            gap = dt
            t += dt
            view.frame = state_at(t, xi, yaw)
            sup.on_state(view.frame, new_epoch=False, gap=gap)
        elif step[0] == "command":
            _, cmd, p = step
            before = len(link.of("COMMAND_ACK"))
            service.handle(link, wire(M.MAVLink_command_long_message(1, 1, cmd, 0, *(p + [0.0] * (7 - len(p))))), t)
            acks = link.of("COMMAND_ACK")[before:]
            assert len(acks) == 1 and acks[0].command == cmd and acks[0].result in VALID_RESULTS, acks
            note(f"{M.enums['MAV_CMD'][cmd].name}: {M.enums['MAV_RESULT'][acks[0].result].name}")
        else:
            service.handle(link, wire(step[1]), t)
            assert sup.config is service.config, "an accepted PARAM_SET reaches the supervisor"
        assert_references_finite(sup, t)
    note(f"final mode {sup.mode.name}")
