"""SITL tier: the planning worker process (autopilot/runtime/planner_pool.py) for real — warmed
at start, a 200-item plan equal to one made here, its progress on the event loop in order, a
PlanError carried back as such; `done` always on the event loop (a job replaced in the queue
is cancelled there, or delivered and dropped by the supervisor: test_background_planning)."""

from __future__ import annotations

import asyncio
import time
from concurrent.futures import Future

import numpy as np

from autopilot.config import load_autopilot_config
from autopilot.guidance import PlanError
from autopilot.mission.planning import PlanJob, run_job
from autopilot.runtime.planner_pool import ProcessPlanner
from auv_tools.restart_drill import survey_mission

CONFIG = load_autopilot_config()


def job(items: int, start_seq: int = 0) -> PlanJob:
    return PlanJob(survey_mission(items), CONFIG.mission, np.array([0.0, 0.0, 5.0]), 0.0, None, None, 0.0,
                   start_seq, None)


def test_the_worker_plans_reports_progress_and_carries_errors_back():
    async def scenario():
        planner = ProcessPlanner(CONFIG.mission)
        try:
            await asyncio.wrap_future(planner.warm)
            loop = asyncio.get_running_loop()
            results: dict[str, object] = {}
            progress: list[float] = []

            def done(name):
                def record(result):
                    assert asyncio.get_running_loop() is loop, "done must run on the event loop"
                    results[name] = result
                return record

            planner.submit(job(20), done("replaced"))           # replaced at once: cancelled unless started
            planner.submit(job(200), done("plan"), progress.append)
            await asyncio.wait_for(_until(lambda: "plan" in results), 120.0)
            planner.submit(job(5, start_seq=9), done("error"))
            await asyncio.wait_for(_until(lambda: "error" in results), 60.0)
            return results, progress
        finally:
            planner.close()

    results, progress = asyncio.run(scenario())
    plan = results["plan"]
    here = run_job(job(200))
    assert [i.seq for i in plan.items] == [i.seq for i in here.items] and len(plan.items) == 200
    assert all(np.array_equal(a.point, b.point) for a, b in zip(plan.items, here.items)), "worker's plan differs"
    assert progress and progress == sorted(progress) and 0.0 < progress[0] and progress[-1] < 1.0, progress
    assert isinstance(results["error"], PlanError) and "start item 9" in str(results["error"]), results["error"]


async def _until(condition) -> None:
    while not condition():
        await asyncio.sleep(0.01)


def test_wait_warm_returns_once_the_warm_up_plan_is_back_or_at_its_timeout():
    """The app waits for the warm-up plan before its loops start (a result unpickled on the
    executor's thread right after they start stalled them ~20 ms)."""
    planner = ProcessPlanner(CONFIG.mission)
    try:
        t0 = time.monotonic()
        planner.wait_warm(120.0)
        assert planner.warm.done() and planner.warm.exception() is None
        assert time.monotonic() - t0 < 60.0
    finally:
        planner.close()
    never = ProcessPlanner.__new__(ProcessPlanner)
    never.warm = Future()
    t0 = time.monotonic()
    never.wait_warm(0.05)
    assert 0.04 < time.monotonic() - t0 < 5.0 and not never.warm.done()
