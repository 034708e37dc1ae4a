"""A simulated vehicle for the ground-tool tests: `auv-sim run --lockstep` (listening; as fast as
it goes, or paced by `speed`) and `auv-autopilot` (connecting to it, in lockstep) on free loopback ports, with one GCS link
toward a free UDP port where the ground tool under test listens. The autopilot's state
directory (parameter file, mission store) and tlog are in a temporary directory, never in
config/ nor the operator's state directory."""

from __future__ import annotations

import math
import subprocess
import sys
from pathlib import Path

from autopilot.mission.items import LOCAL_SCALE, mavlink2
from auv_tools.sitl_pair import Flight, FlightSpec, free_port
from simulator.scenario import SCENARIO_DIR

REPO = Path(__file__).resolve().parents[2]
AUV = [str(Path(sys.executable).with_name("auv"))] if Path(sys.executable).with_name("auv").exists() \
    else [sys.executable, "-m", "auv_tools.cli"]


class GroundVehicle:
    """Both processes; `gcs_port` is where the autopilot's GCS link sends."""

    def __init__(self, tmp: Path, extra_autopilot_args: list[str] | None = None, speed: float | None = None):
        self.tmp = tmp
        self.gcs_port = free_port("mavlink")
        self.tlog = tmp / "gcs.tlog"
        spec = FlightSpec(layout="sim-listens", lockstep=True, speed=speed, duration=None, mission=None,
                          arm=False, scenario=SCENARIO_DIR / "calm.toml",
                          state_dir=tmp,
                          autopilot_args=["--gcs", f"udpout:127.0.0.1:{self.gcs_port}",
                                          "--tlog", str(self.tlog), *(extra_autopilot_args or [])])
        self.flight = Flight(spec, ready_timeout=60.0)

    @property
    def gcs_url(self) -> str:
        """Where a ground tool listens to talk to this vehicle."""
        return f"udpin:127.0.0.1:{self.gcs_port}"

    def start(self) -> "GroundVehicle":
        self.flight.start()
        return self

    def alive(self) -> bool:
        return self.flight.autopilot.alive() and self.flight.sim.alive()

    def tails(self) -> str:
        return (f"auv-autopilot stderr:\n{self.flight.autopilot.tail(20)}\n"
                f"auv-sim stderr:\n{self.flight.sim.tail(5)}")

    def close(self) -> None:
        self.flight.close()


def auv(*args: str, timeout: float = 120.0) -> subprocess.CompletedProcess:
    """Run the `auv` command as an operator would; its exit code, stdout and stderr."""
    return subprocess.run([*AUV, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)


def check_waypoints_reached(stdout: str, sent, tolerance_m: float, context: str) -> list[int]:
    """What `auv start --wait` printed: every NAV_WAYPOINT of the mission `sent` reported
    reached, in order, each within `tolerance_m` of the item (its N/E position at the report).
    Returns the waypoints' sequence numbers; `context` goes into the failure messages."""
    reached = [line.split() for line in stdout.splitlines() if line.startswith("reached item ")]
    seqs = [int(words[2]) for words in reached]
    waypoints = [i.seq for i in sent if i.command == mavlink2.MAV_CMD_NAV_WAYPOINT]
    assert [s for s in seqs if s in waypoints] == waypoints, \
        f"wanted MISSION_ITEM_REACHED for {waypoints} in order, got {seqs}\n{context}"
    for words in reached:
        seq = int(words[2])
        if seq not in waypoints:
            continue
        north, east = float(words[words.index("N") + 1]), float(words[words.index("E") + 1])
        miss = math.hypot(north - sent[seq].x / LOCAL_SCALE, east - sent[seq].y / LOCAL_SCALE)
        assert miss < tolerance_m, f"item {seq} reported reached {miss:.1f} m away from it: {' '.join(words)}"
    return waypoints
