"""SITL tier: the REMUS 100 flown as two processes (`auv-sim run --vehicle remus100` and
`auv-autopilot --vehicle remus100`), the vehicle chosen by that one switch: the autopilot
allocates the paper's law's (T, Γ) to the propeller and four fins and sends output channels on
the vehicle bus, the simulator applies them through its wiring and actuator models.

- The REMUS scenario in lockstep, once over MAVLink and once over Zenoh (one process pair
  each, both at once, as fast as they go):
  - Zenoh (float64): the flight is the in-process closed loop's (auv_tools/offline/closed_loop.py,
    the same vehicle, controller, allocation and channel map) bit for bit;
  - MAVLink (float32 on the wire): the same flight within 1 mm of |ξ̃| at every tick;
  - both: on the circle within 0.1 m over the last 40 s, the propeller driving, the fins
    saturating in yaw only while turning onto the track; the GCS link's ACTUATOR_OUTPUT_STATUS
    and SERVO_OUTPUT_RAW show the output channels, every fin within its ±15° (|channel| ≤ 1).
- A mission over MAVLink: a lawnmower generated and uploaded with `auv mission lawnmower`,
  armed and started with `auv start`, every waypoint reported reached in order near its
  position, as on the paper vehicle (tests/sitl/test_cli_flow.py).
"""

from __future__ import annotations

import os
import threading

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.config import load_autopilot_config  # noqa: E402
from autopilot.config.profiles import load_profiles  # noqa: E402
from autopilot.links.gcs.params import save_overrides  # noqa: E402
from autopilot.vehicle_file import read_vehicle_file  # noqa: E402
from auv_tools import missions as mf  # noqa: E402
from auv_tools.offline.closed_loop import run_closed_loop  # noqa: E402
from auv_tools.offline.logs import read_log_record  # noqa: E402
from auv_tools.sitl_pair import Flight, FlightSpec, free_port  # noqa: E402
from ground_vehicle import auv, check_waypoints_reached  # noqa: E402
from simulator.scenario import load_scenario  # noqa: E402
from simulator.vehicle import load_vehicle  # noqa: E402

REMUS = read_vehicle_file("remus100")
CONFIG = load_autopilot_config(REMUS.autopilot)
DURATION = 250.0           # s: the tuned profile settles within 0.1 m after ~208 s (docs/controller.md)
TOLERANCE_M = 1e-3         # MAVLink: float32 state and channels on the wire
FIN_CHANNELS = slice(1, 5)     # output channels 2-5: the fins (docs/sim-link.md, "Actuator channels")
PACED = 10.0               # simulated s per wall s for the mission: 0.2 s of telemetry lag is 3 m at 1.5 m/s
REACH_TOLERANCE_M = 10.0   # acceptance radius (3 m) + that lag
LOADED_MACHINE = {"FS_LINK_TMO": 30.0}
"""Saved parameters of every flight here: in lockstep a process starved of CPU for a second (two
pairs on a loaded 2-core machine) is no lost link; the link-loss failsafe has its own tests."""


def _state_dir(path):
    path.mkdir(parents=True, exist_ok=True)
    save_overrides(path / "params.json", LOADED_MACHINE)
    return path


