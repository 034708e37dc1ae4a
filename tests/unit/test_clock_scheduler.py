"""Clocks and fixed-rate scheduling: absolute deadlines, overrun / missed counting, lockstep.

Real-time tests assert on the schedule (which deadlines were served), never on tight wall
timing: the machine is shared and noisy.
"""

import asyncio
import math
import time

import numpy as np
import pytest

from autopilot.runtime.clock import LockstepClock, WallClock, Watchdog
from autopilot.runtime.scheduler import P99_EVERY, LockstepScheduler, RealTimeScheduler, Tick


def run_for(sched: RealTimeScheduler, seconds: float, start: float | None = None) -> None:
    async def main():
        task = asyncio.create_task(sched.run(start))
        await asyncio.sleep(seconds)
        sched.stop()
        await task
    asyncio.run(main())


def test_wall_clock_is_monotonic_seconds():
    c = WallClock()
    a = c.now()
    time.sleep(0.01)
    b = c.now()
    assert 0.009 <= b - a < 1.0, f"10 ms sleep measured as {b - a} s"


def test_lockstep_clock_moves_only_forward_and_resets_for_a_new_epoch():
    c = LockstepClock()
    assert c.now() == 0.0
    c.advance_to_usec(2_500)
    assert c.now() == pytest.approx(2.5e-3, abs=1e-15)
    c.advance_to(2.5e-3)  # a repeated time stamp is allowed
    with pytest.raises(ValueError, match="backwards"):
        c.advance_to(1e-3)
    with pytest.raises(ValueError, match="finite"):
        c.advance_to(math.nan)
    c.reset(0.0)
    assert c.now() == 0.0


def test_watchdog_on_lockstep_time_ignores_wall_time():
    c = LockstepClock()
    w = Watchdog(c, timeout=0.1)
    assert not w.expired() and w.age() == math.inf
    w.feed()
    time.sleep(0.15)  # wall time passes, vehicle time does not
    assert not w.expired(), "a lockstep watchdog expired on wall time"
    c.advance_to(0.1)
    assert not w.expired(), "expired at exactly the timeout"
    c.advance_to(0.1001)
    assert w.expired() and w.age() == pytest.approx(0.1001)
    w.feed()
    assert not w.expired()
    with pytest.raises(ValueError, match="positive"):
        Watchdog(c, timeout=0.0)


def test_realtime_deadlines_are_absolute_and_do_not_drift():
    period = 2e-3
    sched = RealTimeScheduler()
    ticks: list[Tick] = []
    sched.add("fast", period, ticks.append)
    start = time.monotonic() + 0.05
    run_for(sched, 0.6, start)
    t_end = time.monotonic()
    assert len(ticks) > 100, f"only {len(ticks)} ticks in 0.55 s at 500 Hz"
    for tick in ticks:
        assert tick.deadline == start + tick.index * period, f"tick {tick.index} is off the schedule from start"
        assert tick.now >= tick.deadline, f"tick {tick.index} started {tick.deadline - tick.now} s early"
    indices = [t.index for t in ticks]
    assert indices == sorted(set(indices)), "a deadline was served twice or out of order"
    stats = sched.stats()[0]
    assert stats.ticks == len(ticks)
    assert stats.ticks + stats.missed == ticks[-1].index + 1, "served + missed != deadlines passed"
    # no drift: the last deadline served is within a few periods of the end of the run
    assert t_end - ticks[-1].deadline < 20 * period, \
        f"last deadline {t_end - ticks[-1].deadline} s before the end: the schedule fell behind"
    assert 0 <= stats.lateness_p50 <= stats.lateness_p99 <= stats.lateness_max


def test_realtime_slow_tick_counts_an_overrun_and_skips_ahead_without_burst():
    period = 10e-3
    sched = RealTimeScheduler()
    ticks: list[Tick] = []

    def work(tick: Tick) -> None:
        ticks.append(tick)
        if tick.index == 5:
            while time.monotonic() < tick.deadline + 2.5 * period:  # busy: ends at d_7.5
                pass

    sched.add("slow", period, work)
    run_for(sched, 0.2)
    indices = [t.index for t in ticks]
    assert 6 not in indices, f"deadline 6 (passed during the slow tick) was served late: {indices[:12]}"
    after = ticks[indices.index(5) + 1]
    assert after.index >= 7, f"after the slow tick the loop served deadline {after.index}"
    assert after.dt == pytest.approx((after.index - 5) * period), "dt does not span the skipped deadlines"
    stats = sched.stats()[0]
    assert stats.overruns >= 1, "the slow tick was not counted as an overrun"
    assert stats.missed >= 1, "the skipped deadline was not counted as missed"
    assert stats.work_max > period, f"work_max {stats.work_max} s misses the slow tick"


