"""SITL tier: Zenoh's own user/password authentication on the vehicle bus
(docs/zenoh-link.md, "Authentication"), with the example files of the docs: the vehicle
checks a dictionary of users, the autopilot presents its user and password. The right
password flies; a wrong one gets no state (Zenoh refuses the session); an unreadable or
world-readable credentials file, and a malformed configuration, stop the process at start
with the file named."""

from __future__ import annotations

import subprocess
import time
from pathlib import Path

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import AUTOPILOT_COMMAND, SIM_COMMAND, Flight, FlightSpec


def write(path: Path, text: str, mode: int = 0o600) -> Path:
    path.write_text(text)
    path.chmod(mode)
    return path


def credentials(tmp: Path, password: str = "autopilot-secret") -> tuple[Path, Path]:
    users = write(tmp / "zenoh-users.txt", "autopilot:autopilot-secret\nvehicle:vehicle-secret\n")
    vehicle = write(tmp / "vehicle.json5", f"""{{
  // the vehicle listens and admits the users of the dictionary
  transport: {{ auth: {{ usrpwd: {{ user: "vehicle", password: "vehicle-secret", dictionary_file: "{users}" }} }} }},
}}
""")
    autopilot = write(tmp / "autopilot.json5", f"""{{
  transport: {{ auth: {{ usrpwd: {{ user: "autopilot", password: "{password}" }} }} }},
}}
""")
    return vehicle, autopilot


def spec(tmp: Path, vehicle: Path, autopilot: Path, **kw) -> FlightSpec:
    return FlightSpec(transport="zenoh", sim_args=["--zenoh-config", str(vehicle)],
                      autopilot_args=["--zenoh-config", str(autopilot)], state_dir=tmp, **kw)


def test_the_right_password_flies(tmp_path):
    vehicle, autopilot = credentials(tmp_path)
    log = tmp_path / "flight.auvlog"
    flight = Flight(spec(tmp_path, vehicle, autopilot, duration=3.0, log=log)).start()
    try:
        codes = flight.finish(timeout=120.0)
    finally:
        flight.close()
    assert codes == (0, 0), f"exit codes {codes}"
    ticks = read_tick_log(log)[1]["t"]
    assert len(ticks) >= 299, f"only {len(ticks)} ticks over an authenticated link"


def test_a_wrong_password_gets_no_state(tmp_path):
    vehicle, autopilot = credentials(tmp_path, password="guess")
    flight = Flight(spec(tmp_path, vehicle, autopilot, lockstep=False, speed=1.0, duration=None)).start()
    try:
        time.sleep(3.0)
        status = flight.autopilot.status_lines()
    finally:
        flight.close()
    assert status, "no status line"
    frames = status[-1][1]["frames"]
    assert frames["accepted"] == 0, f"the autopilot with a wrong password received states: {frames}"


def run_sim(link: str, config: Path) -> subprocess.CompletedProcess:
    return subprocess.run([*SIM_COMMAND, "run", "--transport", "zenoh", "--link", link, "--zenoh-config", str(config),
                           "--duration", "1"], capture_output=True, text=True, timeout=60)


def test_unusable_credentials_stop_the_process_at_start(tmp_path):
    vehicle, autopilot = credentials(tmp_path)
    link = "tcp/127.0.0.1:1"
    users = tmp_path / "zenoh-users.txt"
    users.chmod(0o000)
    try:
        run = run_sim(link, vehicle)
    finally:
        users.chmod(0o600)
    if run.returncode != 2:         # root reads a mode 000 file: try a missing one instead
        users.rename(tmp_path / "gone.txt")
        run = run_sim(link, vehicle)
        users = tmp_path / "gone.txt"
        users.rename(tmp_path / "zenoh-users.txt")
    assert run.returncode == 2 and "dictionary_file" in run.stderr and "zenoh-users.txt" in run.stderr, run.stderr

    (tmp_path / "zenoh-users.txt").chmod(0o644)
    run = run_sim(link, vehicle)
    assert run.returncode == 2 and "readable by others" in run.stderr and "chmod 600" in run.stderr, run.stderr

    autopilot.chmod(0o644)
    ap = subprocess.run([*AUTOPILOT_COMMAND, "--transport", "zenoh", "--vehicle-link", link, "--state-dir",
                         str(tmp_path), "--zenoh-config", str(autopilot)], capture_output=True, text=True, timeout=60)
    assert ap.returncode == 2 and "holds a password" in ap.stderr and str(autopilot) in ap.stderr, ap.stderr

    bad = write(tmp_path / "bad.json5", "{ transport: { auth: { usrpwd: { username: \"x\" } } } }")
    run = run_sim(link, bad)
    assert run.returncode == 2 and "bad.json5" in run.stderr and "username" in run.stderr, run.stderr
    mavlink = subprocess.run([*AUTOPILOT_COMMAND, "--vehicle-link", "udpout:127.0.0.1:9", "--state-dir",
                              str(tmp_path), "--zenoh-config", str(bad)], capture_output=True, text=True, timeout=60)
    assert mavlink.returncode == 2 and "--transport zenoh" in mavlink.stderr, mavlink.stderr
