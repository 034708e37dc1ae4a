"""Mission plans built in a worker process, off the event loop (real time only).

build_mission_plan is pure Python: in a thread it would hold the GIL and delay the control
loop's ticks by the interpreter's switch interval again and again (docs/RELIABILITY.md,
"Planning on the event loop", has the figures). One worker process, started at boot and
warmed with a small plan (its imports done before the first MISSION_START), plans instead;
only the job and the plan cross, pickled. The worker drops the real-time policy and the CPU
pin it inherits and runs niced, so it never competes with the loop it serves. A result
reaches the supervisor through `loop.call_soon_threadsafe`, on the event loop. A worker that
dies is replaced; its job is answered with a PlanError.
"""

from __future__ import annotations

import asyncio
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures.process import BrokenProcessPool

import numpy as np

from autopilot.guidance import PlanError
from autopilot.guidance.envelope import Envelope
from autopilot.mission.items import Mission, waypoint_item
from autopilot.mission.planning import PlanDone, PlanJob, run_job

WORKER_NICE = 10       # the worker yields to the autopilot and the simulator on a busy machine


def _worker_init(control_cpu: int) -> None:
    """Off SCHED_FIFO/RR, off the control loop's CPU (when there is another), niced."""
    try:
        os.sched_setscheduler(0, os.SCHED_OTHER, os.sched_param(0))
    except (OSError, AttributeError):
        pass
    try:
        cpus = set(range(os.cpu_count() or 1))
        if control_cpu >= 0 and len(cpus) > 1:
            os.sched_setaffinity(0, cpus - {control_cpu})
        else:
            os.sched_setaffinity(0, cpus)
    except (OSError, AttributeError):
        pass
    os.nice(WORKER_NICE)


def warm_up_job(envelope: Envelope) -> PlanJob:
    """A two-waypoint plan: the worker imports and runs every piece a real plan needs."""
    items = Mission.of([waypoint_item(0, (40.0, 0.0, 5.0)), waypoint_item(1, (40.0, 40.0, 5.0))])
    return PlanJob(items, envelope, np.array([0.0, 0.0, 5.0]), 0.0, None, None, 0.0, 0, None)


class ProcessPlanner:
    background = True

    def __init__(self, envelope: Envelope, control_cpu: int = -1):
        self._control_cpu = control_cpu
        self._pool = self._start()
        self._latest: Future | None = None
        self.warm = self._pool.submit(run_job, warm_up_job(envelope))

    def _start(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=1, mp_context=multiprocessing.get_context("spawn"),
                                   initializer=_worker_init, initargs=(self._control_cpu,))

    def submit(self, job: PlanJob, done: PlanDone) -> None:
        """Plan `job` in the worker; `done` runs on the calling event loop. A job still queued
        behind it is cancelled (the supervisor drops its result anyway)."""
        loop = asyncio.get_running_loop()
        if self._latest is not None:
            self._latest.cancel()
        try:
            future = self._pool.submit(run_job, job)
        except BrokenProcessPool:
            self._pool = self._start()
            future = self._pool.submit(run_job, job)
        self._latest = future
        future.add_done_callback(lambda f: loop.call_soon_threadsafe(self._deliver, f, done))

    def _deliver(self, future: Future, done: PlanDone) -> None:
        if future.cancelled():
            return
        exc = future.exception()
        if exc is None:
            done(future.result())
        elif isinstance(exc, PlanError):
            done(exc)
        else:
            if isinstance(exc, BrokenProcessPool):
                self._pool = self._start()
            done(PlanError(f"the planning worker failed: {exc!r}"))

    def close(self) -> None:
        self._pool.shutdown(wait=False, cancel_futures=True)
