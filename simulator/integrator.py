"""The simulator's one integrator: classical RK4 with the input held over each step.

Every vehicle's dynamics plug-in (simulator.dynamics) is integrated here. A plug-in supplies a
right-hand side `rhs_into(x, u, v_f, P, dx)` over its own state and input vectors, with its
parameters packed in one float64 array P, and registers it under a number in `_rhs_into`
below; its state vector starts with ξ (3, NED position) and q (4, body→NED, scalar first),
which this integrator renormalises after every step, the same way for every vehicle.

(numba cannot cache a kernel that receives another kernel as a value, so the right-hand
sides are chosen by number in one compiled switch rather than passed in.)
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from simulator import paper_physics, remus_physics

PAPER = 0
REMUS100 = 1
KINDS = {"paper": PAPER, "remus100": REMUS100}
"""Dynamics plug-in name → its number in the switch."""


@njit(cache=True)
def _rhs_into(kind, x, u, v_f, P, dx):
    """ẋ of dynamics `kind` into dx."""
    if kind == PAPER:
        paper_physics.rhs_into(x, u, v_f, P, dx)
    elif kind == REMUS100:
        remus_physics.rhs_into(x, u, v_f, P, dx)
    else:
        raise ValueError("unknown dynamics kind")


@njit(cache=True)
def derivative(kind, x, u, v_f, P):
    """ẋ of one state (tests, energy checks)."""
    dx = np.empty(x.shape[0])
    _rhs_into(kind, x, u, v_f, P, dx)
    return dx


@njit(cache=True)
def body_velocity(kind, x, v_f, P):
    """[V; Ω] (6,) of dynamics `kind`: body velocity over ground and rates (the state frame's)."""
    if kind == PAPER:
        return paper_physics.body_velocity(x, v_f, P)
    if kind == REMUS100:
        return remus_physics.body_velocity(x, v_f, P)
    raise ValueError("unknown dynamics kind")


@njit(cache=True)
def integrate(kind, x, u, v_f, P, duration, n_steps):
    """Classical RK4 over `duration` in `n_steps` equal steps, input held (zero-order hold).
    Returns a new array; x is not modified."""
    h = duration / n_steps
    x = x.copy()
    n = x.shape[0]
    k1 = np.empty(n)
    k2 = np.empty(n)
    k3 = np.empty(n)
    k4 = np.empty(n)
    y = np.empty(n)
    for _ in range(n_steps):
        _rhs_into(kind, x, u, v_f, P, k1)
        for i in range(n):
            y[i] = x[i] + 0.5 * h * k1[i]
        _rhs_into(kind, y, u, v_f, P, k2)
        for i in range(n):
            y[i] = x[i] + 0.5 * h * k2[i]
        _rhs_into(kind, y, u, v_f, P, k3)
        for i in range(n):
            y[i] = x[i] + h * k3[i]
        _rhs_into(kind, y, u, v_f, P, k4)
        for i in range(n):
            x[i] += (h / 6.0) * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i])
        # renormalise the attitude each step, one sign (w ≥ 0) as quat_normalize does
        q = math.sqrt(x[3] * x[3] + x[4] * x[4] + x[5] * x[5] + x[6] * x[6])
        if x[3] < 0.0:
            q = -q
        for i in range(3, 7):
            x[i] /= q
    return x


@njit(cache=True)
def integrate_series(kind, x0, t, U, VF, physics_hz, P):
    """States at the times t[0..N-1] under the zero-order-held inputs U[i] on [t[i], t[i+1]),
    with the current VF[i] held on the same interval; row 0 is x0."""
    n = t.shape[0]
    out = np.empty((n, x0.shape[0]))
    out[0] = x0
    x = x0.copy()
    for i in range(n - 1):
        duration = t[i + 1] - t[i]
        steps = max(1, int(math.ceil(duration * physics_hz - 1e-9)))
        x = integrate(kind, x, U[i], VF[i], P, duration, steps)
        out[i + 1] = x
    return out
