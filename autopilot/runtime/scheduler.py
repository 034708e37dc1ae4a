"""Fixed-rate loops on absolute deadlines, in real time or in lockstep, behind one interface.

Each loop has deadlines d_k = start + k * period, computed from k (never accumulated, so
they do not drift). A tick whose start finds later deadlines already passed skips ahead to
the latest one (counted as `missed`) instead of bursting through the backlog; a tick whose
work ends after the next deadline counts as an `overrun`. The lateness of each tick start
(start - d_k) is kept in a ring buffer for jitter statistics.

Two schedulers, same use:

    sched = RealTimeScheduler() or LockstepScheduler(lockstep_clock)
    sched.add("outer", 1 / 100, outer_tick)   # added first: runs first when both are due
    sched.add("inner", 1 / 400, inner_tick)
    on each fresh state frame:  sched.notify_state(frame.time_usec * 1e-6)
    await sched.run()                          # until sched.stop()

`RealTimeScheduler` runs all loops from one asyncio task on wall-clock deadlines: it sleeps
on its timer until `spin` s (the margin) before the earliest deadline, then spins on the
clock until it (autopilot.runtime.clock.wait_until), yielding to the event loop so other
tasks and readers keep running, or busy. With asyncio's timer (about 1 ms late by design) the
margin must be above 1 ms; with a timerfd it only covers the wake-up latency ([realtime] in
the configuration, docs/BENCHMARKS.md "Real time: loop timing"). With `gc_freeze` it collects
once and freezes the start-up heap out of the garbage collector's reach before its first
deadline, so a later full collection walks only what the loops allocate. `notify_state` does
nothing there.

`LockstepScheduler` has no timers: its ticks are the arrivals of state frames.
`notify_state(t)` advances the lockstep clock to the frame's time and runs every loop whose
deadline t has reached, in the same order, synchronously; a loop with period None ticks once
per frame. The vehicle waits for the answer, so nothing overruns there; `missed` counts
deadlines that the vehicle's frames stepped over.

Callbacks are plain functions `callback(tick: Tick) -> None` (a control tick computes, it
does not wait); a callback that raises stops `run()` with that exception.
"""

from __future__ import annotations

import asyncio
import gc
import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.runtime.clock import AsyncioTimer, Clock, LockstepClock, Timer, WallClock, wait_until

SPIN_S = 1.5e-3           # s before a deadline at which asyncio's timer gives way to spinning
HISTORY = 8192            # ticks of lateness / work time kept for the statistics
P99_EVERY = HISTORY // 32  # ticks between two computations of telemetry's lateness p99
_EPS = 1e-9               # s: lockstep deadlines within this of a frame time count as reached


@njit(cache=True)
def lockstep_deadline(t, start, k, period, prev):
    """(due, k, d_k, dt) of a periodic lockstep loop at frame time t: due when its next deadline
    start + k·period is reached (within _EPS), k then skipped to the latest deadline passed,
    dt = d_k − prev (the period for the first tick: prev NaN). The per-tick arithmetic of
    LockstepScheduler, shared with the compiled campaign loop (auv_tools/offline/compiled_loop.py)."""
    if start + k * period > t + _EPS:
        return False, k, 0.0, 0.0
    latest = math.floor((t - start + _EPS) / period)
    if latest > k:
        k = latest
    deadline = start + k * period
    return True, k, deadline, (period if math.isnan(prev) else deadline - prev)


class Tick(NamedTuple):
    """What a callback is told: the deadline it serves and the time step since the last (a
    NamedTuple: one is made per tick, and a frozen dataclass costs several times as much)."""

    index: int        # k of the deadline d_k
    deadline: float   # s, d_k on the scheduler's clock
    now: float        # s, when the tick started (= frame time in lockstep)
    dt: float         # s, d_k minus the previous tick's deadline (period, more after a skip)


FusedCallback = Callable[[float, float, float, float], None]
"""LockstepScheduler.fuse's callback: (t, first loop's dt, second loop's deadline, its dt)."""


