"""SITL tier: MAVLink 2 signing on the GCS links (docs/gcs.md, "Signing").

Real processes (auv-sim lockstep, auv-autopilot with `--signing-key`); the tests are ground
stations on the autopilot's `udpin` link, signed with pymavlink's own signing or not at all.
Covered: signed arm, mission and PARAM_SET accepted; unsigned and wrong-key ones refused with
nothing changed, and neither becomes a telemetry client; a replayed signed PARAM_SET refused;
the key file's checks (others may read it, a passphrase); SETUP_SIGNING only over a signed or
trusted link, persisted; the signing timestamp never going backwards across a restart; the
`auv` CLI and MAVProxy's `signing key`.
"""

from __future__ import annotations

import hashlib
import json
import struct
import subprocess
import time
from pathlib import Path

import pytest

from auv_tools.sitl_pair import free_port
from autopilot.links.gcs.signing import EPOCH_2015, TimestampStore, now_timestamp
from autopilot.mission.items import GeodeticOrigin, waypoint_item
from ground_vehicle import GroundVehicle, auv
from test_gcs import AUTOPILOT, Gcs, M, Pair
from test_mavproxy import MAVPROXY, MavproxyProcess

KEY = bytes(range(1, 33))
OTHER_KEY = bytes(range(101, 133))
PASSPHRASE = "correct-horse-battery-staple"


def key_file(tmp: Path, name: str, text: str, mode: int = 0o600) -> Path:
    path = tmp / name
    path.write_text(text + "\n")
    path.chmod(mode)
    return path


def frame_timestamp(msg) -> int:
    """The signing timestamp (10 µs since 2015) of a received signed frame."""
    buf = msg.get_msgbuf()
    low, high = struct.unpack("<IH", bytes(buf[-12:-6]))
    return low + (high << 32)


class SignedGcs(Gcs):
    """A ground station that signs with `key` (None: unsigned) and takes only signed frames."""

    def __init__(self, port: int, key: bytes | None, link_id: int = 0, sysid: int = 255, timestamp: int | None = None):
        super().__init__(port)
        if sysid != 255:
            self.conn.mav.srcSystem = sysid
        if key is not None:
            self.conn.setup_signing(key, sign_outgoing=True, link_id=link_id,
                                    initial_timestamp=timestamp if timestamp is not None else now_timestamp())

    def quiet_for(self, seconds: float) -> list:
        """Everything received in `seconds` (heartbeats kept going): what this station was sent."""
        got = []
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.beat()
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is not None and m.get_type() != "BAD_DATA":
                got.append(m)
        return got


@pytest.fixture
def signed_pair(tmp_path):
    made = []

    def make(*extra, key_text: str = KEY.hex()):
        path = key_file(tmp_path, "vehicle.key", key_text)
        p = Pair(tmp_path, "--signing-key", str(path), "--status-interval", "0.5", *extra)
        made.append(p)
        p.gcs.close()                                  # the pair's own ground station is unsigned
        return p

    yield make
    for p in made:
        p.close()


def last_status(pair: Pair) -> dict:
    lines = [ln for ln in pair.ap_out.read_text().splitlines() if ln.startswith("{")]
    assert lines, "no status line from the autopilot"
    return json.loads(lines[-1])


