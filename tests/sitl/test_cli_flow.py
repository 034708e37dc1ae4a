"""SITL tier: the operator's flow through the `auv` CLI against auv-sim + auv-autopilot in
lockstep: upload a waypoint mission, download it back identical, read and set parameters,
arm, AUTO and start, and see every waypoint reached in order near its position; a mode
refused and one accepted; a rejected upload and a rejected parameter keep what was in force
and exit 1 with the right code."""

from __future__ import annotations

import json

import pytest

from auv_tools import missions as mf
from auv_tools.sitl_pair import free_port
from ground_vehicle import REPO, GroundVehicle, auv, check_waypoints_reached

BOX = REPO / "config" / "missions" / "box.toml"
REACH_TOLERANCE_M = 8.0     # acceptance radius (3 m) + the wall-clock lag of 5 Hz telemetry in lockstep
PACED = 10.0                # simulated s per wall s where positions are judged: 0.2 s of telemetry lag is 1.6 m


@pytest.fixture
def vehicle(tmp_path):
    v = GroundVehicle(tmp_path).start()
    yield v
    v.close()


@pytest.fixture
def paced_vehicle(tmp_path):
    v = GroundVehicle(tmp_path, speed=PACED).start()
    yield v
    v.close()


def ok(result, what: str):
    assert result.returncode == 0, f"{what}: exit {result.returncode}, wanted 0\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    return result


def test_cli_uploads_flies_and_reports_every_waypoint_in_order(paced_vehicle, tmp_path):
    vehicle = paced_vehicle
    url = ["--connect", vehicle.gcs_url, "--timeout", "10"]
    sent = mf.read_mission(BOX)

    ok(auv("mission", "upload", str(BOX), *url), "mission upload")
    for suffix in (".plan", ".waypoints", ".toml"):
        back_file = tmp_path / f"back{suffix}"
        ok(auv("mission", "download", "-o", str(back_file), *url), f"mission download {suffix}")
        diffs = mf.item_differences(sent, mf.read_mission(back_file))
        assert not diffs, f"downloaded mission ({suffix}) differs from the uploaded one: {diffs}"

    # a mission the vehicle cannot fly (below the depth envelope) is refused; the box stays
    deep = tmp_path / "deep.toml"
    deep.write_text('[[items]]\ncommand = "waypoint"\nnorth = 0.0\neast = 60.0\ndepth = 900.0\n')
    refused = auv("mission", "upload", str(deep), *url)
    assert refused.returncode == 1, f"an out-of-envelope mission must exit 1, got {refused.returncode}: {refused.stderr}"
    assert "MAV_MISSION_INVALID_PARAM7" in refused.stderr, f"wanted the MAV_MISSION_RESULT named: {refused.stderr}"
    kept = tmp_path / "kept.toml"
    ok(auv("mission", "download", "-o", str(kept), *url), "download after the refusal")
    assert not mf.item_differences(sent, mf.read_mission(kept)), "a refused upload must leave the mission in force"

    # parameters: list, set (echoed), refused set keeps the value
    listing = ok(auv("param", "list", "FS_*", *url), "param list")
    names = [line.split()[0] for line in listing.stdout.splitlines()]
    assert "FS_GCS_TMO" in names and all(n.startswith("FS_") for n in names), listing.stdout
    ok(auv("param", "set", "FS_GCS_TMO", "7.5", *url), "param set")
    got = ok(auv("param", "get", "FS_GCS_TMO", *url), "param get")
    assert float(got.stdout.split()[1]) == 7.5, f"FS_GCS_TMO reads {got.stdout!r} after setting 7.5"
    bad = auv("param", "set", "FS_GCS_TMO", "1e6", *url)
    assert bad.returncode == 1 and "kept 7.5" in bad.stderr, f"an out-of-range set must exit 1 keeping 7.5: {bad.stderr}"

    # AUTO and the follow in one process: AUTO flies the mission at once, and at x10 the start
    # of another `auv` process under load is tens of simulated seconds, in which item 1 can be
    # reached before anyone listens (seen once at load 8). `auv mode` is flown in the next test.
    ok(auv("arm", *url), "arm")
    run = ok(auv("start", "--auto", "--wait", "--wait-timeout", "300", *url, timeout=360), "start --auto --wait")
    check_waypoints_reached(run.stdout, sent, REACH_TOLERANCE_M, f"{run.stderr}\n{vehicle.tails()}")

    snap = json.loads(ok(auv("monitor", "--once", "--json", "--listen", "1.5", *url), "monitor --once").stdout)
    assert snap["armed"] is True and snap["mode"] in ("loiter", "auto"), f"after the mission: {snap['mode']}, armed {snap['armed']}"
    assert snap["position_ned"] is not None and snap["actuators"] is not None, snap
    assert "xi_err" in snap["named"], f"no tracking error in NAMED_VALUE_FLOAT: {snap['named']}"
    ok(auv("disarm", *url), "disarm")
    assert vehicle.alive(), vehicle.tails()


def test_cli_refusals_and_timeouts_exit_1_with_the_reason(vehicle, tmp_path):
    url = ["--connect", vehicle.gcs_url, "--timeout", "10"]
    ok(auv("mission", "clear", *url), "mission clear")
    ok(auv("arm", *url), "arm")
    refused = auv("mode", "auto", *url)
    assert refused.returncode == 1, f"AUTO without a mission must be refused, got {refused.returncode}"
    assert "MAV_RESULT_DENIED" in refused.stderr and "mission" in refused.stderr, refused.stderr
    accepted = ok(auv("mode", "loiter", *url), "mode loiter")
    assert "mode LOITER" in accepted.stderr, accepted.stderr
    ok(auv("disarm", *url), "disarm")
    nobody = auv("arm", "--connect", f"udpin:127.0.0.1:{free_port('mavlink')}", "--timeout", "0.5")
    assert nobody.returncode == 1 and "no HEARTBEAT" in nobody.stderr, nobody.stderr


def test_generated_circle_uploads_and_flies(vehicle):
    url = ["--connect", vehicle.gcs_url, "--timeout", "10"]
    ok(auv("mission", "circle", "--radius", "15", "--speed", "0.8", "--turns", "1", "--center", "20", "60",
           "--depth", "10", "--upload", *url), "mission circle --upload")
    run = ok(auv("start", "--arm", "--auto", "--wait", "--wait-timeout", "300", *url, timeout=360), "start")
    assert "reached item 1" in run.stdout, f"the loiter item was not reported reached:\n{run.stdout}\n{run.stderr}"
