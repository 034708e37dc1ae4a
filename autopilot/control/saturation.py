"""The saturation stage: clip thrust and torques to the actuators' limits and say what was clipped.

The flags (−1 clipped low, 0 free, +1 clipped high; order T, Γ1, Γ2, Γ3) feed the inner
loop's anti-windup and the telemetry. For a vehicle with real actuators (a packed actuator
model A, autopilot.control.allocation) the stage then allocates the clipped command to them
and reports what they achieve: the flags mark what the fins and the propeller could not give
at this speed, as well as what the box limits clipped.
"""

from __future__ import annotations

import numpy as np
from numba import njit

from autopilot.control.allocation import N_ACTUATORS, allocate


@njit(cache=True, inline="always")
def clip_axis(value, limit):
    """(clipped value, flag) of one axis."""
    if value > limit:
        return limit, 1
    if value < -limit:
        return -limit, -1
    return value, 0


@njit(cache=True, inline="always")
def saturate(thrust, torque, limits):
    """|T| ≤ T_max, |Γ_i| ≤ Γ_max,i (Section IV). Returns (T, Γ, flags)."""
    flags = np.zeros(4, dtype=np.int8)
    T, flags[0] = clip_axis(thrust, limits.thrust_max)
    Gamma = np.empty(3)
    for i in range(3):
        Gamma[i], flags[i + 1] = clip_axis(torque[i], limits.torque_max[i])
    return T, Gamma, flags


@njit(cache=True)
def saturation_stage(thrust, torque, limits, A, V):
    """(T, Γ, flags, actuators): `saturate`, then, when A holds an actuator model, the
    allocation of (T, Γ) to it at body velocity V. T and Γ are then what the actuators achieve,
    `actuators` their commands (n rpm, four fin angles rad); a torque vehicle (A empty) gets
    the clipped (T, Γ) and zeros. A flag set by the box limits is kept; the others say whether
    the actuators fell short (+1) or over (−1) of the clipped command."""
    T, Gamma, flags = saturate(thrust, torque, limits)
    if A.shape[0] == 0:
        return T, Gamma, flags, np.zeros(N_ACTUATORS)
    T_a, Gamma_a, flags_a, act = allocate(A, T, Gamma, V)
    for i in range(4):
        if flags[i] == 0:
            flags[i] = flags_a[i]
    return T_a, Gamma_a, flags, act
