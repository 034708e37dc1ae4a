"""Unit tests of the start and rejoin strategy's turn leg (autopilot.control.turn), its sequence
with the join (autopilot.control.rejoin) and the attitude protection (autopilot.control.attitude):
the turn leg is a feasible path (bounded rate, Munk-moment bound at speed, climb limit) whose
derivatives are those of its position; the virtual reference is C³ across the hand-over and
ends on the reference; the guard leaves Ω_d alone inside the limits, stops the motion towards
a limit at the limit, and rights a vehicle beyond it."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.config.profiles import load_profile
from autopilot.control.attitude import attitude_guard, roll_pitch
from autopilot.control.params import AttitudeGuard
from autopilot.control.reference import CircleReference
from autopilot.control.join import closing_profile
from autopilot.control.rejoin import (CLOSE_LEG, DONE, FINAL_TURN_SHARE, JOIN, REJOIN_MIN_TIME, TURN_LEG,
                                     final_ramp, on_track, virtual_reference)
from autopilot.control.turn import (SPEED_STEPS, closing_speed, heading_and_climb, munk_turn_rate, plan_turn,
                                    turn_leg, wrap_angle)
from autopilot.geometry import euler_to_rot

TUNED = load_profile("tuned").params
JOIN_P, MODEL, LIMITS = TUNED.join, TUNED.model, TUNED.limits
J_I = JOIN.indices()
REF = CircleReference(radius=20.0, speed=1.0)


# -- turn leg ----------------------------------------------------------------------------
def test_munk_rate_bound_is_the_steady_turn_whose_munk_moment_takes_the_share():
    """In a steady turn at rate ω and speed U the control model sideslips at
    v = −m̂1 U ω / (k̂_dl2 + k̂_dq2 U); at ω_Munk its Munk moment |m̂12| U |v| is the share."""
    for U in (0.5, 1.0, 2.0):
        w = munk_turn_rate(U, MODEL, LIMITS.torque_max, JOIN_P.turn_share)
        v = MODEL.m1 * U * w / (MODEL.k_dl2 + MODEL.k_dq2 * U)
        assert abs(MODEL.m12) * U * v == pytest.approx(JOIN_P.turn_share * min(LIMITS.torque_max[1:]))
    assert munk_turn_rate(2.0, MODEL, LIMITS.torque_max, 0.5) < munk_turn_rate(1.0, MODEL, LIMITS.torque_max, 0.5)


def _facing_away():
    """Section IV's start turned to face 180° from v_r(0) (north): the vehicle points south, at rest."""
    return np.array([-20.0, 15.0, 10.0]), euler_to_rot(0.0, 0.0, math.pi), np.zeros(3)


def test_turn_leg_is_a_bounded_rate_path_with_consistent_derivatives():
    xi, R, V = _facing_away()
    s = REF.sample(0.0)
    psi0, gamma0, d_psi, d_gamma, U0, U_c, omega_t, ramp_t, ramp_u, ramp_b = plan_turn(
        JOIN_P, MODEL, LIMITS, xi, R, V, s.xi, s.v, s.a)
    assert abs(d_psi) > math.radians(120.0), "a vehicle facing away turns round"
    assert omega_t <= JOIN_P.turn_rate + 1e-12
    args = (psi0, gamma0, d_psi, d_gamma, U0, JOIN_P.turn_speed, U_c, omega_t, ramp_t, ramp_u, ramp_b)
    T_end = turn_leg(0.0, *args)[3]
    ts = np.linspace(0.0, T_end, 801)
    v0 = turn_leg(0.0, *args)[0]
    assert np.allclose(v0 / np.linalg.norm(v0), R[:, 0]), "starts along the vehicle's axis"
    h = 1e-5
    for t in ts[1:-1]:
        v, a, j, _ = turn_leg(t, *args)
        vp, ap, _, _ = turn_leg(t + h, *args)
        vm, am, _, _ = turn_leg(t - h, *args)
        assert np.allclose((vp - vm) / (2 * h), a, atol=1e-5)
        assert np.allclose((ap - am) / (2 * h), j, atol=1e-4)
        U = np.linalg.norm(v)
        rate = np.linalg.norm(np.cross(v, a)) / (U * U)        # rate of turn of the course
        assert rate <= omega_t * 1.001 + 1e-9, t
        assert rate <= munk_turn_rate(U, MODEL, LIMITS.torque_max, JOIN_P.turn_share) * 1.001 + 1e-9, t
        assert abs(heading_and_climb(v, math.pi / 2)[1]) <= JOIN_P.climb_max + 1e-9
    v_end = turn_leg(T_end, *args)[0]
    psi_end, gamma_end = heading_and_climb(v_end, math.pi / 2)
    assert wrap_angle(psi_end - (psi0 + d_psi)) == pytest.approx(0.0, abs=1e-9)
    assert np.linalg.norm(v_end) == pytest.approx(U_c)


