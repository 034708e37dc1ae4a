"""SITL tier: the autopilot's ground-station link, driven by a pymavlink ground station.

Real processes on loopback: `auv-sim run --lockstep --speed max` (started first, its banner
awaited: the MAVLink vehicle link announces itself only once) and `auv-autopilot --lockstep`
with a GCS link `udpin` on a free port; the test is the ground station (`udpout`, system
255, MAV_TYPE_GCS heartbeats). Covered: HEARTBEAT contents, AUTOPILOT_VERSION via
REQUEST_MESSAGE, the QGroundControl handshake, the parameter protocol (REAL32, set/echo/
persist across a restart, rejections with the old value and a STATUSTEXT), arming refused
without fresh state, unknown commands, SET_MESSAGE_INTERVAL, a waypoint mission uploaded,
downloaded identical and flown with every MISSION_ITEM_REACHED in order, and the .tlog read
back by pymavlink's mavlogdump.py.
"""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from auv_tools.sitl_pair import free_port
from autopilot.config import load_autopilot_config  # noqa: E402
from autopilot.links.gcs.params import PARAMS, markdown_table  # noqa: E402
from autopilot.mission.items import GeodeticOrigin, waypoint_item  # noqa: E402

BIN = Path(sys.executable).parent
SIM = [str(BIN / "auv-sim")] if (BIN / "auv-sim").exists() else [sys.executable, "-m", "simulator.cli"]
AUTOPILOT = ([str(BIN / "auv-autopilot")] if (BIN / "auv-autopilot").exists()
             else [sys.executable, "-m", "autopilot.runtime.main"])
ROOT = Path(__file__).resolve().parents[2]
RECV_BUFFER = 4 * 1024 * 1024     # bytes asked for the ground station's UDP receive buffer


def wait_banner(proc, path: Path, text: str, timeout: float = 60.0) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if text in path.read_text(errors="replace"):
            return
        if proc.poll() is not None:
            break
        time.sleep(0.05)
    raise AssertionError(f"no {text!r} from {proc.args[0]} within {timeout} s; output: {path.read_text()[-2000:]!r}")


class Pair:
    """auv-sim and auv-autopilot on free loopback ports, output in files (never a full pipe)."""

    def __init__(self, tmp: Path, *extra: str, lockstep_sim: tuple[str, ...] = ("--lockstep", "--speed", "max"),
                 sim: bool = True):
        self.tmp = tmp
        self.vport, self.gport = free_port("mavlink"), free_port("mavlink")
        self.params = tmp / "params.json"         # the state directory's files (--state-dir tmp)
        self.store = tmp / "mission.json"
        self.tlog = tmp / "gcs.tlog"
        self.procs = []
        if sim:
            self.sim_out = tmp / "sim.out"
            with open(self.sim_out, "w") as out:
                self.sim = subprocess.Popen([*SIM, "run", "--link", f"udpin:127.0.0.1:{self.vport}", *lockstep_sim],
                                            stdout=out, stderr=subprocess.STDOUT, text=True)
            self.procs.append(self.sim)
            wait_banner(self.sim, self.sim_out, "auv-sim: vehicle")
        self.ap_out = tmp / "autopilot.out"
        with open(self.ap_out, "w") as out:
            self.ap = subprocess.Popen([*AUTOPILOT, "--vehicle-link", f"udpout:127.0.0.1:{self.vport}", "--lockstep",
                                        "--gcs", f"udpin:127.0.0.1:{self.gport}", "--state-dir", str(tmp),
                                        "--tlog", str(self.tlog),
                                        "--status-interval", "0", *extra],
                                       stdout=out, stderr=subprocess.STDOUT, text=True)
        self.procs.append(self.ap)
        wait_banner(self.ap, self.ap_out, "autopilot up")
        self.gcs = Gcs(self.gport)

    def stop_autopilot(self) -> None:
        self.gcs.close()
        self.ap.terminate()
        self.ap.wait(timeout=15)

    def close(self) -> None:
        self.gcs.close()
        for p in self.procs:
            if p.poll() is None:
                p.terminate()
                try:
                    p.wait(timeout=10)
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()


