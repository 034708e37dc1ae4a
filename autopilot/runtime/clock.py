"""Clocks behind one interface, so every timeout is measured on the clock the run uses.

Real time runs on `WallClock` (time.monotonic). Lockstep runs on `LockstepClock`, whose
time is the vehicle's: it is set from each state frame's time stamp and stands still in
between, so a run faster (or slower) than real time never trips a timeout falsely.

Because a lockstep clock stands still while nothing arrives, a silent vehicle stops its
time too: a timeout on it detects gaps in the vehicle's time line (e.g. frames that keep
coming but are rejected, whose time stamps still advance the clock), not silence. Silence
(a dead simulator) is detected by a second `Watchdog` on a `WallClock`, whose limit can be
generous because a lockstep vehicle sends its next frame as soon as it gets an answer.

Real-time loops wait for their deadlines with `wait_until`: sleep on a `Timer` until a
margin before the deadline, then spin on the clock. asyncio's own timer (`AsyncioTimer`)
wakes up to 1 ms late by design, because the selector's epoll timeout is rounded up to whole
milliseconds; a Linux timerfd (`TimerFd`) armed for the absolute time wakes the event loop
when the kernel's high-resolution timer fires, so the margin only has to cover the wake-up
latency (docs/BENCHMARKS.md, "Real time: loop timing").
"""

from __future__ import annotations

import abc
import asyncio
import ctypes
import ctypes.util
import math
import os
import time
from collections.abc import Awaitable, Callable

from autopilot.config.schema import TIMERS


class Clock(abc.ABC):
    """A source of time in seconds; only differences between readings are meaningful."""

    @abc.abstractmethod
    def now(self) -> float: ...


class WallClock(Clock):
    """Monotonic wall time (not loop.time(): uvloop caches it at 1 ms resolution)."""

    def now(self) -> float:
        return time.monotonic()


class LockstepClock(Clock):
    """Vehicle time, advanced only by time-stamped state frames."""

    def __init__(self, start: float = 0.0):
        self._t = float(start)

    def now(self) -> float:
        return self._t

    def advance_to(self, t: float) -> None:
        """Move to vehicle time `t` s; it may not go backwards (a restarted vehicle is a new
        epoch: call `reset`)."""
        if not math.isfinite(t):
            raise ValueError(f"lockstep time must be finite, got {t!r}")
        if t < self._t:
            raise ValueError(f"lockstep time may not go backwards: {t!r} s after {self._t!r} s "
                             "(a restarted vehicle is a new epoch: reset the clock)")
        self._t = float(t)

    def advance_to_usec(self, time_usec: int) -> None:
        """`advance_to` from a StateFrame.time_usec."""
        self.advance_to(time_usec * 1e-6)

    def reset(self, t: float) -> None:
        """Start a new epoch at vehicle time `t` s, which may be earlier than now."""
        if not math.isfinite(t):
            raise ValueError(f"lockstep time must be finite, got {t!r}")
        self._t = float(t)


class Watchdog:
    """Expires when `feed` has not been called for `timeout` s of `clock` time."""

    def __init__(self, clock: Clock, timeout: float):
        if not timeout > 0:
            raise ValueError(f"watchdog timeout must be positive, got {timeout!r} s")
        self.clock, self.timeout = clock, float(timeout)
        self._last: float | None = None

    def feed(self) -> None:
        self._last = self.clock.now()

    def reset(self) -> None:
        """Forget the last feed (new epoch); `expired` stays False until the next one."""
        self._last = None

    def age(self) -> float:
        """Seconds since the last feed; infinite before the first."""
        return math.inf if self._last is None else self.clock.now() - self._last

    def expired(self) -> bool:
        """True once fed and then starved for longer than `timeout`; before the first feed
        the owner decides (e.g. a start-up timeout), so this stays False."""
        return self._last is not None and self.clock.now() - self._last > self.timeout


# -- waiting for a deadline -------------------------------------------------------------------------
class Timer(abc.ABC):
    """Wakes the awaiting task at, or after, an absolute time of `time.monotonic()`."""

    name: str

    @abc.abstractmethod
    async def sleep_until(self, t: float) -> None: ...

    def close(self) -> None:
        """Release what the timer holds (nothing for most)."""