@dataclass(frozen=True)
class LoopStats:
    """Counters for telemetry and logs; times in s."""

    name: str
    period: float | None
    ticks: int
    overruns: int
    missed: int
    lateness_p50: float
    lateness_p99: float
    lateness_max: float
    work_p99: float
    work_max: float


class _Loop:
    """Deadline arithmetic and counters of one periodic loop (shared by both schedulers)."""

    def __init__(self, name: str, period: float | None, callback: Callable[[Tick], None]):
        if period is not None and not (math.isfinite(period) and period > 0):
            raise ValueError(f"loop {name!r}: period must be a positive number of seconds, got {period!r}")
        self.name, self.period, self.callback = name, period, callback
        self.start: float | None = None
        self.k = 0
        self.prev_deadline: float | None = None
        self.ticks = self.overruns = self.missed = 0
        self._lateness = np.zeros(HISTORY)
        self._work = np.zeros(HISTORY)
        self._p99 = (-P99_EVERY, 0.0)             # (ticks when computed, lateness p99)

    def deadline(self, k: int) -> float:
        return self.start + k * self.period

    def next_deadline(self) -> float:
        return self.deadline(self.k)

    def tick(self, t_start: float, clock: Clock, eps: float = 0.0, due_at: float | None = None) -> None:
        """Run the tick due at `t_start`, skipping to the latest deadline already passed at
        `due_at` (default `t_start`): the time the scheduler woke and decided which loops were
        due, so a later loop never serves an instant an earlier one has not served yet."""
        if self.period is None:
            deadline = t_start
        else:
            latest = math.floor(((t_start if due_at is None else due_at) - self.start + eps) / self.period)
            if latest > self.k:
                self.missed += latest - self.k
                self.k = latest
            deadline = self.deadline(self.k)
        dt = self.period if self.prev_deadline is None else deadline - self.prev_deadline
        self.callback(Tick(self.k, deadline, t_start, dt))
        t_end = clock.now()
        i = self.ticks % HISTORY
        self._lateness[i] = t_start - deadline
        self._work[i] = t_end - t_start
        self.ticks += 1
        self.prev_deadline = deadline
        self.k += 1
        if self.period is not None and t_end > self.deadline(self.k) + eps:
            self.overruns += 1

    def lockstep_due(self, t: float) -> tuple[bool, int, float, float]:
        """lockstep_deadline of this loop at frame time t (a loop without a period is due at
        every frame); nothing is changed."""
        if self.period is None:
            return True, self.k, t, (self.period if self.prev_deadline is None else t - self.prev_deadline)
        return lockstep_deadline(t, self.start, self.k, self.period,
                                 math.nan if self.prev_deadline is None else self.prev_deadline)

    def lockstep_ran(self, t: float, k: int, deadline: float) -> None:
        """The counters of the lockstep tick at t of deadline d_k (as `tick` keeps them; the
        vehicle's clock stands still during the work, so it took no time)."""
        if k > self.k:
            self.missed += k - self.k
        i = self.ticks % HISTORY
        self._lateness[i] = t - deadline
        self._work[i] = 0.0
        self.ticks += 1
        self.prev_deadline = deadline
        self.k = k + 1
        if self.period is not None and t > self.start + self.k * self.period + _EPS:
            self.overruns += 1

    def lateness_p99(self) -> float:
        """The p99 of the recent lateness (s), as stats() has it, computed again only after
        P99_EVERY more ticks: every telemetry cycle asks for it (~12 a second), a percentile of
        HISTORY samples costs ~0.2 ms of the event loop that the loops' deadlines share, and
        1/32 of the samples moves it little."""
        at, p99 = self._p99
        if self.ticks - at >= P99_EVERY or self.ticks < at:
            n = min(self.ticks, HISTORY)
            p99 = float(np.percentile(self._lateness[:n], 99)) if n else 0.0
            self._p99 = (self.ticks, p99)
        return p99

    def stats(self) -> LoopStats:
        n = min(self.ticks, HISTORY)
        if n == 0:
            return LoopStats(self.name, self.period, 0, 0, 0, 0.0, 0.0, 0.0, 0.0, 0.0)
        late, work = self._lateness[:n], self._work[:n]
        p50, p99 = np.percentile(late, [50, 99])
        work_max = work.max()
        # every percentile of equal values is that value: a lockstep loop's work (all 0) costs no sort
        work_p99 = work_max if work.min() == work_max else np.percentile(work, 99)
        return LoopStats(self.name, self.period, self.ticks, self.overruns, self.missed,
                         float(p50), float(p99), float(late.max()), float(work_p99), float(work_max))


