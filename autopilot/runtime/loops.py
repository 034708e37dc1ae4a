"""The scheduler's two callbacks: the outer loop and the inner loop on the latest state.

The outer tick runs the outer loop (for a single-rate controller, its whole step) on the
latest accepted state; the inner tick runs the inner loop and the saturation stage, answers
the state with the actuator frame and writes the tick-log row. Between outer ticks the inner
loop carries Ω_d forward with Ω̇_d (the core does it, given the time since the outer tick).
The supervisor's rules run around them: a stale state stops the output before the tick, a
non-finite command disarms after it.
"""

from __future__ import annotations

import time

import numpy as np

from autopilot.runtime.scheduler import Tick
from autopilot.runtime.tick_log import FAILSAFE_CODES, ROW, TickLogWriter
from autopilot.runtime.vehicle_link import VehicleLink
from autopilot.vehicle.core import ControlCore, TickResult
from autopilot.vehicle.supervisor import Supervisor

_R = ROW.indices()
"""Where each quantity goes in a tick-log row (autopilot.runtime.tick_log.ROW)."""
# ξ, ξ_r, q, V, Ω, T, Γ and the saturation flags are adjacent in a row: they are written by one
# concatenate into the row's buffer; the counters from `active` to the frame counters, by one tuple.
assert (_R.xi.stop, _R.xi_r.stop, _R.q.stop, _R.V.stop) == (_R.xi_r.start, _R.q.start, _R.V.start, _R.Omega.start)
assert (_R.Omega.stop, _R.thrust + 1, _R.torque.stop) == (_R.thrust, _R.torque.start, _R.flags.start)
assert (_R.flags.stop, _R.active + 1, _R.failsafe + 1, _R.work_us + 1, _R.late_us + 1, _R.overruns + 1,
        _R.missed + 1) == (_R.active, _R.failsafe, _R.work_us, _R.late_us, _R.overruns, _R.missed, _R.frames.start)
_VALUES = slice(_R.xi.start, _R.flags.stop)
_COUNTERS = slice(_R.active, _R.frames.stop)
_NO_REFERENCE = np.full(3, np.nan)


class ControlLoops:
    def __init__(self, core: ControlCore, supervisor: Supervisor, link: VehicleLink, scheduler,
                 log: TickLogWriter | None = None):
        self.core = core
        self.supervisor = supervisor
        self.link = link
        self.scheduler = scheduler
        self.log = log
        self._outer_time = 0.0
        self._work_start: float | None = None   # perf_counter at the start of this tick's work
        self._thrust = np.zeros(1)               # T of the row being written, as an array for its concatenate

    def outer(self, tick: Tick) -> None:
        frame = self.link.frame
        if frame is None:
            return
        self._work_start = time.perf_counter()
        self.supervisor.check_state_age()
        self.core.outer_tick(frame, tick.dt)
        self._outer_time = tick.now

    def inner(self, tick: Tick) -> None:
        frame = self.link.frame
        if frame is None:
            return
        if self._work_start is None:
            self._work_start = time.perf_counter()
        self.supervisor.check_state_age()
        result = self.core.inner_tick(frame, tick.dt, since_outer=max(0.0, tick.now - self._outer_time))
        self._answered(frame, result, tick.now, tick.deadline)

    def outer_inner(self, t: float, outer_dt: float, inner_deadline: float, inner_dt: float) -> None:
        """Lockstep, a frame where both loops are due (LockstepScheduler.fuse): `outer` then
        `inner` in one pass, the two loops and the saturation in one compiled call
        (ControlCore.outer_inner_tick)."""
        frame = self.link.frame
        if frame is None:
            return
        self._work_start = time.perf_counter()
        self.supervisor.check_state_age()
        result = self.core.outer_inner_tick(frame, outer_dt, inner_dt)
        self._outer_time = t
        self._answered(frame, result, t, inner_deadline)

    def _answered(self, frame, result: TickResult, now: float, deadline: float) -> None:
        # The answer goes out first: the vehicle steps while the limits and the log row are done
        # (neither changes this answer; what they decide acts from the next tick on).
        self.link.answer(frame, result.frame)
        self.supervisor.after_tick()
        if self.log is not None:
            self._write_row(frame, result, now, deadline)
        self._work_start = None

    def _write_row(self, s, r: TickResult, now: float, deadline: float) -> None:
        row = self.log.row
        row[_R.t] = s.time_usec * 1e-6
        command = r.command
        thrust = self._thrust
        thrust[0] = command.thrust
        np.concatenate((s.xi, r.reference.xi if r.reference is not None else _NO_REFERENCE, s.q, s.V, s.Omega,
                        thrust, command.torque, command.flags), out=row[_VALUES])
        overruns, missed = self.scheduler.counters(1)
        c = self.link.state_input.counters
        # work is wall time on either clock: in lockstep the vehicle clock stands still meanwhile
        row[_COUNTERS] = (float(self.core.active), FAILSAFE_CODES[self.supervisor.failsafe_name],
                          (time.perf_counter() - self._work_start) * 1e6 if self._work_start is not None else 0.0,
                          (now - deadline) * 1e6, overruns, missed,
                          c.lost, c.duplicate, c.out_of_order, c.invalid, c.future, self.link.malformed)
        row[_R.diag] = r.diag.values if r.diag is not None else np.nan
        self.log.commit()
