"""The modes' references, and the leg solver and path builder that missions are planned with.

Geometry: the path passes *through* each waypoint. At a waypoint the vehicle turns (curvature
blended in over `transition_length_m` up to 1/min_turn_radius, held, blended out) until it
heads for the next goal, then runs straight: a Dubins-like turn-then-straight leg whose turn
angle is found by a 1-D root search (both directions tried, the shorter taken). A loiter
circle is joined tangentially: the straight ends in a transition into the circle's
curvature, placed in closed form so the vehicle lands on the circle; it leaves the circle
(after its turns) where the exit transition points it at the next goal. Depth changes along
the path with the climb angle bounded; a depth change too steep for its leg (only the first
leg from the vehicle, or the way home, can be: validation rejects the others) finishes later.
"""

from __future__ import annotations

import functools
import math

import numpy as np

from autopilot.guidance.envelope import Envelope
from autopilot.guidance.path import DepthProfile, HorizontalPath, PathReference, Segment, SpeedProfile, wrap


class PlanError(ValueError):
    """The mission cannot be turned into a reference from this start (the message says why)."""


# -- leg solving ----------------------------------------------------------------------------
@functools.lru_cache(maxsize=8192)
def _transition_end(length: float, ka: float, kb: float) -> tuple[float, float, float]:
    """End pose of a curvature transition in its start frame. The leg solver evaluates the same
    few transitions (into and out of the full turn rate) tens of thousands of times per
    mission; each is a Gauss-Legendre quadrature, so they are computed once (a 200-item
    mission planned in 5.5 s on the event loop, stalling the control loop)."""
    return Segment(0.0, length, 0.0, 0.0, 0.0, ka, kb).end()


def _end_pose(x, y, psi, pieces) -> tuple[float, float, float, float]:
    """Pose and length after (length, ka, kb) pieces, without building a path."""
    total = 0.0
    for L, ka, kb in pieces:
        if L <= 0:
            continue
        if ka != kb:
            dx, dy, dpsi = _transition_end(L, ka, kb)
            c, s = math.cos(psi), math.sin(psi)
            x, y, psi = x + c * dx - s * dy, y + s * dx + c * dy, psi + dpsi
        elif abs(ka) < 1e-12:                     # straight (closed form, as Segment.at)
            x, y = x + L * math.cos(psi), y + L * math.sin(psi)
        else:                                     # arc
            end = psi + ka * L
            x, y, psi = x + (math.sin(end) - math.sin(psi)) / ka, y - (math.cos(end) - math.cos(psi)) / ka, end
        total += L
    return x, y, psi, total


def _turn_pieces(dpsi: float, kmax: float, Lt: float):
    """Heading change dpsi (signed) with blended curvature: up, hold, down."""
    sgn = 1.0 if dpsi >= 0 else -1.0
    a = abs(dpsi)
    if a < 1e-12:
        return []
    if a >= kmax * Lt:
        return [(Lt, 0.0, sgn * kmax), ((a / kmax) - Lt, sgn * kmax, sgn * kmax), (Lt, sgn * kmax, 0.0)]
    k = a / Lt
    return [(Lt, 0.0, sgn * k), (Lt, sgn * k, 0.0)]


def _exit_pieces(phi: float, k_loiter: float, Lt: float):
    """Stay on the loiter circle for phi rad, then blend the curvature out."""
    return [(phi / abs(k_loiter), k_loiter, k_loiter), (Lt, k_loiter, 0.0)]


class _PointGoal:
    def __init__(self, p):
        self.p = np.asarray(p, dtype=float)[:2]

    def heading_from(self, x, y):
        dx, dy = self.p[0] - x, self.p[1] - y
        d = math.hypot(dx, dy)
        return (math.atan2(dy, dx), d) if d > 1e-6 else None


class _CircleGoal:
    """Centre, radius, direction; reached by a straight then a transition into κ = ±1/R."""

    def __init__(self, c, radius: float, sgn: float, Lt: float):
        self.c = np.asarray(c, dtype=float)[:2]
        self.k = sgn / radius
        ex, ey, epsi, _ = _end_pose(0.0, 0.0, 0.0, [(Lt, 0.0, self.k)])
        self.off = (ex - math.sin(epsi) / self.k, ey + math.cos(epsi) / self.k)   # centre in the entry frame

    def heading_from(self, x, y):
        dx, dy = self.c[0] - x, self.c[1] - y
        rho2 = dx * dx + dy * dy
        cx, cy = self.off
        if rho2 <= cy * cy:
            return None
        d = math.sqrt(rho2 - cy * cy) - cx
        if d < 0:
            return None
        return math.atan2(dy, dx) - math.atan2(cy, d + cx), d


