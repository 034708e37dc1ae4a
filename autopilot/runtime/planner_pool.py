"""Mission plans built in a worker process, off the event loop (real time only).

build_mission_plan is pure Python: in a thread it would hold the GIL and delay the control
loop's ticks by the interpreter's switch interval again and again (docs/RELIABILITY.md,
"Planning on the event loop", has the figures). One worker process, started at boot and
warmed with a small plan (its imports done before the first MISSION_START), plans instead;
only the job and the plan cross, pickled. The worker drops the real-time policy and the CPU
pin it inherits and runs niced, so it never competes with the loop it serves. A result
reaches the supervisor through `loop.call_soon_threadsafe`, on the event loop; the worker's
progress (the fraction of the items planned, in PROGRESS_STEP steps) through a pipe the loop
reads when it is readable. A worker that dies is replaced; its job is answered with a PlanError.
"""

from __future__ import annotations

import asyncio
import itertools
import multiprocessing
import os
from concurrent.futures import Future, ProcessPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from multiprocessing.connection import Connection

import numpy as np

from autopilot.guidance import PlanError
from autopilot.guidance.envelope import Envelope
from autopilot.mission.items import Mission, waypoint_item
from autopilot.mission.planning import PlanDone, PlanJob, PlanProgress, run_job

WORKER_NICE = 10       # the worker yields to the autopilot and the simulator on a busy machine
PROGRESS_STEP = 0.05   # the worker reports its progress in steps of this fraction of the items
_progress_pipe: Connection | None = None   # in the worker: where progress goes


def _worker_init(control_cpu: int, nice: int, pipe: Connection) -> None:
    """Off SCHED_FIFO/RR, off the control loop's CPU (when there is another), niced."""
    global _progress_pipe
    _progress_pipe = pipe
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
    os.nice(nice)


def _plan_in_worker(job: PlanJob, ticket: int):
    """run_job, telling the parent (ticket, fraction) at each PROGRESS_STEP of the items."""
    last = [0.0]

    def progress(fraction: float) -> None:
        if fraction - last[0] >= PROGRESS_STEP and _progress_pipe is not None:
            last[0] = fraction
            _progress_pipe.send((ticket, fraction))

    return run_job(job, progress)


def warm_up_job(envelope: Envelope) -> PlanJob:
    """A two-waypoint plan: the worker imports and runs every piece a real plan needs."""
    items = Mission.of([waypoint_item(0, (40.0, 0.0, 5.0)), waypoint_item(1, (40.0, 40.0, 5.0))])
    return PlanJob(items, envelope, np.array([0.0, 0.0, 5.0]), 0.0, None, None, 0.0, 0, None)


class ProcessPlanner:
    background = True

    def __init__(self, envelope: Envelope, control_cpu: int = -1, nice: int = WORKER_NICE):
        self._control_cpu, self._nice = control_cpu, nice
        self._context = multiprocessing.get_context("spawn")
        self._progress_in, self._progress_out = self._context.Pipe(duplex=False)
        self._pool = self._start()
        self._latest: Future | None = None
        self._tickets = itertools.count(1)
        self._progress: dict[int, PlanProgress] = {}    # ticket → whom to tell, while it runs
        self._reading = None                            # the loop the pipe is watched on
        self.warm = self._pool.submit(run_job, warm_up_job(envelope))

    def wait_warm(self, timeout: float) -> None:
        """Block until the warm-up plan is back, `timeout` s at most. Its result is unpickled on
        the executor's own thread, which takes the GIL from the loops meanwhile: arriving just
        after they start, it made a ~20 ms stall (docs/BENCHMARKS.md, "Real time", run 5)."""
        wait([self.warm], timeout)      # late or failed: the first real plan finds out

    def _start(self) -> ProcessPoolExecutor:
        return ProcessPoolExecutor(max_workers=1, mp_context=self._context, initializer=_worker_init,
                                   initargs=(self._control_cpu, self._nice, self._progress_out))

    def submit(self, job: PlanJob, done: PlanDone, progress: PlanProgress | None = None) -> None:
        """Plan `job` in the worker; `done` and `progress` run on the calling event loop. A job
        still queued behind it is cancelled (the supervisor drops its result anyway)."""
        loop = asyncio.get_running_loop()
        if self._reading is None:
            loop.add_reader(self._progress_in.fileno(), self._read_progress)
            self._reading = loop
        if self._latest is not None:
            self._latest.cancel()
        ticket = next(self._tickets)
        if progress is not None:
            self._progress[ticket] = progress
        try:
            future = self._pool.submit(_plan_in_worker, job, ticket)
        except BrokenProcessPool:
            self._pool = self._start()
            future = self._pool.submit(_plan_in_worker, job, ticket)
        self._latest = future
        future.add_done_callback(lambda f: loop.call_soon_threadsafe(self._finished, f, ticket, done))

    def _read_progress(self) -> None:
        while self._progress_in.poll():
            try:
                ticket, fraction = self._progress_in.recv()
            except (EOFError, OSError):
                return
            tell = self._progress.get(ticket)
            if tell is not None:
                tell(fraction)

    def _finished(self, future: Future, ticket: int, done: PlanDone) -> None:
        self._read_progress()                       # what the worker said before it finished
        self._progress.pop(ticket, None)
        self._deliver(future, done)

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
        if self._reading is not None:
            self._reading.remove_reader(self._progress_in.fileno())
            self._reading = None
        self._pool.shutdown(wait=False, cancel_futures=True)
        self._progress_in.close()
