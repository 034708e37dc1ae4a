"""Mission protocol state machine: upload/download/clear/set current, timeouts, rejections (no sockets)."""

import math
import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.mission.items import GeodeticOrigin, Mission, MissionItem, waypoint_item  # noqa: E402
from autopilot.mission.protocol import MissionProtocol, ProtocolSettings, TransferState  # noqa: E402
from autopilot.mission.store import MissionStore  # noqa: E402
from autopilot.guidance.envelope import Envelope  # noqa: E402
from autopilot.mission.validation import validate  # noqa: E402

ORIGIN = GeodeticOrigin(43.1, 5.9, 0.0)
ENV = Envelope()
GCS = (255, 190)


def wire(msg, src=GCS):
    """Through a real MAVLink 2 encode/decode, so headers (source ids) exist as on a link."""
    buf = msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return M.MAVLink(None).decode(bytearray(buf))


def mission_items():
    return [waypoint_item(0, [40, 0, 5], ORIGIN), waypoint_item(1, [40, 40, 8], ORIGIN),
            MissionItem(2, M.MAV_FRAME_MISSION, M.MAV_CMD_DO_CHANGE_SPEED, param1=1, param2=0.5, param3=-1),
            waypoint_item(3, [0, 40, 8], ORIGIN),
            waypoint_item(4, [0, -40, 6], ORIGIN, command=M.MAV_CMD_NAV_LOITER_TURNS, param1=2, param3=-10)]


def make(accepted=None, mission=None):
    installs = [] if accepted is None else accepted
    proto = MissionProtocol(lambda items: validate(items, ENV, ORIGIN), mission=mission,
                            on_accept=lambda m: installs.append(m))
    return proto, installs


def upload(proto, items, now=0.0, src=GCS):
    """Drive an upload like a GCS; returns every message the vehicle sent."""
    sent = proto.handle(wire(M.MAVLink_mission_count_message(1, 1, len(items), 0), src), now)
    out = list(sent)
    while sent and sent[0].get_type() == "MISSION_REQUEST_INT":
        req = sent[0]
        assert (req.target_system, req.target_component) == src
        sent = proto.handle(wire(items[req.seq].to_message(1, 1), src), now)
        out += sent
    return out


def download(proto, now=0.0):
    count = proto.handle(wire(M.MAVLink_mission_request_list_message(1, 1, 0)), now)[0]
    assert count.get_type() == "MISSION_COUNT"
    items = []
    for seq in range(count.count):
        msg = proto.handle(wire(M.MAVLink_mission_request_int_message(1, 1, seq, 0)), now)[0]
        assert msg.get_type() == "MISSION_ITEM_INT" and msg.seq == seq
        items.append(MissionItem.from_message(wire(msg, (1, 1))))
    proto.handle(wire(M.MAVLink_mission_ack_message(1, 1, M.MAV_MISSION_ACCEPTED, 0)), now)
    return items


def acks(msgs):
    return [m.type for m in msgs if m.get_type() == "MISSION_ACK"]


def test_upload_download_round_trip_is_identical():
    proto, installs = make()
    out = upload(proto, mission_items())
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]
    assert len(installs) == 1 and list(installs[0]) == mission_items()
    assert math.isnan(installs[0][0].param4)      # NaN yaw survives and compares equal
    assert download(proto) == mission_items()
    assert proto.state is TransferState.IDLE


def test_legacy_mission_request_answered_with_item_int():
    proto, _ = make(mission=Mission.of(mission_items()))
    msg = proto.handle(wire(M.MAVLink_mission_request_message(1, 1, 1, 0)), 0.0)[0]
    assert msg.get_type() == "MISSION_ITEM_INT" and msg.seq == 1


def test_legacy_mission_item_upload_is_converted():
    proto, installs = make()
    proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 1, 0)), 0.0)
    legacy = M.MAVLink_mission_item_message(1, 1, 0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT,
                                            0, 1, 0, 0, 0, 0, 30.5, -12.25, 4.0)
    out = proto.handle(wire(legacy), 0.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED]
    assert (installs[0][0].x, installs[0][0].y) == (305000, -122500)


def test_rejection_keeps_previous_mission_and_names_the_item():
    old = Mission.of(mission_items())
    proto, installs = make(mission=old)
    bad = [waypoint_item(0, [40, 0, 5], ORIGIN), waypoint_item(1, [40, 0, 80], ORIGIN)]
    out = upload(proto, bad)
    assert acks(out) == [M.MAV_MISSION_INVALID_PARAM7]
    text = "".join(m.text for m in out if m.get_type() == "STATUSTEXT")
    assert "item 1" in text and "depth" in text
    assert installs == [] and proto.mission == old and download(proto) == list(old)


def test_unsupported_command_and_frame_codes():
    proto, _ = make()
    takeoff = [MissionItem(0, M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, M.MAV_CMD_NAV_TAKEOFF)]
    assert acks(upload(proto, takeoff)) == [M.MAV_MISSION_UNSUPPORTED]
    body = [MissionItem(0, M.MAV_FRAME_BODY_NED, M.MAV_CMD_NAV_WAYPOINT, z=5.0)]
    assert acks(upload(proto, body)) == [M.MAV_MISSION_UNSUPPORTED_FRAME]