def test_realtime_two_rates_share_one_event_loop_in_phase_and_in_order():
    sched = RealTimeScheduler()
    log: list[tuple[str, int, float]] = []
    sched.add("outer", 1 / 100, lambda t: log.append(("outer", t.index, t.deadline)))
    sched.add("inner", 1 / 400, lambda t: log.append(("inner", t.index, t.deadline)))
    run_for(sched, 0.3)
    outer = [e for e in log if e[0] == "outer"]
    inner = [e for e in log if e[0] == "inner"]
    assert len(outer) >= 5 and len(inner) >= 5, f"{len(outer)} outer and {len(inner)} inner ticks in 0.3 s"
    for (_, k, deadline), s in ((outer[-1], sched.stats()[0]), (inner[-1], sched.stats()[1])):
        assert s.ticks + s.missed == k + 1, f"{s.name}: served + missed != deadlines passed: {s}"
    for _, k, deadline in outer:
        assert deadline == pytest.approx(outer[0][2] + 4 * k * (1 / 400), abs=1e-9), "loops out of phase"
    # where both served the same instant, the outer (added first) ran first
    pos = {(name, k): i for i, (name, k, _) in enumerate(log)}
    shared = [k for _, k, _ in outer if ("inner", 4 * k) in pos]
    assert shared, "no instant served by both loops"
    for k in shared:
        assert pos[("outer", k)] < pos[("inner", 4 * k)], f"inner ran before outer at outer tick {k}"


class SlowReadClock:
    """A clock each reading of which takes `cost` s, and a timer that wakes exactly on time:
    a late, loaded loop, deterministic."""

    def __init__(self, cost: float):
        self.t, self.cost = 0.0, cost

    def now(self) -> float:
        self.t += self.cost
        return self.t

    async def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def close(self) -> None:
        pass


@pytest.mark.parametrize("cost", [0.4e-3, 0.9e-3, 1.3e-3, 2.1e-3])
def test_late_loops_still_serve_a_shared_instant_outer_first(cost):
    """The loops due are decided at one reading of the clock: when time passes between the two
    loops' ticks, the inner loop must not serve an instant the outer has not served yet (it
    would run on the previous Ω_d; a 0.3 s run at load 3 did this once)."""
    clock = SlowReadClock(cost)
    sched = RealTimeScheduler(clock, spin=0.0, timer=clock)
    log: list[tuple[str, float]] = []

    def outer(t: Tick) -> None:
        log.append(("outer", t.deadline))

    def inner(t: Tick) -> None:
        log.append(("inner", t.deadline))
        if len(log) > 400:
            sched.stop()

    sched.add("outer", 1 / 100, outer)
    sched.add("inner", 1 / 400, inner)
    asyncio.run(sched.run(0.0))
    served_outer = {round(d, 9) for name, d in log if name == "outer"}
    assert len(served_outer) > 20
    for i, (name, d) in enumerate(log):
        key = round(d, 9)
        if name == "inner" and any(abs(key - o) < 1e-9 for o in served_outer):
            first_outer = next(j for j, (n, dd) in enumerate(log) if n == "outer" and round(dd, 9) == key)
            assert first_outer < i, f"inner served {d:.4f} s before the outer did (reading cost {cost * 1e3} ms)"


def test_realtime_scheduler_rejects_a_loop_without_period_and_duplicate_names():
    sched = RealTimeScheduler()
    with pytest.raises(ValueError, match="needs a period"):
        sched.add("x", None, lambda t: None)
    sched.add("x", 0.01, lambda t: None)
    with pytest.raises(ValueError, match="already scheduled"):
        sched.add("x", 0.02, lambda t: None)
    with pytest.raises(ValueError, match="positive"):
        sched.add("y", -1.0, lambda t: None)


def test_lockstep_ticks_follow_state_arrivals_on_vehicle_time():
    clock = LockstepClock()
    sched = LockstepScheduler(clock)
    log: list[tuple[str, Tick]] = []
    sched.add("outer", 0.01, lambda t: log.append(("outer", t)))
    sched.add("inner", None, lambda t: log.append(("inner", t)))
    for n in range(40):                       # 400 Hz frames, 0.1 s of vehicle time
        sched.notify_state(100.0 + n * 2_500e-6)
    inner = [t for name, t in log if name == "inner"]
    outer = [t for name, t in log if name == "outer"]
    assert len(inner) == 40, "inner loop must tick once per state frame"
    assert [t.index for t in outer] == list(range(10)), "outer must tick every 4th frame"
    assert all(t.now == t.deadline for t in outer), "outer deadline not on a frame time"
    assert clock.now() == pytest.approx(100.0 + 39 * 2.5e-3)
    assert [name for name, _ in log[:5]] == ["outer", "inner", "inner", "inner", "inner"]
    assert inner[1].dt == pytest.approx(2.5e-3) and outer[1].dt == pytest.approx(0.01)
    s_outer, s_inner = sched.stats()
    assert (s_outer.missed, s_outer.overruns, s_inner.missed) == (0, 0, 0)
    assert s_outer.lateness_max == pytest.approx(0.0, abs=1e-9)