class AsyncioTimer(Timer):
    """asyncio.sleep: portable, but its wake-ups come up to 1 ms late (epoll's ms timeout)."""

    name = "asyncio"

    async def sleep_until(self, t: float) -> None:
        delay = t - time.monotonic()
        if delay > 0:
            await asyncio.sleep(delay)


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_CLOCK_MONOTONIC, _TFD_TIMER_ABSTIME = 1, 1
_TFD_FLAGS = os.O_NONBLOCK | os.O_CLOEXEC     # TFD_NONBLOCK, TFD_CLOEXEC have the O_ values


class TimerFd(Timer):
    """A Linux timerfd on CLOCK_MONOTONIC (time.monotonic's clock), armed for the absolute
    time and watched by the running event loop as a reader: nanosecond resolution.

    OSError at construction where the platform has none (not Linux, no libc timerfd)."""

    name = "timerfd"

    def __init__(self):
        libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
        try:
            self._create, self._settime = libc.timerfd_create, libc.timerfd_settime
        except AttributeError:
            raise OSError("this C library has no timerfd_create (a Linux interface)") from None
        self._settime.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Itimerspec), ctypes.c_void_p]
        self.fd = self._create(_CLOCK_MONOTONIC, _TFD_FLAGS)
        if self.fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        self._spec = _Itimerspec()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._waiter: asyncio.Future | None = None

    def _fired(self) -> None:
        try:
            os.read(self.fd, 8)
        except BlockingIOError:       # re-armed since it became readable: not this wait's expiry
            return
        if self._waiter is not None and not self._waiter.done():
            self._waiter.set_result(None)

    async def sleep_until(self, t: float) -> None:
        loop = asyncio.get_running_loop()
        if self._loop is not loop:
            if self._loop is not None:
                self._loop.remove_reader(self.fd)
            loop.add_reader(self.fd, self._fired)
            self._loop = loop
        sec = math.floor(t)
        self._spec.it_value.tv_sec, self._spec.it_value.tv_nsec = sec, min(int((t - sec) * 1e9), 999_999_999)
        if self._settime(self.fd, _TFD_TIMER_ABSTIME, ctypes.byref(self._spec), None) != 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_settime: {os.strerror(err)}")
        self._waiter = loop.create_future()
        try:
            await self._waiter
        finally:
            self._waiter = None

    def close(self) -> None:
        if self._loop is not None and not self._loop.is_closed():
            self._loop.remove_reader(self.fd)
        self._loop = None
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


def make_timer(kind: str) -> tuple[Timer, str | None]:
    """The timer named `kind` (TIMERS), and why another one was used instead (None: it was
    not): a timerfd where the platform has none falls back to asyncio's."""
    if kind == "asyncio":
        return AsyncioTimer(), None
    if kind != "timerfd":
        raise ValueError(f"unknown timer {kind!r}: one of {', '.join(TIMERS)}")
    try:
        return TimerFd(), None
    except OSError as exc:
        return AsyncioTimer(), f"no timerfd here ({exc}): asyncio's timer, up to 1 ms late, is used"


async def _yield() -> None:
    await asyncio.sleep(0)


async def wait_until(deadline: float, clock: Clock, timer: Timer, margin: float, *, busy: bool = False,
                     yield_: Callable[[], Awaitable[None]] = _yield) -> None:
    """Return at the first reading of `clock` at or after `deadline`: sleep on `timer` until
    `margin` s before it, then spin, yielding to the event loop between readings (other
    tasks run meanwhile, and may delay the return by their run time) or, `busy`, holding it
    (for at most the margin plus the timer's lateness). The timer's times are the clock's:
    use a WallClock with a real timer."""
    while (remaining := deadline - clock.now()) > 0:
        if remaining > margin:
            await timer.sleep_until(deadline - margin)
        elif busy:
            while clock.now() < deadline:
                pass
            return
        else:
            await yield_()
