"""Attitude protection: roll and pitch kept within limits by shaping Ω_d before the torque loop.

Why: a torpedo rolls over not through its roll torque (the roll axis has its own actuator and
the gravity torque restores it, C8) but through the law's yaw and pitch rates: with the nose
up at θ, a body yaw rate r turns into an Euler roll rate r cos φ tan θ (issue 11: pitched 69°
while yawing, 4242:7 rolled to 76°). The Euler rates of a body rate Ω are

    φ̇ = p + tan θ (q sin φ + r cos φ),   θ̇ = q cos φ − r sin φ,   ψ̇ = (q sin φ + r cos φ)/cos θ,

and the directions that change them are independent: p moves φ̇ alone, n_θ = (0, cos φ,
−sin φ) moves θ̇ alone (and leaves φ̇ and ψ̇ as they are). The guard bounds the commanded
Euler rates as a barrier does,

    −k_θ (θ_max + θ) ≤ θ̇_d ≤ k_θ (θ_max − θ),   −k_φ (φ_max + φ) ≤ φ̇_d ≤ k_φ (φ_max − φ),

by moving Ω_d along n_θ, then along e1, only by what exceeds the bound: within the limits and
away from them the law's Ω_d passes unchanged; near a limit the commanded motion towards it
slows to zero at the limit; beyond it (a vehicle launched rolled) the bound becomes a rate
back, at least k (|φ| − φ_max), while the law's roll term λ (39) rights it. The roll gets its
own rate whatever the law asks of pitch and yaw: roll first. Ω̇_d is differentiated along
the measured motion (φ̇, θ̇ from Ω), so the torque loop's feed-forward Ĵ Ω̇_d stays the
derivative of what it tracks. Pure (numba).
"""

from __future__ import annotations

import math

from numba import njit

from autopilot.vec3 import row3, vec3

COS_PITCH_MIN = 0.05
"""cos θ floor in tan θ and its rate (|θ| ≤ 87°): the Euler roll is meaningless beyond."""


@njit(cache=True, inline="always")
def roll_pitch(R):
    """Euler roll φ, pitch θ (ZYX, as the display and the campaigns' roll criterion) from R."""
    g3 = row3(R, 2)                                           # Rᵀe3 = (−sθ, sφ cθ, cφ cθ)
    return math.atan2(g3[1], g3[2]), math.asin(min(max(-g3[0], -1.0), 1.0))


@njit(cache=True, inline="always")
def _excess(rate, x, x_max, k):
    """How far `rate` (ẋ) lies outside the barrier's bounds [−k (x_max + x), k (x_max − x)]
    (0 inside them)."""
    lo, hi = -k * (x_max + x), k * (x_max - x)
    if rate > hi:
        return rate - hi
    if rate < lo:
        return rate - lo
    return 0.0


@njit(cache=True, inline="always")
def attitude_guard(guard, R, Omega, Omega_d, Omega_d_dot):
    """Ω_d and Ω̇_d bounded by the module docstring's barriers (unchanged with both limits 0)."""
    o0, o1, o2 = Omega_d[0], Omega_d[1], Omega_d[2]
    d0, d1, d2 = Omega_d_dot[0], Omega_d_dot[1], Omega_d_dot[2]
    if guard.roll_max <= 0.0 and guard.pitch_max <= 0.0:
        return vec3(o0, o1, o2), vec3(d0, d1, d2)
    phi, theta = roll_pitch(R)
    cp, sp = math.cos(phi), math.sin(phi)
    ct = max(math.cos(theta), COS_PITCH_MIN)
    tt = math.sin(theta) / ct
    p, q, r = Omega[0], Omega[1], Omega[2]
    phi_dot = p + tt * (q * sp + r * cp)                      # measured Euler rates
    theta_dot = q * cp - r * sp
    if guard.pitch_max > 0.0:
        rate = cp * o1 - sp * o2
        rate_dot = -sp * phi_dot * o1 + cp * d1 - cp * phi_dot * o2 - sp * d2
        x = _excess(rate, theta, guard.pitch_max, guard.k_pitch)
        if x != 0.0:
            x_dot = rate_dot + guard.k_pitch * theta_dot      # d/dt of either bound is −k θ̇
            o1 -= x * cp
            o2 += x * sp
            d1 -= x_dot * cp - x * sp * phi_dot
            d2 += x_dot * sp + x * cp * phi_dot
    if guard.roll_max > 0.0:
        yz = o1 * sp + o2 * cp
        yz_dot = d1 * sp + o1 * cp * phi_dot + d2 * cp - o2 * sp * phi_dot
        rate = o0 + tt * yz
        rate_dot = d0 + theta_dot / (ct * ct) * yz + tt * yz_dot
        y = _excess(rate, phi, guard.roll_max, guard.k_roll)
        if y != 0.0:
            o0 -= y
            d0 -= rate_dot + guard.k_roll * phi_dot
    return vec3(o0, o1, o2), vec3(d0, d1, d2)