def test_lockstep_counts_deadlines_stepped_over_and_restarts_on_a_new_epoch():
    clock = LockstepClock()
    sched = LockstepScheduler(clock)
    outer: list[Tick] = []
    sched.add("outer", 0.01, outer.append)
    sched.notify_state(0.0)
    sched.notify_state(0.035)                 # frames stepped over deadlines 1 and 2
    assert [t.index for t in outer] == [0, 3]
    assert outer[1].deadline == pytest.approx(0.03) and outer[1].dt == pytest.approx(0.03)
    assert sched.stats()[0].missed == 2
    assert sched.stats()[0].lateness_max == pytest.approx(0.005)
    with pytest.raises(ValueError, match="backwards"):
        sched.notify_state(0.0)
    sched.new_epoch(0.0)
    sched.notify_state(0.0)
    sched.notify_state(0.01)
    assert [t.index for t in outer[2:]] == [0, 1], "a new epoch must restart the deadlines"
    assert outer[2].dt == pytest.approx(0.01), "the first tick of an epoch has dt = period"
    assert sched.stats()[0].ticks == 4


def test_lockstep_run_returns_on_stop():
    sched = LockstepScheduler(LockstepClock())

    async def main():
        task = asyncio.create_task(sched.run())
        await asyncio.sleep(0)
        assert not task.done()
        sched.stop()
        await asyncio.wait_for(task, 1.0)
    asyncio.run(main())


def _lockstep_pair(fused: bool, inner_period: float):
    """An outer loop at 100 Hz and an inner loop, optionally fused; every call logged."""
    sched = LockstepScheduler(LockstepClock())
    log: list[tuple] = []
    sched.add("outer", 0.01, lambda t: log.append(("outer", t.now, t.deadline, t.dt)))
    sched.add("inner", inner_period, lambda t: log.append(("inner", t.now, t.deadline, t.dt)))
    if fused:
        sched.fuse("outer", "inner", lambda t, odt, ideadline, idt: log.append(
            ("both", t, odt, ideadline, idt)))
    return sched, log


def test_a_fused_pair_ticks_once_where_both_are_due_with_the_same_deadlines_and_counters():
    """Frames at 200 Hz with a gap (deadlines stepped over), inner at 400 Hz: where both loops
    are due the fused callback runs once with the dt and deadline each would have had; elsewhere
    each loop's own callback; every counter is the unfused scheduler's."""
    times = [n * 0.005 for n in range(12)] + [0.0875 + n * 0.005 for n in range(8)]
    for inner_period in (0.01, 0.0025):
        plain, plain_log = _lockstep_pair(False, inner_period)
        fused, fused_log = _lockstep_pair(True, inner_period)
        for t in times:
            plain.notify_state(t)
            fused.notify_state(t)
        expanded = []
        for entry in fused_log:
            if entry[0] == "both":
                _, t, odt, ideadline, idt = entry
                outer_deadline = next(e[2] for e in plain_log if e[0] == "outer" and e[1] == t)
                expanded += [("outer", t, outer_deadline, odt), ("inner", t, ideadline, idt)]
            else:
                expanded.append(entry)
        assert expanded == plain_log
        assert any(e[0] == "both" for e in fused_log)
        assert fused.stats() == plain.stats() and plain.stats()[0].missed > 0
    with pytest.raises(ValueError, match="one after the other"):
        LockstepScheduler(LockstepClock()).fuse("outer", "inner", lambda *a: None)


def _percentile_stats(loop) -> tuple[float, ...]:
    """lateness p50, p99, max and work p99, max as np.percentile gives them on the rings."""
    n = min(loop.ticks, len(loop._lateness))
    late, work = loop._lateness[:n], loop._work[:n]
    return (*np.percentile(late, [50, 99]), late.max(), np.percentile(work, 99), work.max())


