"""Smooth references from a horizontal curvature path, a depth profile and a speed profile.

The horizontal path is parameterised by arc length s and built from straights, circular
arcs and curvature *transitions* κ(σ) = κa + (κb − κa) S3(σ/L), S3 = 3x² − 2x³: curvature is
continuous and its derivative too, so acceleration (v²κ) is continuous and jerk (v³κ')
continuous and bounded. Depth z(s) changes along blended-linear ramps (slope blended in
and out with the quintic S5, so z''' and the jerk stay continuous), and the speed u(t) = ṡ changes along quintic smootherstep
transitions (u̇, ü continuous). With ξ(s) = (x, y, z):

    v = ξ' u,   v̇ = ξ'' u² + ξ' u̇,   v̈ = ξ''' u³ + 3 ξ'' u u̇ + ξ' ü

ξ' = (cos ψ, sin ψ, z'),  ξ'' = (−κ sin ψ, κ cos ψ, z''),
ξ''' = (−κ' sin ψ − κ² cos ψ, κ' cos ψ − κ² sin ψ, z''')   (ψ heading from north, NED).
Positions on transitions are integrated by 24-point Gauss–Legendre (heading is a quartic
in σ there), straights and arcs in closed form; every derivative is analytic.
"""

from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from autopilot.control.reference import ReferenceSample

_GL_X, _GL_W = np.polynomial.legendre.leggauss(24)


def s3(x: float) -> float:
    return x * x * (3.0 - 2.0 * x)


def s3_d(x: float) -> float:
    return 6.0 * x * (1.0 - x)


def s3_dd(x: float) -> float:
    return 6.0 - 12.0 * x


def s3_int(x: float) -> float:
    """∫₀ˣ S3."""
    return x ** 3 - 0.5 * x ** 4


def s5(x: float) -> float:
    """Quintic smootherstep: first and second derivatives vanish at both ends."""
    return x ** 3 * (10.0 - 15.0 * x + 6.0 * x * x)


def s5_d(x: float) -> float:
    return 30.0 * x * x * (1.0 - x) ** 2


def s5_dd(x: float) -> float:
    return 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)


def s5_int(x: float) -> float:
    """∫₀ˣ S5 (= 1/2 at 1, like S3)."""
    return x ** 4 * (2.5 - 3.0 * x + x * x)


def wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@dataclass(frozen=True)
class Segment:
    """A piece of horizontal path from pose (x0, y0, ψ0) with curvature going ka → kb over length L
    (ka = kb: straight or arc, closed form; otherwise an S3 transition)."""

    s0: float
    length: float
    x0: float
    y0: float
    psi0: float
    ka: float
    kb: float

    @property
    def is_transition(self) -> bool:
        return self.ka != self.kb

    def _psi(self, sig: np.ndarray | float):
        if not self.is_transition:
            return self.psi0 + self.ka * sig
        L = self.length
        x = np.asarray(sig) / L
        return self.psi0 + self.ka * sig + (self.kb - self.ka) * L * (x ** 3 - 0.5 * x ** 4)

    def at(self, sig: float) -> tuple[float, float, float, float, float]:
        """(x, y, ψ, κ, dκ/ds) at σ from the segment's start."""
        if not self.is_transition:
            k = self.ka
            psi = self.psi0 + k * sig
            if abs(k) < 1e-12:
                return (self.x0 + sig * math.cos(self.psi0), self.y0 + sig * math.sin(self.psi0), psi, 0.0, 0.0)
            return (self.x0 + (math.sin(psi) - math.sin(self.psi0)) / k,
                    self.y0 - (math.cos(psi) - math.cos(self.psi0)) / k, psi, k, 0.0)
        L = self.length
        x = sig / L
        dk = self.kb - self.ka
        kappa = self.ka + dk * s3(x)
        dkappa = dk * s3_d(x) / L
        psi = float(self._psi(sig))
        if sig == 0.0:
            return self.x0, self.y0, psi, kappa, dkappa
        nodes = 0.5 * sig * (_GL_X + 1.0)
        ph = self._psi(nodes)
        half = 0.5 * sig
        return (self.x0 + half * float(_GL_W @ np.cos(ph)), self.y0 + half * float(_GL_W @ np.sin(ph)),
                psi, kappa, dkappa)

    def end(self) -> tuple[float, float, float]:
        x, y, psi, _, _ = self.at(self.length)
        return x, y, psi