def _solve_leg(x, y, psi, kappa, goal, env: Envelope):
    """(pieces, straight length) of the shortest turn-then-straight (or exit-then-straight) leg."""
    kmax, Lt = 1.0 / env.min_turn_radius_m, env.transition_length_m
    if abs(kappa) > 1e-12:
        options = [(lambda p: _exit_pieces(p, kappa, Lt))]
    else:
        options = [(lambda p: _turn_pieces(p, kmax, Lt)), (lambda p: _turn_pieces(-p, kmax, Lt))]
    best = None
    for make in options:
        def g(p, make=make):
            ex, ey, epsi, _ = _end_pose(x, y, psi, make(p))
            h = goal.heading_from(ex, ey)
            return math.nan if h is None else wrap(h[0] - epsi)
        grid = np.linspace(0.0, 2.0 * math.pi, 145)
        vals = [g(p) for p in grid]
        for a, b, ga, gb in zip(grid[:-1], grid[1:], vals[:-1], vals[1:]):
            if math.isnan(ga) or abs(ga) > 1.0:
                continue
            if abs(ga) < 1e-12:                           # on the goal's bearing already
                p = a
            elif math.isnan(gb) or abs(gb) > 1.0 or ga * gb > 0.0:
                continue
            else:                                         # the bearing is crossed in [a, b]
                from scipy.optimize import brentq         # here: scipy.optimize is ~0.5 s of every process start

                p = brentq(g, a, b, xtol=1e-13)
            pieces = make(p)
            ex, ey, epsi, L = _end_pose(x, y, psi, pieces)
            h = goal.heading_from(ex, ey)
            if h is not None and abs(wrap(h[0] - epsi)) < 1e-6:
                if best is None or L + h[1] < best[2]:
                    best = (pieces, h[1], L + h[1])
            break
    if best is None:
        raise PlanError("no turn-then-straight path reaches the goal from here")
    return best[0], best[1]


# -- the plan builder -----------------------------------------------------------------------
class PathBuilder:
    """A path (horizontal curvature, depth and speed profiles) built leg by leg from a pose.

    Speeds are commanded horizontally (`speed`, then `speed_from`); `reference` flies them
    slower where the path climbs or dives, so that |v_r| = u √(1 + z'²) stays within the
    envelope's max_speed: a slow-down ends where a depth ramp begins, and the commanded speed
    comes back where it ends."""

    def __init__(self, position, heading: float, env: Envelope, speed: float):
        p = np.asarray(position, dtype=float)
        self.env = env
        self.path = HorizontalPath(p[0], p[1], heading)
        self.depth = DepthProfile(p[2], env.depth_blend_m)
        self._speeds: list[tuple[float, float]] = [(0.0, float(speed))]   # (from arc length s, u)
        self._depth_from = 0.0

    def speed_from(self, s: float, u: float) -> None:
        """Fly horizontal speed u from arc length s on (a DO_CHANGE_SPEED item)."""
        self._speeds.append((float(s), float(u)))

    @property
    def s(self) -> float:
        return self.path.length

    def _apply(self, pieces):
        for L, ka, kb in pieces:
            if L > 0:
                self.path.add(L, kb)

    def depth_to(self, z: float, s_arrive: float) -> None:
        """Reach depth z at s_arrive, or as soon after as the climb angle allows."""
        z = min(max(z, self.env.min_depth_m), self.env.max_depth_m) if z != 0.0 else 0.0
        s0 = self._depth_from
        need = self.env.depth_run(z - self.depth.z_end)
        s1 = max(s_arrive, s0 + need)
        self.depth.add(s0, s1, z)
        self._depth_from = max(s1, s0)

    def to_point(self, p, *, come_around: bool = False) -> None:
        """Turn and run to `p`. A point too close to turn onto from here (inside both turning
        circles, or where the vehicle is) is a PlanError, or with `come_around` is reached after
        running straight on for `min_leg_m` first: a torpedo overshoots and comes back."""
        try:
            pieces, d = _solve_leg(self.path.x, self.path.y, self.path.psi, self.path.kappa, _PointGoal(p), self.env)
        except PlanError:
            if not come_around:
                raise
            self.path.add(self.env.min_leg_m, 0.0)
            pieces, d = _solve_leg(self.path.x, self.path.y, self.path.psi, self.path.kappa, _PointGoal(p), self.env)
        self._apply(pieces)
        self.path.add(d, 0.0)

    def to_circle(self, c, radius: float, sgn: float) -> None:
        goal = _CircleGoal(c, radius, sgn, self.env.transition_length_m)
        pieces, d = _solve_leg(self.path.x, self.path.y, self.path.psi, self.path.kappa, goal, self.env)
        self._apply(pieces)
        self.path.add(d, 0.0)
        self.path.add(self.env.transition_length_m, goal.k)

    def circle_here(self, radius: float, sgn: float) -> None:
        """Blend into a circle from the current pose (a loiter through the current point)."""
        k = sgn / radius
        if abs(self.path.kappa - k) > 1e-12:
            self.path.add(self.env.transition_length_m, k)

    def forever(self) -> None:
        if self.path.kappa == 0.0:
            self.circle_here(self.env.min_turn_radius_m, 1.0)
        self.path.add(math.inf)

    def reference(self, t0: float) -> PathReference:
        speed, top = self._speed_profile()
        return PathReference(self.path, self.depth, speed, t0, max_speed=top)

    def _speed_profile(self) -> tuple[SpeedProfile, float]:
        """The commanded speeds held under each depth ramp's climb speed; (profile, sup |v_r|)."""
        events: dict[float, list[tuple[str, float, float]]] = {}
        for s, u in self._speeds:
            events.setdefault(s, []).append(("speed", u, 0.0))
        for s0, s1, z0, z1, b in self.depth.ramps:
            slope = abs(z1 - z0) / ((s1 - s0) - b)            # the ramp's steepest, between its blends
            events.setdefault(s1, []).append(("level", 0.0, 0.0))
            events.setdefault(s0, []).append(("climb", self.env.climb_speed(slope), slope))
        profile: SpeedProfile | None = None
        command, cap, slope, target, top = 0.0, math.inf, 0.0, 0.0, 0.0
        for s in sorted(events):
            climbs = False
            for kind, value, ramp_slope in sorted(events[s], key=lambda e: e[0] != "level"):
                if kind == "speed":
                    command = value
                elif kind == "level":
                    cap, slope = math.inf, 0.0
                else:
                    cap, slope, climbs = value, ramp_slope, True
            new = min(command, cap)
            top = max(top, new * math.sqrt(1.0 + slope * slope))
            if profile is None:
                profile = SpeedProfile(new, self.env.speed_change_accel)
            elif new != target:
                slow_down_first = climbs and new < target
                profile.change_at(max(0.0, s - profile.change_length(target, new)) if slow_down_first else s, new)
            target = new
        for s0, s1, z0, z1, b in self.depth.ramps:
            u = profile.at(profile.time_at(s0))[1]
            if u * math.sqrt(1.0 + (abs(z1 - z0) / ((s1 - s0) - b)) ** 2) > self.env.max_speed * (1.0 + 1e-9):
                raise PlanError(f"the reference cannot slow to its climb speed before the depth change "
                                f"{s0:.1f} m along the path (a speed change just before it)")
        return profile, top


