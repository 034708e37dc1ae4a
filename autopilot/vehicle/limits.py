"""The vehicle's limits as failsafes: depth, range from home, loss of control.

`LimitMonitor.check(sample)` looks at one control tick — the state it answered, the reference
it flew, home — against `[failsafe]` (autopilot.config.Failsafes) and says which limits trip
now and which breaches have ended. It decides nothing else: the supervisor changes the mode,
tells the ground station and holds the operator's choices while a breach lasts. Pure: no
clock (times are the ticks' vehicle times), no I/O; docs/autopilot.md, "Failsafes and
recovery", is the contract.

The limits (each off when its parameter is 0):
- depth: deeper than `depth_max`, or shallower than `depth_min` while a dive is commanded (the
  reference deeper than `depth_min + dive_margin`, in any mode but SURFACE: a vehicle that
  rose faster than SURFACE's climbing reference is not diving);
- range: farther than `range_max` horizontally from home;
- loss of control: |roll| beyond `roll_max` (judged while |pitch| < ROLL_PITCH_LIMIT, where
  roll is defined), or |ξ̃| more than `xi_growth` above its least value since the track was
  reached. The track is reached once |ξ̃| has stayed below `xi_tracked` for `xi_dwell` s of
  vehicle time; every new reference (a mode, a mission, a GUIDED target, a restart: a new
  `reference_epoch`) starts that watch again, since a new reference legitimately jumps ξ̃.

Latching, as ArduSub does it: a limit trips when its breach begins (while the vehicle flies);
it then stays tripped — latched — until the operator acknowledges by selecting a mode
(`acknowledge`), and it can trip again only after that and after its breach has ended, so
one breach is one trip whatever the action does (a SURFACE that cannot climb out of a
downwelling does not re-trip; a loss of control in SURFACE does not oscillate). Disarming
(`reset`) clears everything.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass

import numpy as np

from autopilot.config import Failsafes
from autopilot.config.schema import PARAM

ROLL_PITCH_LIMIT = math.radians(60.0)
"""Roll (ZYX Euler φ) loses its meaning as the body axis nears the vertical (θ → ±90°, where a
rotation about the axis changes φ by any amount): the roll limit is judged only while
|θ| < 60° (cos θ ≥ 0.5). A vehicle pointing up or down is still watched by depth and |ξ̃|."""


class Limit(enum.Enum):
    """A limit failsafe; its value is the name the status line, the events and the log use."""

    DEPTH = "depth"
    RANGE = "range"
    LOSS_OF_CONTROL = "loss_of_control"


def _mav(key: str) -> str:
    """The MAVLink id of a [failsafe] key, as the operator sets it (FS_DEPTH_MAX, ...)."""
    return PARAM[f"failsafe.{key}"].mavlink


def _distance(a: np.ndarray, b: np.ndarray) -> float:
    """|a − b|: what np.linalg.norm computes for a vector (√(d·d)), without its per-call checks."""
    d = a - b
    return math.sqrt(float(d.dot(d)))


@dataclass(frozen=True)
class Sample:
    """One control tick as the limits see it (SI, NED)."""

    t: float                       # s, vehicle time of the state
    xi: np.ndarray                 # m, ξ
    q: np.ndarray                  # body → NED, scalar first
    xi_r: np.ndarray | None        # m, ξ_r of this tick (None: no reference flown)
    reference_epoch: int           # changes whenever the reference is replaced or restarted
    home: np.ndarray | None        # m, NED (None: not known yet)
    flying: bool                   # armed in a flying mode: only then does a breach trip
    surfacing: bool = False        # SURFACE flies: shallow is where it goes, never a dive


@dataclass(frozen=True)
class Trip:
    limit: Limit
    text: str                      # what was breached, with the value and the parameter


@dataclass(frozen=True)
class Report:
    trips: tuple[Trip, ...] = ()   # limits that trip on this tick
    ended: tuple[Limit, ...] = ()  # tripped limits whose breach ended on this tick, the first time since the trip


_NOTHING = Report()
"""The report of a tick that changes nothing (check_tick; a Report is immutable)."""


class TrackWatch:
    """|ξ̃| once the track is reached, for the loss-of-control limit (see the module doc)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self, epoch: int | None = None) -> None:
        self.epoch = epoch
        self.below_since: float | None = None   # s: since when |ξ̃| < xi_tracked (not yet tracked)
        self.least: float | None = None         # m: least |ξ̃| since tracked (None: not tracked)

    @property
    def tracked(self) -> bool:
        return self.least is not None

    def update(self, t: float, err: float | None, epoch: int, fs: Failsafes) -> float | None:
        """|ξ̃| − its least since tracked (m), or None while the track is not reached."""
        if err is None:
            self.reset()
            return None
        if epoch != self.epoch:
            self.reset(epoch)
        if self.least is None:
            if err >= fs.xi_tracked:
                self.below_since = None
                return None
            if self.below_since is None:
                self.below_since = t
            if t - self.below_since < fs.xi_dwell:
                return None
            self.least = err
        self.least = min(self.least, err)
        return err - self.least


