"""SITL tier: `auv-sim run` and `auv-autopilot` as two real processes on loopback.

- Lockstep over MAVLink and over Zenoh against the in-process closed loop
  (auv_tools/offline/closed_loop.py: the same simulated vehicle, frame validation, lockstep
  scheduler and control core, same config, physics at the simulator's 200 Hz), and a repeat
  (of the first 30 s, to keep the file short) gives bit-for-bit the same log columns (state,
  reference, commands, flags, failsafe). Zenoh carries float64, so its log equals the
  in-process record bit for bit (state, reference, commands, flags). MAVLink ODOMETRY carries
  float32, so the controller sees the state rounded to ~1e-7 relative (~2 µm on 20 m) and
  HIL_ACTUATOR_CONTROLS rounds T/T_max to float32 too: |ξ̃| agrees within 0.1 mm at every
  tick (measured: 2e-6 m at most).
- Real time, 10 s: the inner loop holds 100 Hz (median status rate ≥ 95 Hz; a machine loaded
  well beyond its 2 cores misses deadlines and fails this, see docs/BENCHMARKS.md), no
  failsafe, the error shrinks.
- Faults: a killed simulator puts the autopilot into the link-lost failsafe within the
  configured link timeout (which aborts the mission to SURFACE); a new simulator on the same
  port is a new epoch, flown from its start. Malformed datagrams and foreign-system frames sent to the autopilot's port are
  ignored and counted, and the flight goes on.

The layouts and start order are in auv_tools/sitl_pair.py: the autopilot listens (udpin) and
starts first, except in the restart test, where the simulator listens on a fixed port.
"""

from __future__ import annotations

import json
import os
import socket
import threading
import time

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

from autopilot.config import load_autopilot_config  # noqa: E402
from autopilot.config.profiles import controller_for  # noqa: E402
from autopilot.runtime.tick_log import read_tick_log  # noqa: E402
from auv_tools.offline.closed_loop import run_closed_loop  # noqa: E402
from auv_tools.offline.logs import STATE_COLUMNS, read_log_record  # noqa: E402
from auv_tools.sitl_pair import Flight, FlightSpec  # noqa: E402
from simulator.model import DEFAULT_PHYSICS_HZ  # noqa: E402
from simulator.scenario import load_scenario  # noqa: E402
from simulator.vehicle import load_vehicle  # noqa: E402

ACCURACY_S = 100.0
REPEAT_S = 30.0           # the repeat for determinism flies the first 30 s again (test time)
MIN_RATE_HZ = 95.0        # real time: 100 Hz asked; a quiet machine serves 99.7 % of the deadlines (BENCHMARKS)
TOLERANCE_M = 1e-4       # MAVLink (float32 on the wire); measured 2.1e-6 m at most (BENCHMARKS)
COMPARED = (*STATE_COLUMNS, "x_r", "y_r", "z_r", "thrust", "tau_x", "tau_y", "tau_z",
            "sat_thrust", "sat_x", "sat_y", "sat_z", "active", "failsafe")
CONFIG = load_autopilot_config()


def _fly(spec: FlightSpec, timeout: float) -> Flight:
    flight = Flight(spec)
    with flight:
        flight.finish(timeout)
    return flight


@pytest.fixture(scope="module")
def lockstep_runs(tmp_path_factory):
    """Two 100 s lockstep flights per transport, all four at once (the runs wait on their
    links far more than they compute, so together they take little longer than one)."""
    out = tmp_path_factory.mktemp("lockstep")
    specs = {(tr, i): FlightSpec(transport=tr, duration=ACCURACY_S if i == 0 else REPEAT_S,
                                 log=out / f"{tr}{i}.auvlog")
             for tr in ("mavlink", "zenoh") for i in (0, 1)}
    flights, errors = {}, {}

    def go(key):
        try:
            flights[key] = _fly(specs[key], timeout=240.0)
        except Exception as exc:  # noqa: BLE001 - reported by the tests below
            errors[key] = exc

    threads = [threading.Thread(target=go, args=(key,)) for key in specs]
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    return specs, flights, errors