def test_out_of_sequence_item_is_re_requested_and_dropped():
    proto, installs = make()
    items = mission_items()
    req = proto.handle(wire(M.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0)[0]
    assert req.seq == 0
    again = proto.handle(wire(items[2].to_message(1, 1)), 0.1)
    assert [m.get_type() for m in again] == ["MISSION_REQUEST_INT"] and again[0].seq == 0
    out = []
    for it in items:
        out = proto.handle(wire(it.to_message(1, 1)), 0.2)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and list(installs[0]) == items


def test_timeout_retries_then_cancels_and_keeps_previous():
    old = Mission.of(mission_items()[:2])
    proto, installs = make(mission=old)
    s = ProtocolSettings()
    proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 3, 0)), 0.0)
    proto.handle(wire(mission_items()[0].to_message(1, 1)), 0.1)
    assert proto.poll(0.5) == []                          # not due yet
    resent = []
    now = 0.1
    for _ in range(s.max_retries):
        now += s.item_timeout_s + 1e-3
        msgs = proto.poll(now)
        assert [m.get_type() for m in msgs] == ["MISSION_REQUEST_INT"] and msgs[0].seq == 1
        resent += msgs
        assert msgs[0].target_system == GCS[0]
    final = proto.poll(now + s.item_timeout_s + 1e-3)
    assert acks(final) == [M.MAV_MISSION_OPERATION_CANCELLED]
    assert proto.state is TransferState.IDLE and proto.mission == old and installs == []


def test_slow_client_within_timeout_succeeds_with_resends():
    proto, installs = make()
    items = mission_items()
    proto.handle(wire(M.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0)
    now = 0.0
    for it in items:
        now += 1.5                                   # slower than the item timeout
        assert proto.poll(now)[0].get_type() == "MISSION_REQUEST_INT"
        out = proto.handle(wire(it.to_message(1, 1)), now)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and len(installs) == 1


def test_second_uploader_is_denied_during_upload():
    proto, _ = make()
    proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 3, 0)), 0.0)
    other = proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 2, 0), (254, 1)), 0.0)
    assert acks(other) == [M.MAV_MISSION_DENIED] and other[0].target_system == 254


def test_lost_final_ack_is_repeated():
    proto, _ = make()
    items = mission_items()
    upload(proto, items)
    again = proto.handle(wire(items[-1].to_message(1, 1)), 1.0)
    assert acks(again) == [M.MAV_MISSION_ACCEPTED]


def test_clear_all_and_zero_count():
    proto, installs = make(mission=Mission.of(mission_items()))
    out = proto.handle(wire(M.MAVLink_mission_clear_all_message(1, 1, 0)), 0.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and len(proto.mission) == 0 and len(installs[-1]) == 0
    upload(proto, mission_items())
    out = proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 0, 0)), 0.0)
    assert acks(out) == [M.MAV_MISSION_ACCEPTED] and len(proto.mission) == 0


def test_set_current():
    proto, _ = make(mission=Mission.of(mission_items()))
    out = proto.handle(wire(M.MAVLink_mission_set_current_message(1, 1, 3)), 0.0)
    assert out[0].get_type() == "MISSION_CURRENT" and out[0].seq == 3 and proto.current_seq == 3
    out = proto.handle(wire(M.MAVLink_mission_set_current_message(1, 1, 9)), 0.0)
    assert out[0].get_type() == "STATUSTEXT" and proto.current_seq == 3


def test_fence_and_rally_download_empty_upload_unsupported():
    proto, _ = make()
    count = proto.handle(wire(M.MAVLink_mission_request_list_message(1, 1, M.MAV_MISSION_TYPE_FENCE)), 0.0)[0]
    assert count.get_type() == "MISSION_COUNT" and count.count == 0 and count.mission_type == 1
    out = proto.handle(wire(M.MAVLink_mission_count_message(1, 1, 2, M.MAV_MISSION_TYPE_RALLY)), 0.0)
    assert acks(out) == [M.MAV_MISSION_UNSUPPORTED]


def test_messages_for_other_systems_are_ignored():
    proto, _ = make()
    assert proto.handle(wire(M.MAVLink_mission_request_list_message(7, 1, 0)), 0.0) == []


def test_request_out_of_range():
    proto, _ = make(mission=Mission.of(mission_items()))
    out = proto.handle(wire(M.MAVLink_mission_request_int_message(1, 1, 99, 0)), 0.0)
    assert acks(out) == [M.MAV_MISSION_INVALID_SEQUENCE]


def test_store_round_trip_and_corrupt_file(tmp_path):
    store = MissionStore(tmp_path / "mission.json")
    assert len(store.load()) == 0 and store.load_error is None
    m = Mission.of(mission_items())
    store.save(m)
    assert MissionStore(tmp_path / "mission.json").load() == m
    (tmp_path / "mission.json").write_text("{ not json")
    s2 = MissionStore(tmp_path / "mission.json")
    assert len(s2.load()) == 0 and "not valid JSON" in s2.load_error
    store.save(m)
    text = (tmp_path / "mission.json").read_text().replace('"command": 16', '"command": 17', 1)
    (tmp_path / "mission.json").write_text(text)
    s3 = MissionStore(tmp_path / "mission.json")
    assert len(s3.load()) == 0 and "hash" in s3.load_error


def test_rejected_upload_never_touches_the_store(tmp_path):
    store = MissionStore(tmp_path / "mission.json")
    good = Mission.of(mission_items())
    store.save(good)
    proto = MissionProtocol(lambda items: validate(items, ENV, ORIGIN), mission=store.load(),
                            on_accept=lambda m: store.save(m))
    upload(proto, [MissionItem(0, M.MAV_FRAME_LOCAL_NED, M.MAV_CMD_NAV_WAYPOINT, z=math.nan)])
    assert MissionStore(tmp_path / "mission.json").load() == good
