"""SITL tier: crashes and restarts (docs/RELIABILITY.md, section 3).

One simulator, one state directory and one ground station for the whole file
(auv_tools/restart_drill.py's Rig: `auv-sim run --lockstep --speed max`, the calm scenario,
`auv-autopilot --lockstep --gcs udpout:...` toward a GcsClient listening, as QGroundControl
does); the autopilot is killed with SIGKILL and started again on the same state directory
and ports, the ground station staying up. In order:

1. mid-mission, in AUTO past the first item, in a burst of PARAM_SETs sent without waiting
   (each saved with fsync before its echo, so the kill most likely lands in a save): the new
   autopilot boots disarmed in STANDBY and says so in a STATUSTEXT naming the dead pid; every
   parameter is what the ground station saw echoed, except the burst's, which is the last
   echoed or one sent after it (saved, not yet echoed), never an older or another value; the
   stored mission downloads identical; nothing damaged, no temporary left; it stays disarmed;
2. mid-upload of a 200-item mission (killed when item 100 went out): the previous mission,
   whole; then the same upload to its MISSION_ACK and a kill right after it: the 200 items
   (the ACK comes only once the mission is on disk);
3. the simulator killed mid-mission and started again on the same port: the link_lost
   failsafe within the link timeout, then the new epoch flown (SURFACE, as the lost link
   aborted the mission), the times printed (`pytest -s`) and recorded as properties.

The tests depend on each other's state (what is stored); they run in file order.
"""

from __future__ import annotations

import json
import math
import random

import pytest

from autopilot.config import load_autopilot_config
from autopilot.links.gcs.params import ParamTable
from autopilot.mission.items import f32
from autopilot.mission.store import read_mission
from auv_tools.gcs.client import mavlink2 as M
from auv_tools.restart_drill import Rig, kill_in_param_burst, kill_in_upload, loop_mission, survey_mission

CONFIG = load_autopilot_config()
DEFAULTS = {name: f32(v) for name, v in ParamTable(CONFIG).defaults.items()}   # as PARAM_VALUE carries them
STORM = "FS_GCS_TMO"            # harmless in flight; 5 s by default, the storm sets 10, 10.5, ...
PRESET = {"CTL_KXI_Y": 1500.0, "MIS_END_ACT": 1.0}    # accepted before the flight


class Ledger:
    """What the ground station saw accepted: the truth a restarted autopilot must hold."""

    def __init__(self):
        self.params: dict[str, float] = {}
        self.mission = None


@pytest.fixture(scope="module")
def rig(tmp_path_factory):
    with Rig(tmp_path_factory.mktemp("restart-state"), lockstep=True, speed=None, status_interval=0.1) as r:
        r.ledger = Ledger()
        yield r


def restart(rig: Rig, pid: int):
    """Start the autopilot again; the boot report checked; the restart's record."""
    r = rig.restart_autopilot(pid)
    assert r.boot_text.startswith(f"Rebooted after an unclean stop (pid {pid}, started "), \
        f"wanted the boot STATUSTEXT to name the unclean stop of pid {pid}, got {r.boot_text!r}"
    assert "disarmed, STANDBY" in r.boot_text, r.boot_text
    assert r.boot_severity == M.MAV_SEVERITY_WARNING, f"boot report severity {r.boot_severity}, wanted WARNING"
    return r


def assert_standby_and_idle(rig: Rig, seconds: float = 1.5) -> None:
    """HEARTBEATs disarmed in STANDBY for `seconds`, status lines idle (no command)."""
    g = rig.gcs
    t0 = g.telemetry.received_at["HEARTBEAT"]
    beats = []
    end = t0 + seconds
    while g.telemetry.received_at["HEARTBEAT"] < end or not beats:
        m = g.wait_for("HEARTBEAT", 5.0, "HEARTBEAT")
        beats.append((bool(m.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED), m.custom_mode, m.system_status))
    assert all(b == (False, 0, M.MAV_STATE_STANDBY) for b in beats), \
        f"wanted every HEARTBEAT disarmed in STANDBY (custom_mode 0, MAV_STATE_STANDBY), got {beats}"
    statuses = rig.status()
    assert statuses, f"no status line from the restarted autopilot; {rig.tails()}"
    assert all(not s["armed"] and s["mode"] == "STANDBY" and not s["active"] for s in statuses), \
        f"the restarted autopilot armed or flew by itself: {[(s['armed'], s['mode'], s['active']) for s in statuses]}"
    assert all(s["thrust"] in (None, 0.0) for s in statuses), f"thrust while disarmed: {[s['thrust'] for s in statuses]}"


def assert_state_files_clean(rig: Rig) -> None:
    d = rig.state_dir
    left = sorted(p.name for p in d.iterdir() if p.name.endswith(".tmp") or ".damaged-" in p.name)
    assert not left, f"temporaries or damaged copies in the state directory after the restart: {left}"
    text = rig.autopilot.text("stderr")
    assert "damaged" not in text and "CRITICAL" not in text, f"the restart found a damaged state file:\n{text}"


