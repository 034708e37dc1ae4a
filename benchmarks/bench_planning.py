"""What planning a big mission does to the 400 Hz control loop: inline on the event loop (as
before), in a thread, or in the warmed worker process (autopilot.runtime.planner_pool).

A RealTimeScheduler ticks a 400 Hz loop (work: one tick of the paper controller) for 1 s,
then a survey of N items is planned while it ticks, then 0.5 s more; reported: the planning
time and, over the ticks from the request to the plan's arrival + 0.1 s, the lateness p99 and
max (after the scheduler's skip, so at most a period), the longest gap between two
ticks, and the missed deadlines; `none`
is the same window without planning, the share the machine's load takes anyway.

    PYTHONPATH=. python benchmarks/bench_planning.py [--items 200 1000] [--how none inline thread process]
        [--nice 10]
"""

from __future__ import annotations

import argparse
import asyncio
import time
from concurrent.futures import ThreadPoolExecutor

import numpy as np

from autopilot.config import load_autopilot_config
from autopilot.control.controller import TrackingController
from autopilot.control.reference import CircleReference
from autopilot.frames import StateFrame
from autopilot.mission.items import GeodeticOrigin
from autopilot.mission.planning import PlanJob, run_job
from autopilot.runtime.planner_pool import WORKER_NICE, ProcessPlanner
from autopilot.runtime.scheduler import RealTimeScheduler
from autopilot.vehicle.core import ControlCore
from auv_tools.restart_drill import survey_mission

CONFIG = load_autopilot_config()


async def one(how: str, items: int, planner: ProcessPlanner | None) -> dict:
    g = CONFIG.geodetic
    job = PlanJob(survey_mission(items), CONFIG.mission, np.array([0.0, 0.0, 5.0]), 0.0,
                  GeodeticOrigin(g.lat_deg, g.lon_deg, g.alt_m), None, 0.0, 0, None)
    core = ControlCore(TrackingController(CONFIG.controller), CircleReference(), CONFIG.controller.limits)
    core.arm()
    frame = StateFrame(0, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    sched = RealTimeScheduler()
    ticks: list[tuple[float, float, int]] = []          # (start, lateness, missed so far)

    def tick(t):
        core.tick(frame, 1.0 / 400.0)
        ticks.append((t.now, t.now - t.deadline, sched.counters(0)[1]))

    sched.add("inner", 1.0 / 400.0, tick)
    runner = asyncio.create_task(sched.run())
    await asyncio.sleep(1.0)
    loop = asyncio.get_running_loop()
    done = asyncio.Event()
    t0 = time.monotonic()
    if how == "none":                                   # the same window with no planning: the machine's own share
        await asyncio.sleep(0.5)
        done.set()
    elif how == "inline":
        run_job(job)
        done.set()
    elif how == "thread":
        fut = ThreadPoolExecutor(1).submit(run_job, job)
        fut.add_done_callback(lambda f: loop.call_soon_threadsafe(done.set))
    else:
        planner.submit(job, lambda plan: done.set())
    await done.wait()
    t1 = time.monotonic()
    await asyncio.sleep(0.5)
    sched.stop()
    await runner
    window = [(late, missed) for start, late, missed in ticks if t0 <= start <= t1 + 0.1]
    starts = [t0] + [start for start, _, _ in ticks if t0 <= start <= t1 + 0.1]
    gap = max(np.diff(starts)) if len(starts) > 1 else t1 - t0
    before = [m for start, _, m in ticks if start < t0]
    late = np.array([w[0] for w in window]) if window else np.zeros(1)
    missed = (window[-1][1] if window else 0) - (before[-1] if before else 0)
    return {"how": how, "items": items, "plan_s": t1 - t0, "ticks": len(window),
            "late_p99_ms": float(np.percentile(late, 99) * 1e3), "late_max_ms": float(late.max() * 1e3),
            "gap_ms": float(gap * 1e3), "missed": missed, "missed_pct": 100.0 * missed / max(1, missed + len(window))}


async def main(items_list, hows, nice: int) -> None:
    planner = ProcessPlanner(CONFIG.mission, nice=nice) if "process" in hows else None
    if planner is not None:
        planner.warm.result()                           # started and warmed, as at boot
    for items in items_list:
        for how in hows:
            r = await one(how, items, planner)
            print(f"{r['items']:5d} items {r['how']:8s} plan {r['plan_s']:6.2f} s  ticks {r['ticks']:5d}  "
                  f"lateness p99 {r['late_p99_ms']:5.2f} ms  max {r['late_max_ms']:5.1f} ms  "
                  f"longest gap {r['gap_ms']:7.1f} ms  "
                  f"missed {r['missed']} ({r['missed_pct']:.0f} %)",
                  flush=True)
    if planner is not None:
        planner.close()


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--items", type=int, nargs="+", default=[200, 1000])
    ap.add_argument("--nice", type=int, default=WORKER_NICE, help="the worker's nice increment")
    ap.add_argument("--how", nargs="+", default=["none", "inline", "thread", "process"],
                    choices=["none", "inline", "thread", "process"])
    a = ap.parse_args()
    asyncio.run(main(a.items, a.how, a.nice))