@pytest.fixture(scope="module")
def in_process():
    """The reference: the same controller (the configured profile) and plant in one process, 100 s plus the tick at
    100 s (the autopilot logs its answer to the frame at t = 100 s too)."""
    return run_closed_loop(controller_for(CONFIG), load_vehicle(), load_scenario(), duration=ACCURACY_S + 0.01,
                           rates=CONFIG.rates, physics_hz=DEFAULT_PHYSICS_HZ)


def _run(lockstep_runs, transport, i=0):
    specs, flights, errors = lockstep_runs
    if (transport, i) in errors:
        pytest.fail(f"the {transport} lockstep flight #{i} failed: {errors[(transport, i)]}")
    return specs[(transport, i)], flights[(transport, i)]


@pytest.mark.parametrize("transport", ["mavlink", "zenoh"])
def test_lockstep_matches_in_process_run(lockstep_runs, in_process, transport):
    spec, _ = _run(lockstep_runs, transport)
    record, summary = read_log_record(spec.log)
    assert summary.epochs == 1 and len(record.t) == len(in_process.t), (
        f"wanted one epoch of {len(in_process.t)} active rows (t = 0..100 s) in the {transport} log, "
        f"got {summary.epochs} epoch(s), {len(record.t)} active of {summary.rows} rows")
    k = np.round(record.t * CONFIG.rates.control_hz).astype(int)
    assert np.array_equal(k, np.arange(len(in_process.t))), f"{transport}: log time stamps are not k/100 s"
    diff = np.abs(record.err - in_process.err)
    at_end = abs(record.err[-1] - in_process.err[-1])
    print(f"{transport}: |ξ̃|(100 s) = {record.err[-1]:.9f} m (two processes) vs "
          f"{in_process.err[-1]:.9f} m (in-process): Δ {at_end:.3e} m, max Δ over the run {diff.max():.3e} m")
    assert at_end < TOLERANCE_M, (
        f"{transport}: wanted |ξ̃| at 100 s within {TOLERANCE_M} m of the in-process run's "
        f"{in_process.err[-1]:.6f} m, got {record.err[-1]:.6f} m (Δ {at_end:.2e} m)")
    assert diff.max() < TOLERANCE_M, (
        f"{transport}: wanted |ξ̃| within {TOLERANCE_M} m of the in-process run at every tick, "
        f"largest difference {diff.max():.2e} m at t = {record.t[diff.argmax()]:.2f} s")
    if transport == "zenoh":   # float64 on the wire: the same code on the same numbers
        for name, ours, theirs in (("xi", record.xi, in_process.xi), ("q", record.q, in_process.q),
                                   ("V", record.V, in_process.V), ("Omega", record.Omega, in_process.Omega),
                                   ("xi_r", record.xi_r, in_process.xi_r), ("thrust", record.thrust, in_process.thrust),
                                   ("torque", record.torque, in_process.torque), ("flags", record.flags, in_process.flags)):
            same = np.all(ours == theirs, axis=tuple(range(1, ours.ndim)))
            assert same.all(), (
                f"zenoh: wanted the two-process log's {name} to equal the in-process record bit for bit; first "
                f"difference at t = {record.t[np.argmin(same)]:.2f} s: {ours[np.argmin(same)]} vs "
                f"{theirs[np.argmin(same)]}")


@pytest.mark.parametrize("transport", ["mavlink", "zenoh"])
def test_lockstep_is_bit_for_bit_deterministic(lockstep_runs, transport):
    spec_a, _ = _run(lockstep_runs, transport, 0)
    spec_b, _ = _run(lockstep_runs, transport, 1)
    _, a = read_tick_log(spec_a.log)
    _, b = read_tick_log(spec_b.log)
    n = len(b["t"])
    assert n == round(REPEAT_S * CONFIG.rates.control_hz) + 1 and len(a["t"]) > n, (
        f"{transport}: wanted {round(REPEAT_S * CONFIG.rates.control_hz) + 1} rows in the {REPEAT_S:g} s repeat "
        f"and more in the {ACCURACY_S:g} s run, got {n} and {len(a['t'])}")
    a = {name: column[:n] for name, column in a.items()}   # the 100 s run's first 30 s
    for name in COMPARED:
        same = (a[name] == b[name]) | (np.isnan(a[name]) & np.isnan(b[name]))
        assert same.all(), (
            f"{transport}: wanted identical '{name}' columns in two lockstep repeats; first difference "
            f"at row {np.argmin(same)} (t = {a['t'][np.argmin(same)]:.2f} s): "
            f"{a[name][np.argmin(same)]!r} vs {b[name][np.argmin(same)]!r}")