def _ok(result, what: str):
    assert result.returncode == 0, f"{what}: exit {result.returncode}, wanted 0\nstdout:\n{result.stdout}\nstderr:\n{result.stderr}"
    return result


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    out = tmp_path_factory.mktemp("remus")
    specs = {tr: FlightSpec(transport=tr, duration=DURATION, vehicle=REMUS.file, mission=REMUS.mission,
                            log=out / f"{tr}.auvlog", state_dir=_state_dir(out / f"{tr}-state"),
                            autopilot_args=["--gcs", f"udpout:127.0.0.1:{free_port('mavlink')}",
                                            "--tlog", str(out / f"{tr}.tlog")])
             for tr in ("mavlink", "zenoh")}
    errors, notes = {}, {}

    def go(tr):
        try:
            with Flight(specs[tr]) as flight:
                try:
                    flight.finish(900.0)
                finally:
                    notes[tr] = "\n".join(line for line in flight.autopilot.text("stderr").splitlines()
                                          if "FAILSAFE" in line or " -> " in line)
        except Exception as exc:  # noqa: BLE001 - reported by the tests that read this flight
            errors[tr] = exc

    threads = [threading.Thread(target=go, args=(tr,)) for tr in specs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return out, specs, errors, notes


@pytest.fixture(scope="module")
def in_process():
    controller = load_profiles(REMUS.autopilot, REMUS.profiles).controller_for(CONFIG)
    return run_closed_loop(controller, load_vehicle(REMUS.file), load_scenario(REMUS.scenario),
                           duration=DURATION + 0.01, rates=CONFIG.rates)


def _record(flights, transport):
    _, specs, errors, notes = flights
    if transport in errors:
        pytest.fail(f"the {transport} REMUS flight failed: {errors[transport]}")
    record, summary = read_log_record(specs[transport].log)
    return record, summary, notes.get(transport, "")


@pytest.mark.parametrize("transport", ["zenoh", "mavlink"])
def test_two_processes_fly_the_in_process_flight(flights, in_process, transport):
    record, summary, notes = _record(flights, transport)
    assert summary.epochs == 1 and len(record.t) == len(in_process.t), (
        f"{transport}: wanted {len(in_process.t)} active rows in one epoch, got {len(record.t)} "
        f"in {summary.epochs}")
    assert "FAILSAFE" not in notes, f"{transport}: a failsafe during the flight:\n{notes}"
    diff = np.abs(record.err - in_process.err).max()
    if transport == "zenoh":
        assert np.array_equal(record.xi, in_process.xi) and np.array_equal(record.thrust, in_process.thrust), (
            f"zenoh carries float64: wanted the in-process REMUS flight bit for bit, max |Δ|ξ̃|| {diff:.3e} m")
    else:
        assert diff < TOLERANCE_M, f"mavlink: wanted |ξ̃| within {TOLERANCE_M} m of the in-process flight, got {diff:.2e} m"


@pytest.mark.parametrize("transport", ["zenoh", "mavlink"])
def test_remus_holds_the_circle_with_its_fins(flights, transport):
    record, _, notes = _record(flights, transport)
    last = record.t >= record.t[-1] - 40.0
    worst = record.err[last].max()
    assert worst < 0.1, (f"{transport}: wanted REMUS within 0.1 m of the circle over the last 40 s, got {worst:.3f} m"
                         f"\n{notes}")
    yaw_saturated = np.mean(record.flags[:, 3] != 0)
    assert 0.0 < yaw_saturated < 0.5, (
        f"{transport}: the fins should saturate in yaw while turning onto the track, not most of the time; "
        f"saturated {yaw_saturated:.0%} of the flight")
    assert record.thrust[last].min() > 0.0, f"{transport}: the propeller must drive the vehicle on"


@pytest.mark.parametrize("transport", ["zenoh", "mavlink"])
def test_the_gcs_link_shows_the_output_channels_within_limits(flights, transport):
    out, _, errors, _ = flights
    if transport in errors:
        pytest.fail(f"the {transport} REMUS flight failed: {errors[transport]}")
    log = mavutil.mavlink_connection(str(out / f"{transport}.tlog"))
    status, raw = [], []
    while (msg := log.recv_match(type=["ACTUATOR_OUTPUT_STATUS", "SERVO_OUTPUT_RAW"])) is not None:
        if msg.get_type() == "ACTUATOR_OUTPUT_STATUS":
            status.append((msg.active, list(msg.actuator[:8])))
        else:
            raw.append([msg.servo1_raw, msg.servo2_raw, msg.servo3_raw, msg.servo4_raw, msg.servo5_raw])
    assert len(status) > 100 and len(raw) > 40, (
        f"{transport}: wanted ACTUATOR_OUTPUT_STATUS (5 Hz) and SERVO_OUTPUT_RAW (2 Hz) over {DURATION:g} s "
        f"on the GCS link, got {len(status)} and {len(raw)}")
    assert all(active == 0xFF for active, _ in status), f"{transport}: wanted 8 active channels, got {status[0][0]:#x}"
    channels = np.array([c for _, c in status])
    assert np.all(np.abs(channels) <= 1.0 + 1e-6), f"{transport}: an output beyond ±1: {np.abs(channels).max()}"
    assert channels[:, 0].min() >= 0.0 and channels[:, 0].max() > 0.2, (
        f"{transport}: channel 1 (propeller, forward only) should turn: {channels[:, 0].min():.2f}..{channels[:, 0].max():.2f}")
    fins = channels[:, FIN_CHANNELS]
    assert np.abs(fins).max() > 0.5 and not np.any(channels[:, 5:]), (
        f"{transport}: the fins (channels 2-5) should work, channels 6-8 stay unused: max |fin| "
        f"{np.abs(fins).max():.2f}, max |6-8| {np.abs(channels[:, 5:]).max():.2f}")
    pulses = np.array(raw)
    fin_swing = np.abs(pulses[:, 1:] - 1500).max()
    assert pulses.min() >= 1000 and pulses.max() <= 2000 and pulses[:, 0].max() > 1600 and fin_swing > 100, (
        f"{transport}: SERVO_OUTPUT_RAW should give the propeller and the fins as 1000-2000 µs pulses: "
        f"{pulses.min()}..{pulses.max()}, propeller up to {pulses[:, 0].max()}, fins up to 1500 ± {fin_swing}")


@pytest.fixture
def remus_vehicle(tmp_path):
    """Both processes on the REMUS scenario's start, lockstep paced, disarmed, no mission; one GCS
    link toward a free port where the `auv` commands listen."""
    port = free_port("mavlink")
    spec = FlightSpec(layout="sim-listens", lockstep=True, speed=PACED, duration=None, mission=None, arm=False,
                      vehicle=REMUS.file, state_dir=_state_dir(tmp_path),
                      autopilot_args=["--gcs", f"udpout:127.0.0.1:{port}", "--tlog", str(tmp_path / "gcs.tlog")])
    flight = Flight(spec, ready_timeout=60.0).start()
    yield flight, ["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "10"]
    flight.close()


def test_a_lawnmower_uploaded_over_mavlink_flies_on_remus(remus_vehicle, tmp_path):
    flight, url = remus_vehicle
    plan = tmp_path / "lawnmower.toml"
    # two 120 m legs 100 m apart (a U-turn of 50 m radius, above REMUS's 40 m), 5 m deep, ahead of
    # the scenario's start (N -20, E 15, heading 60°)
    _ok(auv("mission", "lawnmower", "--center", "0", "40", "--width", "100", "--height", "120", "--spacing", "100",
            "--heading", "60", "--depth", "5", "-o", str(plan), "--upload", *url), "mission lawnmower --upload")
    sent = mf.read_mission(plan)
    run = _ok(auv("start", "--arm", "--auto", "--wait", "--wait-timeout", "400", *url, timeout=460), "start")
    waypoints = check_waypoints_reached(run.stdout, sent, REACH_TOLERANCE_M,
                                        f"{run.stderr}\n{flight.autopilot.tail(20)}")
    assert len(waypoints) >= 3, f"the lawnmower has {len(waypoints)} waypoints"
    assert flight.autopilot.alive() and flight.sim.alive(), flight.autopilot.tail(20)