def test_closing_speed_is_the_largest_on_its_grid_within_the_speed_and_climb_bounds():
    """ṡ is searched on the grid speed·k / SPEED_STEPS: it is the largest grid point whose
    closing velocity v_r − ṡ ê keeps each bound, so a bound that binds sets the closing speed."""
    v_r = np.array([1.0, 0.0, 0.0])
    grid = [2.0 * k / SPEED_STEPS for k in range(1, SPEED_STEPS + 1)]

    def largest(ok):
        return max(s for s in grid if ok(s))

    behind = np.array([-1.0, 0.0, 0.0])                          # ê: the vehicle is behind
    assert closing_speed(v_r, behind, 2.0, JOIN_P.speed_min, 1.8, JOIN_P.climb_max) == \
        largest(lambda s: 1.0 + s <= 1.8), "a vehicle behind catches up at speed_max"
    below = np.array([0.0, 0.0, 1.0])                            # deep: climbs at most climb_max
    assert closing_speed(v_r, below, 2.0, JOIN_P.speed_min, 3.0, JOIN_P.climb_max) == \
        largest(lambda s: s <= math.tan(JOIN_P.climb_max)), "a deep offset closes at the climb limit"
    ahead = np.array([1.0, 0.0, 0.0])
    assert closing_speed(v_r, ahead, 2.0, JOIN_P.speed_min, 3.0, JOIN_P.climb_max) == \
        largest(lambda s: 1.0 - s >= JOIN_P.speed_min), "a vehicle ahead waits at speed_min, it does not reverse"
    beside = np.array([0.0, 1.0, 0.0])                           # no bound binds: the closing speed's own
    assert closing_speed(v_r, beside, 2.0, JOIN_P.speed_min, 3.0, JOIN_P.climb_max) == grid[-1]


# -- the sequence: turn leg, join, reference ----------------------------------------------
def _fly_virtual(xi, R, V, join=JOIN_P, dt=0.01, t_max=150.0):
    J = np.zeros(JOIN.size)
    rows = []
    t = 0.0
    while t < t_max:
        s = REF.sample(t)
        xv, vv, av, jv, J, off = virtual_reference(join, MODEL, LIMITS, J, xi, R, V, s.xi, s.v, s.a, s.j, dt)
        rows.append((t, xv.copy(), vv.copy(), av.copy(), jv.copy(), J[J_I.leg], J[J_I.phase], off,
                     J[J_I.speed_c], J[J_I.t_close]))
        if J[J_I.phase] == DONE:
            break
        t += dt
    return rows


