"""Unit tier: the GCS service decodes MAVLink into typed requests and answers with
COMMAND_ACK / STATUSTEXT, against a fake vehicle and fake links (no socket)."""

from __future__ import annotations

import math
import os

import numpy as np

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.config import load_autopilot_config  # noqa: E402
from autopilot.links.gcs.params import ParamTable  # noqa: E402
from autopilot.links.gcs.service import GcsService  # noqa: E402
from autopilot.links.gcs.telemetry import Snapshot  # noqa: E402
from autopilot.mission.progress import ProgressEvent, ProgressKind  # noqa: E402
from autopilot.requests import (Arm, ChangeSpeed, Disarm, Event, GuidedPosition, GuidedVelocity, Outcome,  # noqa: E402
                                ReturnToLaunch, SetMode, Severity, StartMission)
from gcs_fakes import GCS, FakeLink, wire  # noqa: E402

CONFIG = load_autopilot_config()


Link = FakeLink


class Vehicle:
    """Records the requests; refuses what `refuse` names."""

    armed = False

    def __init__(self, refuse: str = ""):
        self.requests: list = []
        self.refuse = refuse
        self.lost: list = []

    def handle(self, request):
        self.requests.append(request)
        return Outcome.refused(self.refuse) if self.refuse else Outcome.ok()

    def max_ref_speed(self):
        return 1.0

    def gain_problem(self, config):
        return None

    def gcs_lost(self, why):
        self.lost.append(why)

    def gcs_regained(self):
        self.lost.append("regained")


def make(vehicle=None, links=2):
    vehicle = vehicle or Vehicle()
    links = [Link() for _ in range(links)]
    applied = []
    snap = Snapshot(time_boot_ms=1, custom_mode=1, armed=True, critical=False, flying=True, auto=True,
                    mission_seq=3, mission_total=5, mission_state=M.MISSION_STATE_ACTIVE)
    service = GcsService(links, CONFIG, ParamTable(CONFIG), vehicle, lambda: snap, applied.append,
                         sysid=1, compid=1, params_path=None)
    return service, vehicle, links, applied


def command(cmd, *params):
    p = list(params) + [0.0] * (7 - len(params))
    return wire(M.MAVLink_command_long_message(1, 1, cmd, 0, *p))


def test_commands_become_typed_requests_acked_on_the_asking_link():
    service, vehicle, (a, b), _ = make()
    for msg in (command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0),
                command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3),
                command(M.MAV_CMD_MISSION_START, 2), command(M.MAV_CMD_DO_CHANGE_SPEED, 1, 0.6),
                command(M.MAV_CMD_NAV_RETURN_TO_LAUNCH)):
        service.handle(a, msg, 0.0)
    assert vehicle.requests == [Arm(), Disarm(), SetMode(3), StartMission(2), ChangeSpeed(np.float32(0.6)),
                                ReturnToLaunch()]
    acks = a.of("COMMAND_ACK")
    assert len(acks) == 6 and all(ack.result == M.MAV_RESULT_ACCEPTED for ack in acks)
    assert all((ack.target_system, ack.target_component) == GCS for ack in acks)
    assert not b.sent, "a command's answer goes back on the link it came on"


def test_a_refusal_is_denied_with_a_statustext_on_every_link():
    service, vehicle, (a, b), _ = make(Vehicle(refuse="Arm refused: no vehicle state received yet"))
    service.handle(a, command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1), 0.0)
    assert a.of("COMMAND_ACK")[0].result == M.MAV_RESULT_DENIED
    for link in (a, b):
        text = link.of("STATUSTEXT")
        assert link.texts() == ["Arm refused: no vehicle state received yet"]
        assert text[0].severity == M.MAV_SEVERITY_WARNING


def test_a_mode_without_the_custom_flag_or_not_whole_is_refused_before_the_vehicle():
    service, vehicle, (a, _), _ = make()
    service.handle(a, command(M.MAV_CMD_DO_SET_MODE, 0, 1), 0.0)
    service.handle(a, command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 2.5), 0.0)
    assert not vehicle.requests
    assert [ack.result for ack in a.of("COMMAND_ACK")] == [M.MAV_RESULT_DENIED] * 2
    texts = a.texts()
    assert "CUSTOM_MODE_ENABLED" in texts[0] and "2.5" in texts[1], texts


def test_an_unknown_command_is_unsupported():
    service, vehicle, (a, _), _ = make()
    service.handle(a, command(M.MAV_CMD_DO_SET_SERVO, 1, 1500), 0.0)
    assert a.of("COMMAND_ACK")[0].result == M.MAV_RESULT_UNSUPPORTED and not vehicle.requests


