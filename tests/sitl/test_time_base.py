"""SITL tier: the ground segment in vehicle time (docs/gcs.md, "Time base").

A plain pymavlink ground station against `auv-sim run --lockstep` and `auv-autopilot`, over
MAVLink and Zenoh, paced at ×1 and as fast as it goes:
- pairing LOCAL_POSITION_NED with POSITION_TARGET_LOCAL_NED by `time_boot_ms` gives the
  autopilot's own tracking error (its tick log) to the float32 rounding of the wire, and
  NAV_CONTROLLER_OUTPUT in the same cycle says the same;
- `time_boot_ms` is the simulated time: it advances by the simulated time flown;
then the operator's side: the `auv` CLI reaches an autopilot whose GCS link listens (udpin),
and the paper's own Section IV mission over MAVLink is accepted and flown, while a mission
that climbs too steeply is refused naming its item.
"""

from __future__ import annotations

import math
import os
import time
from pathlib import Path

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.runtime.tick_log import read_tick_log  # noqa: E402
from auv_tools.sitl_pair import Flight, FlightSpec, free_port  # noqa: E402
from ground_vehicle import auv  # noqa: E402

FLOAT32_M = 1e-5       # float32 carries ~7 digits: 1e-5 m on positions of tens of metres


def listen(port: int) -> mavutil.mavfile:
    conn = mavutil.mavlink_connection(f"udpin:127.0.0.1:{port}", source_system=255, source_component=190)
    conn.mav = M.MAVLink(conn, srcSystem=255, srcComponent=190)
    conn.mav.robust_parsing = True
    return conn


def gather(conn, seconds: float, kinds: set[str]) -> tuple[dict[str, list], dict[int, object]]:
    """Messages by type, and each NAV_CONTROLLER_OUTPUT (which has no stamp) by the stamp of the
    LOCAL_POSITION_NED sent before it: a cycle sends its streams together, equal rates share it."""
    out: dict[str, list] = {k: [] for k in kinds}
    nav_at: dict[int, object] = {}
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        msg = conn.recv_match(blocking=True, timeout=0.1)
        if msg is None or msg.get_type() not in kinds or msg.get_srcSystem() != 1:
            continue
        out[msg.get_type()].append(msg)
        if msg.get_type() == "NAV_CONTROLLER_OUTPUT" and out["LOCAL_POSITION_NED"]:
            nav_at[out["LOCAL_POSITION_NED"][-1].time_boot_ms] = msg
    return out, nav_at


@pytest.mark.parametrize("transport, speed", [("mavlink", None), ("mavlink", 1.0), ("zenoh", None), ("zenoh", 1.0)],
                         ids=["mavlink-max", "mavlink-x1", "zenoh-max", "zenoh-x1"])
def test_a_ground_station_pairing_by_stamp_sees_the_autopilots_own_error(tmp_path, transport, speed):
    port = free_port("mavlink")
    log = tmp_path / "run.auvlog"
    duration = 60.0 if speed is None else 12.0
    spec = FlightSpec(transport=transport, speed=speed, duration=duration, log=log,
                      autopilot_args=["--gcs", f"udpout:127.0.0.1:{port}"])
    conn = listen(port)
    kinds = {"LOCAL_POSITION_NED", "POSITION_TARGET_LOCAL_NED", "NAV_CONTROLLER_OUTPUT"}
    flight = Flight(spec).start()
    try:
        seen, navs = gather(conn, 8.0 if speed is None else duration - 2.0, kinds)
        flight.finish(timeout=120.0)
    finally:
        flight.close()
        conn.close()
    _, cols = read_tick_log(log)
    row_at = {int(round(t * 1e3)): i for i, t in enumerate(cols["t"])}    # the log's rows by vehicle ms
    targets = {m.time_boot_ms: m for m in seen["POSITION_TARGET_LOCAL_NED"]}
    pairs = [(p, targets[p.time_boot_ms]) for p in seen["LOCAL_POSITION_NED"] if p.time_boot_ms in targets]
    assert len(pairs) >= 20, f"only {len(pairs)} position/target pairs share a stamp ({len(seen['LOCAL_POSITION_NED'])} positions)"
    for pos, tgt in pairs:
        i = row_at.get(pos.time_boot_ms)
        assert i is not None, f"no control tick at time_boot_ms {pos.time_boot_ms}: the stamp is not the vehicle's time"
        gcs_error = math.dist((pos.x, pos.y, pos.z), (tgt.x, tgt.y, tgt.z))
        log_error = math.dist((cols["x"][i], cols["y"][i], cols["z"][i]), (cols["x_r"][i], cols["y_r"][i], cols["z_r"][i]))
        assert abs(gcs_error - log_error) < FLOAT32_M, \
            f"at {pos.time_boot_ms} ms the ground station sees |ξ̃| = {gcs_error:.6f} m, the autopilot logged {log_error:.6f} m"
        nav = navs.get(pos.time_boot_ms)
        if nav is not None:
            assert abs(nav.alt_error - (cols["z"][i] - cols["z_r"][i])) < FLOAT32_M
            assert abs(nav.xtrack_error) <= log_error + FLOAT32_M
    stamps = [p.time_boot_ms for p in seen["LOCAL_POSITION_NED"]]
    span_s = (stamps[-1] - stamps[0]) * 1e-3
    assert stamps == sorted(stamps), "time_boot_ms never goes back within one vehicle epoch"
    if speed is None:
        # against the wall time the stamps came in over, not the 8 s window: how fast lockstep runs
        # (and how much of the window start-up takes) is the machine's load, not the time base
        positions = seen["LOCAL_POSITION_NED"]
        wall_s = positions[-1]._timestamp - positions[0]._timestamp
        assert span_s > 2.0 * wall_s, (f"time_boot_ms should advance by the simulated time, faster than the wall "
                                       f"clock in a fast lockstep: {span_s:.1f} s of stamps over {wall_s:.1f} s")
    else:
        assert abs(span_s - (len(stamps) - 1) / 5.0) < 0.5, f"5 Hz of vehicle time: {len(stamps)} over {span_s:.1f} s"


