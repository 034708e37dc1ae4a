"""SITL tier: the vehicle bus over Zenoh's TLS (docs/zenoh-link.md, "Authentication", TLS
example): the vehicle listens on a `tls/` endpoint with its certificate, the autopilot checks
it against its root CA. A vehicle certificate the autopilot does not trust gets no session and
so no state; with `enable_mtls` the vehicle refuses an autopilot without a certificate of its
CA. Certificates are made for each run by trustme (a throwaway CA)."""

from __future__ import annotations

import json
import subprocess
import time
from pathlib import Path

import pytest
import trustme

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import SIM_COMMAND, Flight, FlightSpec, free_port


def write(path: Path, data: bytes | str, mode: int = 0o600) -> Path:
    path.write_bytes(data.encode() if isinstance(data, str) else data)
    path.chmod(mode)
    return path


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


def tls_flight(tmp: Path, vehicle: Path, autopilot: Path, **kw) -> Flight:
    link = f"tls/localhost:{free_port('zenoh')}"
    return Flight(FlightSpec(transport="zenoh", sim_args=["--link", link, "--zenoh-config", str(vehicle)],
                             autopilot_args=["--vehicle-link", link, "--zenoh-config", str(autopilot)],
                             state_dir=tmp, **kw))


def accepted_after(flight: Flight, seconds: float) -> dict:
    time.sleep(seconds)
    status = flight.autopilot.status_lines()
    assert status, "no status line from the autopilot"
    return status[-1][1]["frames"]


def test_a_vehicle_certificate_of_the_trusted_ca_flies(tmp_path, pki):
    vehicle = zenoh_config(tmp_path / "vehicle.json5", listen_certificate=pki["vehicle_cert"],
                    listen_private_key=pki["vehicle_key"])
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["ca"])
    log = tmp_path / "flight.auvlog"
    flight = tls_flight(tmp_path, vehicle, autopilot, duration=3.0, log=log).start()
    try:
        codes = flight.finish(timeout=120.0)
    finally:
        flight.close()
    assert codes == (0, 0), f"exit codes {codes}"
    ticks = read_tick_log(log)[1]["t"]
    assert len(ticks) >= 299, f"only {len(ticks)} ticks over the TLS link"


def test_a_vehicle_certificate_of_another_ca_gets_no_state(tmp_path, pki):
    vehicle = zenoh_config(tmp_path / "vehicle.json5", listen_certificate=pki["vehicle_cert"],
                    listen_private_key=pki["vehicle_key"])
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["other_ca"])
    flight = tls_flight(tmp_path, vehicle, autopilot, lockstep=False, speed=1.0, duration=None).start()
    try:
        frames = accepted_after(flight, 3.0)
    finally:
        flight.close()
    assert frames["accepted"] == 0, f"the autopilot took states from a vehicle it does not trust: {frames}"


@pytest.mark.parametrize("with_certificate", [True, False], ids=["client-certificate", "none"])
def test_mutual_tls_admits_only_an_autopilot_with_a_certificate(tmp_path, pki, with_certificate):
    vehicle = zenoh_config(tmp_path / "vehicle.json5", listen_certificate=pki["vehicle_cert"],
                    listen_private_key=pki["vehicle_key"], root_ca_certificate=pki["ca"], enable_mtls=True)
    client = {"connect_certificate": pki["autopilot_cert"], "connect_private_key": pki["autopilot_key"],
              "enable_mtls": True} if with_certificate else {}
    autopilot = zenoh_config(tmp_path / "autopilot.json5", root_ca_certificate=pki["ca"], **client)
    flight = tls_flight(tmp_path, vehicle, autopilot, lockstep=False, speed=1.0, duration=None).start()
    try:
        frames = accepted_after(flight, 3.0)
    finally:
        flight.close()
    if with_certificate:
        assert frames["accepted"] > 100, f"an autopilot with its certificate should get state: {frames}"
    else:
        assert frames["accepted"] == 0, f"the vehicle gave state to an autopilot without a certificate: {frames}"


def test_a_private_key_others_can_read_stops_the_vehicle_at_start(tmp_path, pki):
    vehicle = zenoh_config(tmp_path / "vehicle.json5", listen_certificate=pki["vehicle_cert"],
                           listen_private_key=pki["vehicle_key"])
    pki["vehicle_key"].chmod(0o644)
    run = subprocess.run([*SIM_COMMAND, "run", "--transport", "zenoh", "--link", "tls/localhost:1",
                          "--zenoh-config", str(vehicle), "--duration", "1"], capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 2 and "listen_private_key" in run.stderr and "readable by others" in run.stderr \
        and str(pki["vehicle_key"]) in run.stderr, run.stderr
