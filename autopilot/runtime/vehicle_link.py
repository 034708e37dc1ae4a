"""The autopilot's end of the vehicle bus: state frames in, validated; actuator frames out.

It reads the transport whenever its file descriptor is readable (asyncio add_reader), sorts
every frame with the state input (docs/sim-link.md: invalid, duplicate, out of order, new
epoch, accepted), keeps the two ages the failsafes need — of any frame on the wall clock (the
link), of the last fresh state on the clock in use (the state) — and answers in lockstep:

- a duplicate of the state last answered is the vehicle re-sending because our answer was
  lost: the answer is sent again;
- a fresh state that no loop answered (no loop was due at its time stamp) gets the command
  held since the last tick (zero-order hold), so the vehicle never waits.

Every fresh state goes to `on_state(frame, new_epoch, gap)` before the lockstep scheduler
runs the loops on it. The link is the supervisor's `VehicleView`.
"""

from __future__ import annotations

import asyncio
import functools
import logging
import os
import time
from typing import Callable

import numpy as np

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.vehicle_bus import PollWindow, Transport
from autopilot.runtime.clock import Clock, Watchdog
from autopilot.vehicle.state_input import StateInput, Verdict

log = logging.getLogger("auv.autopilot")

OnState = Callable[[StateFrame, bool, "float | None"], None]
BUSY_SLICE = 1e-3   # s of busy-polling between two turns of the event loop


