"""SITL tier: the vehicle's limits as failsafes, provoked over MAVLink (docs/autopilot.md,
"The vehicle's limits"; the figures are in docs/RELIABILITY.md, section 2).

Real processes on loopback, in lockstep at full speed (`--speed max`): `auv-autopilot` first,
with a GCS link listening (udpin) that the test's pymavlink ground station (tests/sitl/
test_gcs.py's Gcs) joins before `auv-sim` starts, so no event of the flight happens before the
ground station listens. The flights that provoke a limit start armed on a mission
(`--arm --mission`) with their parameters set before the simulator starts: the ground station
only watches, so the tick log is the same on every run. Covered:
- a mission item past the range fence, or deeper than the depth limit, is refused at upload
  (MISSION_ACK error, STATUSTEXT naming the item and the limit) and the previous mission stays
  in force; a fence lowered after the upload refuses MISSION_START;
- a strong downward current (config/scenarios/downwelling.toml) trips the depth limit: SURFACE,
  one CRITICAL STATUSTEXT, HEARTBEAT SURFACE/CRITICAL, the log's failsafe code 4 from the first
  tick below the limit, and no second trip while the current keeps the vehicle sinking;
- a strong upward current (config/scenarios/upwelling.toml) carries the vehicle above
  FS_DEPTH_MIN while its mission is at 10 m: the shallow side of the depth limit, SURFACE, and
  the end of the breach told (SURFACE commands no dive) while the latch holds;
- a GUIDED velocity target flies out through the range fence: SURFACE; GUIDED refused while
  outside; once back within (the fence raised) the failsafe stays CRITICAL until the operator
  selects a mode;
- a current step sweeps a vehicle that was on its track off it (config/scenarios/
  current_step.toml): loss of control by |xi~| growth, SURFACE, once, log code 6;
- a knockdown rolls the vehicle past FS_ROLL_MAX (config/scenarios/knockdown.toml): loss of
  control by roll, with FS_LOC_ACT = loiter: LOITER, CRITICAL until the operator selects LOITER.

Each provoking test prints one `FIGURES ...` line (pytest -s) with what it measured.
"""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pytest

