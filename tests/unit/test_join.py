"""Unit tests of the join manoeuvre (autopilot.control.join): the virtual reference starts
at the vehicle, ahead of it along its axis, reaches the reference with bounded speed, and
its derivatives are those of its position (the law is fed v, a and j of ξ_v)."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.control.controller import Measurement, TrackingController
from autopilot.control.join import TAU_SPAN, JoinParams, blend_coefficients, closing_profile, join_offset
from autopilot.control.reference import CircleReference
from autopilot.geometry import euler_to_quat, quat_to_rot

SPEED, RAMP, TAU = 1.0, 5.0, 3.0


@pytest.mark.parametrize("D", [0.3, 5.0, 27.0])
def test_closing_profile_covers_the_distance_with_bounded_speed(D):
    ts = np.linspace(0.0, 60.0, 6001)
    s = np.array([closing_profile(t, D, SPEED, RAMP)[0] for t in ts])
    s_d = np.array([closing_profile(t, D, SPEED, RAMP)[1] for t in ts])
    T_end = closing_profile(0.0, D, SPEED, RAMP)[4]
    assert s[0] == 0.0 and abs(s[-1] - D) < 1e-12
    assert np.all(np.diff(s) >= -1e-12)                  # never backs away
    assert s_d.max() <= SPEED + 1e-12
    assert T_end == pytest.approx(max(D / SPEED, RAMP) + RAMP)


@pytest.mark.parametrize("D", [2.0, 27.0])
def test_closing_profile_derivatives_match_finite_differences(D):
    h = 1e-4
    for t in np.linspace(0.05, 40.0, 97):
        f = [closing_profile(t + k * h, D, SPEED, RAMP) for k in (-1, 0, 1)]
        for n in range(3):
            fd = (f[2][n] - f[0][n]) / (2 * h)
            assert abs(fd - f[1][n + 1]) < 1e-5, (t, n)


def _straight(w0):
    """c₁, c₂, c₃ of issue 6's blend w₀ t e^(−t/τ): the join straight from the vehicle."""
    return w0, np.zeros(3), np.zeros(3)


def test_straight_blend_is_w0_t_exp():
    w0 = np.array([0.3, -0.2, 0.1])
    c1, c2, c3 = blend_coefficients(w0, -2.0 * w0 / TAU, 3.0 * w0 / TAU ** 2, TAU)
    assert np.allclose(c1, w0) and np.allclose(c2, 0.0) and np.allclose(c3, 0.0)


def test_join_offset_starts_at_the_vehicle_and_ends_on_the_reference():
    e0 = np.array([-20.0, 15.0, 10.0])
    w0 = np.array([0.13, 0.48, 0.0]) - np.array([1.0, 0.0, 0.0])
    e, e_d, _, _, done = join_offset(0.0, e0, *_straight(w0), 0.0, SPEED, RAMP, TAU)
    assert np.allclose(e, e0) and np.allclose(e_d, w0) and not done
    e, e_d, e_dd, e_ddd, done = join_offset(TAU_SPAN * TAU + 30.0, e0, *_straight(w0), 0.0, SPEED, RAMP, TAU)
    assert done and not np.any(e) and not np.any(e_d) and not np.any(e_dd) and not np.any(e_ddd)
    h = 1e-4
    for t in np.linspace(0.1, 40.0, 53):
        f = [join_offset(t + k * h, e0, *_straight(w0), 0.0, SPEED, RAMP, TAU) for k in (-1, 0, 1)]
        for n in range(3):
            fd = (f[2][n] - f[0][n]) / (2 * h)
            assert np.allclose(fd, f[1][n + 1], atol=1e-5), (t, n)


