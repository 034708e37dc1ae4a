"""Who builds a mission plan, and when the supervisor hears of it.

`build_mission_plan` is pure Python and takes about 2 ms per item (0.4 s for a 200-item
survey): run on the event loop it stalls the 400 Hz control loop for that long. So the
supervisor hands a `PlanJob` (everything the plan depends on, frozen at the request) to a
`Planner` and is told the result later through `done`, on the event loop. `InlinePlanner`
plans at once, inside `submit` (lockstep: the flight stays bit-for-bit deterministic); the
runtime's process pool (autopilot.runtime.planner_pool) plans in a worker process, so the GIL
stays with the loop. A job is picklable and `run_job` is a module-level function for that.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Callable, Protocol

import numpy as np

from autopilot.guidance.envelope import Envelope
from autopilot.guidance.planner import PlanError
from autopilot.mission.items import GeodeticOrigin, Mission
from autopilot.mission.plan import MissionPlan, build_mission_plan

PlanDone = Callable[["MissionPlan | PlanError"], None]
PlanProgress = Callable[[float], None]     # the fraction of the items planned so far


@dataclass(frozen=True, eq=False)
class PlanJob:
    """The arguments of build_mission_plan, taken when the request came."""

    mission: Mission
    envelope: Envelope
    position: np.ndarray
    heading: float
    origin: GeodeticOrigin | None
    home: np.ndarray | None
    t0: float
    start_seq: int
    speed: float | None


def run_job(job: PlanJob, progress: PlanProgress | None = None) -> MissionPlan:
    """The plan of `job` (PlanError when the mission cannot be flown from there)."""
    return build_mission_plan(job.mission, job.envelope, job.position, job.heading, origin=job.origin,
                              home=job.home, t0=job.t0, start_seq=job.start_seq, speed=job.speed,
                              progress=progress)


class Planner(Protocol):
    """Builds plans; `done(plan or PlanError)` is called once per job, on the caller's thread,
    `progress(fraction)` now and then before it (background planners)."""

    background: bool      # True: `done` comes later (never inside submit)

    def submit(self, job: PlanJob, done: PlanDone, progress: PlanProgress | None = None) -> None: ...

    def close(self) -> None: ...


class InlinePlanner:
    """Plans inside `submit`: `done` has been called when it returns."""

    background = False

    def __init__(self, plan: Callable[[PlanJob], MissionPlan] = run_job):
        self._plan = plan

    def submit(self, job: PlanJob, done: PlanDone, progress: PlanProgress | None = None) -> None:
        try:
            plan = self._plan(job)
        except PlanError as exc:
            done(exc)
            return
        done(plan)

    def close(self) -> None:
        pass