from autopilot.geometry import quat_to_euler
from autopilot.mission.items import GeodeticOrigin, MissionItem, waypoint_item
from autopilot.runtime.tick_log import FAILSAFE_CODES, read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec, free_port
from simulator.scenario import SCENARIO_DIR
from test_gcs import Gcs, M  # the ground station of the GCS tests

ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)        # config/autopilot.toml [geodetic]
AUTO, GUIDED, LOITER, SURFACE = 1, 2, 3, 4
VEL_ONLY = (M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE
            | M.POSITION_TARGET_TYPEMASK_Z_IGNORE | M.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | M.POSITION_TARGET_TYPEMASK_AY_IGNORE | M.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | M.POSITION_TARGET_TYPEMASK_YAW_IGNORE | M.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
CIRCLE_10M = """\
[mission]
name = "circle_10m"
kind = "circle"
radius = 20.0
speed = 1.0
start = [0.0, 0.0, 10.0]   # where every failsafe scenario starts the vehicle
heading_deg = 0.0
turn = "port"
time_origin = "vehicle"
"""


class Ground:
    """The ground station's view: HEARTBEATs (custom_mode, system_status), STATUSTEXTs (MAVLink 2
    chunks joined), LOCAL_POSITION_NED (vehicle time, position), gathered from everything the
    Gcs received, also while it waited for a COMMAND_ACK."""

    def __init__(self, g: Gcs):
        self.g = g
        self.beats: list[tuple[int, int]] = []
        self.beat_texts: list[int] = []             # len(texts) when each HEARTBEAT arrived
        self.texts: list[str] = []
        self.pos: list[tuple[float, np.ndarray]] = []
        self._chunks: dict[int, dict[int, str]] = {}
        self._seen = 0

    def _absorb(self) -> None:
        for m in self.g.seen[self._seen:]:
            kind = m.get_type()
            if kind == "HEARTBEAT" and m.get_srcSystem() == 1:
                self.beats.append((m.custom_mode, m.system_status))
                self.beat_texts.append(len(self.texts))
            elif kind == "LOCAL_POSITION_NED":
                self.pos.append((m.time_boot_ms * 1e-3, np.array([m.x, m.y, m.z])))
            elif kind == "STATUSTEXT":
                if not m.id:
                    self.texts.append(m.text)
                    continue
                parts = self._chunks.setdefault(m.id, {})
                parts[m.chunk_seq] = m.text
                if len(m.text) < 50:
                    self.texts.append("".join(parts[k] for k in sorted(parts)))
                    del self._chunks[m.id]
        self._seen = len(self.g.seen)

    def run(self, seconds: float, until=None) -> bool:
        """Gather for `seconds` of wall time or until `until(self)` (then True)."""
        deadline = time.monotonic() + seconds
        while time.monotonic() < deadline:
            self.g.recv(("HEARTBEAT", "STATUSTEXT", "LOCAL_POSITION_NED"), min(0.2, deadline - time.monotonic()))
            self._absorb()
            if until is not None and until(self):
                return True
        self._absorb()
        return until is None

    def command(self, cmd: int, *params: float):
        ack = self.g.command(cmd, *params)
        self._absorb()
        return ack

    def with_text(self, needle: str) -> list[str]:
        self._absorb()
        return [t for t in self.texts if needle in t]

    def beats_after(self, needle: str) -> list[tuple[int, int]]:
        """The HEARTBEATs (custom_mode, system_status) received after the first STATUSTEXT
        holding `needle`: on one link and one thread, everything built after that event."""
        self._absorb()
        first = next(i for i, t in enumerate(self.texts) if needle in t)
        return [b for b, n in zip(self.beats, self.beat_texts) if n > first]

    def vehicle_time(self) -> float:
        return self.pos[-1][0] if self.pos else 0.0


class Vehicle:
    """auv-autopilot (GCS link listening) with the test's ground station on it, then auv-sim."""

    def __init__(self, tmp: Path, *, scenario: str = "calm", mission: Path | None = None, arm: bool = False):
        self.gport = free_port("mavlink")
        self.log = tmp / "run.auvlog"
        spec = FlightSpec(duration=None, speed=None, mission=mission, arm=arm, log=self.log,
                          scenario=SCENARIO_DIR / f"{scenario}.toml", state_dir=tmp / "state", status_interval=0,
                          autopilot_args=["--gcs", f"udpin:127.0.0.1:{self.gport}"])
        self.flight = Flight(spec)
        self.g: Gcs | None = None
        try:
            self.flight.start_autopilot()
            self.g = Gcs(self.gport)
            self.ground = Ground(self.g)
            # The ground station's first datagram opens the link; the asked HEARTBEAT comes at once.
            ack = self.ground.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
            assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"no answer on the GCS link: {ack}"
            assert self.ground.run(3.0, lambda w: bool(w.beats)), "no HEARTBEAT from the autopilot"
        except BaseException:
            self.close()
            raise

    def close(self) -> None:
        if self.g is not None:
            self.g.close()
            self.g = None
        self.flight.close()

    def set_param(self, name: str, value: float) -> None:
        echo = self.g.set_param(name, value)
        assert echo is not None and echo.param_value == pytest.approx(value), f"PARAM_SET {name} {value}: {echo}"

    def start_sim(self) -> None:
        self.flight.start_sim()

    def stop(self) -> dict[str, np.ndarray]:
        """Stop both processes; the tick log's columns."""
        self.close()
        return read_tick_log(self.log)[1]

    def tail(self) -> str:
        return self.flight.autopilot.tail(20)


@pytest.fixture
def vehicles(tmp_path):
    made: list[Vehicle] = []

    def make(**kw) -> Vehicle:
        d = tmp_path / f"v{len(made)}"
        d.mkdir()
        v = Vehicle(d, **kw)
        made.append(v)
        return v

    yield make
    for v in made:
        v.close()


@pytest.fixture(scope="class")
def calm(tmp_path_factory):
    """One vehicle in calm water, no mission, shared by the two tests of TestTheRangeFence that
    the ground station drives (the refusals before flight, then the fence in flight): each
    starts by disarming and sets the parameters it needs, so neither needs the other's end."""
    v = Vehicle(tmp_path_factory.mktemp("calm"))
    v.start_sim()
    yield v
    v.close()


def upload(g: Gcs, items: list[MissionItem]):
    """The MISSION_ACK of an upload of `items` (accepted or not)."""
    sent = [it.to_message(1, 1) for it in items]
    g.mav.mission_count_send(1, 1, len(sent), M.MAV_MISSION_TYPE_MISSION)
    while True:
        m = g.recv(("MISSION_REQUEST_INT", "MISSION_ACK"), 5.0)
        assert m is not None, "upload stalled: no MISSION_REQUEST_INT or MISSION_ACK"
        if m.get_type() == "MISSION_ACK":
            return m
        g.mav.send(sent[m.seq])


def download(g: Gcs) -> list[tuple[int, int, int, float]]:
    g.mav.mission_request_list_send(1, 1, M.MAV_MISSION_TYPE_MISSION)
    count = g.recv("MISSION_COUNT", 5.0)
    assert count is not None, "no MISSION_COUNT"
    items = []
    for seq in range(count.count):
        g.mav.mission_request_int_send(1, 1, seq, M.MAV_MISSION_TYPE_MISSION)
        m = g.recv("MISSION_ITEM_INT", 5.0, lambda m: m.seq == seq)
        assert m is not None, f"no MISSION_ITEM_INT {seq}"
        items.append((m.command, m.x, m.y, round(m.z, 3)))
    g.mav.mission_ack_send(1, 1, M.MAV_MISSION_ACCEPTED, M.MAV_MISSION_TYPE_MISSION)
    return items


def _home(v: Vehicle) -> np.ndarray:
    """HOME_POSITION (NED, m) as the ground station asks for it."""
    assert v.ground.run(10.0, lambda w: bool(w.pos)), "no LOCAL_POSITION_NED"
    ack = v.ground.command(M.MAV_CMD_GET_HOME_POSITION)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"GET_HOME_POSITION: {ack}"
    hp = v.g.recv("HOME_POSITION", 3.0)
    assert hp is not None, "no HOME_POSITION"
    return np.array([hp.x, hp.y, hp.z])


def _first(cols, code: int) -> int:
    hits = np.flatnonzero(cols["failsafe"] == code)
    assert hits.size, f"the log never shows failsafe code {code}: codes {sorted(set(cols['failsafe']))}"
    return int(hits[0])


def _euler_deg(cols) -> np.ndarray:
    """(roll, pitch, yaw) in degrees of every logged tick."""
    q = np.column_stack([cols["qw"], cols["qx"], cols["qy"], cols["qz"]])
    return np.degrees(np.array([quat_to_euler(qq) for qq in q]))


def _heartbeat_now(w: Ground, after: str) -> list[tuple[int, int]]:
    """Ask for a HEARTBEAT (REQUEST_MESSAGE) and return every HEARTBEAT received after the
    first STATUSTEXT holding `after`, the asked one included."""
    n = len(w.beats)
    ack = w.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"REQUEST_MESSAGE(HEARTBEAT): {ack}"
    assert w.run(3.0, lambda w: len(w.beats) > n), "no HEARTBEAT after REQUEST_MESSAGE"
    return w.beats_after(after)


class TestTheRangeFence:
    """Before flight and in flight, on one vehicle in calm water (the `calm` fixture)."""

    def test_a_mission_past_the_fence_is_refused_before_flight_and_the_previous_one_stays(self, calm):
        v = calm
        w = v.ground
        ack = w.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"disarm: {ack}"
        v.set_param("FS_RANGE_MAX", 1000.0)
        v.set_param("FS_DEPTH_MAX", 60.0)
        p0 = _home(v)                                   # the first state, until the vehicle is armed
        a = [waypoint_item(0, p0 + [60.0, 0.0, 0.0], ORIGIN), waypoint_item(1, p0 + [60.0, 60.0, 0.0], ORIGIN)]
        ack = upload(v.g, a)
        assert ack.type == M.MAV_MISSION_ACCEPTED, f"mission A: {ack}"
        before = download(v.g)
        assert len(before) == 2

        v.set_param("FS_RANGE_MAX", 100.0)
        past = [waypoint_item(0, p0 + [60.0, 0.0, 0.0], ORIGIN), waypoint_item(1, p0 + [160.0, 0.0, 0.0], ORIGIN)]
        ack = upload(v.g, past)
        assert ack.type == M.MAV_MISSION_INVALID_PARAM5_X, f"an item 160 m from home past a 100 m fence: {ack}"
        assert w.run(3.0, lambda w: bool(w.with_text("Mission rejected"))), f"no rejection STATUSTEXT: {w.texts}"
        text = w.with_text("Mission rejected")[0]
        assert "item 1:" in text and "from home, beyond the range fence FS_RANGE_MAX 100 m" in text, text

        v.set_param("FS_DEPTH_MAX", 30.0)
        deep = [waypoint_item(0, p0 + [60.0, 0.0, 0.0], ORIGIN), waypoint_item(1, p0 + [60.0, 90.0, 30.0], ORIGIN)]
        ack = upload(v.g, deep)
        assert ack.type == M.MAV_MISSION_INVALID_PARAM7, f"an item at 40 m below a 30 m depth limit: {ack}"
        assert w.run(3.0, lambda w: len(w.with_text("Mission rejected")) == 2), f"no second rejection: {w.texts}"
        text = w.with_text("Mission rejected")[1]
        assert "item 1:" in text and "deeper than the depth limit FS_DEPTH_MAX 30 m" in text, text
        assert download(v.g) == before, "a refused upload leaves the mission in force as it was"

        # Accepted, then the fence lowered below it: refused when the flight would start.
        v.set_param("FS_RANGE_MAX", 70.0)             # item 0 is 60 m from home, item 1 85 m
        ack = w.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"arm: {ack}"
        ack = w.command(M.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED, f"MISSION_START past a 70 m fence: {ack}"
        assert w.run(3.0, lambda w: bool(w.with_text("leaves the vehicle's limits"))), w.texts
        assert "item 1:" in w.with_text("leaves the vehicle's limits")[0] and "FS_RANGE_MAX 70 m" in \
            w.with_text("leaves the vehicle's limits")[0]
        v.set_param("FS_RANGE_MAX", 1000.0)
        ack = w.command(M.MAV_CMD_MISSION_START, 0, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"MISSION_START within the fence: {ack}"
        assert _heartbeat_now(w, "mode STANDBY -> AUTO")[-1] == (AUTO, M.MAV_STATE_ACTIVE), \
            f"HEARTBEAT after MISSION_START: {w.beats[-3:]}"
        assert not w.with_text("FAILSAFE"), w.texts
        print("\nFIGURES before flight: " + " | ".join(w.with_text("Mission rejected") + w.with_text("leaves the vehicle")))

    def test_the_range_fence_trips_in_flight_and_holds_until_back_inside_and_acknowledged(self, calm):
        v = calm
        w = v.ground
        ack = w.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"disarm: {ack}"
        v.set_param("FS_RANGE_MAX", 10.0)
        v.set_param("FS_DEPTH_MAX", 60.0)
        n_failsafes = len(w.with_text("FAILSAFE"))
        ack = w.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"arm: {ack}"
        ack = w.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"GUIDED: {ack}"
        home = _home(v)[:2]
        v.g.mav.set_position_target_local_ned_send(0, 1, 1, M.MAV_FRAME_LOCAL_NED, VEL_ONLY, 0, 0, 0, 0.9, 0.0, 0.0,
                                                   0, 0, 0, 0, 0)
        switched = "mode GUIDED -> SURFACE (range)"
        assert w.run(60.0, lambda w: bool(w.with_text(switched))), \
            f"no range failsafe; farthest {max(np.linalg.norm(p[:2] - home) for _, p in w.pos):.1f} m; {w.texts}"
        text = w.with_text("FAILSAFE range")[0]
        assert "m from home, beyond FS_RANGE_MAX 10 m; action surface" in text, text
        distance = float(text.split("FAILSAFE range: ")[1].split(" m from home")[0])
        assert 10.0 <= distance < 10.1, f"tripped at {distance} m (to 0.1 m): at the fence, not later"
        beats = _heartbeat_now(w, switched)
        assert beats and all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), beats

        ack = w.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
        assert ack is not None and ack.result == M.MAV_RESULT_DENIED, f"GUIDED outside the fence: {ack}"
        assert w.run(3.0, lambda w: bool(w.with_text("failsafe active (range)"))), w.texts

        v.set_param("FS_RANGE_MAX", 1000.0)             # the fence moved out: back within it
        back = "range failsafe: back within the limit; select a mode"
        assert w.run(5.0, lambda w: bool(w.with_text(back))), w.texts
        beats = _heartbeat_now(w, back)
        assert beats and all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), \
            f"latched until the operator selects a mode: {beats}"
        ack = w.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, GUIDED)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"GUIDED once back within: {ack}"
        assert _heartbeat_now(w, "mode SURFACE -> GUIDED")[-1] == (GUIDED, M.MAV_STATE_ACTIVE), w.beats[-3:]
        assert len(w.with_text("FAILSAFE")) == n_failsafes + 1, w.with_text("FAILSAFE")
        t_selected = w.vehicle_time()
        assert w.run(30.0, lambda w: w.vehicle_time() > t_selected + 2.0), "the flight stopped after the selection"
        cols = read_tick_log(v.log)[1]                  # flushed every 100 ticks: up to about 1 s ago
        k = _first(cols, FAILSAFE_CODES["range"])
        d = np.hypot(cols["x"] - home[0], cols["y"] - home[1])
        assert d[k] > 10.0 and d[k - 1] <= 10.0, f"the trip at the first tick past 10 m: {d[k - 1]:.3f} -> {d[k]:.3f} m"
        cleared = k + int(np.argmax(cols["failsafe"][k:] == 0))
        assert cleared > k and np.all(cols["failsafe"][:k] == 0) and np.all(cols["failsafe"][k:cleared] == 5) \
            and np.all(cols["failsafe"][cleared:] == 0), "code 5 from the trip to the operator's selection, then 0"
        print(f"\nFIGURES range: GUIDED 0.9 m/s north from home; first tick past "
              f"FS_RANGE_MAX 10 m at t = {cols['t'][k]:.2f} s, {d[k]:.3f} m from home (previous tick {d[k - 1]:.3f} m), "
              f"STATUSTEXT '{text}'; log code 5 from that tick to the operator's selection at t = {cols['t'][cleared]:.2f} s; "
              f"GUIDED DENIED while outside; CRITICAL after back within until GUIDED was selected")


