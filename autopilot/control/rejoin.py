"""The start and rejoin strategy: what the law is asked to track from engagement to the reference.

When the controller engages (arm, a mode change, a new mission: ControlCore.retarget), the
law is not handed ξ_r but a virtual reference ξ_v with its derivatives v_v, a_v, j_v, so
(25)–(37) are unchanged and only their input is shaped:

1. turn leg (autopilot.control.turn), when `turn_rate` > 0: from the vehicle's position,
   along its axis, turn at a bounded rate and speed to the course of the join, then speed up
   to the closing speed on that course; ξ_v is integrated here, tick by tick, from the leg's
   exact v_v, a_v, j_v (a third-order Taylor step: the law sees ξ_v and v_v consistent to
   O(dt⁴) per tick);
2. join (autopilot.control.join): ξ_v = ξ_r + e(t), from the turn leg's end (offset e₀,
   velocity, acceleration and jerk all continuous: ξ_v is C³ across the hand-over) closing e
   to zero at the join's closing speed, bounded below, above and in climb
   (turn.closing_speed). With a turn leg configured, the closing leg is planned again, C³
   again, whenever the closing speed those bounds allow has moved by more than REPLAN_STEP
   (the reference turning towards the vehicle lets it close faster, or away, slower), and its
   last ramp, which turns the virtual velocity from the closing course onto the reference's,
   is long enough for that turn to keep within the turn leg's rate bound, or `final_turn_rate`
   (final_ramp; without a turn leg too, when that is set);
3. done: ξ_v = ξ_r.

Without a turn leg the join starts from the vehicle's own state (issue 6's join). The state
block JOIN lives in the controller state; `TrackingController.rejoin` zeroes it.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.control.join import blend_coefficients, closing_profile, join_offset, ramp_shape
from autopilot.control.layout import Layout
from autopilot.control.turn import closing_speed, munk_turn_rate, plan_turn, predict_reference, turn_leg
from autopilot.geometry import cross, dot3, mat_vec, norm

NOT_STARTED, JOINING, DONE = 0.0, 1.0, 2.0
"""JOIN.phase."""
TURN_LEG, CLOSE_LEG = 0.0, 1.0
"""JOIN.leg while JOINING."""

JOIN = Layout([
    ("phase", 1),                      # NOT_STARTED, JOINING, DONE
    ("leg", 1),                        # TURN_LEG, CLOSE_LEG
    ("elapsed", 1, "s"),               # since engagement
    ("t_close", 1, "s"),               # elapsed when the closing leg started
    ("xi_v", 3, "m"),                  # ξ_v along the turn leg (integrated)
    ("psi0", 1, "rad"),                # turn leg plan (turn.plan_turn)
    ("gamma0", 1, "rad"),
    ("d_psi", 1, "rad"),
    ("d_gamma", 1, "rad"),
    ("U0", 1, "m/s"),
    ("U_c", 1, "m/s"),
    ("omega_t", 1, "rad/s"),
    ("ramp_t", 1, "s"),
    ("ramp_u", 1, "s"),
    ("ramp_b", 1, "s"),
    ("e0", 3, "m"),                    # closing leg: e at its start
    ("c1", 3, "m/s"),                  # w(t) = (c1 t + c2 t² + c3 t³) e^(−t/τ)
    ("c2", 3, "m/s²"),
    ("c3", 3, "m/s³"),
    ("s0_dot", 1, "m/s"),              # closing speed at its start
    ("speed_c", 1, "m/s"),             # closing speed held
    ("ramp_down", 1, "s"),             # its last ramp (0: the join's ramp)
    ("restarts", 1),                   # times joined again from the vehicle (rejoin_distance)
])
"""The strategy's state, a block of the controller state (controller.STATE)."""

_J = JOIN.indices()

NEAR_DISTANCE = 2.0
"""m: a vehicle this close to the reference, pointing along it (NEAR_ANGLE), is joined without a turn leg."""
NEAR_ANGLE = math.radians(30.0)
"""rad: largest angle between the vehicle's axis and the reference's velocity for that."""
REJOIN_MIN_TIME = 5.0
"""s: a leg runs at least this long before a vehicle far from ξ_v is joined again."""
REPLAN_STEP = 0.05
"""m/s: change of the allowed closing speed that plans the closing leg again."""
FINAL_TURN_SHARE = 0.5
"""Share of the turn leg's rate bound the closing leg's last ramp may turn at: the vehicle is
faster and often pitched there, braking while it turns (6161:114: 0.37 rad/s at 28° of pitch
overshot the heading by 30° and the track by 0.6 m)."""
FINAL_RAMP_SAMPLES = 16
"""Points of the last ramp at which final_ramp checks the rate of turn."""


