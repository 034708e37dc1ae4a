"""SITL tier: Zenoh's own authentication on the vehicle bus (docs/zenoh-link.md,
"Authentication"), with the example files of the docs.

User and password: the vehicle checks a dictionary of users, the autopilot presents its user
and password. The right password flies; a wrong one gets no state (Zenoh refuses the
session); an unreadable or world-readable credentials file, and a malformed configuration,
stop the process at start with the file named.

TLS: the vehicle listens on a `tls/` endpoint with its certificate, the autopilot checks it
against its root CA. A vehicle certificate the autopilot does not trust gets no session and so
no state; with `enable_mtls` the vehicle refuses an autopilot without a certificate of its CA;
a private key others can read stops the start. Certificates are made for each run by trustme
(a throwaway CA)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import trustme

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import AUTOPILOT_COMMAND, SIM_COMMAND, Flight, FlightSpec, free_port


def write(path: Path, data: bytes | str, mode: int = 0o600) -> Path:
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    path.chmod(mode)
    return path


def ticks_of_a_lockstep_flight(spec: FlightSpec) -> int:
    """Fly `spec` (lockstep, a duration) to its end; the ticks its log holds."""
    flight = Flight(spec).start()
    try:
        codes = flight.finish(timeout=120.0)
    finally:
        flight.close()
    assert codes == (0, 0), f"exit codes {codes}"
    return len(read_tick_log(spec.log)[1]["t"])


def frames_after(flight: Flight, seconds: float = 3.0) -> dict:
    """The autopilot's frame counters after `seconds` of a real-time flight, which then ends."""
    flight.start()
    try:
        time.sleep(seconds)
        status = flight.autopilot.status_lines()
    finally:
        flight.close()
    assert status, "no status line from the autopilot"
    return status[-1][1]["frames"]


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
    ticks = ticks_of_a_lockstep_flight(spec(tmp_path, vehicle, autopilot, duration=3.0, log=tmp_path / "flight.auvlog"))
    assert ticks >= 299, f"only {ticks} ticks over an authenticated link"


def test_a_wrong_password_gets_no_state(tmp_path):
    vehicle, autopilot = credentials(tmp_path, password="guess")
    frames = frames_after(Flight(spec(tmp_path, vehicle, autopilot, lockstep=False, speed=1.0, duration=None)))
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


def zenoh_config(path: Path, **tls: Path | bool) -> Path:
    """A Zenoh configuration with these `transport/link/tls` keys (JSON is JSON5)."""
    values = {k: v if isinstance(v, bool) else str(v) for k, v in tls.items()}
    return write(path, json.dumps({"transport": {"link": {"tls": values}}}, indent=2))


@pytest.fixture
def pki(tmp_path):
    """A CA with the vehicle's server certificate and the autopilot's client certificate, and a
    second, unrelated CA."""
    ca, other = trustme.CA(), trustme.CA()
    files = {"ca": tmp_path / "ca.pem", "other_ca": tmp_path / "other-ca.pem"}
    ca.cert_pem.write_to_path(str(files["ca"]))
    other.cert_pem.write_to_path(str(files["other_ca"]))
    for name, cert in (("vehicle", ca.issue_cert("localhost", "127.0.0.1")),
                       ("autopilot", ca.issue_cert("autopilot.local"))):
        files[f"{name}_cert"] = write(tmp_path / f"{name}.pem", b"".join(b.bytes() for b in cert.cert_chain_pems))
        files[f"{name}_key"] = write(tmp_path / f"{name}.key", cert.private_key_pem.bytes())
    return files


def tls_spec(tmp: Path, vehicle: Path, autopilot: Path, **kw) -> FlightSpec:
    link = f"tls/localhost:{free_port('zenoh')}"
    return FlightSpec(transport="zenoh", sim_args=["--link", link, "--zenoh-config", str(vehicle)],
                      autopilot_args=["--vehicle-link", link, "--zenoh-config", str(autopilot)], state_dir=tmp, **kw)


def tls_frames(tmp: Path, vehicle: Path, autopilot: Path) -> dict:
    return frames_after(Flight(tls_spec(tmp, vehicle, autopilot, lockstep=False, speed=1.0, duration=None)))


def server_tls(tmp: Path, pki: dict, **more) -> Path:
    """The vehicle's configuration: its certificate and key (and `more` keys)."""
    return zenoh_config(tmp / "vehicle.json5", listen_certificate=pki["vehicle_cert"],
                        listen_private_key=pki["vehicle_key"], **more)


def test_a_vehicle_certificate_of_the_trusted_ca_flies(tmp_path, pki):
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["ca"])
    ticks = ticks_of_a_lockstep_flight(tls_spec(tmp_path, server_tls(tmp_path, pki), autopilot, duration=3.0,
                                                log=tmp_path / "flight.auvlog"))
    assert ticks >= 299, f"only {ticks} ticks over the TLS link"


def test_a_vehicle_certificate_of_another_ca_gets_no_state(tmp_path, pki):
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["other_ca"])
    frames = tls_frames(tmp_path, server_tls(tmp_path, pki), autopilot)
    assert frames["accepted"] == 0, f"the autopilot took states from a vehicle it does not trust: {frames}"


@pytest.mark.parametrize("with_certificate", [True, False], ids=["client-certificate", "none"])
def test_mutual_tls_admits_only_an_autopilot_with_a_certificate(tmp_path, pki, with_certificate):
    vehicle = server_tls(tmp_path, pki, root_ca_certificate=pki["ca"], enable_mtls=True)
    client = {"connect_certificate": pki["autopilot_cert"], "connect_private_key": pki["autopilot_key"],
              "enable_mtls": True} if with_certificate else {}
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["ca"], **client)
    frames = tls_frames(tmp_path, vehicle, autopilot)
    if with_certificate:
        assert frames["accepted"] > 100, f"an autopilot with its certificate should get state: {frames}"
    else:
        assert frames["accepted"] == 0, f"the vehicle gave state to an autopilot without a certificate: {frames}"


def test_a_private_key_others_can_read_stops_the_vehicle_at_start(tmp_path, pki):
    vehicle = server_tls(tmp_path, pki)
    pki["vehicle_key"].chmod(0o644)
    run = subprocess.run([*SIM_COMMAND, "run", "--transport", "zenoh", "--link", "tls/localhost:1",
                          "--zenoh-config", str(vehicle), "--duration", "1"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "listen_private_key" in run.stderr and "readable by others" in run.stderr \
        and str(pki["vehicle_key"]) in run.stderr, run.stderr
