"""Join manoeuvre: a smooth virtual reference from where the vehicle is to the reference.

Why: the law of Proposition 2 is almost globally stable in theory, but from a large initial
error its thrust and torques saturate for tens of seconds, and on some perturbed vehicles the
heading swings past 90° from v̄_r, α_r (34) changes sign and the law settles on its second,
tail-first equilibrium (docs/controller.md). PX4 and ArduSub do not hand a far-away setpoint
to their position loops either: they plan a path from the current position. Here the law
tracks ξ_v = ξ_r + e(t) instead of ξ_r, where the offset e starts at the error seen when the
controller engages and goes to zero along a jerk-limited closing profile:

    e(t) = ê₀ (D − s(t)) + w(t),     D = |e₀|, ê₀ = e₀ / D
    w(t) = w₀ t exp(−t/τ),           w₀ = v(0) + c r₁(0) − v_r(0)

s(t) is the distance closed at the closing speed `speed` (smooth quintic ramps of `ramp`
seconds), so ξ_v(0) = ξ(0); w bends the virtual velocity v_r + ė from v(0) + c r₁ (ahead
of the vehicle along its axis, so α_r < 0: forward flight) to v_r within a few τ. With the
error kept small the law stays unsaturated and on its forward equilibrium; once e = 0 it
tracks ξ_r itself. e is C³ (ξ_v, v_v, a_v, j_v feed the law like any reference). Pure
functions (numba), no clocks: the elapsed time lives in the controller state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.layout import Layout


class JoinParams(NamedTuple):
    """Options of the join manoeuvre (config table [join])."""

    enabled: bool = False
    speed: float = 1.0       # m/s, closing speed of the offset (relative to the reference)
    ramp: float = 5.0        # s, time of each smooth ramp of the closing speed
    tau: float = 3.0         # s, time constant of the initial-velocity blend w(t)
    lead: float = 0.5        # m/s, c: initial speed of ξ_v ahead of the vehicle along r₁


_P = Layout.of(JoinParams).indices()


@njit(cache=True)
def read_join(B):
    """The JoinParams packed in the block B (PARAMS' "join" block)."""
    return JoinParams(enabled=B[_P.enabled] != 0.0, speed=B[_P.speed], ramp=B[_P.ramp], tau=B[_P.tau],
                      lead=B[_P.lead])


TAU_SPAN = 15.0
"""w(t) is dropped after TAU_SPAN·τ (|w| < 5e-5 |w₀| τ there)."""


@njit(cache=True)
def _ramp(x):
    """S(x) = 6x⁵ − 15x⁴ + 10x³ on [0, 1], its integral and two derivatives."""
    S = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    I = x * x * x * x * (2.5 + x * (-3.0 + x))
    dS = 30.0 * x * x * (1.0 - x) * (1.0 - x)
    ddS = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return I, S, dS, ddS


@njit(cache=True)
def closing_profile(t, D, speed, ramp):
    """s(t), ṡ, s̈, s⃛: D closed at `speed` with quintic ramps; the speed is lowered for a short
    D so that the two ramps alone cover it. Returns the duration too."""
    v = speed
    if D < speed * ramp:
        v = D / ramp
    T_p = D / v - ramp if v > 0.0 else 0.0
    T_end = 2.0 * ramp + T_p
    if t <= 0.0 or v <= 0.0:
        return 0.0, 0.0, 0.0, 0.0, T_end
    if t >= T_end:
        return D, 0.0, 0.0, 0.0, T_end
    if t < ramp:
        I, S, dS, ddS = _ramp(t / ramp)
        return v * ramp * I, v * S, v / ramp * dS, v / (ramp * ramp) * ddS, T_end
    if t < ramp + T_p:
        return 0.5 * v * ramp + v * (t - ramp), v, 0.0, 0.0, T_end
    I, S, dS, ddS = _ramp((t - ramp - T_p) / ramp)
    return (0.5 * v * ramp + v * T_p + v * ramp * ((t - ramp - T_p) / ramp - I), v * (1.0 - S),
            -v / ramp * dS, -v / (ramp * ramp) * ddS, T_end)


@njit(cache=True)
def join_offset(t, e0, w0, speed, ramp, tau):
    """e(t), ė, ë, e⃛ of the module docstring and whether the join is over at t."""
    D = math.sqrt(e0 @ e0)
    s, s_d, s_dd, s_ddd, T_end = closing_profile(t, D, speed, ramp)
    e_hat = e0 / D if D > 1e-9 else np.zeros(3)
    e = e_hat * (D - s)
    e_d = -e_hat * s_d
    e_dd = -e_hat * s_dd
    e_ddd = -e_hat * s_ddd
    if t < TAU_SPAN * tau:
        x = t / tau
        k = math.exp(-x)
        e = e + w0 * (t * k)
        e_d = e_d + w0 * ((1.0 - x) * k)
        e_dd = e_dd + w0 * ((x - 2.0) / tau * k)
        e_ddd = e_ddd + w0 * ((3.0 - x) / (tau * tau) * k)
    done = t >= T_end and t >= TAU_SPAN * tau
    return e, e_d, e_dd, e_ddd, done