@njit(cache=True)
def final_turn_bound(join, model, limits, U):
    """Rate of turn (rad/s) the closing leg's last ramp may take at speed U: FINAL_TURN_SHARE of
    the turn leg's bound min(turn_rate, ω_Munk(U)) with a turn leg, and at most
    `final_turn_rate` when that is set (a finned vehicle, whose turn is bounded by the fins'
    lift at speed rather than by a torque limit: on REMUS 100 a 5 s last ramp asked for
    0.12 rad/s where the fins give 0.071 at full rudder); inf when neither is configured."""
    omega = math.inf
    if join.turn_rate > 0.0:
        omega = FINAL_TURN_SHARE * min(join.turn_rate, munk_turn_rate(U, model, limits.torque_max, join.turn_share))
    if join.final_turn_rate > 0.0:
        omega = min(omega, join.final_turn_rate)
    return omega


@njit(cache=True)
def final_ramp(join, model, limits, xi_r, v_r, a_r, e_hat, D, s0_dot, speed_c):
    """The closing leg's last ramp: at least `ramp`, and long enough that the virtual velocity
    v = v_r − ṡ ê, turning from the closing course onto v_r while ṡ ramps down from speed_c,
    turns no faster than final_turn_bound(|v|). Along the ramp v̇ = v̇_r + speed_c S′(x)/T ê,
    so its rate of turn |v × v̇|/|v|² is at most
    (|v × v̇_r| + speed_c S′ |v × ê| / T) / |v|². v_r and v̇_r are those of the reference
    predicted to the ramp (turn.predict_reference: a circle keeps turning), not those of now,
    which is when the closing leg is planned, 20–30 s before it ends."""
    if join.turn_rate <= 0.0 and join.final_turn_rate <= 0.0:
        return 0.0
    vv_r = dot3(v_r, v_r)
    w = cross(v_r, a_r) / vv_r if vv_r > 1e-12 else np.zeros(3)
    T = join.ramp
    for _ in range(3):                                            # the ramp moves the ramp's start
        T_end = closing_profile(0.0, D, speed_c, join.ramp, s0_dot, T)[4]
        t_last = max(T_end - T, 0.0)
        T_need = join.ramp
        for k in range(1, FINAL_RAMP_SAMPLES):
            x = k / FINAL_RAMP_SAMPLES
            _, S, dS, _ = ramp_shape(x)
            v_ref = predict_reference(t_last + x * T, xi_r, v_r, a_r)[1]
            v = v_ref - speed_c * (1.0 - S) * e_hat
            vv = dot3(v, v)
            if vv < 1e-12:
                continue
            omega = final_turn_bound(join, model, limits, math.sqrt(vv))
            c_ref = cross(v, cross(w, v_ref))
            c_e = cross(v, e_hat)
            spare = omega * vv - norm(c_ref)
            if spare > 1e-9:
                T_need = max(T_need, speed_c * dS * norm(c_e) / spare)
        T = max(T, T_need)
    return T


@njit(cache=True)
def _turn(J):
    return (J[_J.psi0], J[_J.gamma0], J[_J.d_psi], J[_J.d_gamma], J[_J.U0], J[_J.U_c], J[_J.omega_t],
            J[_J.ramp_t], J[_J.ramp_u], J[_J.ramp_b])


@njit(cache=True)
def _start_turn(Jn, join, model, limits, xi, R, V, xi_r, v_r, a_r):
    Jn[_J.leg] = TURN_LEG
    Jn[_J.xi_v] = xi
    plan = plan_turn(join, model, limits, xi, R, V, xi_r, v_r, a_r)
    (Jn[_J.psi0], Jn[_J.gamma0], Jn[_J.d_psi], Jn[_J.d_gamma], Jn[_J.U0], Jn[_J.U_c], Jn[_J.omega_t],
     Jn[_J.ramp_t], Jn[_J.ramp_u], Jn[_J.ramp_b]) = plan