def test_the_cli_reaches_an_autopilot_whose_gcs_link_listens(tmp_path):
    port = free_port("mavlink")
    spec = FlightSpec(duration=None, mission=None, arm=False, autopilot_args=["--gcs", f"udpin:127.0.0.1:{port}"])
    flight = Flight(spec).start()
    try:
        url = ["--connect", f"udpout:127.0.0.1:{port}", "--timeout", "10"]
        armed = auv("arm", *url)
        assert armed.returncode == 0, f"auv arm toward a listening autopilot: {armed.stderr}"
        disarmed = auv("disarm", *url)
        assert disarmed.returncode == 0, disarmed.stderr
    finally:
        flight.close()


PAPER_MISSION = """\
# Section IV over MAVLink: 1 m/s, a level loiter of 20 m radius centred 20 m west of the origin,
# counter-clockwise (the paper's reference turns to port from the origin).
[mission]
name = "section-iv"
speed = 1.0

[[items]]
command = "loiter_unlim"
north = 0.0
east = -20.0
depth = 0.0
radius = 20.0
direction = "ccw"
"""

STEEP_MISSION = """\
[mission]
name = "steep"

[[items]]
command = "waypoint"
north = 40.0
east = 0.0
depth = 5.0

[[items]]
command = "waypoint"
north = 70.0
east = 0.0
depth = 40.0
"""


def flown(log: Path) -> float:
    """Seconds of vehicle time flown (active) so far in a tick log being written."""
    if not log.exists():
        return 0.0
    try:
        _, cols = read_tick_log(log)
    except (ValueError, KeyError):           # the header is not written yet
        return 0.0
    t = cols["t"][cols["active"] == 1.0] if len(cols["t"]) else []
    return float(t[-1] - t[0]) if len(t) else 0.0


def test_the_papers_mission_flies_over_mavlink_and_a_too_steep_one_is_refused(tmp_path):
    port = free_port("mavlink")
    log = tmp_path / "run.auvlog"
    spec = FlightSpec(speed=None, duration=None, mission=None, arm=False, log=log,
                      autopilot_args=["--gcs", f"udpout:127.0.0.1:{port}"])
    (tmp_path / "paper.toml").write_text(PAPER_MISSION)
    (tmp_path / "steep.toml").write_text(STEEP_MISSION)
    url = ["--connect", f"udpin:127.0.0.1:{port}", "--timeout", "10"]
    flight = Flight(spec).start()
    try:
        steep = auv("mission", "upload", str(tmp_path / "steep.toml"), *url)
        assert steep.returncode == 1 and "MAV_MISSION_INVALID_PARAM7" in steep.stderr and "item 1" in steep.stderr \
            and "climb angle" in steep.stderr, f"a climb steeper than the envelope must be refused by item: {steep.stderr}"
        up = auv("mission", "upload", str(tmp_path / "paper.toml"), *url)
        assert up.returncode == 0, f"the paper's own mission must be accepted: {up.stderr}"
        start = auv("start", "--arm", "--auto", *url)
        assert start.returncode == 0, start.stderr
        deadline = time.monotonic() + 120.0
        while time.monotonic() < deadline and flown(log) < 260.0:
            time.sleep(0.5)
    finally:
        flight.close()
    _, cols = read_tick_log(log)
    active = cols["active"] == 1.0
    t = cols["t"][active]
    assert t[-1] - t[0] > 250.0, f"wanted 250 s of flight, got {t[-1] - t[0]:.0f} s"
    err = np.linalg.norm(np.column_stack([cols[c][active] - cols[f"{c}_r"][active] for c in "xyz"]), axis=1)
    last = t >= t[-1] - 50.0
    assert err[last].max() < 0.005, f"wanted the Section IV mission tracked within 5 mm, got {err[last].max() * 1e3:.1f} mm"
    radius = np.hypot(cols["x"][active][last], cols["y"][active][last] + 20.0)
    assert np.all(np.abs(radius - 20.0) < 0.05), f"wanted the vehicle on the 20 m circle, radius {radius.min():.2f}…{radius.max():.2f} m"
    speed = np.linalg.norm(np.column_stack([np.gradient(cols[f"{c}_r"][active][last], t[last]) for c in "xyz"]), axis=1)
    assert np.allclose(speed, 1.0, atol=0.01), f"the reference flies the mission's 1 m/s: {speed.min():.3f}…{speed.max():.3f}"