class HorizontalPath:
    """Segments laid end to end from a start pose; the last one may be infinite (a loiter)."""

    def __init__(self, x: float, y: float, psi: float, kappa: float = 0.0):
        self.segments: list[Segment] = []
        self._starts: list[float] = []
        self.x, self.y, self.psi, self.kappa = float(x), float(y), float(psi), float(kappa)
        self.start = (self.x, self.y, self.psi)
        self.length = 0.0

    def add(self, length: float, kb: float | None = None) -> None:
        """Extend by `length` m with curvature going from the current value to `kb` (default: keep it)."""
        if self.length == math.inf:
            raise ValueError("the path already ends in an endless segment")
        kb = self.kappa if kb is None else float(kb)
        if length <= 0.0:
            if kb != self.kappa:
                raise ValueError("a curvature change needs a positive length")
            return
        seg = Segment(self.length, float(length), self.x, self.y, self.psi, self.kappa, kb)
        self.segments.append(seg)
        self._starts.append(self.length)
        self.length += length
        self.kappa = kb
        if length != math.inf:
            self.x, self.y, self.psi = seg.end()

    def at(self, s: float) -> tuple[float, float, float, float, float]:
        if s <= 0.0 or not self.segments:
            x, y, psi = self.start
            k0 = self.segments[0].ka if self.segments else self.kappa
            if s < 0.0:       # before the start: the tangent line (only before a plan starts)
                return x + s * math.cos(psi), y + s * math.sin(psi), psi, 0.0, 0.0
            return x, y, psi, k0, self.segments[0].at(0.0)[4] if self.segments else 0.0
        i = bisect.bisect_right(self._starts, s) - 1
        seg = self.segments[i]
        sig = s - seg.s0
        if sig > seg.length:    # past a finite end: keep going straight (never for built plans)
            x, y, psi = seg.end()
            d = sig - seg.length
            return x + d * math.cos(psi), y + d * math.sin(psi), psi, 0.0, 0.0
        return seg.at(sig)


class DepthProfile:
    """z(s) piecewise: constant, then blended-linear ramps (s0, s1, z0 → z1), non-overlapping.
    On a ramp the slope is g·w(σ), w rising 0 → 1 by S5 over b, 1, falling by S5 over b: g = Δz/(D − b)."""

    def __init__(self, z0: float, blend: float):
        self.z0 = float(z0)
        self.blend = float(blend)
        self.ramps: list[tuple[float, float, float, float, float]] = []  # (s0, s1, z0, z1, b)
        self.end_s = -math.inf
        self.z_end = self.z0

    def add(self, s0: float, s1: float, z1: float) -> None:
        if s0 < self.end_s - 1e-9 or s1 < s0:
            raise ValueError("depth ramps must follow each other")
        dz = z1 - self.z_end
        if abs(dz) > 1e-9:
            D = s1 - s0
            if D <= 0:
                raise ValueError("a depth change needs a positive length")
            self.ramps.append((s0, s1, self.z_end, z1, min(0.5 * D, self.blend)))
            self.end_s = s1
        self.z_end = float(z1)

    def max_slope(self) -> float:
        return max((abs(z1 - z0) / ((s1 - s0) - b) for s0, s1, z0, z1, b in self.ramps), default=0.0)

    def at(self, s: float) -> tuple[float, float, float, float]:
        """(z, z', z'', z''') at s."""
        z = self.z0
        for s0, s1, z0, z1, b in self.ramps:
            if s < s0:
                return z, 0.0, 0.0, 0.0
            if s >= s1:
                z = z1
                continue
            D = s1 - s0
            g = (z1 - z0) / (D - b)
            sig = s - s0
            if sig < b:
                x = sig / b
                W, w, w1, w2 = b * s5_int(x), s5(x), s5_d(x) / b, s5_dd(x) / b ** 2
            elif sig > D - b:
                x = (D - sig) / b
                W, w, w1, w2 = (D - b) - b * s5_int(x), s5(x), -s5_d(x) / b, s5_dd(x) / b ** 2
            else:
                W, w, w1, w2 = 0.5 * b + (sig - b), 1.0, 0.0, 0.0
            return z0 + g * W, g * w, g * w1, g * w2
        return z, 0.0, 0.0, 0.0




