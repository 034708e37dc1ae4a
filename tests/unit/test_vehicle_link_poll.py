"""Unit tier: the lockstep poll window of the autopilot's vehicle link (VehicleLink.poll).

After a state, `poll` keeps reading the transport for the window so the next state is taken
without the event loop's sleep; with no window it returns at the first empty read, and with a
window it still returns to the event loop within BUSY_SLICE however the link behaves.
"""

from __future__ import annotations

import asyncio
import itertools
import time

import numpy as np
import pytest

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.vehicle_bus import MAX_BACKOFF, PREEMPTED, PollWindow, Transport
from autopilot.runtime.clock import WallClock
from autopilot.runtime.vehicle_link import BUSY_SLICE, VehicleLink
from autopilot.vehicle.state_input import StateInput


def state(k: int) -> StateFrame:
    return StateFrame(10_000 * k, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.zeros(3), np.zeros(3),
                      lockstep=True)


class ScriptedTransport(Transport):
    """recv(0) yields the script's items in order (None = nothing readable), then None forever."""

    def __init__(self, script):
        self.script = list(script)
        self.stats = {}
        self.sent: list[ActuatorFrame] = []
        self.reads = 0

    def recv(self, timeout: float):
        self.reads += 1
        return self.script.pop(0) if self.script else None

    def send(self, frame):
        self.sent.append(frame)

    def close(self):
        pass


def link(script, window: float, lockstep: bool = True) -> tuple[VehicleLink, ScriptedTransport]:
    wall = WallClock()
    vl = VehicleLink(StateInput(period=0.01), wall, wall, lockstep=lockstep, link_timeout=1.0,
                     stale_timeout=1.0, poll_window=window)
    vl.hold = lambda f: ActuatorFrame(f.time_usec, 0.0, np.zeros(3), False)
    transport = ScriptedTransport(script)
    vl.attach(transport)
    return vl, transport


def test_without_a_window_poll_returns_at_the_first_empty_read():
    vl, transport = link([state(1), None, state(2)], window=0.0)
    vl.poll()
    assert [f.time_usec for f in transport.sent] == [10_000]
    assert len(transport.script) == 1, "the second state was read in the same call"


def test_a_window_takes_the_next_state_after_empty_reads_in_the_same_call():
    vl, transport = link([state(1), None, None, None, state(2), None], window=1.0)
    ticks = itertools.count(0.0, 5e-6)
    vl._window = PollWindow(1e-3, clock=lambda: next(ticks))   # 5 µs a poll: never preempted
    vl.poll()
    assert [f.time_usec for f in transport.sent] == [10_000, 20_000]
    assert transport.reads > 6, "poll stopped reading at the end of the script, inside its window"


def test_the_window_ends_the_call_and_the_slice_caps_it():
    vl, transport = link([state(1)], window=2e-4)
    vl.poll()
    assert transport.reads >= 3, "poll did not read again within its window"

    stream = [item for k in range(1, 100_000) for item in (state(k), None)]
    vl, transport = link(stream, window=1.0)
    t0 = time.monotonic()
    vl.poll()
    assert time.monotonic() - t0 < 100 * BUSY_SLICE and transport.script, \
        "a window of 1 s ran past the slice: the event loop was held until the states ran out"


def test_real_time_has_no_window():
    vl, transport = link([state(1), None, state(2)], window=1.0, lockstep=False)
    assert vl.poll_window == 0.0
    vl.poll()
    assert len(transport.script) == 1


def test_poll_window_backs_off_while_it_misses_and_catches_halve_the_back_off():
    w = PollWindow(1e-3)
    assert w.begin(5.0) == 5.0 + 1e-3
    skipped = []
    for _ in range(5):                      # five misses in a row: 1, 2, 4, 8, 16 waits sleep at once
        w.missed()
        n = 0
        while w.begin(0.0) == 0.0:
            n += 1
        skipped.append(n)
    assert skipped == [1, 2, 4, 8, 16]
    for _ in range(3):                      # 16 → 2 after three catches: the next miss skips 4
        w.caught()
    w.missed()
    assert [w.begin(0.0) for _ in range(5)] == [0.0] * 4 + [1e-3], "catches did not halve the back-off"
    for _ in range(40):
        w.missed()
    n = 0
    while w.begin(0.0) == 0.0:
        n += 1
    assert n == MAX_BACKOFF


class Ticking:
    """A clock that a poll advances by `step` s (a poll's own cost, or the core lost meanwhile)."""

    def __init__(self, step: float = 5e-6):
        self.t, self.step = 100.0, step

    def __call__(self) -> float:
        return self.t

    def take(self, results=()):
        results = iter(results)

        def take():
            self.t += self.step
            return next(results, None)
        return take