def test_kill_9_mid_mission_keeps_the_last_accepted_parameters_and_mission(rig):
    g, ledger = rig.gcs, rig.ledger
    ledger.params = g.param_list(timeout=15.0)
    for name, value in PRESET.items():
        ledger.params[name] = g.param_set(name, value)
    ledger.mission = loop_mission()
    rig.fly_mission(ledger.mission)
    rig.wait_reached(0, 120.0)
    assert rig.status()[-1]["mode"] == "AUTO", "not in AUTO after item 0"

    # The storm: values echoed one by one, then a burst sent without waiting (one every 0.5 ms,
    # each saved with fsync before its echo) and the kill in the middle of it, most likely
    # while a save is under way.
    for k in range(12):
        ledger.params[STORM] = g.param_set(STORM, 10.0 + 0.5 * k)
    burst = [10.0 + 0.5 * k for k in range(12, 12 + random.Random(13).randrange(10, 48))]
    kill = kill_in_param_burst(rig, STORM, ledger.params[STORM], burst)

    r = restart(rig, kill.pid)
    assert f"mission {len(ledger.mission)} items kept" in r.boot_text, r.boot_text
    assert_standby_and_idle(rig)
    got = g.param_list(timeout=15.0)
    assert kill.verdict(got[STORM]) != "WRONG", (
        f"{STORM} = {got[STORM]} after the kill, wanted the last one echoed ({kill.last_echoed}) or one sent "
        f"after it ({len(kill.echoed)} echoes of the {len(kill.sent)} sent in the burst)")
    ledger.params[STORM] = got[STORM]         # saved but not echoed is right too: from now on the truth
    diff = {k: (v, got.get(k)) for k, v in ledger.params.items() if got.get(k) != v}
    assert not diff, f"parameters (accepted, after the restart) that differ: {diff}"
    n_saved = sum(1 for k, v in ledger.params.items() if DEFAULTS[k] != v)
    assert f"{n_saved} saved parameters" in r.boot_text, f"wanted {n_saved} saved parameters in {r.boot_text!r}"
    intact, downloaded, _ = rig.mission_intact(ledger.mission)
    assert intact, f"stored mission after the kill: {len(downloaded)} items, not the {len(ledger.mission)} uploaded"
    assert read_mission(rig.state_dir / "mission.json") == ledger.mission
    assert_state_files_clean(rig)
    print(f"\nautopilot kill -9 mid-mission, restarted: up {r.to_up:.2f} s, first HEARTBEAT {r.to_heartbeat:.2f} s, "
          f"boot STATUSTEXT {r.to_boot_text:.2f} s after its start; {STORM}: {len(kill.sent)} sent in the burst, "
          f"{len(kill.echoed)} echoed (last {kill.last_echoed:g}), {got[STORM]:g} after the restart "
          f"({kill.verdict(got[STORM])})")


def test_kill_9_mid_upload_of_200_items_leaves_the_previous_mission(rig):
    g, ledger = rig.gcs, rig.ledger
    big = survey_mission(200)
    kill = kill_in_upload(rig, big, 100)          # right after item 99 went out
    r = restart(rig, kill.pid)
    assert f"mission {len(ledger.mission)} items kept" in r.boot_text, r.boot_text
    intact, downloaded, _ = rig.mission_intact(ledger.mission)
    assert intact, f"after a kill mid-upload: {len(downloaded)} items stored, wanted the previous {len(ledger.mission)}"
    assert_state_files_clean(rig)
    assert g.param_list(timeout=15.0) == ledger.params, "parameters changed by a killed upload"

    # The whole upload, and a kill as soon as its MISSION_ACK arrives: acknowledged is stored.
    kill = kill_in_upload(rig, big, None)
    ledger.mission = big
    r = restart(rig, kill.pid)
    assert "mission 200 items kept" in r.boot_text, r.boot_text
    intact, downloaded, _ = rig.mission_intact(big)
    assert intact, f"a mission acknowledged then killed: {len(downloaded)} items stored, wanted the 200"
    assert_state_files_clean(rig)


def test_simulator_killed_mid_mission_failsafe_then_the_new_epoch_flies(rig, record_property):
    rig.fly_mission(loop_mission())     # not the 200 items: planning them takes seconds of wall time
    start_t = rig.status()[-1]["t"]
    hit = rig.autopilot.wait_line(lambda s, line: s == "stdout" and line.startswith("{")
                                  and json.loads(line)["t"] >= start_t + 10.0, 60.0)
    assert hit is not None, f"not 10 s into the mission; {rig.tails()}"
    assert rig.status()[-1]["mode"] == "AUTO" and rig.status()[-1]["active"]
    s = rig.sim_drill()
    for key, value in vars(s).items():
        record_property(key, value)
    print(f"\nsimulator kill -9 mid-mission (lockstep): first failsafe {s.first_failsafe} {s.to_failsafe:.2f} s after "
          f"the kill, link_lost {s.to_link_lost:.2f} s; new simulator: its first state taken {s.spawn_to_epoch:.2f} s "
          f"after its start, controller running again {s.spawn_to_back:.2f} s, status flying "
          f"{s.spawn_to_tracking:.2f} s, mode {s.mode_after}")
    link_timeout = CONFIG.failsafes.link_timeout
    assert s.first_failsafe == "link_lost", f"lockstep: wanted link_lost first, got {s.first_failsafe}"
    assert link_timeout - 0.1 <= s.to_link_lost <= link_timeout + 0.5, \
        f"link_lost {s.to_link_lost:.2f} s after the kill, wanted the {link_timeout} s link timeout (+0.5 s)"
    assert s.spawn_to_back - s.spawn_to_epoch < 0.5, \
        f"the new simulator's first state at {s.spawn_to_epoch:.2f} s, flown only at {s.spawn_to_back:.2f} s"
    assert s.mode_after == "SURFACE", f"the lost link aborts the mission to SURFACE, flying {s.mode_after}"
    last = rig.status()[-1]
    assert last["frames"]["epochs"] == 1 and last["armed"], f"wanted the new epoch flown armed: {last}"
    assert not math.isnan(last["err"] or 0.0)