def test_real_time_holds_rate_and_error_shrinks(tmp_path):
    # 20 s: tuned turns onto the reference's course before it closes (issue 11): in process |ξ̃|
    # grows from 26.9 to 30.0 m in the turn, is back at 27.0 m after 10 s and at 15.9 m after 20 s
    spec = FlightSpec(transport="mavlink", lockstep=False, speed=1.0, duration=20.0,
                      log=tmp_path / "rt.auvlog", status_interval=0.5)
    flight = _fly(spec, timeout=60.0)
    statuses = [s for _, s in flight.autopilot.status_lines() if s.get("t") is not None]
    steady = [s for s in statuses if s["t"] >= 1.0][:-1]   # the final line covers the shutdown
    assert len(steady) >= 20, f"wanted ≥ 20 status lines over 20 s, got {len(steady)}: {statuses}"
    rates = [s["rate_hz"] for s in steady]
    median = float(np.median(rates))
    assert MIN_RATE_HZ <= median <= 110.0, (
        f"wanted the loop near {CONFIG.rates.inner_hz:g} Hz (≥ {MIN_RATE_HZ:g}), median {median} ({rates})")
    failsafes = sorted({s["failsafe"] for s in statuses})
    assert failsafes == ["none"], (f"wanted no failsafe in a real-time run, status lines show {failsafes}; "
                                   f"events:\n{flight.autopilot.text('stderr')}")
    errs = [s["err"] for s in statuses if s["err"] is not None]
    assert errs[-1] < 0.9 * errs[0], f"wanted |ξ̃| to shrink over 20 s, went {errs[0]} → {errs[-1]} m"


def _status_after(child, mark, predicate, timeout):
    hit = child.wait_line(lambda s, line: s == "stdout" and line.startswith("{") and predicate(json.loads(line)),
                          timeout, since=mark)
    return (hit[0], json.loads(hit[1])) if hit else None


def test_killed_simulator_link_lost_then_new_epoch_flies(tmp_path):
    """Layout sim-listens (auv-sim udpin on a fixed port): the new simulator on the same port
    learns the autopilot's address from what it sends while the link is lost (zero setpoints
    every 0.1 s, HEARTBEAT every 1 s)."""
    spec = FlightSpec(transport="mavlink", duration=None, layout="sim-listens", log=tmp_path / "fault.auvlog",
                      status_interval=0.2)
    link_timeout = CONFIG.failsafes.link_timeout
    with Flight(spec) as flight:
        ap = flight.autopilot
        assert _status_after(ap, None, lambda s: (s["t"] or 0) >= 3.0 and s["active"], 60.0), \
            f"wanted the autopilot flying (t ≥ 3 s, active) before the kill; stderr:\n{ap.tail()}"
        mark = ap.mark()
        killed_at = time.monotonic()
        flight.sim.kill()
        hit = ap.wait_line(lambda s, line: "FAILSAFE link_lost" in line, link_timeout + 5.0, since=mark)
        assert hit is not None, f"wanted a link_lost failsafe after killing the simulator; stderr:\n{ap.tail()}"
        delay = hit[0] - killed_at
        assert delay <= link_timeout + 0.5, (
            f"wanted the link_lost failsafe within the {link_timeout} s link timeout (+0.5 s for the "
            f"1/20 s watchdog poll and a busy machine), it came {delay:.2f} s after the kill")
        assert _status_after(ap, mark, lambda s: s["failsafe"] == "link_lost" and not s["active"], 5.0), \
            "wanted a status line with failsafe link_lost and active false"

        mark = ap.mark()
        flight.start_sim()
        assert ap.wait_line(lambda s, line: "vehicle clock restarted" in line, 20.0, since=mark), \
            f"wanted the autopilot to see a new epoch from the new simulator; stderr:\n{ap.tail()}"
        back = _status_after(ap, mark, lambda s: s["failsafe"] == "none" and s["active"] and s["t"] >= 2.0
                             and s["frames"]["epochs"] == 1, 30.0)
        assert back is not None, f"wanted the autopilot flying the new epoch (failsafe none, active); stdout:\n" \
                                 f"{ap.text('stdout')[-800:]}"
    modes = {st["mode"] for _, st in ap.status_lines() if "mode" in st}
    first, summary = read_log_record(spec.log, epoch=0)
    second, _ = read_log_record(spec.log, epoch=-1)
    assert summary.epochs == 2, f"wanted 2 epochs in the log, got {summary.epochs}"
    # The lost link aborted the mission (docs/gcs.md: a lost link → SURFACE, flown once
    # fresh state is back), so the new run flies SURFACE from where the new vehicle starts: its
    # rows begin at t = 0 at the scenario's initial position, and the errors are the new run's.
    assert second.t[0] < 1.0 and np.array_equal(second.xi[0], first.xi[0]), (
        f"wanted the second epoch's active rows to start at the new run's beginning (t ≈ 0, ξ = "
        f"{first.xi[0]}), got t = {second.t[0]:.2f} s, ξ = {second.xi[0]}")
    assert len(second.t) >= 100 and np.all(np.isfinite(second.err)) and second.err.max() < first.err[0], (
        f"wanted ≥ 1 s of the new epoch flown with finite errors below the first run's initial "
        f"{first.err[0]:.2f} m, got {len(second.t)} rows, max |ξ̃| {np.nanmax(second.err):.3f} m")
    assert "SURFACE" in modes, f"wanted the link loss to abort to SURFACE, status modes were {sorted(modes)}"


