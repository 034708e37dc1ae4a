"""Reference trajectories: ξ_r(t) and the derivatives the controller uses.

The controller needs ξ_r, v_r = ξ̇_r, v̇_r (in f_p (35)) and v̈_r (in the analytic ḟ̄_p
for Ω_γ (23)). Every reference is sampled at the control tick's time and held for the
period (zero-order hold). The paper assumes |v_r| ≥ c_v > 0; `min_speed` states it.
"""

from __future__ import annotations

import math
from typing import NamedTuple, Protocol

import numpy as np
from numba import njit

from autopilot.vec3 import rot as rotate, to_array, vec3


class ReferenceSample(NamedTuple):
    """ξ_r (m), v_r (m/s), v̇_r (m/s²), v̈_r (m/s³), all NED."""

    xi: np.ndarray
    v: np.ndarray
    a: np.ndarray
    j: np.ndarray


class Reference(Protocol):
    def sample(self, t: float) -> ReferenceSample: ...

    @property
    def max_speed(self) -> float: ...

    @property
    def min_speed(self) -> float: ...


class CircleReference:
    """Horizontal circle at constant speed through `origin` at t = 0, heading along `heading`.

    With the defaults it is the paper's ξ_r(t) = [20 sin(t/20), 20(cos(t/20) − 1), 0]:
    it starts at the origin heading north and turns to port (towards −y).
    """

    def __init__(self, radius: float = 20.0, speed: float = 1.0,
                 origin=(0.0, 0.0, 0.0), turn: int = -1, t0: float = 0.0, heading: float = 0.0):
        if radius <= 0 or speed <= 0:
            raise ValueError("a circle needs a positive radius and speed")
        self.radius = float(radius)
        self.speed = float(speed)
        self.omega = speed / radius
        self.origin = np.asarray(origin, dtype=float)
        self.turn = 1 if turn > 0 else -1
        self.t0 = float(t0)
        ch, sh = math.cos(heading), math.sin(heading)
        self._rot = np.array([[ch, -sh, 0.0], [sh, ch, 0.0], [0.0, 0.0, 1.0]])

    @property
    def max_speed(self) -> float:
        return self.speed

    @property
    def min_speed(self) -> float:
        return self.speed

    def sample(self, t: float) -> ReferenceSample:
        return ReferenceSample(*_circle_arrays(self.radius, self.omega, float(self.turn), self.t0,
                                               self.origin, self._rot, t))


@njit(cache=True, inline="always")
def _circle(r, w, s, t0, origin, rot, t):
    """ξ_r, v_r, v̇_r, v̈_r (Vec3) of the circle: along-track r sin θ, cross-track s r (1 − cos θ)."""
    th = w * (t - t0)
    c, sn = math.cos(th), math.sin(th)
    xi = origin + rotate(rot, vec3(r * sn, s * r * (1.0 - c), 0.0))
    v = rotate(rot, vec3(r * w * c, s * r * w * sn, 0.0))
    a = rotate(rot, vec3(-r * w * w * sn, s * r * w * w * c, 0.0))
    j = rotate(rot, vec3(-r * w ** 3 * c, -s * r * w ** 3 * sn, 0.0))
    return xi, v, a, j


@njit(cache=True)
def _circle_arrays(r, w, s, t0, origin, rot, t):
    """_circle's four vectors as arrays, for Python: numba hands an array over faster than the
    Vec3 conversion does."""
    xi, v, a, j = _circle(r, w, s, t0, origin, rot, t)
    return to_array(xi), to_array(v), to_array(a), to_array(j)
