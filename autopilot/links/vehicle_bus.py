"""The vehicle-bus transport interface that MAVLink and Zenoh implement (docs/sim-link.md).

A transport carries the frames of autopilot.frames: `StateFrame` from the vehicle,
`ActuatorFrame` back. The autopilot core never knows which transport is in use.
"""

from __future__ import annotations

import abc
import os
import time
from typing import Callable, TypeVar

from autopilot.argtypes import bounded_float
from autopilot.frames import ActuatorFrame, StateFrame

POLL_WINDOW_US = 500.0
"""Lockstep's default poll window (µs): before sleeping on the vehicle link, an end polls it this
long, yielding the CPU between reads. On an idle machine the other end's next frame comes
40–100 µs after ours over MAVLink and 250–400 µs over Zenoh (docs/BENCHMARKS.md, "Lockstep
speed"), so nearly every step's frame is caught without a sleep and its wake-up, which costs
more than the frame itself."""
POLL_WINDOW_MAX_US = 10_000.0      # longer than a 100 Hz step: that is --busy-poll
POLL_WINDOW_HELP = (f"lockstep: poll the vehicle link for up to US µs (yielding the CPU) before sleeping on it, "
                    f"so the other end's answer is caught without a wake-up; backs off while the window misses "
                    f"(default {POLL_WINDOW_US:g}; 0 sleeps at once; at most {POLL_WINDOW_MAX_US:g})")


def add_poll_window_argument(parser) -> None:
    """`--poll-window-us`, the same on auv-sim run and auv-autopilot."""
    parser.add_argument("--poll-window-us", type=bounded_float(0.0, POLL_WINDOW_MAX_US, "us"), default=None,
                        metavar="US", help=POLL_WINDOW_HELP)


def poll_window_from(lockstep: bool, busy_poll: bool, us: float | None) -> float:
    """The window (s) a command line asks for: `us` or lockstep's default; none in real time or
    busy-polled. ValueError when `us` is given where it would do nothing."""
    if us is not None and (busy_poll or not lockstep):
        raise ValueError("--poll-window-us goes with --lockstep and without --busy-poll (which polls without end)")
    if not lockstep or busy_poll:
        return 0.0
    return 1e-6 * (POLL_WINDOW_US if us is None else us)


MAX_BACKOFF = 1024      # waits: after many misses in a row, one window in this many
PREEMPTED = 300e-6      # s between two polls: another task had the core (a poll takes ~5 µs; a
                        # thread of ours taking the GIL meanwhile, tens; a time slice, milliseconds)
T = TypeVar("T")


class PollWindow:
    """Poll, then sleep, with a back-off. A wait polls until `begin(now)`'s end; `caught()` when
    the frame came in that time, `missed()` when the end passed and the caller must sleep.
    After a miss the next waits sleep at once, 1, 2, 4 … up to MAX_BACKOFF of them as misses
    continue, and each catch halves that. A poll that finds it lost its core meanwhile
    (another task ran) is a miss too: on a busy machine the other end is often not running, a
    spin only takes a core from it and delays this end's own answer (a sleeping end is run as
    soon as the frame wakes it, a polling one waits its turn), so the windows become rare
    there; on an idle machine nearly every step is caught."""

    __slots__ = ("window", "_skip", "_backoff", "_clock", "_end")

    def __init__(self, window: float, clock: Callable[[], float] = time.monotonic):
        self.window = window        # s; 0: always sleep at once
        self._clock = clock
        self._skip = 0              # waits left that sleep at once
        self._backoff = 0           # waits the next miss skips
        self._end = 0.0             # the last wait's window end

    def begin(self, now: float) -> float:
        """The end (s, same clock as `now`) of this wait's polling: `now` when it sleeps at once."""
        if self._skip:
            self._skip -= 1
            return now
        return now + self.window

    def caught(self) -> None:
        self._backoff //= 2

    def missed(self) -> None:
        self._backoff = min(max(1, 2 * self._backoff), MAX_BACKOFF)
        self._skip = self._backoff

    def wait(self, take: Callable[[], T | None], deadline: float, resume: bool = False) -> T | None:
        """Poll `take()` (a frame, or None while nothing is there) until this window's end, at
        most `deadline` (on the window's clock, time.monotonic); None when it passed: the caller
        sleeps then. A poll that finds it lost the core for a while (another task ran) ends the
        wait as a miss. `resume`: go on with the last wait's window, which its deadline cut."""
        clock = self._clock
        now = clock()
        window_end = self._end = self._end if resume else self.begin(now)
        end = min(window_end, deadline)
        if end <= now:
            return None
        before = now
        while True:
            frame = take()
            after = clock()
            if after - before > PREEMPTED:
                self.missed()
                return frame
            if frame is not None:
                self.caught()
                return frame
            if after >= end:
                if end == window_end:       # not cut short by the caller's deadline
                    self.missed()
                return None
            os.sched_yield()        # an idle core returns at once; a loaded one runs the other end meanwhile
            before = after


class Transport(abc.ABC):
    """One endpoint of the vehicle bus. `send` never blocks for long; `recv` waits at most
    `timeout` seconds (wall clock) and returns None when nothing valid arrived.

    Counters of what was dropped at this layer (malformed frames, foreign systems) are in
    `stats`, a dict of int the link's owner publishes in telemetry and logs.
    """

    stats: dict[str, int]

    @abc.abstractmethod
    def send(self, frame: StateFrame | ActuatorFrame) -> None: ...

    @abc.abstractmethod
    def recv(self, timeout: float) -> StateFrame | ActuatorFrame | None: ...

    def fileno(self) -> int | None:
        """A file descriptor that becomes readable when `recv` has data, for asyncio's
        add_reader; None when the transport delivers through its own threads."""
        return None

    def matched(self) -> bool:
        """Whether the other end is there to get what this end sends, as far as the transport can
        tell (Zenoh: a subscriber has matched); True when it cannot tell (a datagram is just sent)."""
        return True

    def before_wait(self) -> None:
        """The owner is about to sleep until fileno() is readable. A transport that reads the
        link only when asked to (Zenoh in a poll window) starts reading for it; most need nothing."""

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