def clamp_speed(u: float, env: Envelope) -> float:
    return min(max(float(u), env.min_speed), env.max_speed)


# -- builders for the modes -----------------------------------------------------------------
def loiter_at(position, heading: float, envelope: Envelope, radius: float | None = None,
              speed: float | None = None, direction: int = 1, t0: float = 0.0) -> PathReference:
    """LOITER: a circle entered from the current pose (a torpedo cannot hover); direction +1 = clockwise."""
    env = envelope
    radius = max(radius or env.min_turn_radius_m, env.min_turn_radius_m)
    b = PathBuilder(position, heading, env, clamp_speed(speed or env.cruise_speed, env))
    b.circle_here(radius, 1.0 if direction >= 0 else -1.0)
    b.forever()
    return b.reference(t0)


def surface_from(position, heading: float, envelope: Envelope, speed: float | None = None,
                 t0: float = 0.0) -> PathReference:
    """SURFACE: circle while climbing at the maximum climb angle to depth 0, then loiter there."""
    env = envelope
    b = PathBuilder(position, heading, env, clamp_speed(speed or env.cruise_speed, env))
    b.depth_to(0.0, 0.0)
    b.circle_here(env.min_turn_radius_m, 1.0)
    b.forever()
    return b.reference(t0)


def guided_to(position, heading: float, target, envelope: Envelope, speed: float | None = None,
              t0: float = 0.0) -> PathReference:
    """GUIDED position setpoint: turn and run to `target` (NED), then loiter through it. A target
    inside the turning circles is reached by the other turn direction; if none works, loiter here."""
    env = envelope
    target = np.asarray(target, dtype=float)
    b = PathBuilder(position, heading, env, clamp_speed(speed or env.cruise_speed, env))
    try:
        b.to_point(target)
    except PlanError:
        return loiter_at(position, heading, env, speed=speed, t0=t0)
    b.depth_to(target[2], b.s)
    b.forever()
    return b.reference(t0)


def guided_velocity(position, heading: float, velocity, envelope: Envelope, t0: float = 0.0) -> PathReference:
    """GUIDED velocity setpoint: turn onto the course of `velocity` (NED, m/s) and hold it at its
    horizontal speed (clamped to the envelope), climbing/diving at its path angle (clamped) to
    the envelope's depth limit in that direction."""
    env = envelope
    v = np.asarray(velocity, dtype=float)
    vh = math.hypot(v[0], v[1])
    course = math.atan2(v[1], v[0]) if vh > 1e-6 else heading
    u = clamp_speed(vh if vh > 1e-6 else env.min_speed, env)
    b = PathBuilder(position, heading, env, u)
    b._apply(_turn_pieces(wrap(course - heading), 1.0 / env.min_turn_radius_m, env.transition_length_m))
    if abs(v[2]) > 1e-6:
        slope = min(abs(v[2]) / max(vh, 1e-6), env.tan_climb * 0.999)
        z_goal = env.max_depth_m if v[2] > 0 else env.min_depth_m
        dz = abs(z_goal - b.depth.z_end)
        run = dz / slope
        b.depth_to(z_goal, b.s + run + min(run, env.depth_blend_m))
    b.path.add(math.inf)
    return b.reference(t0)
