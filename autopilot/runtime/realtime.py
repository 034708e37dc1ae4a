"""What the platform offers a real-time autopilot, applied once at start-up ([realtime] of the
configuration, `auv-autopilot --cpu N --rt-priority N`; docs/autopilot.md, "Real time").

On 2 shared cores a 400 Hz loop under the time-sharing policy is descheduled for whole
milliseconds whenever other processes run (docs/BENCHMARKS.md, "Real time: loop timing"):
SCHED_FIFO lets it preempt them as soon as its timer fires, pinning keeps its cache and its
timer on one core, mlockall keeps its pages from being paged out. What the kernel refuses
(SCHED_FIFO without CAP_SYS_NICE or an RLIMIT_RTPRIO, mlockall above RLIMIT_MEMLOCK) is
reported once as a warning and the process runs on without it: a slower loop, not a dead
vehicle. A CPU the process may not run on is a configuration error.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import errno
import os

from autopilot.config import RealTime
from autopilot.runtime.clock import Clock, make_timer
from autopilot.runtime.scheduler import RealTimeScheduler

_MCL_CURRENT, _MCL_FUTURE = 1, 2


class RealTimeError(ValueError):
    """A setting the process cannot have at all (a CPU it may not run on)."""


def _mlockall(flags: int) -> None:
    libc = ctypes.CDLL(ctypes.util.find_library("c"), use_errno=True)
    if libc.mlockall(flags) != 0:
        err = ctypes.get_errno()
        raise OSError(err, os.strerror(err))


def apply(rt: RealTime, *, sched=os, mlockall=_mlockall) -> list[str]:
    """Apply `rt` to this process: what was done, and a line starting "WARNING" for each
    thing the kernel refused (the process runs on without it). RealTimeError for a CPU
    outside the process's allowed set. `sched` (os) and `mlockall` are parameters so tests
    can play a kernel that refuses."""
    lines: list[str] = []
    if rt.cpu >= 0:
        allowed = sched.sched_getaffinity(0)
        if rt.cpu not in allowed:
            raise RealTimeError(f"CPU {rt.cpu} is not one this process may run on "
                                f"({', '.join(map(str, sorted(allowed)))})")
        sched.sched_setaffinity(0, {rt.cpu})
        lines.append(f"pinned to CPU {rt.cpu}")
    if rt.priority > 0:
        policy = sched.SCHED_FIFO if rt.policy == "fifo" else sched.SCHED_RR
        name = f"SCHED_{rt.policy.upper()}"
        try:
            sched.sched_setscheduler(0, policy, sched.sched_param(rt.priority))
            lines.append(f"{name} priority {rt.priority}")
        except OSError as exc:
            why = ("not permitted: it needs CAP_SYS_NICE or an RLIMIT_RTPRIO of at least the priority"
                   if exc.errno == errno.EPERM else exc.strerror or str(exc))
            lines.append(f"WARNING {name} priority {rt.priority} refused ({why}); running on the time-sharing "
                         "policy, where other processes can delay the loops by milliseconds")
    if rt.lock_memory:
        try:
            mlockall(_MCL_CURRENT | _MCL_FUTURE)
            lines.append("memory locked")
        except OSError as exc:
            lines.append(f"WARNING mlockall refused ({exc.strerror or exc}); pages may be paged out")
    return lines


def scheduler(rt: RealTime, clock: Clock) -> tuple[RealTimeScheduler, str | None]:
    """The real-time scheduler `rt` asks for, and a warning when its timer is not available
    here (the asyncio timer is used instead, and a margin below 1 ms then falls short)."""
    timer, fallback = make_timer(rt.timer)
    warning = None
    if fallback is not None:
        warning = f"WARNING {fallback}" + (f"; realtime.spin_margin {rt.spin_margin:g} s is below its 1 ms lateness"
                                           if rt.spin_margin < 1e-3 else "")
    return RealTimeScheduler(clock, spin=rt.spin_margin, timer=timer, busy=rt.busy_spin,
                             gc_freeze=rt.gc_freeze), warning
