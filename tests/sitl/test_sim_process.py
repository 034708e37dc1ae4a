"""SITL tier: `auv-sim run` as a real subprocess on loopback, driven by a small pymavlink client.

The client uses pymavlink's own codec (not autopilot.links.mavlink), so these tests also check
that what the simulator puts on the wire is standard MAVLink 2 as docs/sim-link.md says.
"""

from __future__ import annotations

import math
import os
import select
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402
from scipy.optimize import brentq  # noqa: E402

from auv_tools.sitl_pair import free_port
from autopilot.geometry import quat_to_euler  # noqa: E402
from autopilot.links.mavlink import ESTIMATOR_TYPE_SIM_LOCKSTEP, MavlinkTransport  # noqa: E402
from autopilot.frames import ActuatorFrame, StateFrame  # noqa: E402
from simulator.model import VehicleModel  # noqa: E402
from simulator.replay import replay  # noqa: E402
from simulator.scenario import SCENARIO_DIR, load_scenario  # noqa: E402
from simulator.vehicle import load_vehicle  # noqa: E402

SCRIPT = Path(sys.executable).with_name("auv-sim")
COMMAND = [str(SCRIPT)] if SCRIPT.exists() else [sys.executable, "-m", "simulator.cli"]
CALM = str(SCENARIO_DIR / "calm.toml")