def _roll(w: float, x: float, y: float, z: float) -> float:
    """ZYX roll of the quaternion (w, x, y, z): rot_to_euler(quat_to_rot(q))'s, the same
    operations in the same order over Python floats, with no 3×3 matrix made."""
    return math.atan2(2.0 * (y * z + w * x), 1.0 - 2.0 * (x * x + y * y))


def _pitch(w: float, x: float, y: float, z: float) -> float:
    """ZYX pitch, as `_roll`."""
    return -math.asin(max(-1.0, min(1.0, 2.0 * (x * z - w * y))))


def _breached(fs: Failsafes, xi: np.ndarray, q: np.ndarray, xi_r: np.ndarray | None, home: np.ndarray | None,
              surfacing: bool, growth: float | None) -> dict[Limit, str]:
    """`breaches` over the tick's arrays: scalar tests, and a sentence only for a limit breached."""
    out: dict[Limit, str] = {}
    depth = float(xi[2])
    if fs.depth_max > 0 and depth > fs.depth_max:
        out[Limit.DEPTH] = f"{depth:.2f} m deep, beyond {_mav('depth_max')} {fs.depth_max:g} m"
    elif (fs.depth_min > 0 and xi_r is not None and not surfacing and depth < fs.depth_min
          and xi_r[2] > fs.depth_min + fs.dive_margin):
        out[Limit.DEPTH] = (f"{depth:.2f} m deep while diving to {float(xi_r[2]):.2f} m, above "
                            f"{_mav('depth_min')} {fs.depth_min:g} m")
    if fs.range_max > 0 and home is not None:
        distance = math.hypot(float(xi[0] - home[0]), float(xi[1] - home[1]))
        if distance > fs.range_max:
            out[Limit.RANGE] = f"{distance:.1f} m from home, beyond {_mav('range_max')} {fs.range_max:g} m"
    if fs.roll_max > 0:
        w, x, y, z = q.tolist()
        roll = _roll(w, x, y, z)
        if abs(roll) > fs.roll_max and abs(_pitch(w, x, y, z)) < ROLL_PITCH_LIMIT:
            out[Limit.LOSS_OF_CONTROL] = (f"roll {math.degrees(roll):.1f} deg, beyond {_mav('roll_max_deg')} "
                                          f"{math.degrees(fs.roll_max):g} deg")
    if Limit.LOSS_OF_CONTROL not in out and fs.xi_growth > 0 and growth is not None and growth > fs.xi_growth:
        err = _distance(xi, xi_r)
        out[Limit.LOSS_OF_CONTROL] = (f"tracking error {err:.2f} m, {growth:.2f} m above its least since the track "
                                      f"was reached, beyond {_mav('xi_growth')} {fs.xi_growth:g} m")
    return out