def test_a_strong_downward_current_trips_the_depth_limit_once(vehicles, tmp_path):
    mission = tmp_path / "circle_10m.toml"
    mission.write_text(CIRCLE_10M)
    v = vehicles(scenario="downwelling", mission=mission, arm=True)
    v.set_param("FS_DEPTH_MAX", 20.0)               # 10 m below the track: reached in about 5 s
    v.start_sim()
    w = v.ground
    switched = "mode AUTO -> SURFACE (depth)"
    assert w.run(30.0, lambda w: bool(w.with_text(switched))), \
        f"no depth failsafe; STATUSTEXTs {w.texts}; autopilot:\n{v.tail()}"
    text = w.with_text("FAILSAFE depth")[0]
    assert "m deep, beyond FS_DEPTH_MAX 20 m; action surface" in text, text
    assert w.texts.index(text) < w.texts.index(w.with_text(switched)[0]), "the cause is told before the mode"
    beats = _heartbeat_now(w, switched)
    assert beats and all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), \
        f"HEARTBEAT (custom_mode, system_status) after the trip: {beats}, wanted SURFACE, CRITICAL"
    t_seen = w.vehicle_time()
    assert w.run(60.0, lambda w: w.vehicle_time() > t_seen + 5.0), "the flight stopped after the trip"
    assert len(w.with_text("FAILSAFE")) == 1, f"SURFACE, still sinking, must not trip again: {w.with_text('FAILSAFE')}"
    beats = w.beats_after(switched)
    assert all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), f"SURFACE and CRITICAL from the trip on: {beats}"

    cols = v.stop()
    k = _first(cols, FAILSAFE_CODES["depth"])
    assert cols["z"][k] > 20.0 and cols["z"][k - 1] <= 20.0, \
        f"the trip at the first tick below 20 m: z {cols['z'][k - 1]:.3f} -> {cols['z'][k]:.3f} m"
    assert np.all(cols["failsafe"][:k] == 0) and np.all(cols["failsafe"][k:] == FAILSAFE_CODES["depth"]), \
        "code 0 before the trip, 4 after it (latched)"
    assert abs(cols["z_r"][k] - 10.0) < 1e-6, "the trip tick still flew the mission's 10 m circle"
    assert abs(cols["z_r"][k + 1] - cols["z"][k]) < 0.1, \
        f"the next tick flies SURFACE from where the vehicle is: z_r {cols['z_r'][k + 1]:.2f} m, z {cols['z'][k]:.2f} m"
    assert np.all(np.diff(cols["z_r"][k + 1:]) <= 1e-9), "SURFACE flies a reference that only climbs"
    assert cols["z"][-1] > cols["z"][k] + 3.0, "the downwelling is stronger than the vehicle: it went on sinking"
    print(f"\nFIGURES depth: first tick below FS_DEPTH_MAX 20 m at t = {cols['t'][k]:.2f} s, z = {cols['z'][k]:.3f} m "
          f"(previous tick {cols['z'][k - 1]:.3f} m); STATUSTEXT '{text}'; log code 4 from that tick; SURFACE from the next "
          f"({(cols['t'][k + 1] - cols['t'][k]) * 1e3:.0f} ms later, z_r {cols['z_r'][k + 1]:.2f} m); "
          f"{len(w.with_text('FAILSAFE'))} trip in {cols['t'][-1] - cols['t'][k]:.1f} s after it, "
          f"z {cols['z'][-1]:.1f} m at t = {cols['t'][-1]:.1f} s (still sinking, SURFACE held); "
          f"HEARTBEATs after the trip {len(beats)}, all SURFACE/CRITICAL")


