"""The turn leg of the start and rejoin strategy: a feasible 3-D turn before the join.

Why: the join (autopilot.control.join) closes the offset to the reference in the reference's
frame, and blends the virtual velocity from the vehicle's to the closing one within a few
seconds. For a vehicle that faces away from where it must go, that blend is a reversal on
the spot, which a torpedo cannot fly: the law then turns the vehicle wherever the apparent
force points, through a steep pitch or a sideslip at speed, and on heavy-Munk vehicles rolls
it over (issue 11: 76° and 113°). The turn leg first turns the virtual reference, from the
vehicle's heading and at its speed, round to the course of the join, at a rate and speed
the vehicle can follow:

    v_v = U(t) d(ψ(t), γ(t)),   d = (cos γ cos ψ, cos γ sin ψ, −sin γ)   (NED, γ > 0 climbs)

ψ and γ go from the vehicle's heading and (clipped) climb angle to those of the closing
velocity v_c = v_r − ṡ ê of the join that follows, along a closing profile of the angle
(join.closing_profile) whose rate is bounded by

    ω_t = min(turn_rate, ω_Munk(U)),   ω_Munk(U) = s Γ_max (k̂_dl2 + k̂_dq2 U) / (|m̂12| m̂1 U²):

in a steady turn at rate ω and speed U the control model (4a) sideslips at
v = −m̂1 U ω / (k̂_dl2 + k̂_dq2 U), and its Munk moment |m̂12| U |v| (the −(M̂V) × V that the
torque loop (14) must cancel) then takes the share s (`turn_share`) of the smaller of the yaw
and pitch torque limits; its ramps are long enough for the remaining (1 − s) Γ_max to give
Ĵ ω̇. The speed goes from the vehicle's (at least `lead`) to `turn_speed` during the turn,
then, once the turn is over, along the new course to |v_c| (speed_ramp_time: speeding up
while the vehicle still sideslips out of the turn lets the Munk moment of a heavy vehicle
beat the yaw torque, and the heading overshoots into a limit cycle at 2 m/s). The climb angle never exceeds
`climb_max`. The course v_c is planned at the start from the reference sample, predicted
ahead on a constant turn (a circle or a straight line), and refined three times with the
time the turn itself takes. Pure functions (numba); the position ξ_v is integrated in the
controller state (autopilot.control.rejoin).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.control.join import RAMP_PEAK_SLOPE, closing_profile, ramp_shape
from autopilot.geometry import cross, dot3, norm

PLAN_ITERATIONS = 4
"""Refinements of the planned course (each with the previous plan's duration)."""
PLAN_SAMPLES = 64
"""Simpson intervals of the predicted turn-leg path (the plan only; the flown path is integrated)."""
THRUST_SHARE = 0.5
"""Share of the thrust the control model's drag leaves that a speed ramp may take (the rest
is the law's, for the model error, the current and the turn's sideslip drag)."""
SPEED_STEPS = 32
"""Closing speeds tried, from `speed` down, when bounding the virtual speed and climb."""


@njit(cache=True)
def munk_turn_rate(U, model, torque_max, share):
    """ω_Munk(U) of the module docstring (rad/s): the steady turn rate at speed U whose Munk
    moment takes `share` of min(Γ_max,y, Γ_max,z)."""
    gamma_max = min(torque_max[1], torque_max[2])
    munk = abs(model.m12) * model.m1 * U * U
    if munk <= 0.0:
        return math.inf
    return share * gamma_max * (model.k_dl2 + model.k_dq2 * U) / munk


@njit(cache=True)
def turn_ramp_time(omega_t, model, torque_max, share, ramp_min):
    """Ramp of the turn rate: at least ramp_min, and long enough that Ĵ ω̇ stays within the
    (1 − share) of the torque limit the Munk moment leaves."""
    gamma_max = min(torque_max[1], torque_max[2])
    J = max(model.J[1], model.J[2])
    return max(ramp_min, RAMP_PEAK_SLOPE * omega_t * J / ((1.0 - share) * gamma_max))


@njit(cache=True)
def speed_ramp_time(U_from, U_to, model, thrust_max, ramp_min):
    """Ramp of a speed change on a straight course: at least ramp_min, and long enough that
    m̂1 U̇ takes at most THRUST_SHARE of the thrust the control model's drag at the speed
    reached leaves (checked at the ramp's quarters, where m̂1 U̇ peaks and the drag grows), so
    the law's thrust need not saturate on a draggier vehicle or against a current. A speed
    beyond the thrust's reach keeps ramp_min."""
    dU = U_to - U_from
    T = ramp_min
    for x in (0.25, 0.5, 0.75):
        _, S, dS, _ = ramp_shape(x)
        U = U_from + dU * S
        spare = thrust_max - (model.k_dl1 * U + model.k_dq1 * U * U)
        if spare > 0.0 and dU > 0.0:
            T = max(T, model.m1 * dU * dS / (THRUST_SHARE * spare))
    return T


@njit(cache=True)
def course_direction(psi, gamma, psi_d, gamma_d, psi_dd, gamma_dd):
    """d(ψ, γ) of the module docstring and its first two time derivatives."""
    cp, sp, cg, sg = math.cos(psi), math.sin(psi), math.cos(gamma), math.sin(gamma)
    d = np.array([cg * cp, cg * sp, -sg])
    d_psi = np.array([-cg * sp, cg * cp, 0.0])
    d_gam = np.array([-sg * cp, -sg * sp, -cg])
    d_pp = np.array([-cg * cp, -cg * sp, 0.0])
    d_pg = np.array([sg * sp, -sg * cp, 0.0])
    d_dot = d_psi * psi_d + d_gam * gamma_d
    d_ddot = (d_psi * psi_dd + d_gam * gamma_dd + d_pp * (psi_d * psi_d) + d_pg * (2.0 * psi_d * gamma_d)
              - d * (gamma_d * gamma_d))
    return d, d_dot, d_ddot


@njit(cache=True)
def heading_and_climb(d, climb_max):
    """ψ and γ (clipped to ±climb_max) of a direction d (NED)."""
    psi = math.atan2(d[1], d[0])
    gamma = math.atan2(-d[2], math.sqrt(d[0] * d[0] + d[1] * d[1]))
    return psi, min(max(gamma, -climb_max), climb_max)


@njit(cache=True)
def wrap_angle(a):
    """a in (−π, π]."""
    return a - 2.0 * math.pi * math.ceil((a - math.pi) / (2.0 * math.pi))


@njit(cache=True)
def turn_durations(d_psi, d_gamma, omega_t, ramp_t, ramp_u, ramp_b):
    """Times of a turn leg: (angle swept A, end of the turn T_a, start of the speed change to
    U_c T_b, end of the leg). The speed reaches U_t within ramp_u; the change to U_c starts
    once the turn is over (speeding up while the vehicle still sideslips out of the turn is
    what lets the Munk moment of a heavy vehicle beat the yaw torque: 9001:134)."""
    A = math.sqrt(d_psi * d_psi + d_gamma * d_gamma)
    T_angle = closing_profile(0.0, A, omega_t, ramp_t)[4] if A > 1e-9 else 0.0
    T_a = max(T_angle, ramp_u)
    T_b = max(T_a, ramp_u)
    return A, T_a, T_b, max(T_a, T_b + ramp_b)


@njit(cache=True)
def _speed(t, U0, U_t, U_c, ramp_u, T_b, ramp_b):
    """U, U̇, Ü of the turn leg: U0 → U_t over [0, ramp_u], U_t → U_c over [T_b, T_b + ramp_b]."""
    if t < ramp_u:
        lo, hi, x, T = U0, U_t, t / ramp_u, ramp_u
    elif t < T_b:
        return U_t, 0.0, 0.0
    elif t < T_b + ramp_b:
        lo, hi, x, T = U_t, U_c, (t - T_b) / ramp_b, ramp_b
    else:
        return U_c, 0.0, 0.0
    _, S, dS, ddS = ramp_shape(min(max(x, 0.0), 1.0))
    return lo + (hi - lo) * S, (hi - lo) * dS / T, (hi - lo) * ddS / (T * T)


@njit(cache=True)
def turn_leg(t, psi0, gamma0, d_psi, d_gamma, U0, U_t, U_c, omega_t, ramp_t, ramp_u, ramp_b):
    """v_v, a_v, j_v of the turn leg at t (s since it started) and its duration. Beyond its
    end the leg goes on straight along the new course at U_c (a_v = j_v = 0)."""
    A, T_a, T_b, T_end = turn_durations(d_psi, d_gamma, omega_t, ramp_t, ramp_u, ramp_b)
    if A > 1e-9:
        s, s_d, s_dd, _, _ = closing_profile(t, A, omega_t, ramp_t)
        f, f_d, f_dd = s / A, s_d / A, s_dd / A
    else:
        f, f_d, f_dd = 1.0, 0.0, 0.0
    d, d_dot, d_ddot = course_direction(psi0 + d_psi * f, gamma0 + d_gamma * f, d_psi * f_d, d_gamma * f_d,
                                        d_psi * f_dd, d_gamma * f_dd)
    U, U_d, U_dd = _speed(t, U0, U_t, U_c, ramp_u, T_b, ramp_b)
    v = U * d
    a = U_d * d + U * d_dot
    j = U_dd * d + 2.0 * U_d * d_dot + U * d_ddot
    return v, a, j, T_end


@njit(cache=True)
def predict_reference(t, xi_r, v_r, a_r):
    """ξ_r(t), v_r(t) predicted from one sample: a constant turn at constant speed, the turn
    rate ω = v_r × v̇_r / |v_r|² (exact for a circle or a straight line at constant speed)."""
    vv = dot3(v_r, v_r)
    if vv < 1e-12:
        return xi_r + 0.5 * a_r * t * t, v_r + a_r * t
    w = cross(v_r, a_r) / vv
    om = norm(w)
    if om * t < 1e-9:
        return xi_r + v_r * t, v_r.copy()
    k_v = cross(w / om, v_r)
    c, s = math.cos(om * t), math.sin(om * t)
    return xi_r + v_r * (s / om) + k_v * ((1.0 - c) / om), v_r * c + k_v * s


@njit(cache=True)
def _closing_ok(v_r, e_hat, s, u_min, u_max, tan_climb):
    """v = v_r − s ê within the speed and climb bounds; by components, as it runs up to
    SPEED_STEPS times a tick on the closing leg (no temporary vector)."""
    v0, v1, v2 = v_r[0] - s * e_hat[0], v_r[1] - s * e_hat[1], v_r[2] - s * e_hat[2]
    h = math.sqrt(v0 * v0 + v1 * v1)
    vv = v0 * v0 + v1 * v1 + v2 * v2
    return u_min * u_min - 1e-12 <= vv <= u_max * u_max + 1e-12 and abs(v2) <= tan_climb * h + 1e-12


@njit(cache=True)
def closing_speed(v_r, e_hat, speed, speed_min, speed_max, climb_max):
    """The largest closing speed ṡ ≤ `speed` such that every closing velocity v_r − s ê on the
    way, 0 ≤ s ≤ ṡ (the ramps sweep them all), is between speed_min and speed_max fast and
    climbs at most climb_max: a vehicle ahead of its reference waits at speed_min, one behind
    it catches up no faster than speed_max, a deep offset closes no steeper than the climb
    limit. A reference slower, faster or steeper than that sets the bound itself; the offset
    always closes, at speed / SPEED_STEPS at least."""
    vh = math.sqrt(v_r[0] * v_r[0] + v_r[1] * v_r[1])
    speed_r = norm(v_r)
    u_min = min(speed_min, speed_r)
    u_max = max(speed_max, speed_r)
    tan_climb = math.tan(climb_max)
    if abs(v_r[2]) > tan_climb * vh:
        tan_climb = abs(v_r[2]) / max(vh, 1e-9)
    best = speed / SPEED_STEPS
    for k in range(1, SPEED_STEPS + 1):
        s = speed * k / SPEED_STEPS
        if not _closing_ok(v_r, e_hat, s, u_min, u_max, tan_climb):
            break
        best = s
    return best


@njit(cache=True)
def _predicted_path(xi0, psi0, gamma0, d_psi, d_gamma, U0, U_t, U_c, omega_t, ramp_t, ramp_u, ramp_b):
    """ξ_v at the end of the turn leg (Simpson's rule over its velocity) and the leg's duration."""
    T_end = turn_durations(d_psi, d_gamma, omega_t, ramp_t, ramp_u, ramp_b)[3]
    h = T_end / PLAN_SAMPLES
    acc = np.zeros(3)
    for k in range(PLAN_SAMPLES + 1):
        v = turn_leg(k * h, psi0, gamma0, d_psi, d_gamma, U0, U_t, U_c, omega_t, ramp_t, ramp_u, ramp_b)[0]
        weight = 1.0 if k == 0 or k == PLAN_SAMPLES else (4.0 if k % 2 == 1 else 2.0)
        acc = acc + weight * v
    return xi0 + acc * (h / 3.0), T_end


@njit(cache=True)
def plan_turn(join, model, limits, xi, R, V, xi_r, v_r, a_r):
    """The turn leg from this vehicle state to the course of the join: (ψ0, γ0, Δψ, Δγ, U0,
    U_c, ω_t, ramp_t, ramp_u, ramp_b). Starts along the body axis r₁ at max(forward speed, lead); Δψ
    is the shorter way round (kept on the same side from one refinement to the next)."""
    psi0, gamma0 = heading_and_climb(R[:, 0], join.climb_max)
    U0 = max(V[0], join.lead)
    U_t = join.turn_speed
    omega_t = min(join.turn_rate, munk_turn_rate(max(U0, U_t), model, limits.torque_max, join.turn_share))
    ramp_t = turn_ramp_time(omega_t, model, limits.torque_max, join.turn_share, join.turn_ramp)
    ramp_u = speed_ramp_time(U0, U_t, model, limits.thrust_max, join.turn_ramp)
    end, t_h = xi.copy(), 0.0
    d_psi, d_gamma, U_c, ramp_b = 0.0, 0.0, U_t, join.turn_ramp
    for it in range(PLAN_ITERATIONS):
        ref, ref_v = predict_reference(t_h, xi_r, v_r, a_r)
        e = end - ref
        D = norm(e)
        e_hat = e / D if D > 1e-9 else np.zeros(3)
        s = closing_speed(ref_v, e_hat, join.speed, join.speed_min, join.speed_max, join.climb_max)
        v_c = ref_v - s * e_hat
        U_c = max(norm(v_c), join.speed_min)
        ramp_b = speed_ramp_time(U_t, U_c, model, limits.thrust_max, join.turn_ramp)
        psi_c, gamma_c = heading_and_climb(v_c, join.climb_max)
        turn = wrap_angle(psi_c - psi0)
        d_psi = turn if it == 0 else d_psi + wrap_angle(turn - d_psi)
        d_gamma = gamma_c - gamma0
        end, t_h = _predicted_path(xi, psi0, gamma0, d_psi, d_gamma, U0, U_t, U_c, omega_t, ramp_t, ramp_u,
                                   ramp_b)
    return psi0, gamma0, d_psi, d_gamma, U0, U_c, omega_t, ramp_t, ramp_u, ramp_b
