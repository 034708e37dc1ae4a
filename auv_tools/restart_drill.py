"""Crash-and-restart drills on a SITL pair (docs/RELIABILITY.md, section 3), shared by
tests/sitl/test_restart.py and benchmarks/bench_restart.py.

A `Rig` is one `auv-sim run` and one `auv-autopilot` (auv_tools/sitl_pair.py, layout
autopilot-listens, the calm scenario), the autopilot's GCS link sending to a ground station in
this process (auv_tools/gcs/client.py's GcsClient on `udpin:`, where QGroundControl listens),
and one state directory that outlives every autopilot process started on it. The ground
station stays up across the restarts, as a real one does.

- `kill_autopilot()`: SIGKILL, as a crash or the OOM killer ends it (no handler runs: the
  marker is not emptied; a power cut would also lose what the kernel had not written, which
  the state files' fsyncs are for but a kill cannot show). `restart_autopilot()` starts
  a new one on the same state directory and ports and times its start on the ground
  station's side: the first HEARTBEAT received, the boot report's STATUSTEXT.
  `mission_intact(expected)` downloads the stored mission and times it.
- kill points: `kill_in_param_burst` (in a burst of PARAM_SETs sent without waiting, each
  saved with fsync before its echo: most likely in the middle of a save) and `kill_in_upload`
  (after item k of a mission upload went out, or right after its MISSION_ACK).
- `kill_sim()` / `restart_sim()`: the vehicle's end dies and comes back (a new epoch); the
  times are read from the autopilot's own time-stamped event lines (the first FAILSAFE, the
  `link_lost` one, "vehicle clock restarted", "fresh state again") and its status lines (the first one flying again:
  active, failsafe none).

Every time is `time.monotonic()` in this process: a line's time is when its reader thread
got it, a message's when the ground station read it (it polls without pause while waiting).
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path

from autopilot.mission.items import Mission, f32, waypoint_item
from auv_tools.gcs.client import GcsClient, GcsTimeout, mavlink2
from auv_tools.sitl_pair import REPO, Child, ChildFailed, Flight, FlightSpec, autopilot_argv, free_port

CALM = REPO / "config" / "scenarios" / "calm.toml"
BOOT_PREFIXES = ("Rebooted after an unclean stop", "Booted:")
FRESH_AGAIN = "fresh state again: leaving the"


def loop_mission() -> Mission:
    """Four waypoints at 10 m depth, local NED, ahead of the calm scenario's start
    ((-20, 15, 10) m heading 75°): item 0 is ~20 m away (reached ~30 s into the flight), the
    whole loop is ~420 m (~9 min at the 0.8 m/s cruise), so a drill stays mid-mission."""
    points = [(-15.0, 35.0, 10.0), (-15.0, 135.0, 10.0), (85.0, 135.0, 10.0), (85.0, 35.0, 10.0)]
    return Mission.of(waypoint_item(i, p) for i, p in enumerate(points))


def survey_mission(n: int = 200, spacing: float = 25.0, per_row: int = 20, depth: float = 5.0) -> Mission:
    """`n` waypoints in a boustrophedon of rows of `per_row`, `spacing` m apart (beyond the
    envelope's 20 m least leg), local NED: a large valid mission for the mid-upload kill."""
    items = []
    for i in range(n):
        row, col = divmod(i, per_row)
        col = col if row % 2 == 0 else per_row - 1 - col
        items.append(waypoint_item(i, (spacing * row, spacing * col, depth)))
    return Mission.of(items)


@dataclass
class AutopilotRestart:
    """One restart of the autopilot after a kill -9, times in s from the new process's start
    (how long after the kill it is started is the supervisor's business: systemd's RestartSec)."""

    pid: int                  # the killed process
    spawn: float              # the new process started (time.monotonic)
    to_up: float              # → its "autopilot up" event
    to_heartbeat: float       # → the first HEARTBEAT the ground station received from it
    to_boot_text: float       # → the boot report's STATUSTEXT at the ground station
    boot_text: str
    boot_severity: int


@dataclass
class SimRestart:
    """One kill -9 and restart of the simulator, times in s (from the autopilot's event and
    status lines)."""

    to_failsafe: float        # kill → the autopilot's first FAILSAFE event
    first_failsafe: str       # its name (stale_state in real time, link_lost in lockstep)
    to_link_lost: float       # kill → the FAILSAFE link_lost event
    spawn_to_epoch: float     # new simulator started → "vehicle clock restarted" (its first state taken)
    spawn_to_back: float      # new simulator started → "fresh state again" (the controller runs again)
    spawn_to_tracking: float  # new simulator started → the first status line active, failsafe none
    mode_after: str           # the mode the autopilot flies after it (the lost link's SURFACE)


class Rig:
    """See the module docstring. `lockstep` True: both processes in lockstep (the simulator at
    `speed`, None = as fast as it goes); False: real time."""

    def __init__(self, state_dir: Path, *, lockstep: bool = True, speed: float | None = None,
                 status_interval: float = 0.1, ready_timeout: float = 60.0, autopilot_args=()):
        self.gcs_port = free_port("mavlink")
        spec = FlightSpec(lockstep=lockstep, speed=speed if speed is not None or lockstep else 1.0,
                          duration=None, mission=None, arm=False, scenario=CALM, state_dir=Path(state_dir),
                          status_interval=status_interval,
                          autopilot_args=["--gcs", f"udpout:127.0.0.1:{self.gcs_port}", *autopilot_args])
        self.flight = Flight(spec, ready_timeout=ready_timeout)
        self.autopilots: list[Child] = []     # every autopilot process started, the killed ones too
        self.gcs: GcsClient | None = None

    @property
    def state_dir(self) -> Path:
        return self.flight.state_dir

    @property
    def autopilot(self) -> Child:
        return self.flight.autopilot

    @property
    def sim(self) -> Child:
        return self.flight.sim

    # -- life cycle ---------------------------------------------------------------------------
    def start(self) -> "Rig":
        try:
            self.gcs = GcsClient(f"udpin:127.0.0.1:{self.gcs_port}", timeout=10.0)
            self.flight.start()
            self.autopilots.append(self.flight.autopilot)
            self.gcs.wait_heartbeat(30.0)
        except BaseException:
            self.close()
            raise
        return self

    def close(self) -> None:
        self.flight.close()
        if self.gcs is not None:
            self.gcs.close()
            self.gcs = None

    def __enter__(self) -> "Rig":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    def tails(self) -> str:
        return (f"auv-autopilot:\n{self.autopilot.tail(20)}\n"
                f"auv-sim:\n{self.sim.tail(5) if self.sim else '(none)'}")

    # -- flying ------------------------------------------------------------------------------
    def fly_mission(self, mission: Mission) -> None:
        """Upload `mission`, arm (once a state has arrived) and start it (AUTO)."""
        self.gcs.mission_upload(list(mission), timeout=10.0)
        self.gcs.wait_for("LOCAL_POSITION_NED", 30.0, "LOCAL_POSITION_NED (a vehicle state)")
        self.gcs.arm(timeout=10.0)
        self.gcs.mission_start(0, 0, timeout=10.0)
        self.gcs.wait_for("HEARTBEAT", 10.0, "HEARTBEAT in AUTO", lambda m: m.custom_mode == 1)

    def wait_reached(self, seq: int, timeout: float) -> None:
        """Until the ground station has seen MISSION_ITEM_REACHED `seq` (GcsTimeout after `timeout` s)."""
        deadline = time.monotonic() + timeout
        while seq not in self.gcs.telemetry.reached:
            if time.monotonic() > deadline:
                raise GcsTimeout(f"no MISSION_ITEM_REACHED {seq} within {timeout:g} s "
                                 f"(reached {self.gcs.telemetry.reached})")
            self.gcs.poll(0.1)

    def status(self, since: float = 0.0) -> list[dict]:
        """The current autopilot's status lines that arrived after `since`."""
        return [s for when, s in self.autopilot.status_lines() if when >= since]

    # -- the autopilot ---------------------------------------------------------------------------
    def kill_autopilot(self) -> float:
        """SIGKILL (and reap); the time the signal was sent."""
        return _kill(self.autopilot)

    def restart_autopilot(self, pid: int, timeout: float = 30.0) -> AutopilotRestart:
        """A new autopilot on the same state directory and ports (`pid`: the killed one), timed
        from its start until its boot report reaches the ground station."""
        g = self.gcs
        g.listen(0.2)                       # whatever the dead one sent before dying
        t0 = time.monotonic()
        child = Child("auv-autopilot", autopilot_argv(self.flight.spec, self.flight.autopilot_url, self.state_dir))
        self.flight.autopilot = child
        self.autopilots.append(child)
        try:
            g.wait_for("HEARTBEAT", timeout, "HEARTBEAT from the restarted autopilot")
        except Exception:
            raise child.failure("sent no HEARTBEAT after its restart") from None
        t_hb = g.telemetry.received_at["HEARTBEAT"]
        deadline = time.monotonic() + timeout
        found = None
        while found is None and time.monotonic() < deadline:
            g.poll(0.05)
            found = next(((t, sev, text) for t, sev, text in g.telemetry.statustext
                          if t >= t0 and text.startswith(BOOT_PREFIXES)), None)
        if found is None:
            raise child.failure(f"no boot STATUSTEXT ({' / '.join(BOOT_PREFIXES)}) within {timeout:g} s")
        up = child.wait_line(lambda s, line: "autopilot up:" in line, timeout)
        if up is None:
            raise child.failure("did not report 'autopilot up:'")
        return AutopilotRestart(pid, t0, up[0] - t0, t_hb - t0, found[0] - t0, found[2], found[1])

    def mission_intact(self, expected: Mission) -> tuple[bool, Mission, float]:
        """(the stored mission is `expected`, what was downloaded, when the download ended)."""
        got = self.gcs.mission_download(timeout=10.0)
        return got == expected, got, time.monotonic()

    # -- the simulator --------------------------------------------------------------------------
    def kill_sim(self) -> float:
        """SIGKILL (and reap); the time the signal was sent."""
        return _kill(self.sim)

    def _line_after(self, mark, needle: str, timeout: float):
        hit = self.autopilot.wait_line(lambda s, line: s == "stderr" and needle in line, timeout, since=mark)
        if hit is None:
            raise self.autopilot.failure(f"no event containing {needle!r} within {timeout:g} s")
        return hit

    def sim_failsafe(self, mark, killed_at: float, timeout: float = 10.0) -> tuple[float, str, float]:
        """After a kill: (s to the first FAILSAFE, its name, s to FAILSAFE link_lost)."""
        when, line = self._line_after(mark, "FAILSAFE ", timeout)
        name = line.split("FAILSAFE ", 1)[1].split(":", 1)[0]
        lost = self._line_after(mark, "FAILSAFE link_lost", timeout)[0]
        return when - killed_at, name, lost - killed_at

    def restart_sim(self, timeout: float = 30.0) -> tuple[float, float, float, str]:
        """A new simulator on the same port; (s from its start to the autopilot's new epoch, to
        "fresh state again", to the first status line flying again, the mode then)."""
        mark = self.autopilot.mark()
        sim = self.flight.start_sim()
        epoch = self._line_after(mark, "vehicle clock restarted", timeout)[0]
        back = self._line_after(mark, FRESH_AGAIN, timeout)[0]
        hit = self.autopilot.wait_line(lambda s, line: s == "stdout" and line.startswith("{")
                                       and _flying(json.loads(line)), timeout, since=mark)
        if hit is None:
            raise self.autopilot.failure("no status line flying again (active, failsafe none)")
        return epoch - sim.started, back - sim.started, hit[0] - sim.started, json.loads(hit[1])["mode"]

    def sim_drill(self, timeout: float = 30.0) -> SimRestart:
        """Kill the simulator, wait for the failsafes, start a new one, wait until the autopilot
        flies again."""
        mark = self.autopilot.mark()
        killed_at = self.kill_sim()
        to_fs, name, to_lost = self.sim_failsafe(mark, killed_at)
        return SimRestart(to_fs, name, to_lost, *self.restart_sim(timeout))


# -- kill points ------------------------------------------------------------------------------------
@dataclass
class ParamKill:
    """A kill -9 inside a burst of PARAM_SETs of one parameter (values sent without waiting)."""

    name: str
    before: float             # its value (echoed) before the burst
    sent: list[float]         # the burst's values, in order, up to the kill
    echoed: list[float]       # the echoes that reached the ground station before the kill
    pid: int
    killed_at: float

    @property
    def last_echoed(self) -> float:
        return self.echoed[-1] if self.echoed else self.before

    def verdict(self, value: float) -> str:
        """'last echoed' (the last value the ground station saw accepted, or the value before the
        burst when none was echoed), 'later' (a value sent after it: saved, killed before its
        echo went out) or 'WRONG' (older than an echo, or never sent)."""
        if value == self.last_echoed:
            return "last echoed"
        order = [self.before, *self.sent]
        if value in order and order.index(value) > order.index(self.last_echoed):
            return "later"
        return "WRONG"


def kill_in_param_burst(rig: Rig, name: str, before: float, values, spacing: float = 0.0005) -> ParamKill:
    """Send PARAM_SET `name` = each of `values` (`spacing` s apart, busy-waited), SIGKILL the
    autopilot right after the last, and collect the echoes already on their way. The values
    must differ from `before` and from each other, so an echo tells which one was saved."""
    g = rig.gcs
    pid = rig.autopilot.proc.pid
    sent = []
    for value in values:
        g.mav.param_set_send(g.target_system, g.target_component, name.encode(), value,
                             mavlink2.MAV_PARAM_TYPE_REAL32)
        sent.append(f32(value))
        end = time.perf_counter() + spacing
        while time.perf_counter() < end:
            pass
    killed_at = rig.kill_autopilot()
    echoed = []
    last = time.monotonic()
    while time.monotonic() - last < 0.3:      # the sender is dead: what is queued, then silence
        m = g.poll(0.05)
        if m is not None:
            last = time.monotonic()
            if m.get_type() == "PARAM_VALUE" and m.param_id == name:
                echoed.append(m.param_value)
    return ParamKill(name, f32(before), sent, echoed, pid, killed_at)


class _Killed(Exception):
    pass


@dataclass
class UploadKill:
    """A kill -9 during a mission upload: after `items_sent` items went out, or after the
    MISSION_ACK (`acked`)."""

    items_sent: int
    acked: bool
    pid: int
    killed_at: float


def kill_in_upload(rig: Rig, mission: Mission, kill_after: int | None) -> UploadKill:
    """Upload `mission` and SIGKILL the autopilot right after item `kill_after` - 1 went out
    (1 ≤ kill_after ≤ len(mission); len(mission): the last item sent, its ACK not yet back), or
    with None right after the MISSION_ACK."""
    pid = rig.autopilot.proc.pid
    if kill_after is None:
        rig.gcs.mission_upload(list(mission), timeout=10.0)
        return UploadKill(len(mission), True, pid, rig.kill_autopilot())
    killed: list[float] = []

    def progress(done, total):
        if done == kill_after:
            killed.append(rig.kill_autopilot())
            raise _Killed

    try:
        rig.gcs.mission_upload(list(mission), progress=progress, timeout=10.0)
    except _Killed:
        return UploadKill(kill_after, False, pid, killed[0])
    raise RuntimeError(f"the upload ended before item {kill_after} of {len(mission)} went out")


def _kill(child: Child) -> float:
    at = time.monotonic()
    child.proc.kill()
    child.proc.wait()
    return at


def _flying(status: dict) -> bool:
    return status.get("active") is True and status.get("failsafe") == "none"


__all__ = ["AutopilotRestart", "ChildFailed", "ParamKill", "Rig", "SimRestart", "UploadKill", "kill_in_param_burst",
           "kill_in_upload", "loop_mission", "survey_mission"]