def test_position_targets_are_decoded_by_frame_and_type_mask():
    service, vehicle, (a, _), _ = make()
    ignore_pos = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_Z_IGNORE)
    ignore_vel = (M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE
                  | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE)

    def target(frame, mask, xyz=(10.0, 20.0, 3.0), v=(0.5, 0.0, 0.1)):
        return wire(M.MAVLink_set_position_target_local_ned_message(0, 1, 1, frame, mask, *xyz, *v,
                                                                     0, 0, 0, 0, 0))

    service.handle(a, target(M.MAV_FRAME_LOCAL_NED, ignore_vel), 0.0)
    service.handle(a, target(M.MAV_FRAME_LOCAL_OFFSET_NED, ignore_vel), 0.0)
    service.handle(a, target(M.MAV_FRAME_LOCAL_NED, ignore_pos), 0.0)
    service.handle(a, target(M.MAV_FRAME_BODY_NED, ignore_vel), 0.0)
    service.handle(a, target(M.MAV_FRAME_LOCAL_NED, ignore_pos | ignore_vel), 0.0)
    pos, rel, vel = vehicle.requests
    assert isinstance(pos, GuidedPosition) and not pos.relative and np.allclose(pos.target, [10, 20, 3])
    assert isinstance(rel, GuidedPosition) and rel.relative
    assert isinstance(vel, GuidedVelocity) and np.allclose(vel.velocity, [0.5, 0.0, 0.1])
    texts = a.texts()
    assert any("frame 8" in t for t in texts) and any("neither position nor velocity" in t for t in texts), texts