def test_signed_station_commands_unsigned_and_wrong_key_ones_change_nothing(signed_pair, tmp_path):
    pair = signed_pair()
    stranger = SignedGcs(pair.gport, None, sysid=254)
    impostor = SignedGcs(pair.gport, OTHER_KEY, sysid=253)
    try:
        # The strangers first: commands, a parameter, a mission. No answer, no telemetry.
        for g in (stranger, impostor):
            g.beat()
            g.mav.command_long_send(1, 1, M.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
            g.mav.param_set_send(1, 1, b"FS_GCS_TMO", 42.0, M.MAV_PARAM_TYPE_REAL32)
            g.mav.mission_count_send(1, 1, 1, M.MAV_MISSION_TYPE_MISSION)
        for name, g in (("unsigned", stranger), ("wrong-key", impostor)):
            got = g.quiet_for(2.0)
            assert not got, f"the {name} station was sent {sorted({m.get_type() for m in got})}: it must not " \
                            "become a client of a signed udpin link"

        owner = SignedGcs(pair.gport, KEY)
        try:
            hb = owner.recv("HEARTBEAT", 10.0, lambda m: m.get_srcSystem() == 1)
            assert hb is not None, "the signed station got no HEARTBEAT"
            assert getattr(hb, "_signed", False), "the vehicle's HEARTBEAT is not signed"
            assert not hb.base_mode & M.MAV_MODE_FLAG_SAFETY_ARMED, "an unsigned ARM went through"
            params = owner.params()
            assert params["FS_GCS_TMO"][0] == pytest.approx(5.0), \
                f"an unsigned or wrong-key PARAM_SET changed FS_GCS_TMO to {params['FS_GCS_TMO'][0]}"
            owner.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
            count = owner.recv("MISSION_COUNT", 5.0)
            assert count is not None and count.count == 0, f"a stranger's MISSION_COUNT started an upload: {count}"

            # The owner: a parameter, a mission, arming: all accepted.
            echo = owner.set_param("FS_GCS_TMO", 7.0)
            assert echo is not None and echo.param_value == pytest.approx(7.0), f"signed PARAM_SET echo {echo}"
            origin = GeodeticOrigin(43.5, -2.0, 0.0)
            items = [waypoint_item(i, p, origin) for i, p in enumerate([(40.0, 0.0, 2.0), (40.0, 40.0, 3.0)])]
            owner.mav.mission_count_send(1, 1, len(items), M.MAV_MISSION_TYPE_MISSION)
            ack = None
            for _ in range(len(items) + 1):
                m = owner.recv(("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0)
                if m is None or m.get_type() == "MISSION_ACK":
                    ack = m
                    break
                owner.mav.send(items[m.seq].to_message(1, 1))
            assert ack is not None and ack.type == M.MAV_MISSION_ACCEPTED, f"signed mission upload: {ack}"
            arm = owner.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
            assert arm is not None and arm.result == M.MAV_RESULT_ACCEPTED, f"signed ARM: {arm}"

            # The strangers still get nothing and the counters say why.
            assert not stranger.quiet_for(1.0) and not impostor.quiet_for(0.5)
            time.sleep(1.2)
            counts = last_status(pair)["gcs"][f"udpin:127.0.0.1:{pair.gport}"]["signing"]
            assert counts["rejected"] > 0 and counts["bad_signature"] > 0, f"signing counters {counts}"
        finally:
            owner.close()
    finally:
        stranger.close()
        impostor.close()


def test_a_replayed_signed_param_set_is_refused(signed_pair):
    pair = signed_pair()
    g = SignedGcs(pair.gport, KEY)
    try:
        assert g.recv("HEARTBEAT", 10.0) is not None
        first = M.MAVLink_param_set_message(1, 1, b"FS_GCS_TMO", 11.0, M.MAV_PARAM_TYPE_REAL32)
        g.mav.send(first)
        captured = bytes(first.get_msgbuf())                 # signed, as a listener on the wire saw it
        assert g.recv("PARAM_VALUE", 5.0, lambda m: m.param_id == "FS_GCS_TMO" and m.param_value == 11.0)
        assert g.set_param("FS_GCS_TMO", 12.0).param_value == pytest.approx(12.0)
        g.conn.write(captured)                                # the replay
        late = g.recv("PARAM_VALUE", 2.0, lambda m: m.param_id == "FS_GCS_TMO")
        assert late is None, f"the replayed PARAM_SET was answered: {late}"
        assert g.params()["FS_GCS_TMO"][0] == pytest.approx(12.0), "the replay changed the parameter"
    finally:
        g.close()


def test_a_key_file_others_can_read_is_refused_and_a_passphrase_works(tmp_path):
    loose = key_file(tmp_path, "loose.key", KEY.hex(), mode=0o644)
    run = subprocess.run([*AUTOPILOT, "--vehicle-link", "udpout:127.0.0.1:9", "--state-dir", str(tmp_path / "s"),
                          "--signing-key", str(loose), "--duration", "1"], capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, f"exit {run.returncode}: {run.stderr[-500:]}"
    assert str(loose) in run.stderr and "readable by others" in run.stderr and "chmod 600" in run.stderr, run.stderr
    missing = subprocess.run([*AUTOPILOT, "--vehicle-link", "udpout:127.0.0.1:9", "--state-dir", str(tmp_path / "s"),
                              "--signing-key", str(tmp_path / "nope.key")], capture_output=True, text=True, timeout=60)
    assert missing.returncode == 2 and "nope.key" in missing.stderr, missing.stderr

    path = key_file(tmp_path, "pass.key", PASSPHRASE)
    pair = Pair(tmp_path, "--signing-key", str(path))
    try:
        pair.gcs.close()
        g = SignedGcs(pair.gport, hashlib.sha256(PASSPHRASE.encode()).digest())
        try:
            ack = g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, "passphrase key: no answer"
        finally:
            g.close()
    finally:
        pair.close()


def test_setup_signing_only_over_a_signed_or_trusted_link_and_it_persists(tmp_path):
    trusted_port = free_port("mavlink")
    pair = Pair(tmp_path, "--gcs-trusted", f"udpin:127.0.0.1:{trusted_port}")
    try:
        g = pair.gcs                                       # unsigned, on the untrusted link
        assert g.recv("HEARTBEAT", 10.0) is not None
        g.mav.setup_signing_send(1, 1, list(KEY), now_timestamp())
        assert g.statustext("SETUP_SIGNING refused", 5.0) is not None, "no refusal on an untrusted unsigned link"
        assert not (tmp_path / "signing.key").exists(), "a refused SETUP_SIGNING stored a key"
        assert g.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION) is not None, \
            "the untrusted link stopped answering unsigned frames after a refused SETUP_SIGNING"

        cable = SignedGcs(trusted_port, None, sysid=250)
        try:
            assert cable.recv("HEARTBEAT", 10.0) is not None
            cable.mav.setup_signing_send(1, 1, list(KEY), now_timestamp())
            assert cable.statustext("Signing key set", 5.0) is not None, "SETUP_SIGNING on the trusted link not taken"
            # the trusted link still takes unsigned frames (as ArduPilot's USB link)
            ack = cable.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
            assert ack is not None and ack.get_msgbuf()[2] & M.MAVLINK_IFLAG_SIGNED, \
                f"trusted link after SETUP_SIGNING: {ack} (it must answer, signed)"
        finally:
            cable.close()
        stored = tmp_path / "signing.key"
        assert stored.exists() and stored.stat().st_mode & 0o077 == 0, "the key is not stored owner-only"
        assert bytes.fromhex(stored.read_text().strip()) == KEY

        g.set_param("FS_GCS_TMO", 9.0)
        owner = SignedGcs(pair.gport, KEY, sysid=249)
        try:
            assert owner.params()["FS_GCS_TMO"][0] == pytest.approx(5.0), "an unsigned PARAM_SET went through"
            # a signed SETUP_SIGNING over the now-signed link: a new key, the old one refused
            owner.mav.setup_signing_send(1, 1, list(OTHER_KEY), now_timestamp())
            owner.conn.setup_signing(OTHER_KEY, sign_outgoing=True, initial_timestamp=now_timestamp())
            assert owner.statustext("Signing key set", 5.0) is not None, "the new key's answer did not come"
        finally:
            owner.close()
        old = SignedGcs(pair.gport, KEY, sysid=248)
        try:
            old.mav.param_set_send(1, 1, b"FS_GCS_TMO", 9.0, M.MAV_PARAM_TYPE_REAL32)
            assert not old.quiet_for(1.5), "a station with the replaced key was answered"
        finally:
            old.close()
        assert bytes.fromhex(stored.read_text().strip()) == OTHER_KEY
        pair.stop_autopilot()
    finally:
        pair.close()

    # the stored key is in force at the next start without --signing-key
    again = Pair(tmp_path)
    try:
        again.gcs.close()
        g = SignedGcs(again.gport, OTHER_KEY)
        try:
            assert g.recv("HEARTBEAT", 10.0) is not None, "the stored key is not used at the next start"
        finally:
            g.close()
        assert "signing on: key from" in again.ap_out.read_text()
    finally:
        again.close()


def test_the_signing_timestamp_never_goes_backwards_across_restarts(tmp_path):
    path = key_file(tmp_path, "vehicle.key", KEY.hex())
    ahead = now_timestamp() + 3600 * 100_000                    # saved by a boot whose clock ran an hour ahead
    TimestampStore(tmp_path / "signing.json").save(ahead)
    seen = []
    for _ in range(2):
        saved = TimestampStore(tmp_path / "signing.json").load().value
        pair = Pair(tmp_path, "--signing-key", str(path))
        try:
            pair.gcs.close()
            # a station already in step with the vehicle (a new stream more than a minute behind
            # the vehicle's timestamp is refused: MAVLink's rule against replays)
            g = SignedGcs(pair.gport, KEY, timestamp=saved + 2 * 60 * 100_000)
            try:
                first = g.recv("HEARTBEAT", 10.0, lambda m: m.get_srcSystem() == 1)
                assert first is not None
                time.sleep(0.3)
                last = g.recv("HEARTBEAT", 3.0, lambda m: m.get_srcSystem() == 1)
                seen.append((frame_timestamp(first), frame_timestamp(last)))
            finally:
                g.close()
            pair.stop_autopilot()
        finally:
            pair.close()
        saved = TimestampStore(tmp_path / "signing.json").load().value
        assert saved >= seen[-1][1], f"saved timestamp {saved} behind the last one sent {seen[-1][1]}"
    assert seen[0][0] >= ahead + 60 * 100_000, \
        f"first boot started at {seen[0][0]}, not a minute past the saved {ahead}"
    assert seen[1][0] > seen[0][1], f"second boot started at {seen[1][0]}, behind the first boot's {seen[0][1]}"
    unix = EPOCH_2015 + seen[1][0] / 100_000
    assert unix > time.time(), "the timestamp fell back to the wall clock"


def test_the_cli_and_mavproxy_talk_to_a_signed_vehicle(tmp_path):
    assert MAVPROXY, "mavproxy.py is not installed beside this interpreter (pip install -e .[test])"
    vehicle_key = key_file(tmp_path, "vehicle.key", PASSPHRASE)
    vehicle = GroundVehicle(tmp_path, ["--signing-key", str(vehicle_key)]).start()
    try:
        refused = auv("param", "get", "FS_GCS_TMO", "--connect", vehicle.gcs_url, "--timeout", "1.5")
        assert refused.returncode == 1, f"an unsigned CLI read a parameter: {refused.stdout} {refused.stderr}"
        ok = auv("param", "get", "FS_GCS_TMO", "--connect", vehicle.gcs_url, "--signing-key", str(vehicle_key))
        assert ok.returncode == 0 and "5" in ok.stdout, f"signed CLI: {ok.returncode} {ok.stdout} {ok.stderr}"

        state = tmp_path / "mavproxy"
        state.mkdir()
        mp = MavproxyProcess(vehicle.gcs_url, state, modules="link,param,signing")
        try:
            mp.expect("Detected vehicle 1:1", 30)
            mark = mp.send(f"signing key {PASSPHRASE}")
            mp.expect("Setup signing key", 10, mark)
            mark = mp.send("param fetch")
            mp.expect("Received", 30, mark)
            mark = mp.send("param show FS_GCS_TMO")
            line = mp.expect("FS_GCS_TMO", 10, mark)
            assert float(line.split()[-1]) == pytest.approx(5.0), f"FS_GCS_TMO through signed MAVProxy: {line!r}"
        finally:
            mp.close()
    finally:
        vehicle.close()