class _Scheduler:
    """What both schedulers share: the loop table, stats and stop()."""

    def __init__(self, clock: Clock):
        self.clock = clock
        self._loops: list[_Loop] = []
        self._stopped = asyncio.Event()

    def add(self, name: str, period: float | None, callback: Callable[[Tick], None]) -> None:
        """Add a loop; loops due at the same instant run in the order they were added."""
        if any(loop.name == name for loop in self._loops):
            raise ValueError(f"a loop named {name!r} is already scheduled")
        self._loops.append(_Loop(name, period, callback))

    def stats(self) -> tuple[LoopStats, ...]:
        return tuple(loop.stats() for loop in self._loops)

    async def after_tick(self, timeout: float) -> None:
        """Return right after the next round of ticks, or after `timeout` s: work that must not
        hold up a deadline starts there (ArduPilot's scheduler runs its tasks in what is left of
        the fast loop's period). Lockstep: at once, the ticks follow the frames."""

    def lateness_p99(self) -> float:
        """The largest of the loops' lateness p99 (s), from `_Loop.lateness_p99`: telemetry's."""
        return max((loop.lateness_p99() for loop in self._loops), default=0.0)

    def overruns(self) -> int:
        return sum(loop.overruns for loop in self._loops)

    def counters(self, index: int) -> tuple[int, int]:
        """(overruns, missed) of the `index`-th loop added: what a per-tick log row needs,
        without the percentiles of stats()."""
        loop = self._loops[index]
        return loop.overruns, loop.missed

    def stop(self) -> None:
        """Make run() return after the tick in progress."""
        self._stopped.set()

    def notify_state(self, t: float) -> None:
        """A fresh state frame with vehicle time `t` s arrived."""


def _wake(waiter: asyncio.Future) -> None:
    if not waiter.done():
        waiter.set_result(None)


class RealTimeScheduler(_Scheduler):
    """All loops on wall-clock deadlines from one asyncio task."""

    def __init__(self, clock: Clock | None = None, *, spin: float = SPIN_S, timer: Timer | None = None,
                 busy: bool = False, gc_freeze: bool = False):
        """`spin`: the margin in s before a deadline at which sleeping on `timer` (default
        asyncio's) gives way to spinning, `busy` without yielding; `gc_freeze`: gc.freeze()
        when run() starts."""
        if not (math.isfinite(spin) and spin >= 0):
            raise ValueError(f"spin margin must be a non-negative number of seconds, got {spin!r}")
        super().__init__(clock or WallClock())
        self.spin, self.busy, self.gc_freeze = spin, busy, gc_freeze
        self.timer = timer if timer is not None else AsyncioTimer()
        self._after: list[asyncio.Future] = []     # after_tick's waiters, woken after each round

    async def after_tick(self, timeout: float) -> None:
        """Right after the next round of ticks, so the caller has the rest of the period before the
        next deadline (a GCS telemetry cycle takes ~1 ms: started at random it would delay a tick
        by up to that); after `timeout` s at the latest (the scheduler stopped, or not started)."""
        waiter = asyncio.get_running_loop().create_future()
        self._after.append(waiter)
        handle = asyncio.get_running_loop().call_later(timeout, _wake, waiter)
        try:
            await waiter
        finally:
            handle.cancel()
            if waiter in self._after:       # timed out or cancelled before a round: not kept
                self._after.remove(waiter)

    def add(self, name: str, period: float | None, callback: Callable[[Tick], None]) -> None:
        if period is None:
            raise ValueError(f"loop {name!r}: a real-time loop needs a period")
        super().add(name, period, callback)

    async def sleep_until(self, deadline: float) -> None:
        """Sleep on the timer until `spin` s before, then spin until the deadline."""
        await wait_until(deadline, self.clock, self.timer, self.spin, busy=self.busy)

    async def run(self, start: float | None = None) -> None:
        """Tick every loop until stop(); the first deadline of every loop is `start`
        (default: now), so loops with commensurate periods stay in phase."""
        if not self._loops:
            raise ValueError("no loop to run: add() at least one")
        if self.gc_freeze:
            gc.collect()
            gc.freeze()
        t0 = self.clock.now() if start is None else start
        for loop in self._loops:
            loop.start, loop.k = t0, 0
        try:
            while not self._stopped.is_set():
                await self.sleep_until(min(loop.next_deadline() for loop in self._loops))
                woke = self.clock.now()
                for loop in self._loops:     # in the order added: at a shared instant the outer first
                    if loop.next_deadline() <= woke:
                        loop.tick(self.clock.now(), self.clock, due_at=woke)
                if self._after:
                    for waiter in self._after:
                        _wake(waiter)
                    self._after.clear()
        finally:
            self.timer.close()


