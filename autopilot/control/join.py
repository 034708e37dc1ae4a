"""Join manoeuvre: a smooth virtual reference from where the vehicle is to the reference.

Why: the law of Proposition 2 is almost globally stable in theory, but from a large initial
error its thrust and torques saturate for tens of seconds, and on some perturbed vehicles the
heading swings past 90° from v̄_r, α_r (34) changes sign and the law settles on its second,
tail-first equilibrium (docs/controller.md). PX4 and ArduSub do not hand a far-away setpoint
to their position loops either: they plan a path from the current position. Here the law
tracks ξ_v = ξ_r + e(t) instead of ξ_r, where the offset e starts at the error seen when the
join starts and goes to zero along a jerk-limited closing profile:

    e(t) = ê₀ (D − s(t)) + w(t),     D = |e₀|, ê₀ = e₀ / D
    w(t) = (c₁ t + c₂ t² + c₃ t³) exp(−t/τ)

s(t) is the distance closed: from an initial closing speed ṡ(0) to the closing speed `speed`
and down to zero with smooth quintic ramps of `ramp` seconds, so ξ_v(0) = ξ_r(0) + e₀; w
bends the virtual velocity v_r + ė from what it was when the join started to the closing
velocity within a few τ (c₁, c₂, c₃ match ė, ë, e⃛ there). Once e = 0 the law tracks ξ_r
itself. e is C³ (ξ_v, v_v, a_v, j_v feed the law like any reference).

This module is the closing leg; the turn leg that comes first on a vehicle facing the wrong
way (autopilot.control.turn) and the sequence of the two (autopilot.control.rejoin) are
beside it. Started straight from the vehicle (no turn leg), e₀ = ξ(0) − ξ_r(0), ṡ(0) = 0 and
w = w₀ t exp(−t/τ) with w₀ = v(0) + c r₁(0) − v_r(0): the virtual velocity starts at the
vehicle's own plus `lead` along its axis (issue 6's join). Pure functions (numba), no clocks:
the elapsed time lives in the controller state.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.layout import Layout
from autopilot.geometry import norm


CLIMB_MAX_DEG = 15.0
"""Default climb limit of the virtual path, deg (as the mission envelope's max_climb_angle_deg)."""


class JoinParams(NamedTuple):
    """Options of the start and rejoin strategy (config table [join]): the closing leg (this
    module) and the turn leg before it (autopilot.control.turn; turn_rate = 0: none)."""

    enabled: bool = False
    speed: float = 1.0       # m/s, closing speed of the offset (relative to the reference)
    ramp: float = 5.0        # s, time of each smooth ramp of the closing speed
    tau: float = 3.0         # s, time constant of the velocity blend w(t)
    lead: float = 0.5        # m/s, c: initial speed of ξ_v ahead of the vehicle along r₁
    turn_rate: float = 0.0   # rad/s, bound on the turn leg's rate of turn; 0: no turn leg
    turn_speed: float = 1.0  # m/s, largest speed of the virtual reference while it turns
    turn_share: float = 0.5  # share of the yaw/pitch torque limit the turn's Munk moment may take
    turn_ramp: float = 2.0   # s, shortest ramp of the turn rate and of the turn's speed change
    climb_max: float = math.radians(CLIMB_MAX_DEG)  # rad, largest climb or dive angle of the virtual path
    speed_min: float = 0.5   # m/s, slowest virtual reference (a vehicle ahead of the reference waits)
    speed_max: float = 2.0   # m/s, fastest virtual reference while it closes (after a turn leg)
    rejoin_distance: float = 0.0  # m, a vehicle this far behind ξ_v is joined again from where it is; 0: never
    final_turn_rate: float = 0.0  # rad/s, bound on the rate of turn of the closing leg's last ramp; 0: the turn leg's


_P = Layout.of(JoinParams).indices()


@njit(cache=True, inline="always")
def read_join(B):
    """The JoinParams packed in the block B (PARAMS' "join" block)."""
    return JoinParams(enabled=B[_P.enabled] != 0.0, speed=B[_P.speed], ramp=B[_P.ramp], tau=B[_P.tau],
                      lead=B[_P.lead], turn_rate=B[_P.turn_rate], turn_speed=B[_P.turn_speed],
                      turn_share=B[_P.turn_share], turn_ramp=B[_P.turn_ramp], climb_max=B[_P.climb_max],
                      speed_min=B[_P.speed_min], speed_max=B[_P.speed_max],
                      rejoin_distance=B[_P.rejoin_distance], final_turn_rate=B[_P.final_turn_rate])


TAU_SPAN = 25.0
"""w(t) is dropped after TAU_SPAN·τ (|w| < 1e-6 (|c₁|τ + |c₂|τ² + |c₃|τ³) there)."""


@njit(cache=True)
def ramp_shape(x):
    """S(x) = 6x⁵ − 15x⁴ + 10x³ on [0, 1], its integral from 0 and two derivatives: S, S′ and
    S″ vanish at both ends, so a speed ramped with S has continuous acceleration and jerk."""
    S = x * x * x * (10.0 + x * (-15.0 + 6.0 * x))
    I = x * x * x * x * (2.5 + x * (-3.0 + x))
    dS = 30.0 * x * x * (1.0 - x) * (1.0 - x)
    ddS = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return I, S, dS, ddS


RAMP_PEAK_SLOPE = 1.875
"""max S′ (at x = 1/2): a ramp of height h over T seconds changes at most 1.875 h / T."""


@njit(cache=True)
def closing_profile(t, D, speed, ramp, v0=0.0, ramp_down=0.0):
    """s(t), ṡ, s̈, s⃛ and the duration: D closed starting at speed v0 ≥ 0, ramped to `speed`,
    held, and ramped down to zero, each ramp a quintic of `ramp` seconds (the last one of
    `ramp_down` if that is longer). A D too short for both ramps lowers the held speed (to
    D/ramp from rest); shorter still than the ramp down from v0 alone, the ramp down is
    shortened to 2D/v0."""
    v = speed
    r1 = ramp
    r3 = max(ramp, ramp_down)
    d1 = 0.5 * r1 * (v0 + v)                   # distance of the first ramp
    if D < d1 + 0.5 * r3 * v:
        v = (D - 0.5 * r1 * v0) / (0.5 * (r1 + r3))
        if v < 0.0:                            # no first ramp: from v0 straight down
            v, r1, d1, r3 = v0, 0.0, 0.0, 2.0 * D / v0
        else:
            d1 = 0.5 * r1 * (v0 + v)
    T_c = (D - d1 - 0.5 * r3 * v) / v if v > 0.0 else 0.0
    T_c = max(T_c, 0.0)
    T_end = r1 + T_c + r3
    if t <= 0.0 or v <= 0.0:
        return 0.0, v0 if v > 0.0 else 0.0, 0.0, 0.0, T_end
    if t >= T_end:
        return D, 0.0, 0.0, 0.0, T_end
    if t < r1:
        I, S, dS, ddS = ramp_shape(t / r1)
        dv = v - v0
        return (v0 * t + dv * r1 * I, v0 + dv * S, dv / r1 * dS, dv / (r1 * r1) * ddS, T_end)
    if t < r1 + T_c:
        return d1 + v * (t - r1), v, 0.0, 0.0, T_end
    x = (t - r1 - T_c) / r3
    I, S, dS, ddS = ramp_shape(x)
    return (d1 + v * T_c + v * r3 * (x - I), v * (1.0 - S), -v / r3 * dS, -v / (r3 * r3) * ddS, T_end)


@njit(cache=True)
def blend_coefficients(W1, W2, W3, tau):
    """c₁, c₂, c₃ of w(t) = (c₁t + c₂t² + c₃t³) e^(−t/τ) with ẇ(0) = W1, ẅ(0) = W2, w⃛(0) = W3
    (w(0) = 0 always): the velocity, acceleration and jerk the blend starts from."""
    c1 = W1.copy()
    c2 = 0.5 * (W2 + 2.0 * c1 / tau)
    c3 = (W3 + 6.0 * c2 / tau - 3.0 * c1 / (tau * tau)) / 6.0
    return c1, c2, c3


@njit(cache=True)
def join_offset(t, e0, c1, c2, c3, s0_dot, speed, ramp, tau, ramp_down=0.0):
    """e(t), ė, ë, e⃛ of the module docstring and whether the join is over at t."""
    D = norm(e0)
    e_hat = e0 / D if D > 1e-9 else np.zeros(3)
    s, s_d, s_dd, s_ddd, T_end = closing_profile(t, D, speed, ramp, s0_dot if D > 1e-9 else 0.0, ramp_down)
    e = e_hat * (D - s)
    e_d = -e_hat * s_d
    e_dd = -e_hat * s_dd
    e_ddd = -e_hat * s_ddd
    if t < TAU_SPAN * tau:
        x = t / tau
        k = math.exp(-x)
        t2 = t * t
        P = c1 * t + c2 * t2 + c3 * (t2 * t)                  # w = P e^(−x)
        P_d = c1 + 2.0 * t * c2 + 3.0 * t2 * c3
        P_dd = 2.0 * c2 + 6.0 * t * c3
        P_ddd = 6.0 * c3
        e = e + P * k
        e_d = e_d + (P_d - P / tau) * k
        e_dd = e_dd + (P_dd - 2.0 * P_d / tau + P / (tau * tau)) * k
        e_ddd = e_ddd + (P_ddd - 3.0 * P_dd / tau + 3.0 * P_d / (tau * tau) - P / (tau * tau * tau)) * k
    done = t >= T_end and t >= TAU_SPAN * tau
    return e, e_d, e_dd, e_ddd, done