def test_poll_window_wait_catches_misses_and_keeps_to_the_deadline():
    clock = Ticking()
    w = PollWindow(1e-3, clock)
    assert w.wait(clock.take([None, None, "frame"]), deadline=clock.t + 1.0) == "frame"
    assert w.begin(0.0) == 1e-3, "a catch was taken for a miss"
    t0 = clock.t
    assert w.wait(clock.take(), deadline=clock.t + 2e-5) is None
    assert clock.t - t0 == pytest.approx(2e-5, abs=6e-6), "the wait did not stop at its deadline"
    assert w.begin(0.0) == 1e-3, "a wait cut short by its deadline was counted as a miss"
    t0 = clock.t
    assert w.wait(clock.take(), deadline=clock.t + 1.0) is None
    assert clock.t - t0 == pytest.approx(1e-3, abs=6e-6), "the wait did not stop at its window's end"
    assert w.begin(0.0) == 0.0, "the window passed without a frame: the next wait should sleep at once"


def test_a_poll_that_lost_the_core_ends_the_wait_as_a_miss():
    clock = Ticking(step=2 * PREEMPTED)     # as if another task had run on this core between two polls
    w = PollWindow(1.0, clock)
    t0 = clock.t
    assert w.wait(clock.take(), deadline=clock.t + 1.0) is None
    assert clock.t - t0 == pytest.approx(2 * PREEMPTED), "the wait went on polling a core it had lost"
    assert w.begin(0.0) == 0.0, "losing the core was not counted as a miss (the next wait sleeps at once)"
    assert w.wait(clock.take(["frame"]), deadline=clock.t + 1.0) == "frame"
    assert [w.begin(0.0) for _ in range(3)] == [0.0, 0.0, 1.0], \
        "a frame taken after losing the core was not a miss (two waits sleep at once after it)"


def test_a_resumed_wait_goes_on_to_the_window_its_deadline_cut_and_misses_there():
    clock = Ticking()
    w = PollWindow(1e-3, clock)
    t0 = clock.t
    assert w.wait(clock.take(), deadline=t0 + 3e-4) is None            # cut by the deadline: no miss
    assert w.wait(clock.take(), deadline=clock.t + 1.0, resume=True) is None
    assert clock.t - t0 == pytest.approx(1e-3, abs=1.1e-5), "the resumed wait did not end at the first window's end"
    assert w.begin(0.0) == 0.0, "the window passed in the resumed wait without a frame: that is a miss"


class Watched(ScriptedTransport):
    """Counts the owner's before_wait calls (the transport told to read for a sleeping owner)."""

    waits = 0

    def before_wait(self):
        self.waits += 1


def test_a_slice_that_ends_inside_a_window_polls_on_after_one_turn_of_the_event_loop():
    ticks = itertools.count(100.0, 5e-6)    # 5 µs a look at the clock: never preempted, whatever the machine does

    def clock():
        return next(ticks)

    async def main():
        wall = WallClock()
        vl = VehicleLink(StateInput(period=0.01), wall, wall, lockstep=True, link_timeout=1.0, stale_timeout=1.0,
                         poll_window=5e-3, poll_clock=clock)   # a window of five slices, and no next state
        vl.hold = lambda f: ActuatorFrame(f.time_usec, 0.0, np.zeros(3), False)
        transport = Watched([state(1)])
        vl.attach(transport)
        vl.watch()
        turns = 0

        def other_work():                   # another callback of the event loop (GCS links, timers)
            nonlocal turns
            turns += 1
            if transport.waits == 0:
                asyncio.get_running_loop().call_soon(other_work)

        asyncio.get_running_loop().call_soon(other_work)
        t0 = clock()
        vl.poll()
        assert transport.waits == 0, "the slice ended inside the window, yet poll told the transport it sleeps"
        for _ in range(10_000):
            if transport.waits:
                break
            await asyncio.sleep(0)
        vl.unwatch()
        return clock() - t0, turns, transport.waits

    elapsed, turns, waits = asyncio.run(main())
    assert waits == 1, "the window passed without a state, yet the transport was not told the owner sleeps"
    assert 5e-3 <= elapsed < 5e-3 + BUSY_SLICE, f"the window lasted {elapsed * 1e3:.2f} ms, not its 5 ms"
    assert turns >= 4, f"the event loop ran other callbacks {turns} times in a window of five slices"