@njit(cache=True)
def _start_close(Jn, t, e0, c1, c2, c3, s0_dot, speed_c, ramp_down):
    Jn[_J.leg] = CLOSE_LEG
    Jn[_J.t_close] = t
    Jn[_J.e0] = e0
    Jn[_J.c1] = c1
    Jn[_J.c2] = c2
    Jn[_J.c3] = c3
    Jn[_J.s0_dot] = s0_dot
    Jn[_J.speed_c] = speed_c
    Jn[_J.ramp_down] = ramp_down


@njit(cache=True)
def _replan(Jn, join, model, limits, t, e, e_d, e_dd, e_ddd, xi_r, v_r, a_r):
    """The closing leg planned again from e, ė, ë, e⃛ now (so ξ_v stays C³) when the closing
    speed allowed along ê = e/|e| has moved by more than REPLAN_STEP and a stretch at the new
    speed is still ahead (not within the last ramps)."""
    D = norm(e)
    if D < 1e-6:
        return
    e_hat = e / D
    speed_c = closing_speed(v_r, e_hat, join.speed, join.speed_min, join.speed_max, join.climb_max)
    if abs(speed_c - Jn[_J.speed_c]) <= REPLAN_STEP:
        return
    s0_dot = max(-dot3(e_d, e_hat), 0.0)
    # final_ramp ≥ ramp: within the last ramps even at the shortest one is the test below's
    # answer, without final_ramp's 3 × 15 samples (it was every tick near the leg's end)
    if D <= 0.5 * join.ramp * (s0_dot + speed_c) + 0.5 * join.ramp * speed_c + speed_c * join.ramp:
        return
    ramp_down = final_ramp(join, model, limits, xi_r, v_r, a_r, e_hat, D, s0_dot, speed_c)
    if D <= 0.5 * join.ramp * (s0_dot + speed_c) + 0.5 * ramp_down * speed_c + speed_c * join.ramp:
        return
    c1, c2, c3 = blend_coefficients(e_d + s0_dot * e_hat, e_dd, e_ddd, join.tau)
    _start_close(Jn, t, e.copy(), c1, c2, c3, s0_dot, speed_c, ramp_down)


@njit(cache=True)
def on_track(xi, R, xi_r, v_r):
    """The vehicle is within NEAR_DISTANCE of the reference and points within NEAR_ANGLE of its
    course: it needs no turn. (The turn leg's plan closes along ê = e/|e|, which is no
    direction at all for an offset of centimetres: a vehicle started on its track turned 86°
    off it and left it by 10 m.)"""
    e = xi - xi_r
    if dot3(e, e) >= NEAR_DISTANCE * NEAR_DISTANCE:
        return False
    u = norm(v_r)
    along = R[0, 0] * v_r[0] + R[1, 0] * v_r[1] + R[2, 0] * v_r[2]
    return u > 1e-9 and along / u >= math.cos(NEAR_ANGLE)


@njit(cache=True)
def _engage(Jn, join, model, limits, xi, R, V, xi_r, v_r, a_r):
    """Start the strategy from this vehicle state: a turn leg, or, with no turn leg configured
    or a vehicle already on its track, the join straight away."""
    Jn[_J.phase] = JOINING
    Jn[_J.elapsed] = 0.0
    if join.turn_rate <= 0.0:                                   # straight from the vehicle's state
        w0 = mat_vec(R, V) + join.lead * R[:, 0] - v_r
        e0 = xi - xi_r
        D = norm(e0)
        ramp_down = final_ramp(join, model, limits, xi_r, v_r, a_r, e0 / D, D, 0.0, join.speed) if D > 1e-9 else 0.0
        _start_close(Jn, 0.0, e0, w0, np.zeros(3), np.zeros(3), 0.0, join.speed, ramp_down)
    elif not on_track(xi, R, xi_r, v_r):
        _start_turn(Jn, join, model, limits, xi, R, V, xi_r, v_r, a_r)
    else:                                                       # from its own velocity, at least `lead`
        w0 = mat_vec(R, V) + max(join.lead - V[0], 0.0) * R[:, 0] - v_r
        _start_close(Jn, 0.0, xi - xi_r, w0, np.zeros(3), np.zeros(3), 0.0, join.speed, 0.0)