class Gcs:
    """A pymavlink ground station (system 255, component 190) that keeps its heartbeat going."""

    def __init__(self, port: int):
        self.conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=255, source_component=190)
        # A paced lockstep run sends ~400 datagrams per wall second: the default 208 KiB buffer
        # holds 0.55 s of them, so a test process starved that long lost whatever came next
        # (a COMMAND_ACK with it). RECV_BUFFER holds ~10 s (capped by net.core.rmem_max).
        self.conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECV_BUFFER)
        self.conn.mav = M.MAVLink(self.conn, srcSystem=255, srcComponent=190)
        self.conn.mav.robust_parsing = True
        self.mav = self.conn.mav
        self._hb = 0.0
        self.seen: list = []

    def beat(self) -> None:
        if time.monotonic() - self._hb > 0.5:
            self.mav.heartbeat_send(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            self._hb = time.monotonic()

    def recv(self, kinds, timeout: float = 5.0, cond=lambda m: True):
        kinds = {kinds} if isinstance(kinds, str) else set(kinds)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            self.beat()
            msg = self.conn.recv_match(blocking=True, timeout=0.1)
            if msg is None or msg.get_type() == "BAD_DATA":
                continue
            self.seen.append(msg)
            if msg.get_type() in kinds and cond(msg):
                return msg
        return None

    def command(self, cmd: int, *params: float, timeout: float = 5.0, tries: int = 3):
        """COMMAND_LONG until its final COMMAND_ACK (None after `timeout` s): re-sent with
        `confirmation` incremented when no ACK came within timeout/tries, as the MAVLink command
        protocol asks of a ground station (an ACK is a datagram and may be lost like any other);
        after MAV_RESULT_IN_PROGRESS it waits for the final ACK without re-sending."""
        p = list(params) + [0.0] * (7 - len(params))
        deadline = time.monotonic() + timeout
        per_try = timeout / max(1, tries)
        for confirmation in range(max(1, tries)):
            self.mav.command_long_send(1, 1, cmd, confirmation, *p)
            try_end = min(deadline, time.monotonic() + per_try)
            while (remaining := try_end - time.monotonic()) > 0:
                ack = self.recv("COMMAND_ACK", remaining, lambda m: m.command == cmd)
                if ack is None:
                    break
                if ack.result != M.MAV_RESULT_IN_PROGRESS:
                    return ack
                try_end = deadline
            if time.monotonic() >= deadline:
                return None
        return None

    def statustext(self, needle: str, timeout: float = 5.0):
        return self.recv("STATUSTEXT", timeout, lambda m: needle in m.text)

    def params(self, timeout: float = 10.0) -> dict[str, tuple[float, int]]:
        self.mav.param_request_list_send(1, 1)
        got: dict[str, tuple[float, int]] = {}
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            m = self.recv("PARAM_VALUE", 1.0)
            if m is not None:
                got[m.param_id] = (m.param_value, m.param_type)
                if len(got) == m.param_count:
                    break
        return got

    def set_param(self, name: str, value: float):
        self.mav.param_set_send(1, 1, name.encode(), value, M.MAV_PARAM_TYPE_REAL32)
        return self.recv("PARAM_VALUE", 5.0, lambda m: m.param_id == name)

    def close(self) -> None:
        self.conn.close()


@pytest.fixture
def pair_factory(tmp_path):
    made = []

    def make(*extra, **kw):
        p = Pair(tmp_path, *extra, **kw)
        made.append(p)
        return p

    yield make
    for p in made:
        p.close()


def test_heartbeat_version_handshake_and_commands(pair_factory):
    pair = pair_factory()
    g = pair.gcs
    hb = g.recv("HEARTBEAT", 10.0, lambda m: m.get_srcSystem() == 1)
    assert hb is not None, "no HEARTBEAT from the autopilot within 10 s"
    assert hb.get_srcComponent() == M.MAV_COMP_ID_AUTOPILOT1, f"heartbeat from component {hb.get_srcComponent()}, wanted 1"
    assert (hb.type, hb.autopilot) == (M.MAV_TYPE_SUBMARINE, M.MAV_AUTOPILOT_GENERIC), f"type/autopilot {hb.type}/{hb.autopilot}"
    assert hb.base_mode & M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, f"base_mode {hb.base_mode:#x} lacks CUSTOM_MODE_ENABLED"
    assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "disarmed vehicle reports the armed flag"
    assert hb.custom_mode == 0 and hb.system_status == M.MAV_STATE_STANDBY, \
        f"wanted STANDBY (custom_mode 0, MAV_STATE_STANDBY), got {hb.custom_mode}, {hb.system_status}"

    # QGroundControl's handshake: AUTOPILOT_VERSION, parameters, mission list.
    ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE(AUTOPILOT_VERSION) ack {ack}"
    ver = g.recv("AUTOPILOT_VERSION", 5.0)
    assert ver is not None, "no AUTOPILOT_VERSION after REQUEST_MESSAGE"
    for cap in ("MISSION_INT", "PARAM_FLOAT", "COMMAND_INT", "MAVLINK2", "SET_POSITION_TARGET_LOCAL_NED"):
        assert ver.capabilities & getattr(M, f"MAV_PROTOCOL_CAPABILITY_{cap}"), f"capability {cap} missing: {ver.capabilities:#x}"
    params = g.params()
    assert len(params) == len(PARAMS), f"PARAM_REQUEST_LIST gave {len(params)} of {len(PARAMS)} parameters"
    assert {t for _, t in params.values()} == {M.MAV_PARAM_TYPE_REAL32}, "every parameter must be REAL32"
    g.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    count = g.recv("MISSION_COUNT", 5.0)
    assert count is not None and count.count == 0, f"wanted MISSION_COUNT 0 for an empty store, got {count}"

    # MAVSDK's: the old capability request, PING, home position.
    ack = g.command(M.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED and g.recv("AUTOPILOT_VERSION", 5.0) is not None
    g.mav.ping_send(123456, 7, 0, 0)
    pong = g.recv("PING", 5.0, lambda m: m.target_system == 255)
    assert pong is not None and (pong.time_usec, pong.seq) == (123456, 7), f"PING reply {pong}"
    ack = g.command(M.MAV_CMD_GET_HOME_POSITION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"GET_HOME_POSITION ack {ack}"
    home = g.recv("HOME_POSITION", 5.0)
    assert home is not None and abs(home.latitude - 43.5e7) < 1e4, f"HOME_POSITION near the configured origin, got {home}"

    # Unknown command → UNSUPPORTED; mode change while disarmed → DENIED with a reason.
    ack = g.command(M.MAV_CMD_DO_SET_CAM_TRIGG_DIST, 1.0)
    assert ack is not None and ack.result == M.MAV_RESULT_UNSUPPORTED, f"unknown command ack {ack}"
    ack = g.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3)
    assert ack is not None and ack.result == M.MAV_RESULT_DENIED, f"LOITER while disarmed: ack {ack}"
    assert g.statustext("armed", 3.0) is not None, "no STATUSTEXT saying the mode needs arming"

    # MAVProxy's FTP probe gets a NAK at once.
    payload = list(bytes([1, 0, 0, M.MAV_FTP_OPCODE_OPENFILERO, 0, 0, 0, 0]) + bytes(4) + b"@PARAM/param.pck")
    g.mav.file_transfer_protocol_send(0, 1, 1, payload + [0] * (251 - len(payload)))
    ftp = g.recv("FILE_TRANSFER_PROTOCOL", 3.0)
    assert ftp is not None and ftp.payload[3] == M.MAV_FTP_OPCODE_NAK and ftp.payload[5] == M.MAV_FTP_OPCODE_OPENFILERO, \
        f"wanted an FTP NAK for OpenFileRO, got {ftp and list(ftp.payload[:12])}"

    # SET_MESSAGE_INTERVAL: ATTITUDE from its configured 10 Hz to one per 5 s of vehicle time on this
    # link (streams run on the vehicle's clock: this lockstep run is much faster than the wall clock).
    ack = g.command(M.MAV_CMD_SET_MESSAGE_INTERVAL, M.MAVLINK_MSG_ID_ATTITUDE, 5_000_000)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"SET_MESSAGE_INTERVAL ack {ack}"
    # Four stamps, however fast this machine's lockstep runs today: the count against the vehicle-time
    # span tells the clocks apart only while vehicle time runs well ahead of the wall, checked too.
    g.recv("ATTITUDE", 2.0)
    stamps, arrivals = [], []
    deadline = time.monotonic() + 20.0
    while len(stamps) < 4 and time.monotonic() < deadline:
        msg = g.recv("ATTITUDE", deadline - time.monotonic())
        if msg is not None:
            stamps.append(msg.time_boot_ms)
            arrivals.append(time.monotonic())
    assert len(stamps) == 4, f"wanted four ATTITUDE at one per 5 s of vehicle time within 20 s, got {stamps}"
    span = (stamps[-1] - stamps[0]) * 1e-3
    wall = arrivals[-1] - arrivals[0]
    assert span > 2.0 * wall, f"ATTITUDE stamps should run on the simulated clock, ahead of the wall's {wall:.1f} s: {stamps}"
    assert abs((len(stamps) - 1) - span / 5.0) <= 1.5, \
        f"wanted one ATTITUDE per 5 s of vehicle time, got {len(stamps)} over {span:.1f} s: {stamps}"


def test_arm_refused_without_fresh_state(pair_factory):
    pair = pair_factory(sim=False)          # no vehicle: no state at all
    g = pair.gcs
    assert g.recv("HEARTBEAT", 10.0) is not None, "no HEARTBEAT"
    ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_DENIED, f"arm without state must be DENIED, got {ack}"
    text = g.statustext("Arm refused", 3.0)
    assert text is not None and "state" in text.text, f"wanted a STATUSTEXT naming the missing state, got {text}"
    hb = g.recv("HEARTBEAT", 3.0)
    assert hb is not None and not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "vehicle armed after a refused arm"


def test_params_set_echo_persist_and_reject(pair_factory):
    pair = pair_factory()
    g = pair.gcs
    assert g.recv("HEARTBEAT", 10.0) is not None
    before = g.params()["CTL_KXI_Y"][0]
    echo = g.set_param("CTL_KXI_Y", 1500.0)
    assert echo is not None and echo.param_value == 1500.0, f"wanted CTL_KXI_Y echoed as 1500, got {echo}"
    assert echo.param_type == M.MAV_PARAM_TYPE_REAL32
    for bad, why in ((1e9, "range"), (float("nan"), "finite")):
        echo = g.set_param("INT_KVI", bad)
        assert echo is not None and echo.param_value == 0.5, f"INT_KVI={bad}: wanted the old 0.5 echoed, got {echo}"
        text = g.statustext("INT_KVI", 3.0)
        assert text is not None and why in text.text, f"INT_KVI={bad}: wanted a STATUSTEXT about {why}, got {text}"
    pair.stop_autopilot()
    assert '"CTL_KXI_Y": 1500.0' in pair.params.read_text(), f"not persisted: {pair.params.read_text()!r}"

    again = pair_factory()
    assert again.gcs.recv("HEARTBEAT", 10.0) is not None
    values = again.gcs.params()
    assert values["CTL_KXI_Y"][0] == 1500.0, f"after a restart CTL_KXI_Y = {values['CTL_KXI_Y'][0]} (was {before}), wanted 1500"
    assert values["INT_KVI"][0] == 0.5


def test_waypoint_mission_upload_download_fly(pair_factory):
    pair = pair_factory()
    g = pair.gcs
    assert g.recv("HEARTBEAT", 10.0) is not None
    origin = GeodeticOrigin(43.5, -2.0, 0.0)
    points = [(40.0, 0.0, 2.0), (40.0, 40.0, 3.0), (0.0, 40.0, 2.0)]
    items = [waypoint_item(i, p, origin) for i, p in enumerate(points)]
    sent = [it.to_message(1, 1) for it in items]
    g.mav.mission_count_send(1, 1, len(sent), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = g.recv(("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0)
        assert m is not None, "upload stalled: no MISSION_REQUEST_INT or MISSION_ACK"
        if m.get_type() == "MISSION_ACK":
            break
        g.mav.send(sent[m.seq])
    assert m.type == M.MAV_MISSION_ACCEPTED, f"upload not accepted: {m}"

    g.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    count = g.recv("MISSION_COUNT", 5.0)
    assert count is not None and count.count == len(sent)
    got = []
    for i in range(count.count):
        g.mav.mission_request_int_send(1, 1, i, M.MAV_MISSION_TYPE_MISSION)
        item = g.recv("MISSION_ITEM_INT", 5.0, lambda m: m.seq == i)
        assert item is not None, f"no MISSION_ITEM_INT {i}"
        got.append(item)
    g.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    fields = ("seq", "frame", "command", "x", "y", "z", "param1", "param2", "param3", "autocontinue")
    for a, b in zip(sent, got):
        assert [getattr(a, f) for f in fields[:6]] == [getattr(b, f) for f in fields[:6]], f"sent {a}, downloaded {b}"

    ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"arm: {ack}; seen {[str(m) for m in g.seen if m.get_type() == 'STATUSTEXT']}"
    ack = g.command(M.MAV_CMD_MISSION_START, 0, 0)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"MISSION_START: {ack}"
    hb = g.recv("HEARTBEAT", 3.0, lambda m: m.custom_mode == 1)
    assert hb is not None and hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "wanted an armed HEARTBEAT in AUTO (1)"

    reached: list[int] = []
    track: list[np.ndarray] = []
    deadline = time.monotonic() + 240.0
    while len(reached) < len(points) and time.monotonic() < deadline:
        m = g.recv(("MISSION_ITEM_REACHED", "LOCAL_POSITION_NED"), 5.0)
        if m is None:
            continue
        if m.get_type() == "LOCAL_POSITION_NED":
            track.append(np.array([m.x, m.y, m.z]))
        else:
            reached.append(m.seq)
    assert reached == list(range(len(points))), f"MISSION_ITEM_REACHED order {reached}"
    linger = time.monotonic() + 1.5   # the samples around the last item arrive after its event
    while time.monotonic() < linger:
        m = g.recv("LOCAL_POSITION_NED", 0.5)
        if m is not None:
            track.append(np.array([m.x, m.y, m.z]))
    # Closest approach over the telemetered track: the simulation races ahead of the wall-clock
    # telemetry, so the sample nearest a MISSION_ITEM_REACHED may lag it by metres.
    track_ = np.array(track)
    for seq, point in enumerate(points):
        d = float(np.min(np.linalg.norm(track_ - np.array(point), axis=1)))
        assert d < 4.0, f"item {seq}: the vehicle came no closer than {d:.1f} m to {point} (acceptance 3 m)"
    pair.stop_autopilot()

    # The tlog holds both directions and reads with pymavlink's own mavlogdump.py.
    dump = subprocess.run([sys.executable, str(BIN / "mavlogdump.py"), "--types", "MISSION_ITEM_REACHED,MISSION_COUNT",
                           str(pair.tlog)], capture_output=True, text=True, timeout=60)
    assert dump.returncode == 0, f"mavlogdump failed: {dump.stderr[-500:]}"
    assert dump.stdout.count("MISSION_ITEM_REACHED") >= len(points) and "MISSION_COUNT" in dump.stdout, \
        f"tlog lacks the mission traffic: {dump.stdout[-800:]!r}"


def test_parameter_table_in_docs_matches_the_declarations():
    doc = (ROOT / "docs" / "gcs.md").read_text()
    table = markdown_table(load_autopilot_config())
    assert table in doc, "docs/gcs.md's parameter table is out of date: regenerate it with " \
                         "`python -m autopilot.links.gcs.params`"