def test_an_upward_current_above_the_minimum_depth_while_diving_trips_the_depth_limit(vehicles, tmp_path):
    mission = tmp_path / "circle_10m.toml"
    mission.write_text(CIRCLE_10M)
    v = vehicles(scenario="upwelling", mission=mission, arm=True)   # FS_DEPTH_MIN 0.5 m, FS_DEPTH_MRG 1 m
    v.start_sim()
    w = v.ground
    switched = "mode AUTO -> SURFACE (depth)"
    back = "depth failsafe: back within the limit; select a mode to clear it"
    assert w.run(30.0, lambda w: bool(w.with_text(back))), f"no depth failsafe; {w.texts}; autopilot:\n{v.tail()}"
    text = w.with_text("FAILSAFE depth")[0]
    assert "m deep while diving to 10.00 m, above FS_DEPTH_MIN 0.5 m; action surface" in text, text
    assert w.texts.index(text) < w.texts.index(w.with_text(switched)[0]) < w.texts.index(w.with_text(back)[0]), \
        f"the cause, the mode, then (SURFACE commands no dive) the end of the breach: {w.texts}"
    beats = _heartbeat_now(w, back)
    assert beats and all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), \
        f"latched until the operator selects a mode: {beats}"
    assert len(w.with_text("FAILSAFE")) == 1, w.with_text("FAILSAFE")

    cols = v.stop()
    k = _first(cols, FAILSAFE_CODES["depth"])
    assert cols["z"][k] < 0.5 <= cols["z"][k - 1] and abs(cols["z_r"][k] - 10.0) < 1e-6, \
        f"the trip at the first tick above 0.5 m, the mission at 10 m: z {cols['z'][k - 1]:.3f} -> {cols['z'][k]:.3f} m"
    assert np.all(cols["failsafe"][:k] == 0) and np.all(cols["failsafe"][k:] == FAILSAFE_CODES["depth"])
    assert np.all(cols["z_r"][k + 1:] <= 0.5 + 1.0), "SURFACE commands no dive: the breach ended on the next tick"
    print(f"\nFIGURES depth (shallow): first tick above FS_DEPTH_MIN 0.5 m at t = {cols['t'][k]:.2f} s, "
          f"z = {cols['z'][k]:.3f} m (previous {cols['z'][k - 1]:.3f} m), the mission at z_r = {cols['z_r'][k]:.2f} m; "
          f"STATUSTEXT '{text}'; log code 4 from that tick; SURFACE from the next (z_r {cols['z_r'][k + 1]:.2f} m), "
          f"so the breach ended and '{back}' followed; HEARTBEAT SURFACE/CRITICAL (latched)")


