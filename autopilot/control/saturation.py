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
from autopilot.vec3 import as_vec3, to_array, vec3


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
    """|T| ≤ T_max, |Γ_i| ≤ Γ_max,i (Section IV). Returns (T, Γ, flags), flags a 4-tuple."""
    T, f0 = clip_axis(thrust, limits.thrust_max)
    G0, f1 = clip_axis(torque[0], limits.torque_max[0])
    G1, f2 = clip_axis(torque[1], limits.torque_max[1])
    G2, f3 = clip_axis(torque[2], limits.torque_max[2])
    return T, vec3(G0, G1, G2), (f0, f1, f2, f3)


@njit(cache=True, inline="always")
def store_flags(out, flags):
    """out[0:4] = the 4-tuple of flags."""
    for i in range(4):
        out[i] = flags[i]


@njit(cache=True, inline="always")
def flags_array(flags):
    """The flags as a new int8 array (what leaves the compiled code: ActuatorCommand.flags)."""
    out = np.empty(4, dtype=np.int8)
    store_flags(out, flags)
    return out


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
    T_a, Gamma_a, flags_a, act = allocate(A, T, to_array(Gamma), to_array(V))
    f0, f1, f2, f3 = flags
    return T_a, as_vec3(Gamma_a), (f0 if f0 != 0 else int(flags_a[0]), f1 if f1 != 0 else int(flags_a[1]),
                                   f2 if f2 != 0 else int(flags_a[2]), f3 if f3 != 0 else int(flags_a[3])), act