@pytest.mark.parametrize("speed", [JOIN_P.speed, 2.0])
def test_virtual_reference_turns_then_joins_and_is_smooth_across_the_hand_overs(speed):
    """Facing away: turn leg, closing leg, planned again as the reference turns (with a high
    `speed` the closing speed is the speed_max bound's, which moves), then the reference. The
    vehicle stays where it is here, so the restart of a vehicle left behind is off."""
    xi, R, V = _facing_away()
    join = JOIN_P._replace(speed=speed, rejoin_distance=0.0)
    rows = _fly_virtual(xi, R, V, join)
    legs = np.array([r[5] for r in rows])
    assert legs[0] == TURN_LEG and legs[-1] == CLOSE_LEG and rows[-1][6] == DONE
    assert np.allclose(rows[0][1], xi), "ξ_v starts at the vehicle"
    dt = 0.01
    x = np.array([r[1] for r in rows])
    v = np.array([r[2] for r in rows])
    a = np.array([r[3] for r in rows])
    # ξ_v, v_v, a_v belong together tick by tick, across the hand-over too (no jump in any)
    assert np.abs((x[2:] - x[:-2]) / (2 * dt) - v[1:-1]).max() < 2e-3
    assert np.abs((v[2:] - v[:-2]) / (2 * dt) - a[1:-1]).max() < 2e-3
    j = np.array([r[4] for r in rows])
    # j_v: the quintic ramps' snap jumps where they start and end, so the central difference
    # of a_v is off by up to h·Δsnap/4 there; no jump in j_v itself
    assert np.abs((a[2:] - a[:-2]) / (2 * dt) - j[1:-1]).max() < 2e-2
    assert np.abs(np.diff(j, axis=0)).max() < 6e-2           # snap below 6 m/s⁴: the speed ramps'
    k = int(np.argmax(legs == CLOSE_LEG))
    assert np.linalg.norm(v[k] - v[k - 1]) < 0.01 and np.linalg.norm(a[k] - a[k - 1]) < 0.01
    assert rows[-1][7] < 1e-6, "ends on the reference"
    assert np.linalg.norm(v, axis=1).max() <= join.speed_max + 0.02
    plans = len({r[9] for r in rows if r[5] == CLOSE_LEG})
    if speed > JOIN_P.speed:
        assert plans > 1, "the closing leg was planned again"


def test_a_vehicle_started_on_its_track_is_joined_without_a_turn_and_stays_on_it():
    """On the reference, along it, at its speed (a knockdown or a current step on a tracking
    vehicle; tests/model/test_failsafe_scenarios.py): no turn leg, and a vehicle that follows
    ξ_v exactly never leaves the reference."""
    ref = CircleReference(radius=20.0, speed=1.0, origin=(0.0, 0.0, 10.0))
    xi, R, V = np.array([0.0, 0.0, 10.0]), np.eye(3), np.array([1.0, 0.0, 0.0])
    s = ref.sample(0.0)
    assert on_track(xi, R, s.xi, s.v)
    assert not on_track(xi, euler_to_rot(0.0, 0.0, math.radians(40.0)), s.xi, s.v), "pointing 40° off"
    assert not on_track(xi + np.array([0.0, 2.5, 0.0]), R, s.xi, s.v), "2.5 m off"
    J = np.zeros(JOIN.size)
    worst = 0.0
    for k in range(2000):
        s = ref.sample(k * 0.01)
        xv, vv, _, _, J, off = virtual_reference(JOIN_P, MODEL, LIMITS, J, xi, R, V, s.xi, s.v, s.a, s.j, 0.01)
        assert J[J_I.leg] == CLOSE_LEG
        worst = max(worst, off)
        xi = xv.copy()                                            # the vehicle follows ξ_v exactly
        U = np.linalg.norm(vv)
        x1 = vv / U
        y1 = np.cross([0.0, 0.0, 1.0], x1)
        y1 /= np.linalg.norm(y1)
        R, V = np.column_stack([x1, y1, np.cross(x1, y1)]), np.array([U, 0.0, 0.0])
    assert worst < 1e-3, f"left the track by {worst:.3f} m"


def test_a_vehicle_left_behind_is_joined_again_from_where_it_is():
    """With rejoin_distance > 0 a vehicle more than that far from ξ_v (here: one that does not
    move at all) is joined again from its own state, at most once per REJOIN_MIN_TIME; the
    restarted ξ_v starts at the vehicle."""
    xi, R, V = _facing_away()
    assert JOIN_P.rejoin_distance > 0.0, "tuned restarts"
    rows = _fly_virtual(xi, R, V, JOIN_P, t_max=30.0)
    J = np.zeros(JOIN.size)
    restarts, last = [], 0.0
    for k in range(3000):
        t = k * 0.01
        s = REF.sample(t)
        xv, _, _, _, J, _ = virtual_reference(JOIN_P, MODEL, LIMITS, J, xi, R, V, s.xi, s.v, s.a, s.j, 0.01)
        if J[J_I.restarts] > len(restarts):
            restarts.append(t)
            assert np.allclose(xv, xi), "joined again from where the vehicle is"
            assert t - last >= REJOIN_MIN_TIME - 1e-9
            last = t
    assert len(restarts) >= 2
    far = [r for r in rows if np.linalg.norm(r[1] - xi) > JOIN_P.rejoin_distance + 0.5]
    assert far, "without the vehicle moving ξ_v leaves it"
    off = JOIN_P._replace(rejoin_distance=0.0)
    J = np.zeros(JOIN.size)
    for k in range(3000):
        s = REF.sample(k * 0.01)
        J = virtual_reference(off, MODEL, LIMITS, J, xi, R, V, s.xi, s.v, s.a, s.j, 0.01)[4]
    assert J[J_I.restarts] == 0.0, "0: never"


