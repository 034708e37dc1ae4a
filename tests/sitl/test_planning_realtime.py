"""SITL tier, real time: a 200-item MISSION_START is planned off the event loop.

`auv-sim run` and `auv-autopilot` in real time on loopback; a ground station (auv_tools'
GcsClient) uploads the 200-item survey, arms and sends MAV_CMD_MISSION_START. Planned on the
event loop, the control loop stood still for the whole plan (0.4 s on a quiet machine) and no
message at all left the autopilot meanwhile. Judged on the order of events, not on wall time:
COMMAND_ACK IN_PROGRESS comes first; between it and the final ACCEPTED the autopilot goes on
telemetering ATTITUDE stamped with advancing vehicle time (each stamp is a control tick's
state), any progress it tells only grows, and its HEARTBEAT still shows STANDBY; after it, AUTO.
"""

from __future__ import annotations

import time

from autopilot.mav import mavlink2 as M
from auv_tools.gcs.client import GcsClient
from auv_tools.restart_drill import survey_mission
from auv_tools.sitl_pair import Flight, FlightSpec, free_port

AUTO, STANDBY = 1, 0


def test_a_200_item_mission_start_in_real_time_is_planned_while_the_loop_ticks(tmp_path):
    gport = free_port("mavlink")
    spec = FlightSpec(lockstep=False, mission=None, arm=False, duration=None, status_interval=0.5,
                      state_dir=tmp_path, autopilot_args=["--gcs", f"udpin:127.0.0.1:{gport}"])
    with Flight(spec), GcsClient(f"udpout:127.0.0.1:{gport}", timeout=10.0) as g:
        g.wait_heartbeat(30.0)
        g.mission_upload(list(survey_mission(200).items), timeout=30.0)
        g.arm(timeout=10.0)
        g.mav.command_long_send(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)
        events: list[tuple[str, int]] = []          # ("ack", result) | ("attitude", ms) | ("heartbeat", mode)
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline:
            m = g.poll(1.0)
            if m is None:
                continue
            kind = m.get_type()
            if kind == "COMMAND_ACK" and m.command == M.MAV_CMD_MISSION_START:
                events.append(("ack", m.result))
                if m.result != M.MAV_RESULT_IN_PROGRESS:
                    break
                events.append(("progress", m.progress))
            elif kind == "ATTITUDE":
                events.append(("attitude", m.time_boot_ms))
            elif kind == "HEARTBEAT":
                events.append(("heartbeat", m.custom_mode))
        acks = [v for k, v in events if k == "ack"]
        if not acks or acks[-1] != M.MAV_RESULT_ACCEPTED:
            g.listen(1.0)                           # the STATUSTEXT saying why trails the ACK
        assert acks and acks[-1] == M.MAV_RESULT_ACCEPTED, f"MISSION_START answers {acks}; {g.telemetry.texts_since(0)}"
        assert acks[0] == M.MAV_RESULT_IN_PROGRESS, f"no IN_PROGRESS before the final ACK: {acks}"
        first = next(i for i, (k, v) in enumerate(events) if k == "ack")
        during = events[first:-1]
        stamps = [v for k, v in during if k == "attitude"]
        assert len(set(stamps)) >= 2 and stamps == sorted(stamps), \
            f"the control loop did not tick while the plan was built (ATTITUDE stamps {stamps})"
        progress = [v for k, v in during if k == "progress" and v != 255]
        assert progress == sorted(progress) and all(0 <= v <= 99 for v in progress), f"IN_PROGRESS progress {progress}"
        modes = [v for k, v in during if k == "heartbeat"]
        assert all(mode == STANDBY for mode in modes), f"the mode changed before the plan was ready: {modes}"
        g.wait_for("HEARTBEAT", 10.0, "HEARTBEAT in AUTO", lambda hb: hb.custom_mode == AUTO)