class Sim:
    """An `auv-sim run` subprocess whose start banner has been seen."""

    def __init__(self, *args: str, port: int | None = None, wait_banner: bool = True):
        self.port = port or free_port("mavlink")
        self.proc = subprocess.Popen([*COMMAND, "run", "--link", f"udpin:127.0.0.1:{self.port}", *args],
                                     stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        if wait_banner:
            ready, _, _ = select.select([self.proc.stdout], [], [], 30.0)
            banner = self.proc.stdout.readline() if ready else ""
            if "auv-sim: vehicle" not in banner:
                self.proc.kill()
                out, err = self.proc.communicate()
                raise AssertionError(f"no start banner; got {banner!r}, stderr {err!r}")
            self.banner = banner

    def finish(self, timeout: float = 10.0) -> tuple[int, str, str]:
        try:
            out, err = self.proc.communicate(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            out, err = self.proc.communicate()
            raise AssertionError(f"auv-sim did not exit within {timeout} s; stderr {err!r}")
        return self.proc.returncode, out, err

    def kill(self):
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.communicate()


@pytest.fixture
def client_factory():
    made, sims = [], []

    def make(port):
        conn = mavutil.mavlink_connection(f"udpout:127.0.0.1:{port}", source_system=1,
                                          source_component=1, dialect="common")
        conn.mav = mavlink2.MAVLink(conn, srcSystem=1, srcComponent=1)
        conn.mav.robust_parsing = True
        conn.mav.heartbeat_send(mavlink2.MAV_TYPE_SUBMARINE, mavlink2.MAV_AUTOPILOT_GENERIC, 0, 0, 0)
        made.append(conn)
        return conn

    yield make, sims
    for conn in made:
        conn.close()
    for sim in sims:
        sim.kill()


def next_odometry(conn, timeout=5.0):
    msg = conn.recv_match(type="ODOMETRY", blocking=True, timeout=timeout)
    assert msg is not None, f"no ODOMETRY within {timeout} s"
    return msg


def answer(conn, msg, thrust, torque=(0.0, 0.0, 0.0)):
    controls = [thrust, *torque] + [0.0] * 12
    conn.mav.hil_actuator_controls_send(msg.time_usec, controls, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED,
                                        mavlink2.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP)


def test_lockstep_constant_thrust_settles_at_the_surge_speed_with_exact_time_stamps(client_factory):
    make, sims = client_factory
    sim = Sim("--lockstep", "--scenario", CALM, "--duration", "15", "--rate", "100")
    sims.append(sim)
    conn = make(sim.port)
    thrust_norm = 0.5
    params = load_vehicle()
    times, epochs = [], set()
    while True:
        msg = next_odometry(conn)
        assert (msg.frame_id, msg.child_frame_id) == (mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD)
        assert msg.estimator_type == ESTIMATOR_TYPE_SIM_LOCKSTEP and math.isnan(msg.pose_covariance[0])
        if not times or msg.time_usec != times[-1]:
            times.append(msg.time_usec)
        epochs.add(msg.reset_counter)
        if msg.time_usec >= 15_000_000:
            break
        # attitude hold (PD on the reported attitude and rates), normalised to Γ_max
        roll, pitch, yaw = quat_to_euler(np.array(msg.q, dtype=float))
        rates = np.array([msg.rollspeed, msg.pitchspeed, msg.yawspeed])
        torque = (-3000.0 * np.array([roll, pitch, yaw - math.radians(75)]) - 1000.0 * rates) / params.torque_max
        answer(conn, msg, thrust_norm, tuple(np.clip(torque, -1, 1)))
    code, out, err = sim.finish()
    assert code == 0, err
    assert "duration reached" in out and "after 1500 steps" in out, out
    assert times == [k * 10_000 for k in range(1501)], "time_usec must be k · 10 ms, each period once, no gaps"
    assert len(epochs) == 1, f"reset_counter changed within one run: {epochs}"
    T = thrust_norm * params.thrust_max
    expected = brentq(lambda u: params.K_dl[0] * u + params.K_dq[0] * u * u - T, 0.0, 10.0)
    assert msg.vx == pytest.approx(expected, rel=2e-3), (
        f"surge speed {msg.vx:.4f} m/s after 15 s at T = {T} N; T = k_dl1 u + k_dq1 u² gives {expected:.4f}")
    assert abs(msg.vy) < 5e-3 and abs(msg.vz) < 5e-3


def test_lockstep_run_reproduces_the_open_loop_replay(client_factory):
    make, sims = client_factory
    sim = Sim("--lockstep", "--duration", "5")
    sims.append(sim)
    conn = make(sim.port)
    reported = {}
    while True:
        msg = next_odometry(conn)
        reported[msg.time_usec] = (msg.x, msg.y, msg.z, msg.vx, msg.vy, msg.vz, msg.yawspeed)
        if msg.time_usec >= 5_000_000:
            break
        answer(conn, msg, 0.8, (0.0, 0.0, 0.05))
    assert sim.finish()[0] == 0
    t = np.arange(500) * 0.01
    inputs = np.tile([160.0, 0.0, 0.0, 8.0], (500, 1))
    table = replay(VehicleModel(load_vehicle()), load_scenario(), t, inputs)
    for k in (100, 250, 500):
        row = table[k]
        got = np.array(reported[k * 10_000])
        want = np.array([row[1], row[2], row[3], row[8], row[9], row[10], row[13]])
        np.testing.assert_allclose(got, want, rtol=1e-5, atol=1e-6,
                                   err_msg=f"SITL state at t = {k / 100} s differs from the replay beyond float32")


def test_unanswered_state_is_resent_and_stale_answers_do_not_advance(client_factory):
    make, sims = client_factory
    sim = Sim("--lockstep", "--duration", "0.05")
    sims.append(sim)
    conn = make(sim.port)
    first = next_odometry(conn)
    seen = [first.time_usec]
    t_end = time.monotonic() + 0.35
    while time.monotonic() < t_end:    # say nothing: the simulator must re-send state 0
        msg = conn.recv_match(type="ODOMETRY", blocking=True, timeout=0.4)
        if msg is not None:
            seen.append(msg.time_usec)
    assert seen.count(0) >= 3 and set(seen) == {0}, f"expected state 0 re-sent about every 100 ms, got {seen}"
    # an answer to a time never published, and a truncated frame
    conn.mav.hil_actuator_controls_send(123_456, [0.5] + [0.0] * 15, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 1)
    conn.write(b"\xfd\x09garbage-not-mavlink")
    msg = conn.recv_match(type="ODOMETRY", blocking=True, timeout=0.5)
    assert msg is not None and msg.time_usec == 0, "a wrong time_usec must not advance the simulation"
    while True:
        msg = next_odometry(conn)
        if msg.time_usec >= 50_000:
            break
        answer(conn, msg, 0.1)
    code, out, err = sim.finish()
    assert code == 0, err
    assert "future=1" in out and "after 5 steps" in out, out
    assert "'malformed': 1" in out, out


def test_port_taken_is_a_clear_error():
    blocker = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    blocker.bind(("127.0.0.1", 0))
    port = blocker.getsockname()[1]
    try:
        sim = Sim("--lockstep", port=port, wait_banner=False)
        code, out, err = sim.finish()
    finally:
        blocker.close()
    assert code == 2, (code, out, err)
    assert f"port {port}" in err and "in use" in err, err
    assert "Traceback" not in err


def test_sigterm_and_sigint_stop_cleanly():
    for sig in (signal.SIGTERM, signal.SIGINT):
        sim = Sim("--rate", "50")            # real time, nobody listening
        try:
            time.sleep(0.3)
            sim.proc.send_signal(sig)
            code, out, err = sim.finish(timeout=5.0)
        finally:
            sim.kill()
        assert code == 0, (sig, code, err)
        assert f"stopped (signal {sig.name})" in out, out
        assert "Traceback" not in err


def test_real_time_holds_the_setpoint_then_zeroes_it_after_the_timeout(client_factory):
    make, sims = client_factory
    sim = Sim("--rate", "50", "--actuator-timeout", "0.2", "--scenario", CALM)
    sims.append(sim)
    conn = make(sim.port)
    msg = next_odometry(conn)
    assert msg.estimator_type != ESTIMATOR_TYPE_SIM_LOCKSTEP
    conn.mav.hil_actuator_controls_send(msg.time_usec, [1.0] + [0.0] * 15, mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 0)
    t_end = time.monotonic() + 1.0
    peak = 0.0
    while time.monotonic() < t_end:
        msg = next_odometry(conn)
        peak = max(peak, msg.vx)
    sim.proc.send_signal(signal.SIGTERM)
    code, out, err = sim.finish()
    assert code == 0, err
    # one setpoint of full thrust held for 0.2 s: u ≈ T/m1 · 0.2 s ≈ 0.3 m/s, then coasting
    assert 0.1 < peak < 0.45, f"peak surge {peak:.3f} m/s; wanted ~0.3 m/s from 0.2 s of 200 N"
    assert msg.vx < peak, "after the timeout the thrust must be zero and the vehicle slow down"
    assert "timeouts=1" in out, out


def test_bus_frames_round_trip_through_pymavlink_and_bad_frames_are_counted():
    port = free_port("mavlink")
    vehicle = MavlinkTransport(f"udpin:127.0.0.1:{port}", "vehicle", vehicle_id=3)
    try:
        frame = StateFrame(time_usec=1_230_000, epoch=42, xi=np.array([1.5, -2.0, 3.25]),
                           q=np.array([0.5, 0.5, -0.5, 0.5]), V=np.array([1.0, 0.1, -0.2]),
                           Omega=np.array([0.01, -0.02, 0.03]), lockstep=True)
        parser = mavlink2.MAVLink(None)
        msg = parser.parse_buffer(vehicle.encode_state(frame))[0]
        assert msg.get_type() == "ODOMETRY" and msg.get_srcSystem() == 3
        assert msg.time_usec == 1_230_000 and msg.reset_counter == 42
        np.testing.assert_allclose([msg.x, msg.y, msg.z, *msg.q, msg.vx, msg.vy, msg.vz,
                                    msg.rollspeed, msg.pitchspeed, msg.yawspeed],
                                   [1.5, -2.0, 3.25, 0.5, 0.5, -0.5, 0.5, 1.0, 0.1, -0.2, 0.01, -0.02, 0.03], rtol=1e-6)
        # an answer packed by an independent pymavlink instance, a corrupt copy and a foreign one
        sender = mavlink2.MAVLink(None, srcSystem=3, srcComponent=1)
        wire = sender.hil_actuator_controls_encode(1_230_000, [0.25, -0.5, 0.75, 1.0] + [0.0] * 12,
                                                   mavlink2.MAV_MODE_FLAG_SAFETY_ARMED, 1).pack(sender)
        foreign = mavlink2.MAVLink(None, srcSystem=9, srcComponent=1)
        other = foreign.hil_actuator_controls_encode(1, [0.0] * 16, 0, 0).pack(foreign)
        corrupt = bytearray(wire)
        corrupt[20] ^= 0xFF
        out = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for datagram in (bytes(corrupt), other, wire):
            out.sendto(datagram, ("127.0.0.1", port))
        got = vehicle.recv(1.0)
        out.close()
        assert isinstance(got, ActuatorFrame)
        assert got.time_usec == 1_230_000 and got.armed and got.thrust == 0.25
        np.testing.assert_array_equal(got.torque, [-0.5, 0.75, 1.0])
        assert vehicle.stats["malformed"] == 1 and vehicle.stats["foreign"] == 1 and vehicle.stats["rx"] == 1
        assert vehicle.recv(0.05) is None
    finally:
        vehicle.close()