class LockstepScheduler(_Scheduler):
    """Loops ticked by the arrival of state frames, on the vehicle's time."""

    def __init__(self, clock: LockstepClock):
        super().__init__(clock)
        self.clock: LockstepClock = clock
        self._fused: tuple[_Loop, _Loop, FusedCallback] | None = None

    def fuse(self, first: str, second: str, callback: FusedCallback) -> None:
        """At a frame where loops `first` and `second` (added in that order, one after the
        other) are both due, call `callback(t, first_dt, second_deadline, second_dt)` once
        instead of their two callbacks: one crossing into compiled code for both control loops
        (ControlLoops.outer_inner). Each loop's counters are kept as if they had ticked apart."""
        names = [loop.name for loop in self._loops]
        if first not in names or second not in names or names.index(second) != names.index(first) + 1:
            raise ValueError(f"cannot fuse loops {first!r} and {second!r}: add them one after the other first")
        self._fused = (self._loops[names.index(first)], self._loops[names.index(second)], callback)

    def notify_state(self, t: float) -> None:
        """Advance the clock to `t` and run, in order, every loop whose deadline it reached
        (a fused pair due together in one call); the first frame (and the first after
        `new_epoch`) sets every loop's start."""
        self.clock.advance_to(t)
        fused = self._fused
        loops = self._loops
        for loop in loops:
            if loop.start is None:
                loop.start, loop.k = t, 0
        for loop in loops:
            if fused is not None and loop is fused[1]:
                continue                         # ticked with or after the first of the pair
            due, k, deadline, dt = loop.lockstep_due(t)
            if fused is not None and loop is fused[0]:
                second = fused[1]
                due2, k2, deadline2, dt2 = second.lockstep_due(t)
                if due and due2:
                    fused[2](t, dt, deadline2, dt2)
                    loop.lockstep_ran(t, k, deadline)
                    second.lockstep_ran(t, k2, deadline2)
                    continue
                if due:
                    self._tick(loop, t, k, deadline, dt)
                if due2:
                    self._tick(second, t, k2, deadline2, dt2)
            elif due:
                self._tick(loop, t, k, deadline, dt)

    @staticmethod
    def _tick(loop: _Loop, t: float, k: int, deadline: float, dt: float) -> None:
        loop.callback(Tick(k, deadline, t, dt))
        loop.lockstep_ran(t, k, deadline)

    def new_epoch(self, t: float) -> None:
        """The vehicle's clock restarted: reset the clock to `t` and restart every loop's
        deadlines at the next frame (counters are kept)."""
        self.clock.reset(t)
        for loop in self._loops:
            loop.start, loop.prev_deadline = None, None

    async def run(self) -> None:
        """Wait until stop(); the ticks themselves run inside notify_state."""
        await self._stopped.wait()