def test_stats_are_the_percentiles_of_the_rings_with_or_without_work():
    """A lockstep loop's work ring is all zeros (stats skips its sort), a loaded real-time
    loop's is not: both give np.percentile's figures exactly."""
    lockstep = LockstepScheduler(LockstepClock())
    lockstep.add("outer", 0.01, lambda t: None)
    for n in range(3000):
        lockstep.notify_state(n * 0.0035)
    clock = SlowReadClock(0.7e-3)
    realtime = RealTimeScheduler(clock, spin=0.0, timer=clock)
    realtime.add("outer", 1 / 400, lambda t: realtime.stop() if t.index > 500 else t.index % 3 and clock.now())
    asyncio.run(realtime.run(0.0))
    for sched in (lockstep, realtime):
        loop, stats = sched._loops[0], sched.stats()[0]
        assert (stats.lateness_p50, stats.lateness_p99, stats.lateness_max, stats.work_p99, stats.work_max) == \
            _percentile_stats(loop), sched
    work = realtime._loops[0]._work[:realtime._loops[0].ticks]
    assert lockstep.stats()[0].work_max == 0.0 and work.min() < work.max(), "both ways of stats are taken"
    assert lockstep.stats()[0].lateness_p99 > 0.0 and realtime.stats()[0].lateness_max > 0.0


def test_telemetry_lateness_p99_is_stats_p99_recomputed_every_p99_every_ticks():
    """The snapshot's p99 is stats()' own at the ticks it is computed, and held in between
    (its percentile is what made every 10 Hz telemetry cycle cost ~1 ms of the event loop)."""
    sched = LockstepScheduler(LockstepClock())
    sched.add("outer", 0.01, lambda t: None)
    sched.add("inner", 0.005, lambda t: None)
    frames = iter(np.cumsum(np.random.default_rng(2).uniform(0.004, 0.012, 20 * P99_EVERY)))
    sched.notify_state(next(frames))
    first = sched.lateness_p99()
    assert first == max(s.lateness_p99 for s in sched.stats())
    seen = {first}
    for _ in range(P99_EVERY // 2):
        sched.notify_state(next(frames))
    assert sched.lateness_p99() == first, "recomputed before P99_EVERY more ticks"
    for _ in range(10 * P99_EVERY):
        sched.notify_state(next(frames))
        seen.add(sched.lateness_p99())
    assert len(seen) > 1, "never recomputed"
    for loop in sched._loops:           # at a recomputation it is the stats' figure, exactly
        loop._p99 = (loop.ticks - P99_EVERY, 0.0)
    assert sched.lateness_p99() == max(s.lateness_p99 for s in sched.stats())
    assert sched.overruns() == sum(s.overruns for s in sched.stats())


class YieldingClock(SlowReadClock):
    """SlowReadClock whose timer lets the event loop run other tasks while it 'sleeps'."""

    async def sleep_until(self, t: float) -> None:
        await asyncio.sleep(0)
        self.t = max(self.t, t)


def test_after_tick_wakes_right_after_each_round_of_ticks_and_times_out_without_one():
    """The GCS cycle and the status line wait for after_tick, so they start in the slack
    after a round, never just before a deadline."""
    clock = YieldingClock(1e-5)
    sched = RealTimeScheduler(clock, spin=0.0, timer=clock)
    events: list[str] = []
    sched.add("outer", 0.01, lambda t: events.append("outer") or (t.index >= 20 and sched.stop()))
    sched.add("inner", 0.0025, lambda t: events.append("inner"))

    async def background():
        while not sched._stopped.is_set():
            await sched.after_tick(timeout=10.0)
            events.append("after")

    async def main():
        task = asyncio.create_task(background())
        await sched.run(0.0)
        await asyncio.wait_for(task, 1.0)

    asyncio.run(main())
    assert events.count("after") >= 70, events
    for i, e in enumerate(events):
        if e == "after":
            assert events[i - 1] in ("outer", "inner"), f"woke at {i} not right after a tick: {events[i - 3:i + 1]}"
            assert events[i - 1] != "after"

    async def stopped():
        t0 = time.monotonic()
        await RealTimeScheduler().after_tick(timeout=0.02)
        return time.monotonic() - t0

    assert 0.015 < asyncio.run(stopped()) < 1.0, "after_tick with no round did not return at its timeout"
    assert asyncio.run(asyncio.wait_for(LockstepScheduler(LockstepClock()).after_tick(10.0), 0.5)) is None


def test_after_tick_keeps_no_waiter_that_timed_out():
    async def waits():
        sched = RealTimeScheduler()
        for _ in range(5):
            await sched.after_tick(timeout=0.001)
        return sched._after

    assert asyncio.run(waits()) == []
