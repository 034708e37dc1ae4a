"""Validation of the vehicle's state frames, as docs/sim-link.md specifies.

Each frame is classified before the controller sees it:

- **invalid**: a non-finite value, or a quaternion whose norm is off by more than 1e-3 →
  dropped and counted (a norm within tolerance is renormalised);
- **new epoch**: `epoch` (ODOMETRY.reset_counter) changed → the vehicle restarted: counters
  of order restart, the caller resets its controller and mission clock. A clock that went back
  by more than `restart_jump` in the same epoch is a restart too (a vehicle that does not count
  its resets) once RESYNC_FRAMES frames in a row agree with one another, as below (in lockstep,
  the vehicle's re-sends of its first state count); until then each is out of order, so a lone
  stale frame never resets the controller;
- **duplicate**: same time stamp as the last accepted frame → counted; in lockstep it is
  the vehicle re-sending because our answer was lost, so the caller re-sends that answer;
- **out of order**: older than the last accepted frame (same epoch) → dropped and counted;
- **future**: further ahead of the last accepted frame (same epoch) than the vehicle can have
  run — more than `restart_jump` in lockstep (the vehicle steps one period per answer), more
  than the wall time since that frame plus `restart_jump` otherwise → dropped and counted,
  unless it is the RESYNC_FRAMES-th of a run of future frames consistent with one another
  (each no further ahead of the one before than the time between them allows): then the
  vehicle really is that far ahead — we were stalled longer than the socket buffer holds,
  and read old frames before the fresh ones — and it is accepted. A lone frame stamped ahead
  (damaged, forged) never becomes the reference that would lock out the real ones, and a run
  ends when a frame is accepted;
- **accepted**, with `lost` frames counted from the gap to the previous one in periods.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field

import numpy as np
from numba import njit

from autopilot.frames import StateFrame

QUAT_TOLERANCE = 1e-3
RESYNC_FRAMES = 3           # frames in a row that agree: the reference moves forward, or the clock restarted


@njit(cache=True)
def _finite(a) -> bool:
    """Every value a number (np.all(np.isfinite(a)) without the temporary)."""
    for v in a:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def checked_state(xi, q, V, Omega):
    """(valid, renormalised, q to use) of a state frame's values: valid when every value is
    finite and |q| is within QUAT_TOLERANCE of 1; q/|q| when |q| is not exactly 1 (then
    `renormalised`), else q itself. The per-frame arithmetic of `StateInput.classify`, shared
    with the compiled campaign loop (auv_tools/offline/compiled_loop.py)."""
    if not (_finite(xi) and _finite(q) and _finite(V) and _finite(Omega)):
        return False, False, q
    qn = math.sqrt(q @ q)          # |q| of 1e308 is inf: invalid
    if abs(qn - 1.0) > QUAT_TOLERANCE:
        return False, False, q
    if qn != 1.0:
        return True, True, q / qn
    return True, False, q


_FLOAT64 = np.dtype(np.float64)


def _f64(v) -> np.ndarray:
    """A frame's vector as the contiguous, writeable float64 array checked_state is compiled for
    (the transports' already are). Anything else is copied to one, so no other array type ever
    reaches the kernel: a strided or read-only view would compile a second version of it
    mid-flight, seconds of a stalled loop. The dtype is compared with the dtype object:
    `== np.float64` converts the type to a dtype at every call; an equal dtype that is not this
    object (one with metadata) is copied too, to the same values."""
    if type(v) is np.ndarray and v.dtype is _FLOAT64:
        flags = v.flags
        if flags.c_contiguous and flags.writeable:
            return v
    return np.array(v, dtype=np.float64)


class Verdict(enum.Enum):
    ACCEPTED = "accepted"
    NEW_EPOCH = "new_epoch"       # accepted, and the first of a new vehicle epoch
    DUPLICATE = "duplicate"
    OUT_OF_ORDER = "out_of_order"
    FUTURE = "future"             # stamped later than the vehicle can have run
    INVALID = "invalid"


@dataclass
class StateCounters:
    accepted: int = 0
    lost: int = 0
    duplicate: int = 0
    out_of_order: int = 0
    future: int = 0
    invalid: int = 0
    epochs: int = 0

    def as_dict(self) -> dict[str, int]:
        return dict(self.__dict__)


@dataclass
class _Run:
    """The latest of a run of frames that agree with one another, and how many in a row."""

    frame: StateFrame | None = None
    wall: float | None = None
    count: int = 0


@dataclass
class StateInput:
    """Stateful classifier of incoming frames (one per vehicle link)."""

    period: float                       # s, the expected frame period
    restart_jump: float = 1.0           # s, a clock going back this much is a restart
    counters: StateCounters = field(default_factory=StateCounters)
    last: StateFrame | None = None
    last_wall: float | None = None      # wall time the last frame was accepted (when given)
    _ahead: _Run = field(default_factory=_Run)      # future frames since the last accepted one
    _behind: _Run = field(default_factory=_Run)     # frames from a clock restarted in the same epoch

    def classify(self, frame: StateFrame, now: float | None = None) -> tuple[Verdict, StateFrame | None]:
        """(verdict, the frame to use: renormalised quaternion) — None when dropped. `now`: wall
        time (s) of arrival, for the real-time future check."""
        valid, renormalised, q = checked_state(_f64(frame.xi), _f64(frame.q), _f64(frame.V), _f64(frame.Omega))
        if not valid:
            self.counters.invalid += 1
            return Verdict.INVALID, None
        if renormalised:
            frame = StateFrame(frame.time_usec, frame.epoch, frame.xi, q, frame.V, frame.Omega, frame.lockstep)
        last = self.last
        if last is None or frame.epoch != last.epoch:
            return self._accept(frame, now, Verdict.ACCEPTED if last is None else Verdict.NEW_EPOCH)
        if frame.time_usec < last.time_usec - self.restart_jump * 1e6:
            # the clock went back further than any reordering: a restart that kept its epoch, or
            # a stale frame; lockstep re-sends of the vehicle's first state count towards the run
            if self._confirmed(self._behind, frame, now, resends=frame.lockstep):
                return self._accept(frame, now, Verdict.NEW_EPOCH)
            self.counters.out_of_order += 1
            return Verdict.OUT_OF_ORDER, None
        if frame.time_usec == last.time_usec:
            self.counters.duplicate += 1
            return Verdict.DUPLICATE, frame
        if frame.time_usec < last.time_usec:
            self.counters.out_of_order += 1
            return Verdict.OUT_OF_ORDER, None
        if self._beyond(frame, last, self.last_wall, now) and \
                not self._confirmed(self._ahead, frame, now, resends=False):
            self.counters.future += 1
            return Verdict.FUTURE, None
        gap = (frame.time_usec - last.time_usec) * 1e-6 / self.period
        if gap > 1.5:
            self.counters.lost += int(round(gap)) - 1
        return self._accept(frame, now, Verdict.ACCEPTED)

    def _accept(self, frame: StateFrame, now: float | None, verdict: Verdict) -> tuple[Verdict, StateFrame]:
        """`frame` becomes the reference; runs of the frames that disagreed with the old one end."""
        if verdict is Verdict.NEW_EPOCH:
            self.counters.epochs += 1
        self.counters.accepted += 1
        self.last, self.last_wall = frame, now
        if self._ahead.count or self._behind.count:      # (no allocation on the usual frame)
            self._ahead, self._behind = _Run(), _Run()
        return verdict, frame

    def _beyond(self, frame: StateFrame, ref: StateFrame, ref_wall: float | None, now: float | None) -> bool:
        """`frame` further ahead of `ref` than the vehicle can have run since."""
        ahead = (frame.time_usec - ref.time_usec) * 1e-6
        if frame.lockstep:
            return ahead > self.restart_jump
        return now is not None and ref_wall is not None and ahead > (now - ref_wall) + self.restart_jump

    def _confirmed(self, run: _Run, frame: StateFrame, now: float | None, *, resends: bool) -> bool:
        """Count `frame` into `run`, the frames in a row that agree with one another (same epoch,
        later — or the same stamp again when `resends` — and within reach of the one before);
        True when the run is long enough to believe."""
        prev = run.frame
        consistent = prev is not None and prev.epoch == frame.epoch \
            and (frame.time_usec > prev.time_usec or (resends and frame.time_usec == prev.time_usec)) \
            and not self._beyond(frame, prev, run.wall, now)
        run.count = run.count + 1 if consistent else 1
        run.frame, run.wall = frame, now
        return run.count >= RESYNC_FRAMES
