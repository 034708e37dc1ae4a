"""The autopilot's status line: one JSON object on stdout per `--status-interval` of wall time.

Operators' scripts and `auv demo` read it (docs/autopilot.md, "Status lines"): vehicle time,
tracking error, command, loop rate, armed/mode/failsafe, frame counters, link and loop
statistics.
"""

from __future__ import annotations

import json

import numpy as np

from autopilot.runtime.vehicle_link import VehicleLink
from autopilot.vehicle.supervisor import Supervisor


def status_line(supervisor: Supervisor, link: VehicleLink, loop_stats, ticks: int, elapsed: float,
                gcs: dict | None = None) -> str:
    """The status of the last `elapsed` s of wall time, in which `ticks` states were answered;
    `gcs`: the GCS links' counters by connection string."""
    core = supervisor.core
    r = core.last_result
    f = link.frame
    status = {
        "t": round(f.time_usec * 1e-6, 3) if f else None,
        "err": (round(float(np.linalg.norm(f.xi - r.reference.xi)), 4)
                if f is not None and r is not None and r.reference is not None else None),
        "thrust": round(r.command.thrust, 1) if r else None,
        "torque": [round(float(v), 1) for v in r.command.torque] if r else None,
        "rate_hz": round(ticks / elapsed, 1),
        "armed": core.armed, "mode": supervisor.mode.name, "active": core.active,
        "failsafe": supervisor.failsafe_name,
        "frames": link.state_input.counters.as_dict(),
        "link": link.stats,
        "loops": {s.name: {"overruns": s.overruns, "missed": s.missed,
                           "late_p99_us": round(s.lateness_p99 * 1e6, 1)} for s in loop_stats},
    }
    if gcs:
        status["gcs"] = gcs
    return json.dumps(status)


class StatusPrinter:
    """Counts answered states between lines and prints them at the wall-clock interval."""

    def __init__(self, supervisor: Supervisor, link: VehicleLink, scheduler, interval: float, gcs=None):
        self.supervisor, self.link, self.scheduler = supervisor, link, scheduler
        self.gcs = gcs or dict
        self.interval = interval
        self._last_answers = 0
        self._last_time: float | None = None

    def due(self, now: float) -> bool:
        if self._last_time is None:
            self._last_time = now
        return self.interval > 0 and now - self._last_time >= self.interval

    def print(self, now: float) -> None:
        elapsed = max(1e-9, now - self._last_time) if self._last_time is not None else self.interval
        ticks = self.link.answers - self._last_answers
        print(status_line(self.supervisor, self.link, self.scheduler.stats(), ticks, elapsed, self.gcs()), flush=True)
        self._last_answers = self.link.answers
        self._last_time = now
