"""SITL tier: MAVProxy (from PyPI, the test extra) drives the simulated vehicle through its
standard input, as ../shared/ground-tools.md describes: `wp load` of a QGC WPL 110 file,
its parameter download, `arm throttle`, `mode` (by number: for MAV_TYPE_SUBMARINE MAVProxy's
mode names are ArduSub's), `wp list`. Judged by its output (its exit code is 1 however it
exits) and by the vehicle's answers in its tlog."""

from __future__ import annotations

import shutil
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from auv_tools import missions as mf
from auv_tools.missions.generators import Anchor, lawnmower
from ground_vehicle import GroundVehicle

MAVPROXY = shutil.which("mavproxy.py", path=str(Path(sys.executable).parent))


class MavproxyProcess:
    """mavproxy.py with a pipe on stdin and its output collected line by line."""

    def __init__(self, master: str, state_dir: Path, modules: str = "link,param,wp,arm,misc,cmdlong,mode"):
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self.proc = subprocess.Popen(
            [sys.executable, MAVPROXY, f"--master={master}", f"--state-basedir={state_dir}",
             f"--default-modules={modules}",
             "--cmd=set param_ftp 0;set flushlogs 1"],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, bufsize=1,
            cwd=state_dir, start_new_session=True)
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self):
        for line in self.proc.stdout:
            with self._cond:
                self.lines.append(line.rstrip("\n"))
                self._cond.notify_all()

    def send(self, command: str) -> int:
        """Type one command; returns the output position before it, for `expect(since=...)`."""
        with self._cond:
            mark = len(self.lines)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return mark

    def expect(self, text: str, timeout: float, since: int = 0) -> str:
        deadline = time.monotonic() + timeout
        with self._cond:
            while True:
                for line in self.lines[since:]:
                    if text in line:
                        return line
                remaining = deadline - time.monotonic()
                if remaining <= 0 or self.proc.poll() is not None:
                    tail = "\n".join(self.lines[-30:])
                    raise AssertionError(f"MAVProxy did not print {text!r} within {timeout:g} s; its last output:\n{tail}")
                self._cond.wait(min(remaining, 0.2))

    def close(self):
        if self.proc.poll() is None:
            try:
                self.proc.stdin.write("exit\n")
                self.proc.stdin.flush()
            except (BrokenPipeError, OSError):
                pass
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()


@pytest.fixture
def vehicle(tmp_path):
    v = GroundVehicle(tmp_path).start()
    yield v
    v.close()


def test_mavproxy_loads_a_mission_downloads_parameters_arms_and_sets_the_mode(vehicle, tmp_path):
    assert MAVPROXY, "mavproxy.py is not installed beside this interpreter (pip install -e .[test])"
    # MAVProxy scales x/y of position items by 1e7 whatever the frame: give it global items
    items = lawnmower(40, 60, 40, 75.0, Anchor(lat=43.5, lon=-2.0), depth=10.0, speed=0.8)
    wp_file = tmp_path / "survey.waypoints"
    mf.write_mission(wp_file, items)
    state = tmp_path / "mavproxy"
    state.mkdir()
    mp = MavproxyProcess(vehicle.gcs_url, state)
    try:
        mp.expect("Detected vehicle 1:1", 30)          # its commands go nowhere before the HEARTBEAT
        mark = mp.send("param fetch")
        mp.expect("Received", 30, mark)
        mark = mp.send("param show FS_GCS_TMO")
        line = mp.expect("FS_GCS_TMO", 10, mark)
        assert float(line.split()[-1]) == pytest.approx(5.0), f"FS_GCS_TMO as MAVProxy shows it: {line!r}"

        mark = mp.send(f"wp load {wp_file}")
        mp.expect(f"Loaded {len(items)} waypoints", 10, mark)
        mp.expect("Sent all", 30, mark)
        mark = mp.send("wp list")
        mp.expect(f"Saved {len(items)} waypoints", 30, mark)

        mark = mp.send("arm throttle")
        mp.expect("COMPONENT_ARM_DISARM: ACCEPTED", 15, mark)
        mp.expect("ARMED", 15, mark)
        mark = mp.send("mode 1")                    # our AUTO = custom mode 1
        mp.expect("DO_SET_MODE: ACCEPTED", 15, mark)
        # The vehicle's own word, as MAVProxy shows it: in lockstep at full speed the 5-item survey
        # can be flown and the vehicle loitering (mission complete) before another client asks.
        mp.expect("mode STANDBY -> AUTO", 15, mark)
        mp.expect("mission item 1 reached", 60, mark)
    finally:
        mp.close()

    # what the vehicle holds is what MAVProxy sent (its 1e7 scaling truncates, so to 1e-7 deg)
    from auv_tools.gcs.client import GcsClient
    with GcsClient(vehicle.gcs_url, timeout=10) as client:
        client.wait_heartbeat()
        assert client.telemetry.mode() in ("auto", "loiter"), f"flying the survey or, done, loitering: {client.telemetry.mode()}"
        held = client.mission_download()
    assert len(held) == len(items), f"vehicle holds {len(held)} items, MAVProxy loaded {len(items)}"
    for want, got in zip(items, held):
        assert got.command == want.command, (want, got)
        assert abs(got.x - want.x) <= 1 and abs(got.y - want.y) <= 1, (want, got)
        assert got.z == want.z, (want, got)