def test_a_current_step_after_convergence_is_a_loss_of_control_once(vehicles, tmp_path):
    mission = tmp_path / "circle_10m.toml"
    mission.write_text(CIRCLE_10M)
    v = vehicles(scenario="current_step", mission=mission, arm=True)
    v.start_sim()
    w = v.ground
    switched = "mode AUTO -> SURFACE (loss_of_control)"
    assert w.run(60.0, lambda w: bool(w.with_text(switched))), f"no failsafe; {w.texts}; autopilot:\n{v.tail()}"
    texts = w.with_text("FAILSAFE")
    assert texts[0].startswith("FAILSAFE loss_of_control: tracking error") and \
        "beyond FS_XI_GROW 5 m; action surface" in texts[0], texts
    beats = _heartbeat_now(w, switched)
    assert beats and all(b == (SURFACE, M.MAV_STATE_CRITICAL) for b in beats), beats
    t_seen = w.vehicle_time()
    assert w.run(60.0, lambda w: w.vehicle_time() > t_seen + 5.0), "the flight stopped after the trip"
    assert len(w.with_text("FAILSAFE")) == 1, f"swept on in SURFACE: no second trip: {w.with_text('FAILSAFE')}"

    cols = v.stop()
    k = _first(cols, FAILSAFE_CODES["loss_of_control"])
    err = np.sqrt((cols["x"] - cols["x_r"]) ** 2 + (cols["y"] - cols["y_r"]) ** 2 + (cols["z"] - cols["z_r"]) ** 2)
    assert 15.0 < cols["t"][k] < 20.0, f"tripped at t = {cols['t'][k]:.2f} s; the current steps at 15 s"
    calm = (cols["t"] > 10.0) & (cols["t"] < 15.0)
    assert np.max(err[calm]) < 0.5, f"on the track before the step: |xi~| up to {np.max(err[calm]):.2f} m"
    assert 5.0 < err[k] < 5.0 + np.min(err[calm]) + 0.2, f"tripped at |xi~| = {err[k]:.2f} m, 5 m above its least"
    assert np.all(cols["failsafe"][:k] == 0) and np.all(cols["failsafe"][k:] == FAILSAFE_CODES["loss_of_control"])
    print(f"\nFIGURES loss_of_control (xi~): on the track before the step (|xi~| <= {np.max(err[calm]):.3f} m over "
          f"10-15 s); the current steps at 15 s; tripped at t = {cols['t'][k]:.2f} s "
          f"({cols['t'][k] - 15.0:.2f} s after the step), |xi~| = {err[k]:.2f} m; STATUSTEXT '{texts[0]}'; "
          f"log code 6 from that tick; 1 trip in {cols['t'][-1] - cols['t'][k]:.1f} s of SURFACE after it")