class SpeedProfile:
    """u(t) = ṡ: constant between quintic transitions placed where the path reaches given s."""

    def __init__(self, u0: float, accel: float, min_duration: float = 2.0):
        self.u0 = float(u0)
        self.accel = float(accel)
        self.min_duration = min_duration
        self.changes: list[tuple[float, float, float, float, float]] = []  # (t0, s0, ua, ub, tau)
        self._t_end, self._s_end, self.u_end = 0.0, 0.0, self.u0

    def change_length(self, ua: float, ub: float) -> float:
        """Arc length a change from speed ua to ub takes."""
        return 0.5 * (ua + ub) * self._duration(ua, ub)

    def _duration(self, ua: float, ub: float) -> float:
        return max(abs(ub - ua) / self.accel, self.min_duration)

    def change_at(self, s: float, u: float) -> None:
        """From arc length s (or when the last change ends, if later) go to speed u."""
        u = float(u)
        if abs(u - self.u_end) < 1e-12:
            return
        t, s_cur, ua = self._t_end, self._s_end, self.u_end
        if s > s_cur:
            t += (s - s_cur) / ua
            s_cur = s
        tau = self._duration(ua, u)
        self.changes.append((t, s_cur, ua, u, tau))
        self._t_end, self._s_end, self.u_end = t + tau, s_cur + 0.5 * (ua + u) * tau, u
        self._t0s = [c[0] for c in self.changes]

    @property
    def speeds(self) -> list[float]:
        return [self.u0] + [c[3] for c in self.changes]

    def at(self, t: float) -> tuple[float, float, float, float]:
        """(s, u, u̇, ü) at t ≥ 0 (before 0: constant initial speed)."""
        if not self.changes or t < self.changes[0][0]:
            return self.u0 * t, self.u0, 0.0, 0.0
        i = bisect.bisect_right(self._t0s, t) - 1
        t0, s0, ua, ub, tau = self.changes[i]
        if t >= t0 + tau:
            return s0 + 0.5 * (ua + ub) * tau + ub * (t - t0 - tau), ub, 0.0, 0.0
        x = (t - t0) / tau
        du = ub - ua
        s = s0 + ua * (t - t0) + du * tau * (2.5 * x ** 4 - 3.0 * x ** 5 + x ** 6)
        u = ua + du * s5(x)
        ud = du * 30.0 * x * x * (1.0 - x) ** 2 / tau
        udd = du * 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x) / tau ** 2
        return s, u, ud, udd

    def time_at(self, s: float) -> float:
        """The first time the path reaches arc length s."""
        t_prev, s_prev, u_prev = 0.0, 0.0, self.u0
        for t0, s0, ua, ub, tau in self.changes:
            if s <= s0:
                break
            s1 = s0 + 0.5 * (ua + ub) * tau
            if s <= s1:
                lo, hi = t0, t0 + tau
                for _ in range(60):
                    mid = 0.5 * (lo + hi)
                    if self.at(mid)[0] < s:
                        lo = mid
                    else:
                        hi = mid
                return 0.5 * (lo + hi)
            t_prev, s_prev, u_prev = t0 + tau, s1, ub
        return t_prev + (s - s_prev) / u_prev


class PathReference:
    """A Reference (autopilot.control.reference) over a horizontal path, depth and speed profile;
    plan time 0 is vehicle time `t0`."""

    def __init__(self, path: HorizontalPath, depth: DepthProfile, speed: SpeedProfile, t0: float = 0.0,
                 max_speed: float | None = None):
        """`max_speed`: sup |v_r| when the caller knows it (the speeds flown on each depth ramp);
        otherwise bounded by the fastest speed at the steepest slope."""
        self.path, self.depth, self.speed, self.t0 = path, depth, speed, float(t0)
        self._min_speed = min(speed.speeds)
        self._max_speed = (max(speed.speeds) * math.sqrt(1.0 + depth.max_slope() ** 2)
                           if max_speed is None else float(max_speed))

    @property
    def max_speed(self) -> float:
        return self._max_speed

    @property
    def min_speed(self) -> float:
        return self._min_speed

    def sample_s(self, t: float) -> float:
        return self.speed.at(t - self.t0)[0]

    def position_at_s(self, s: float) -> np.ndarray:
        x, y, _, _, _ = self.path.at(s)
        return np.array([x, y, self.depth.at(s)[0]])

    def sample(self, t: float) -> ReferenceSample:
        s, u, ud, udd = self.speed.at(t - self.t0)
        x, y, psi, k, kd = self.path.at(s)
        z, z1, z2, z3 = self.depth.at(s)
        c, sn = math.cos(psi), math.sin(psi)
        d1 = np.array([c, sn, z1])
        d2 = np.array([-k * sn, k * c, z2])
        d3 = np.array([-kd * sn - k * k * c, kd * c - k * k * sn, z3])
        return ReferenceSample(np.array([x, y, z]), d1 * u, d2 * u * u + d1 * ud,
                               d3 * u ** 3 + 3.0 * d2 * u * ud + d1 * udd)