def test_join_after_a_turn_leg_starts_with_its_velocity_acceleration_and_jerk():
    """The closing leg handed over from a turn leg: ė, ë, e⃛ at t = 0 are the leg's (C³)."""
    e0 = np.array([-12.0, 4.0, 3.0])
    e_hat = e0 / np.linalg.norm(e0)
    s0 = 0.4
    W1, W2, W3 = np.array([0.5, 0.2, -0.1]), np.array([0.05, -0.1, 0.02]), np.array([0.01, 0.0, -0.02])
    c1, c2, c3 = blend_coefficients(W1 + s0 * e_hat, W2, W3, TAU)
    h = 1e-3
    f = [join_offset(k * h, e0, c1, c2, c3, s0, SPEED, RAMP, TAU) for k in range(4)]
    assert np.allclose(f[0][0], e0)
    assert np.allclose(f[0][1], W1, atol=1e-12)
    assert np.allclose(f[0][2], W2, atol=1e-9)
    assert np.allclose(f[0][3], W3, atol=1e-9)
    for t in np.linspace(0.1, 40.0, 41):
        g = [join_offset(t + k * 1e-4, e0, c1, c2, c3, s0, SPEED, RAMP, TAU) for k in (-1, 0, 1)]
        for n in range(3):
            assert np.allclose((g[2][n] - g[0][n]) / 2e-4, g[1][n + 1], atol=1e-5), (t, n)


@pytest.mark.parametrize("D,v0", [(27.0, 0.6), (2.0, 0.6), (0.5, 1.5)])
def test_closing_profile_from_a_moving_start_covers_the_distance(D, v0):
    ts = np.linspace(0.0, 60.0, 6001)
    prof = np.array([closing_profile(t, D, SPEED, RAMP, v0)[:2] for t in ts])
    assert prof[0, 1] == pytest.approx(v0) and abs(prof[-1, 0] - D) < 1e-12
    assert np.all(np.diff(prof[:, 0]) >= -1e-12) and prof[:, 1].max() <= max(SPEED, v0) + 1e-12


def _tracking(join: JoinParams) -> TrackingController:
    return TrackingController(load_autopilot_config().controller._replace(join=join))


def test_controller_flies_the_virtual_reference_and_hands_over_to_the_real_one():
    """With the join on, the first tick sees no position error (ξ_v(0) = ξ(0)) and α_r < 0 for
    a vehicle facing away from v_r; the join phase ends and the real reference takes over."""
    ref = CircleReference(radius=20.0, speed=1.0)
    R = quat_to_rot(euler_to_quat(0.0, 0.0, np.radians(150.0)))   # 150° from v_r(0) = north
    meas = Measurement(np.array([-20.0, 15.0, 10.0]), R, np.zeros(3), np.zeros(3))
    plain, joined = _tracking(JoinParams()), _tracking(JoinParams(enabled=True))
    _, _, d_plain = plain.step(plain.initial_state(), meas, ref.sample(0.0), 0.01)
    _, s, d_join = joined.step(joined.initial_state(), meas, ref.sample(0.0), 0.01)
    assert d_plain["alpha_r"] > 0.0                  # the printed law starts on its tail-first branch
    assert d_join["alpha_r"] < 0.0                   # ξ_v leads along the axis: forward flight
    assert d_join["join_offset"] == pytest.approx(np.linalg.norm(meas.xi - ref.sample(0.0).xi))
    assert np.allclose([d_join["xi_tilde_x"], d_join["xi_tilde_y"], d_join["xi_tilde_z"]],
                       meas.xi - ref.sample(0.0).xi)   # diagnostics report the real error
    assert s.join_phase == 1
    t, dt = 0.01, 0.5
    while t < 120.0:
        _, s, d = joined.step(s, meas, ref.sample(t), dt)
        t += dt
    assert s.join_phase == 2 and d["join_offset"] == 0.0
    reset = joined.initial_state()
    assert reset.join_phase == 0                     # a re-arm joins again from where the vehicle is


def test_closing_profile_with_a_longer_last_ramp_still_covers_the_distance():
    for D, ramp_down in ((27.0, 9.0), (3.0, 9.0)):
        ts = np.linspace(0.0, 80.0, 8001)
        prof = np.array([closing_profile(t, D, SPEED, RAMP, 0.0, ramp_down)[:3] for t in ts])
        T_end = closing_profile(0.0, D, SPEED, RAMP, 0.0, ramp_down)[4]
        assert abs(prof[-1, 0] - D) < 1e-12 and np.all(np.diff(prof[:, 0]) >= -1e-12)
        last = ts > T_end - ramp_down
        assert np.abs(prof[last, 2]).max() <= 1.875 * SPEED / ramp_down + 1e-9, "the last ramp is the long one"
