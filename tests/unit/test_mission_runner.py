"""Unit tier: the mission runner — store, protocol and progress — with no socket: MAVLink
messages go through a real encode/decode and straight into its protocol."""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.guidance import Envelope  # noqa: E402
from autopilot.mission.items import GeodeticOrigin, Mission, waypoint_item  # noqa: E402
from autopilot.mission.progress import ProgressKind  # noqa: E402
from autopilot.mission.runner import MissionRunner  # noqa: E402
from autopilot.mission.store import MissionStore, read_mission  # noqa: E402

ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)
ENV = Envelope()
GCS = (255, 190)


def wire(msg, src=GCS):
    buf = msg.pack(M.MAVLink(None, srcSystem=src[0], srcComponent=src[1]))
    return M.MAVLink(None).decode(bytearray(buf))


def upload(runner: MissionRunner, items) -> list:
    out = runner.protocol.handle(wire(M.MAVLink_mission_count_message(1, 1, len(items), 0)), 0.0)
    sent = list(out)
    while out and out[0].get_type() == "MISSION_REQUEST_INT":
        out = runner.protocol.handle(wire(items[out[0].seq].to_message(1, 1)), 0.0)
        sent += out
    return sent


def square():
    return [waypoint_item(0, [40.0, 0.0, 5.0], ORIGIN), waypoint_item(1, [40.0, 40.0, 5.0], ORIGIN)]


def test_an_accepted_upload_is_stored_and_announced(tmp_path):
    store = MissionStore(tmp_path / "mission.json")
    runner = MissionRunner(store, lambda: ENV, ORIGIN)
    changes = []
    runner.on_change = lambda what: changes.append(what)
    sent = upload(runner, square())
    assert sent[-2].get_type() == "MISSION_ACK" and sent[-2].type == M.MAV_MISSION_ACCEPTED, sent[-2]
    assert len(runner.items) == 2 and read_mission(store.path) == runner.items
    assert changes == ["mission"]
    again = MissionRunner(store, lambda: ENV, ORIGIN)
    events = again.load()
    assert len(events) == 1 and "mission of 2 items loaded" in events[0].text, events
    assert again.items == runner.items and again.protocol.mission == runner.items


def test_a_store_that_cannot_be_written_refuses_the_upload_and_keeps_the_old_mission(tmp_path):
    blocked = tmp_path / "file"
    blocked.write_text("")
    runner = MissionRunner(MissionStore(blocked / "mission.json"), lambda: ENV, ORIGIN)
    sent = upload(runner, square())
    ack = next(m for m in sent if m.get_type() == "MISSION_ACK")
    assert ack.type == M.MAV_MISSION_DENIED and not runner.items
    texts = [m.text for m in sent if m.get_type() == "STATUSTEXT"]
    assert any("cannot save the mission" in t for t in texts), texts


def test_a_damaged_store_starts_empty_with_a_warning(tmp_path):
    path = tmp_path / "mission.json"
    path.write_text("{not json")
    runner = MissionRunner(MissionStore(path), lambda: ENV, ORIGIN)
    events = runner.load()
    assert not runner.items and len(events) == 1 and "not valid JSON" in events[0].text, events


def test_validation_uses_the_envelope_in_force():
    limit = [ENV]
    runner = MissionRunner(None, lambda: limit[0], ORIGIN)
    far = [waypoint_item(0, [0.0, 900.0, 5.0], ORIGIN)]
    assert upload(runner, far)[-2].type == M.MAV_MISSION_ACCEPTED
    limit[0] = Envelope(max_range_m=500.0)
    sent = upload(runner, far)
    ack = next(m for m in sent if m.get_type() == "MISSION_ACK")
    assert ack.type != M.MAV_MISSION_ACCEPTED and len(runner.items) == 1, "the previous mission stays"


def test_progress_events_and_mission_state():
    runner = MissionRunner(None, lambda: ENV, ORIGIN)
    assert runner.mission_state(active=False) == (0, 0, M.MISSION_STATE_NO_MISSION)
    runner.items = Mission.of(square())
    assert runner.mission_state(active=False) == (0, 2, M.MISSION_STATE_NOT_STARTED)
    assert runner.select(5) is not None and runner.select(1) is None and runner.start_seq == 1
    runner.select(0)
    ref = runner.plan([0.0, 0.0, 5.0], 0.0, 0.0, ENV, home=None, speed=None)
    assert abs(ref.sample(0.0).xi[0]) < 1e-9
    assert runner.mission_state(active=True) == (0, 2, M.MISSION_STATE_ACTIVE)
    assert runner.mission_state(active=False)[2] == M.MISSION_STATE_PAUSED
    first, second = runner.progress.plan.items
    events = runner.update(first.t + 1.0, first.point)
    assert [(e.kind, e.seq) for e in events] == [(ProgressKind.REACHED, 0), (ProgressKind.CURRENT, 1)]
    assert runner.protocol.current_seq == 1
    events = runner.update(second.t + 1.0, second.point)
    assert [(e.kind, e.seq) for e in events] == [(ProgressKind.REACHED, 1), (ProgressKind.COMPLETE, 1)]
    assert runner.mission_state(active=True)[2] == M.MISSION_STATE_COMPLETE
    assert runner.end_action == "loiter"


def test_set_current_asks_the_owner():
    runner = MissionRunner(None, lambda: ENV, ORIGIN)
    upload(runner, square())
    runner.on_change = lambda what: "no vehicle state yet" if what == "current" else None
    out = runner.protocol.handle(wire(M.MAVLink_mission_set_current_message(1, 1, 1)), 0.0)
    assert out[0].get_type() == "STATUSTEXT" and "no vehicle state yet" in out[0].text, out
    runner.on_change = lambda what: None
    out = runner.protocol.handle(wire(M.MAVLink_mission_set_current_message(1, 1, 1)), 0.0)
    assert out[0].get_type() == "MISSION_CURRENT" and runner.start_seq == 1