def test_malformed_and_foreign_frames_ignored_and_counted(tmp_path):
    spec = FlightSpec(transport="mavlink", duration=20.0, log=tmp_path / "inject.auvlog", status_interval=0.2)
    mav = mavlink2.MAVLink(None, srcSystem=2, srcComponent=197)
    nan21 = [float("nan")] + [0.0] * 20
    foreign = [mav.odometry_encode(0, mavlink2.MAV_FRAME_LOCAL_NED, mavlink2.MAV_FRAME_BODY_FRD, 1.0, 2.0, 3.0,
                                   [1.0, 0.0, 0.0, 0.0], 0, 0, 0, 0, 0, 0, nan21, nan21).pack(mav)
               for _ in range(5)]
    gcs = mavlink2.MAVLink(None, srcSystem=255, srcComponent=190)
    foreign.append(gcs.heartbeat_encode(mavlink2.MAV_TYPE_GCS, mavlink2.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(gcs))
    good = bytearray(foreign[0])
    good[5] = 1                                         # our system id, but the CRC no longer matches
    malformed = [b"\x00garbage\xff" * 5, bytes(good), foreign[0][:20], os.urandom(64), b"\xfd"]
    with Flight(spec) as flight:
        ap = flight.autopilot
        assert _status_after(ap, None, lambda s: (s["t"] or 0) >= 2.0, 60.0), f"not flying; {ap.tail()}"
        port = int(flight.autopilot_url.rsplit(":", 1)[1])
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for datagram in malformed + foreign:
                s.sendto(datagram, ("127.0.0.1", port))
                time.sleep(0.02)
        flight.finish(timeout=120.0)
        assert flight.autopilot.proc.returncode == 0, f"autopilot exit {flight.autopilot.proc.returncode}"
    final = [s for _, s in ap.status_lines()][-1]
    link = final["link"]
    assert link["malformed"] >= len(malformed), (
        f"wanted ≥ {len(malformed)} malformed datagrams counted, link stats {link}")
    assert link["foreign"] >= len(foreign), f"wanted ≥ {len(foreign)} foreign frames counted, link stats {link}"
    record, summary = read_log_record(spec.log)
    assert summary.epochs == 1 and record.t[-1] == pytest.approx(20.0), (
        f"wanted the flight to go on to t = 20 s in one epoch, got {summary.epochs} epoch(s) up to "
        f"t = {record.t[-1]:.2f} s")
    assert final["frames"]["invalid"] == 0 and abs(record.xi[:, 0]).max() < 100, \
        f"wanted no foreign state to reach the controller: frames {final['frames']}"