def test_a_knockdown_past_the_roll_limit_is_a_loss_of_control_loiter_until_acknowledged(vehicles, tmp_path):
    mission = tmp_path / "circle_10m.toml"
    mission.write_text(CIRCLE_10M)
    v = vehicles(scenario="knockdown", mission=mission, arm=True)
    v.set_param("FS_LOC_ACT", 1.0)                  # loiter
    v.start_sim()
    w = v.ground
    switched = "mode AUTO -> LOITER (loss_of_control)"
    assert w.run(30.0, lambda w: bool(w.with_text(switched))), f"no failsafe; {w.texts}; autopilot:\n{v.tail()}"
    text = w.with_text("FAILSAFE")[0]
    assert text.startswith("FAILSAFE loss_of_control: roll ") and "deg, beyond FS_ROLL_MAX 45 deg; action loiter" \
        in text, text
    beats = _heartbeat_now(w, switched)
    assert beats and all(b == (LOITER, M.MAV_STATE_CRITICAL) for b in beats), beats
    assert w.run(30.0, lambda w: w.vehicle_time() > 2.0), "the flight stopped after the trip"   # righted at ~1 s
    beats = _heartbeat_now(w, switched)
    assert all(b == (LOITER, M.MAV_STATE_CRITICAL) for b in beats), f"righted, still latched: {beats}"
    ack = w.command(M.MAV_CMD_DO_SET_MODE, M.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER)
    assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"LOITER selected: {ack}"
    n = len(w.beats)
    w.command(M.MAV_CMD_REQUEST_MESSAGE, M.MAVLINK_MSG_ID_HEARTBEAT)
    assert w.run(3.0, lambda w: len(w.beats) > n and w.beats[-1] == (LOITER, M.MAV_STATE_ACTIVE)), \
        f"the operator's selection (the same mode) clears the latch: {w.beats[-3:]}"
    assert len(w.with_text("FAILSAFE")) == 1, w.with_text("FAILSAFE")

    cols = v.stop()
    roll = np.abs(_euler_deg(cols)[:, 0])
    k = _first(cols, FAILSAFE_CODES["loss_of_control"])
    assert roll[k] > 45.0 and roll[k - 1] <= 45.0, f"the trip at the first tick past 45 deg: {roll[k - 1]:.1f} -> {roll[k]:.1f}"
    assert np.all(cols["failsafe"][:k] == 0), "no failsafe before the knockdown's roll passed the limit"
    within = k + int(np.argmax(roll[k:] <= 45.0))
    cleared = k + int(np.argmax(cols["failsafe"][k:] == 0))
    assert cols["t"][within] < cols["t"][cleared] and np.all(cols["failsafe"][k:cleared] == 6) \
        and np.all(cols["failsafe"][cleared:] == 0), "code 6 from the trip until the operator selected a mode"
    print(f"\nFIGURES loss_of_control (roll): first tick past FS_ROLL_MAX 45 deg at t = {cols['t'][k]:.2f} s, roll "
          f"{roll[k]:.1f} deg (previous {roll[k - 1]:.1f}); STATUSTEXT '{text}'; largest "
          f"roll {roll.max():.1f} deg; back within 45 deg at t = {cols['t'][within]:.2f} s; log code 6 until LOITER was "
          f"selected at t = {cols['t'][cleared]:.2f} s, then 0; 1 trip")