def breaches(s: Sample, fs: Failsafes, growth: float | None) -> dict[Limit, str]:
    """The limits breached by sample `s` (with their sentences); `growth` from TrackWatch."""
    return _breached(fs, s.xi, s.q, s.xi_r, s.home, s.surfacing, growth)


@dataclass
class _State:
    tripped: bool = False          # tripped and not yet ready to trip again
    acked: bool = False            # the operator has selected a mode since the trip
    breached: bool = False         # breached at the last check
    ended: bool = False            # its breach has ended (at least once) since the trip
    order: int = 0                 # when it tripped (the latest latched limit is shown)


class LimitMonitor:
    def __init__(self, failsafes: Failsafes):
        self.failsafes = failsafes
        self.track = TrackWatch()
        self._state: dict[Limit, _State] = {limit: _State() for limit in Limit}
        self._trips = 0
        self.texts: dict[Limit, str] = {}        # the last sentence of each breach
        self._quiet = True                       # nothing tripped or breached (see _settled)

    def check(self, s: Sample) -> Report:
        return self.check_tick(s.t, s.xi, s.q, s.xi_r, s.reference_epoch, s.home, s.flying, s.surfacing)

    def check_tick(self, t: float, xi: np.ndarray, q: np.ndarray, xi_r: np.ndarray | None, reference_epoch: int,
                   home: np.ndarray | None, flying: bool, surfacing: bool = False) -> Report:
        """`check(Sample(t, xi, ...))` without making the Sample, for every control tick: a tick
        that breaches nothing while every limit is at rest changes nothing, so it returns at once."""
        fs = self.failsafes
        err = _distance(xi, xi_r) if xi_r is not None and flying else None
        growth = self.track.update(t, err, reference_epoch, fs)
        now = _breached(fs, xi, q, xi_r, home, surfacing, growth)
        if not now and self._quiet:
            return _NOTHING
        return self._latch(now, flying)

    def _latch(self, now: dict[Limit, str], flying: bool) -> Report:
        """Apply the latching rules (module doc) to the limits breached `now`."""
        self.texts.update(now)
        trips, ended = [], []
        for limit, st in self._state.items():
            breached = limit in now
            if breached and not st.tripped and flying:
                self._trips += 1
                st.tripped, st.acked, st.ended, st.order = True, False, False, self._trips
                trips.append(Trip(limit, now[limit]))
            elif st.tripped and st.breached and not breached and not st.ended:
                st.ended = True
                ended.append(limit)
            if st.tripped and st.acked and not breached:
                st.tripped = False
            st.breached = breached
        self._settled()
        return Report(tuple(trips), tuple(ended))

    def _settled(self) -> None:
        """Note whether every limit is at rest (not tripped, not breached): then a tick that
        breaches nothing changes nothing, which check_tick relies on."""
        self._quiet = not any(st.tripped or st.breached for st in self._state.values())

    def acknowledge(self) -> None:
        """The operator selected a mode: every latched limit is acknowledged; one whose breach
        has ended may trip again at once, one still breached once that breach has ended."""
        for st in self._state.values():
            if st.tripped:
                st.acked = True
                if not st.breached:
                    st.tripped = False
        self._settled()

    def reset(self) -> None:
        """Disarmed: nothing tripped, the track watch from the start."""
        for st in self._state.values():
            st.tripped = st.acked = st.breached = False
        self.track.reset()
        self._quiet = True

    # -- what the supervisor shows -----------------------------------------------------------
    @property
    def latched(self) -> tuple[Limit, ...]:
        """The limits tripped and not yet acknowledged, earliest first."""
        if self._quiet:
            return ()
        states = sorted(((st.order, limit) for limit, st in self._state.items() if st.tripped and not st.acked),
                        key=lambda x: x[0])
        return tuple(limit for _, limit in states)

    @property
    def holding(self) -> tuple[Limit, ...]:
        """The tripped limits whose breach lasts (the operator's choice of mode is restricted)."""
        if self._quiet:
            return ()
        return tuple(limit for limit, st in self._state.items() if st.tripped and st.breached)