class VehicleLink:
    def __init__(self, state_input: StateInput, wall: Clock, clock: Clock, *,
                 lockstep: bool, link_timeout: float, stale_timeout: float, poll_window: float = 0.0,
                 poll_clock: Callable[[], float] = time.monotonic):
        """`poll_window` (s, lockstep): after a state, `poll` keeps reading this long for the next
        one (at most BUSY_SLICE in all) before it returns to the event loop's sleep. `poll_clock`
        times the window and the slice (a test's own clock; time.monotonic)."""
        self.transport: Transport | None = None    # set by `attach` once the link is opened
        self.poll_window = poll_window if lockstep else 0.0
        self._poll_clock = poll_clock
        self._window = PollWindow(self.poll_window, poll_clock) if self.poll_window > 0.0 else None
        self._wall = wall
        self.state_input = state_input
        self.lockstep = lockstep
        self.link_watchdog = Watchdog(wall, link_timeout)
        self.stale_watchdog = Watchdog(clock, stale_timeout)
        self.on_state: OnState | None = None      # the supervisor's rules, before the loops
        self.on_lockstep: Callable[[float], None] | None = None   # the lockstep scheduler's notify_state
        self.hold: Callable[[StateFrame], ActuatorFrame] | None = None   # the zero-output answer
        self._frame: StateFrame | None = None      # latest accepted state
        self._answered_usec: int | None = None
        self._last_answer: ActuatorFrame | None = None
        self._fd: int | None = None
        self._watching = False                    # read through asyncio's add_reader (not busy-polled)
        self.answers = 0                          # frames answered (status line's loop rate)

    # -- VehicleView ------------------------------------------------------------------------------
    @property
    def frame(self) -> StateFrame | None:
        return self._frame

    def link_age(self) -> float:
        return self.link_watchdog.age()

    def state_age(self) -> float:
        return self.stale_watchdog.age()

    def set_timeouts(self, link_timeout: float, stale_timeout: float) -> None:
        """New failsafe timeouts (FS_LINK_TMO, FS_STALE_TMO)."""
        self.link_watchdog.timeout = link_timeout
        self.stale_watchdog.timeout = stale_timeout

    @property
    def stats(self) -> dict[str, int]:
        """The transport's own counters (malformed frames, foreign systems)."""
        return dict(self.transport.stats) if self.transport is not None else {}

    @property
    def malformed(self) -> int:
        """The transport's count of malformed frames (the log's column), without copying `stats`."""
        return self.transport.stats.get("malformed", 0) if self.transport is not None else 0

    # -- frames in ----------------------------------------------------------------------------------
    def attach(self, transport: Transport) -> None:
        self.transport = transport

    def watch(self) -> None:
        """Read the transport from the running event loop whenever it is readable."""
        self._watching = True
        self._watch(self.transport.fileno())

    async def spin(self, stop: asyncio.Event) -> None:
        """Busy-poll (--busy-poll): read the transport in a tight loop that yields the CPU
        between reads (sched_yield), and to the event loop (GCS links, housekeeping) every
        BUSY_SLICE s, until `stop` is set."""
        clock = time.perf_counter
        poll = self.poll
        yield_cpu = os.sched_yield      # an idle core returns at once; a loaded one runs the vehicle meanwhile
        while not stop.is_set():
            end = clock() + BUSY_SLICE
            while clock() < end:
                poll()
                yield_cpu()
            await asyncio.sleep(0)

    def unwatch(self) -> None:
        self._watching = False
        if self._fd is not None:
            asyncio.get_running_loop().remove_reader(self._fd)
            self._fd = None

    def _watch(self, fd: int | None) -> None:
        loop = asyncio.get_running_loop()
        if self._fd is not None:
            loop.remove_reader(self._fd)
        self._fd = fd
        if fd is not None:
            loop.add_reader(fd, self.poll)

    def poll(self, resume: bool = False) -> None:
        """Take every frame readable now. Also called from housekeeping while the link is silent:
        the transport sends its keep-alive from recv (MAVLink HEARTBEAT, 1 Hz), so a udpin vehicle
        that starts after us (or restarts) learns our address. In lockstep with a poll window it
        keeps reading for the window after each state, so the next one, due as soon as the vehicle
        has stepped, is taken without the event loop's sleep and wake-up. When BUSY_SLICE ends
        inside a window the event loop gets one turn and the window goes on in a new call
        (`resume`) rather than sleeping, which over Zenoh would hand the next frame to a thread."""
        transport = self.transport
        take = functools.partial(transport.recv, 0.0)
        frame = take()
        waiting = resume and self._window is not None   # for the next state, in a window
        slice_end = None
        cut = False
        while frame is not None or waiting:
            if frame is not None:
                if isinstance(frame, StateFrame):
                    self._on_frame(frame)
                frame = take()
                waiting, resume = self._window is not None, False
                continue
            slice_end = slice_end or self._poll_clock() + BUSY_SLICE
            frame = self._window.wait(take, slice_end, resume)
            if frame is None:
                cut = self._poll_clock() >= slice_end
                break
        if cut and self._watching:
            asyncio.get_running_loop().call_soon(self._poll_on)
        else:
            transport.before_wait()
        fd = transport.fileno()
        if self._watching and fd != self._fd:  # tcpin: the listening socket became the accepted connection
            self._watch(fd)

    def _poll_on(self) -> None:
        if self._watching:
            self.poll(resume=True)

    def _on_frame(self, frame: StateFrame) -> None:
        verdict, frame = self.state_input.classify(frame, self._wall.now())
        if frame is None:
            return
        self.link_watchdog.feed()
        if verdict is Verdict.DUPLICATE:
            if self.lockstep and self._last_answer is not None and self._answered_usec == frame.time_usec:
                self.send(self._last_answer)   # the vehicle did not get our answer: repeat it
            return
        new_epoch = verdict is Verdict.NEW_EPOCH
        previous = self._frame
        gap = None if previous is None or new_epoch else (frame.time_usec - previous.time_usec) * 1e-6
        if new_epoch:
            self.stale_watchdog.reset()
        self._frame = frame
        self.stale_watchdog.feed()
        if self.on_state is not None:
            self.on_state(frame, new_epoch, gap)
        if self.lockstep:
            if self.on_lockstep is not None:
                self.on_lockstep(frame.time_usec * 1e-6)
            if self._answered_usec != frame.time_usec:
                # No loop was due at this frame: answer with the held command (zero-order hold).
                held = self._last_answer or self.hold(frame)
                self.answer(frame, ActuatorFrame(frame.time_usec, held.thrust, held.torque, held.armed))

    # -- frames out ---------------------------------------------------------------------------------
    def send(self, frame: ActuatorFrame) -> None:
        try:
            self.transport.send(frame)
        except OSError as exc:
            log.debug("send failed: %s", exc)

    def answer(self, state: StateFrame, out: ActuatorFrame) -> None:
        """Send the answer to `state` and remember it (lockstep re-sends and zero-order hold)."""
        self.send(out)
        self._answered_usec = state.time_usec
        self._last_answer = out
        self.answers += 1

    def send_zero(self, armed: bool) -> None:
        """Zero thrust and torque, stamped with the latest state (link lost, shutdown)."""
        if self._frame is not None:
            self.send(ActuatorFrame(self._frame.time_usec, 0.0, np.zeros(3), armed))

    def close(self) -> None:
        self.unwatch()
        if self.transport is not None:
            self.transport.close()