def test_param_set_applies_echoes_to_every_link_and_a_rejection_keeps_the_value():
    service, vehicle, (a, b), applied = make()
    service.handle(a, wire(M.MAVLink_param_set_message(1, 1, b"INR_K1_Z", 1234.0, M.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert len(applied) == 1 and applied[0].controller.inner.K1[2] == 1234.0
    for link in (a, b):
        echo = link.of("PARAM_VALUE")[-1]
        assert echo.param_id == "INR_K1_Z" and echo.param_value == 1234.0
    service.handle(a, wire(M.MAVLink_param_set_message(1, 1, b"INR_K1_Z", math.nan, M.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert len(applied) == 1 and b.of("PARAM_VALUE")[-1].param_value == 1234.0, "the old value is echoed"
    assert any("INR_K1_Z" in t and "finite" in t for t in b.texts()), b.texts()


def test_events_and_mission_progress_go_out_as_mavlink():
    service, _, (a, b), _ = make()
    service.event(Event.critical("FAILSAFE link_lost: no frame from the vehicle for 1.20 s; zero thrust and torque"))
    service.mission_event(ProgressEvent(ProgressKind.REACHED, 2))
    service.mission_event(ProgressEvent(ProgressKind.CURRENT, 3))
    for link in (a, b):
        chunks = link.of("STATUSTEXT")
        assert len(chunks) == 2 and chunks[0].severity == Severity.CRITICAL, "a long text in 50-character chunks"
        assert "".join(c.text for c in chunks).startswith("FAILSAFE link_lost")
        assert link.of("MISSION_ITEM_REACHED")[0].seq == 2
        current = link.of("MISSION_CURRENT")[0]
        assert (current.seq, current.total, current.mission_state) == (3, 5, M.MISSION_STATE_ACTIVE)


def test_statustext_is_ascii_with_the_symbols_spelt_out():
    """pymavlink decodes STATUSTEXT as ASCII: a "°" sent as UTF-8 arrived as "��"."""
    service, _, (a, _b), _ = make()
    service.event(Event.warning("Arm refused: sup|v_r| ≤ 0.154 m/s by (38), on a 15° climb; |ξ̃| 5 µs — Ĵ×2"))
    chunks = a.of("STATUSTEXT")
    assert all(len(c.text) == 50 for c in chunks[:-1]) and len(chunks) == 2, [c.text for c in chunks]
    assert "".join(c.text for c in chunks) == \
        "Arm refused: sup|v_r| <= 0.154 m/s by (38), on a 15 deg climb; |xi| 5 us - Jx2"


def test_gcs_heartbeat_loss_and_regain_reach_the_vehicle_once_each():
    service, vehicle, (a, _), _ = make()
    hb = wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    service.handle(a, hb, 10.0)
    service.poll(14.0)
    assert vehicle.lost == []
    service.poll(15.5)
    service.poll(16.0)
    assert len(vehicle.lost) == 1 and "no GCS heartbeat for 5.5 s" in vehicle.lost[0]
    service.handle(a, hb, 17.0)
    assert vehicle.lost[-1] == "regained"
    beats = a.of("HEARTBEAT")
    assert beats and beats[0].type == M.MAV_TYPE_SUBMARINE and beats[0].custom_mode == 1
    assert beats[0].base_mode & M.MAV_MODE_FLAG_AUTO_ENABLED and beats[0].base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED


class Clock:
    """A vehicle whose clock the test moves: the snapshot is stamped with its time."""

    def __init__(self):
        self.t = 0.0

    def snapshot(self) -> Snapshot:
        return Snapshot(time_boot_ms=int(round(self.t * 1e3)), custom_mode=1, armed=True, critical=False,
                        flying=True, auto=True, xi=np.array([self.t, 0.0, 5.0]), q=np.array([1.0, 0.0, 0.0, 0.0]),
                        V=np.array([1.0, 0.0, 0.0]), Omega=np.zeros(3), time_usec=int(round(self.t * 1e6)),
                        ref_xi=np.array([self.t, 0.002, 5.0]), ref_v=np.array([1.0, 0.0, 0.0]),
                        ref_a=np.zeros(3))


def stamped(link: Link, kind: str) -> list[int]:
    return [m.time_boot_ms for m in link.of(kind)]


def fly(speed_up: float, wall_s: float, poll_s: float = 0.01):
    """Poll the service every `poll_s` of wall time while the vehicle clock runs `speed_up` times faster."""
    clock = Clock()
    vehicle = Vehicle()
    (link,) = links = [Link()]
    service = GcsService(links, CONFIG, ParamTable(CONFIG), vehicle, clock.snapshot, lambda c: None,
                         sysid=1, compid=1, params_path=None)
    for k in range(int(round(wall_s / poll_s)) + 1):
        clock.t = k * poll_s * speed_up
        service.poll(100.0 + k * poll_s, clock.t)
    return link


def test_streams_run_per_vehicle_second_and_one_cycle_shares_one_stamp():
    link = fly(speed_up=1.0, wall_s=2.0)
    position, target = stamped(link, "LOCAL_POSITION_NED"), stamped(link, "POSITION_TARGET_LOCAL_NED")
    assert position == target, "equal-rate streams are sampled in the same cycle, with the same stamp"
    assert len(position) == 11 and np.allclose(np.diff(position), 200), f"5 Hz of vehicle time: {position}"
    assert len(stamped(link, "ATTITUDE")) == 21
    assert set(position) <= set(stamped(link, "ATTITUDE")), "the 5 Hz instants are 10 Hz instants too"
    xtrack = [m.xtrack_error for m in link.of("NAV_CONTROLLER_OUTPUT")]
    assert len(xtrack) == 11 and np.allclose(xtrack, -0.002, atol=1e-6), "2 mm to port of the reference's course"


def test_a_fast_vehicle_clock_is_capped_in_whole_cycles():
    link = fly(speed_up=50.0, wall_s=2.0)
    cycles = sorted(set(stamped(link, "ATTITUDE")))
    assert len(cycles) <= 2 * CONFIG.gcs.max_cycle_hz + 1, f"{len(cycles)} cycles in 2 s of wall time"
    for kind in ("ATTITUDE", "LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED"):
        stamps = stamped(link, kind)
        assert len(stamps) == len(set(stamps)), f"{kind}: at most one message per cycle"
    assert stamped(link, "LOCAL_POSITION_NED") == stamped(link, "POSITION_TARGET_LOCAL_NED"), \
        "a skipped cycle is skipped whole: position and target still pair by stamp"
    assert stamped(link, "ATTITUDE")[-1] >= 99_000, "the stamps run on the vehicle's clock (100 s in 2 s)"


def test_a_restarted_vehicle_clock_restarts_the_streams():
    clock = Clock()
    (link,) = links = [Link()]
    service = GcsService(links, CONFIG, ParamTable(CONFIG), Vehicle(), clock.snapshot, lambda c: None,
                         sysid=1, compid=1, params_path=None)
    for k, t in enumerate([50.0, 50.2, 50.4, 0.0, 0.2, 0.4]):
        clock.t = t
        service.poll(10.0 + 0.2 * k, t)
    assert stamped(link, "LOCAL_POSITION_NED") == [50_000, 50_200, 50_400, 0, 200, 400]