@njit(cache=True)
def _advance(Jn, join, model, limits, xi_r, v_r, a_r, j_r, dt):
    """ξ_v, v_v, a_v, j_v at Jn's elapsed time, |ξ_v − ξ_r|; Jn moved on by dt."""
    t = Jn[_J.elapsed]
    if Jn[_J.leg] == TURN_LEG:
        psi0, gamma0, d_psi, d_gamma, U0, U_c, omega_t, ramp_t, ramp_u, ramp_b = _turn(Jn)
        v, a, j, T_end = turn_leg(t, psi0, gamma0, d_psi, d_gamma, U0, join.turn_speed, U_c, omega_t,
                                  ramp_t, ramp_u, ramp_b)
        xi_v = Jn[_J.xi_v].copy()
        if t < T_end:
            Jn[_J.xi_v] = xi_v + v * dt + a * (0.5 * dt * dt) + j * (dt * dt * dt / 6.0)
            Jn[_J.elapsed] = t + dt
            e = xi_v - xi_r
            return xi_v, v, a, j, norm(e)
        e0 = xi_v - xi_r                                        # hand over at this tick
        D = norm(e0)
        e_hat = e0 / D if D > 1e-9 else np.zeros(3)
        speed_c = closing_speed(v_r, e_hat, join.speed, join.speed_min, join.speed_max, join.climb_max)
        W1 = v - v_r
        s0_dot = max(-dot3(W1, e_hat), 0.0)
        c1, c2, c3 = blend_coefficients(W1 + s0_dot * e_hat, a - a_r, j - j_r, join.tau)
        _start_close(Jn, t, e0, c1, c2, c3, s0_dot, speed_c,
                     final_ramp(join, model, limits, xi_r, v_r, a_r, e_hat, D, s0_dot, speed_c))
    t_rel = t - Jn[_J.t_close]
    e, e_d, e_dd, e_ddd, done = join_offset(t_rel, Jn[_J.e0], Jn[_J.c1], Jn[_J.c2], Jn[_J.c3],
                                            Jn[_J.s0_dot], Jn[_J.speed_c], join.ramp, join.tau, Jn[_J.ramp_down])
    if join.turn_rate > 0.0 and t_rel >= join.ramp and not done:
        _replan(Jn, join, model, limits, t, e, e_d, e_dd, e_ddd, xi_r, v_r, a_r)
    Jn[_J.elapsed] = t + dt
    if done:
        Jn[_J.phase] = DONE
    return xi_r + e, v_r + e_d, a_r + e_dd, j_r + e_ddd, norm(e)


@njit(cache=True, inline="always")
def joining(join, J):
    """The strategy shapes this tick's reference: it is on and has not handed over to ξ_r."""
    return join.enabled and J[_J.phase] != DONE


@njit(cache=True, inline="always")
def virtual_reference(join, model, limits, J, xi, R, V, xi_r, v_r, a_r, j_r, dt):
    """ξ_v, v_v, a_v, j_v for this tick, the next JOIN block and |ξ_v − ξ_r|. A vehicle that
    has fallen more than `rejoin_distance` behind ξ_v (a turn it could not follow: a strong
    current, a heavy Munk moment) is joined again from where it is and where it points, at
    most once per REJOIN_MIN_TIME."""
    if not joining(join, J):
        return xi_r, v_r, a_r, j_r, J, 0.0                      # the caller copies J into the next state
    Jn = J.copy()
    if J[_J.phase] == NOT_STARTED:                              # engage
        _engage(Jn, join, model, limits, xi, R, V, xi_r, v_r, a_r)
    restart = Jn.copy()
    xi_v, v_v, a_v, j_v, off = _advance(Jn, join, model, limits, xi_r, v_r, a_r, j_r, dt)
    if join.rejoin_distance > 0.0 and Jn[_J.phase] == JOINING and restart[_J.elapsed] >= REJOIN_MIN_TIME:
        d = xi - xi_v
        if dot3(d, d) > join.rejoin_distance * join.rejoin_distance:
            Jn = restart
            _engage(Jn, join, model, limits, xi, R, V, xi_r, v_r, a_r)
            Jn[_J.restarts] += 1.0
            xi_v, v_v, a_v, j_v, off = _advance(Jn, join, model, limits, xi_r, v_r, a_r, j_r, dt)
    return xi_v, v_v, a_v, j_v, Jn, off