def test_final_ramp_keeps_the_turn_onto_the_reference_within_the_rate_bound():
    """On a straight reference the last ramp's turn, v = v_r − ṡ ê with ṡ ramping down, stays
    within FINAL_TURN_SHARE of the turn bound; on the circle the ramp is planned for the
    reference where it will be then, and is longer when the circle turns the same way."""
    v_r, a_r, xi_r = np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3)
    e_hat = np.array([-0.3, 0.95, 0.0]) / np.linalg.norm([-0.3, 0.95])   # behind and to the side
    speed_c = 1.2
    T = final_ramp(JOIN_P, MODEL, LIMITS, xi_r, v_r, a_r, e_hat, 20.0, speed_c, speed_c)
    assert T >= JOIN_P.ramp
    xs = np.linspace(0.0, 1.0, 2001)
    prof = [closing_profile(x * T, speed_c * T / 2, speed_c, 1e-9, speed_c, T) for x in xs]
    v = np.array([v_r - p[1] * e_hat for p in prof])
    a = np.array([-p[2] * e_hat for p in prof])
    U = np.linalg.norm(v, axis=1)
    rate = np.linalg.norm(np.cross(v, a), axis=1) / U ** 2
    bound = np.array([FINAL_TURN_SHARE * min(JOIN_P.turn_rate,
                                             munk_turn_rate(u, MODEL, LIMITS.torque_max, JOIN_P.turn_share))
                      for u in U])
    assert np.all(rate <= bound * 1.02), float((rate / bound).max())
    s = REF.sample(0.0)
    on_circle = final_ramp(JOIN_P, MODEL, LIMITS, s.xi, s.v, s.a, e_hat, 30.0, speed_c, speed_c)
    assert on_circle != pytest.approx(T), "the circle's turn by the time of the ramp counts"


def test_final_turn_rate_bounds_the_last_ramp_without_a_turn_leg():
    """A finned vehicle (REMUS 100's `tuned`: no turn leg, final_turn_rate) gets a last ramp
    whose turn stays within final_turn_rate, planned when the join engages; without the bound
    the join keeps its `ramp` (final_ramp 0), as before."""
    join = JOIN_P._replace(turn_rate=0.0, final_turn_rate=0.045, speed=0.5, ramp=5.0)
    v_r, a_r, xi_r = np.array([1.5, 0.0, 0.0]), np.zeros(3), np.zeros(3)
    e_hat = np.array([-0.3, 0.95, 0.0]) / np.linalg.norm([-0.3, 0.95])
    T = final_ramp(join, MODEL, LIMITS, xi_r, v_r, a_r, e_hat, 25.0, 0.0, join.speed)
    assert T > 2.0 * join.ramp, "the bound, not the 5 s ramp, sets the last ramp"
    xs = np.linspace(0.0, 1.0, 2001)
    prof = [closing_profile(x * T, join.speed * T / 2, join.speed, 1e-9, join.speed, T) for x in xs]
    v = np.array([v_r - p[1] * e_hat for p in prof])
    a = np.array([-p[2] * e_hat for p in prof])
    rate = np.linalg.norm(np.cross(v, a), axis=1) / np.linalg.norm(v, axis=1) ** 2
    assert rate.max() <= join.final_turn_rate * 1.02 and rate.max() > 0.9 * join.final_turn_rate, rate.max()
    assert final_ramp(join._replace(final_turn_rate=0.0), MODEL, LIMITS, xi_r, v_r, a_r, e_hat, 25.0, 0.0,
                      join.speed) == 0.0
    xi, R, V = xi_r + 25.0 * e_hat, np.eye(3), np.array([1.5, 0.0, 0.0])
    J = virtual_reference(join, MODEL, LIMITS, np.zeros(JOIN.size), xi, R, V, xi_r, v_r, a_r, np.zeros(3), 0.01)[4]
    assert J[J_I.leg] == CLOSE_LEG
    assert J[J_I.ramp_down] == pytest.approx(final_ramp(join, MODEL, LIMITS, xi_r, v_r, a_r, e_hat, 25.0, 0.0,
                                                        join.speed))


# -- attitude protection ------------------------------------------------------------------
GUARD = AttitudeGuard(roll_max=math.radians(20.0), pitch_max=math.radians(30.0), k_roll=1.0, k_pitch=1.0)


def _euler_rates(R, Om):
    phi, theta = roll_pitch(R)
    p, q, r = Om
    return (p + math.tan(theta) * (q * math.sin(phi) + r * math.cos(phi)),
            q * math.cos(phi) - r * math.sin(phi))


def test_guard_off_or_inside_the_limits_passes_omega_d_unchanged():
    R = euler_to_rot(0.05, 0.1, 1.0)
    Om, Od, Odd = np.array([0.01, 0.02, 0.1]), np.array([0.02, 0.05, 0.2]), np.array([0.1, -0.1, 0.3])
    for guard in (AttitudeGuard(), GUARD):
        out, out_dot = attitude_guard(guard, R, Om, Od, Odd)
        assert np.array_equal(out, Od) and np.array_equal(out_dot, Odd)


def test_guard_stops_the_motion_towards_the_limit_and_rights_a_vehicle_beyond_it():
    Om = np.zeros(3)
    Od = np.array([0.3, 0.3, 0.4])                                # rolls, pitches and yaws positive
    for phi_deg, theta_deg in ((19.5, 10.0), (10.0, 29.5), (25.0, 10.0), (10.0, 35.0), (-25.0, -35.0)):
        phi, theta = math.radians(phi_deg), math.radians(theta_deg)
        R = euler_to_rot(phi, theta, 0.3)
        out, _ = attitude_guard(GUARD, R, Om, Od, np.zeros(3))
        phi_d, theta_d = _euler_rates(R, out)
        assert phi_d <= GUARD.k_roll * (GUARD.roll_max - phi) + 1e-12
        assert phi_d >= -GUARD.k_roll * (GUARD.roll_max + phi) - 1e-12
        assert theta_d <= GUARD.k_pitch * (GUARD.pitch_max - theta) + 1e-12
        assert theta_d >= -GUARD.k_pitch * (GUARD.pitch_max + theta) - 1e-12
        if abs(phi) > GUARD.roll_max:
            assert phi_d * math.copysign(1.0, phi) <= -GUARD.k_roll * (abs(phi) - GUARD.roll_max) + 1e-12, \
                "a vehicle rolled beyond the limit is commanded back"


def test_guard_rate_is_the_derivative_of_what_it_commands():
    """Ω̇_d of the guard is d/dt of its Ω_d along the measured motion (R rotating at Ω)."""
    rng = np.random.default_rng(3)
    checked = 0
    for _ in range(20):
        phi, theta = math.radians(rng.uniform(15.0, 24.0)), math.radians(rng.uniform(25.0, 33.0))
        R0 = euler_to_rot(phi * rng.choice([-1, 1]), theta * rng.choice([-1, 1]), rng.uniform(-3, 3))
        Om = rng.normal(scale=0.2, size=3)
        Od, Odd = rng.normal(scale=0.4, size=3), rng.normal(scale=0.3, size=3)
        h = 1e-6

        def at(t):
            w = Om * t
            th = np.linalg.norm(w)
            K = np.array([[0, -w[2], w[1]], [w[2], 0, -w[0]], [-w[1], w[0], 0]])
            Rt = R0 @ (np.eye(3) + (math.sin(th) / th if th else 1.0) * K
                       + ((1 - math.cos(th)) / th ** 2 if th else 0.5) * K @ K)
            return attitude_guard(GUARD, Rt, Om, Od + Odd * t, Odd)

        out0, out_dot0 = at(0.0)
        fd = (at(h)[0] - at(-h)[0]) / (2 * h)
        if np.array_equal(out0, Od):
            continue                                              # inside the bands: nothing to check
        assert np.allclose(fd, out_dot0, atol=1e-5), (fd, out_dot0)
        checked += 1
    assert checked >= 10, "most draws lie in a band"
