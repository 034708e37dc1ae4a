"""Unit tests of the control laws: σ, h, the integrator (29), u on S², the rewriting
(33) → (36), the analytic derivatives, saturation and anti-windup, the corrections to the
printed paper (C1–C6 of docs/controller.md), and the outer and inner loops run apart against
one step. No sockets, no clocks."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import load_profile
from autopilot.control.conditions import check_gain_conditions, max_admissible_speed
from autopilot.control.controller import (STATE, ControllerState, Measurement, TrackingController,
                                          _rotate_on_sphere)
from autopilot.control.inner import inner_integrator_step, inner_torque
from autopilot.control.integrator import (integrator_accel, integrator_jerk, integrator_step,
                                          sat, ultimate_bounds)
from autopilot.control.outer import (alpha_r, alpha_r_rate, apparent_force, apparent_force_rate,
                                     drag_force, h, momentum_rate, position_feedback,
                                     proposed_attitude, sigma, simple_attitude, thrust_command)
from autopilot.control.join import JoinParams
from autopilot.control.params import BASE_MODEL_FIELDS, DerivativeOptions, control_model
from autopilot.control.reference import CircleReference
from autopilot.control.saturation import saturate
from autopilot.geometry import cross, euler_to_rot, quat_derivative, quat_normalize, quat_to_rot

PARAMS = load_autopilot_config().controller
MODEL, GAINS, INTEG = PARAMS.model, PARAMS.gains, PARAMS.integrator


def random_rotation(rng):
    return quat_to_rot(quat_normalize(rng.normal(size=4)))


# -- σ (28) and h (39) -------------------------------------------------------------------
def test_sigma_keeps_alpha_away_from_zero():
    eps = 0.1
    assert sigma(-400.0, eps) == -400.0
    assert sigma(0.5, eps) == 0.5
    assert sigma(0.05, eps) == eps           # 0 < x ≤ ε → ε
    assert sigma(0.0, eps) == -eps           # 0 ≥ x ≥ −ε → −ε
    assert sigma(-0.05, eps) == -eps
    for x in np.linspace(-1, 1, 201):
        assert abs(sigma(x, eps)) >= eps


def test_h_bounds_the_position_term():
    eta = GAINS.eta
    s = np.linspace(0.0, 1e5, 20001)
    values = np.array([h(x * x, eta) * x for x in s])
    assert np.all(values < eta)                       # h(s²)s < η
    slopes = np.diff(values) / np.diff(s)
    assert np.all(slopes <= 1.0 + 1e-9)               # ∂/∂s (h(s²)s) < β = 1
    assert h(0.0, eta) == 1.0


# -- the bounded integrator (29) --------------------------------------------------------
def test_integrator_stays_within_its_ultimate_bounds():
    rng = np.random.default_rng(7)
    I_bound, Idot_bound, Iddot_bound = ultimate_bounds(INTEG)
    I, I_dot = np.zeros(3), np.zeros(3)
    dt = 0.01
    worst = np.zeros(3)
    for k in range(60000):
        if k % 6000 == 0:
            xi_tilde = rng.normal(scale=rng.choice([0.05, 1.0, 30.0]), size=3)
        I_ddot = integrator_accel(I, I_dot, xi_tilde, INTEG)
        worst = np.maximum(worst, [np.linalg.norm(I), np.linalg.norm(I_dot), np.linalg.norm(I_ddot)])
        I, I_dot = integrator_step(I, I_dot, I_ddot, dt)
    assert worst[1] <= Idot_bound * (1 + 1e-3), f"|İ| reached {worst[1]:.4f} > {Idot_bound:.4f}"
    assert worst[2] <= Iddot_bound * (1 + 1e-3), f"|Ï| reached {worst[2]:.4f} > {Iddot_bound:.4f}"
    assert worst[0] <= I_bound, f"|I| reached {worst[0]:.4f} > {I_bound:.4f}"
    assert worst[0] > 0.9 * INTEG.delta_I, "the test never drove the integrator to its bound"


def test_integrator_jerk_matches_finite_difference():
    rng = np.random.default_rng(3)
    for _ in range(50):
        I, I_dot = rng.normal(scale=0.3, size=3), rng.normal(scale=0.01, size=3)
        xi0, xi_dot = rng.normal(scale=0.4, size=3), rng.normal(scale=0.5, size=3)
        h_ = 1e-6

        def accel(s):
            I_s = I + s * I_dot + 0.5 * s * s * integrator_accel(I, I_dot, xi0, INTEG)
            I_dot_s = I_dot + s * integrator_accel(I, I_dot, xi0, INTEG)
            return integrator_accel(I_s, I_dot_s, xi0 + s * xi_dot, INTEG)

        fd = (accel(h_) - accel(-h_)) / (2 * h_)
        I_ddot = integrator_accel(I, I_dot, xi0, INTEG)
        np.testing.assert_allclose(integrator_jerk(I, I_dot, I_ddot, xi0, xi_dot, INTEG), fd,
                                   atol=1e-6, rtol=1e-4)


# -- u on S² (22) -------------------------------------------------------------------------
def test_u_stays_on_the_sphere():
    rng = np.random.default_rng(11)
    u = np.array([-1.0, 0.0, 0.0])
    for _ in range(20000):
        u = _rotate_on_sphere(u, rng.normal(scale=3.0, size=3), 0.01)
    assert abs(np.linalg.norm(u) - 1.0) < 1e-12


def test_rotation_on_sphere_follows_the_ode():
    u = quat_normalize(np.array([0.0, 0.3, -0.8, 0.5]))[1:]
    u = u / np.linalg.norm(u)
    Omega_u = np.array([0.2, -0.7, 0.4])
    dt = 1e-5
    np.testing.assert_allclose((_rotate_on_sphere(u, Omega_u, dt) - u) / dt, cross(u, Omega_u), atol=1e-4)


# -- the rewriting (33) → (36) is an identity of the control model (4a) -------------------
def _p_tilde_dot_model(R, V, Omega, T, v_bar, a_bar):
    """P̃̇ from (4a) with Δ_F = 0: M V̇ = (MV) × Ω + F_gb + F_d(V) + T e1, P̃ = M(V − Rᵀv̄_r)."""
    M = MODEL.M_diag
    MV_dot = cross(M * V, Omega) + drag_force(MODEL, V) + MODEL.beta_gb * R[2, :]
    MV_dot[0] += T
    w = R.T @ v_bar
    return MV_dot - M * (cross(w, Omega) + R.T @ a_bar)


def _rewriting_36_point(rng):
    """One random state of the control model: both sides of (36) for the corrected law, and
    what the printed sign of T_p (C1) and the printed −β_dl P (C2) would add to the left one."""
    m2 = MODEL.m2
    K_P = np.array([GAINS.k_p1 + GAINS.k_p2, GAINS.k_p1, GAINS.k_p1])
    R = random_rotation(rng)
    V, Omega = rng.normal(scale=1.0, size=3), rng.normal(scale=0.3, size=3)
    xi, xi_bar = rng.normal(scale=5, size=3), rng.normal(scale=5, size=3)
    v_bar, a_bar = rng.normal(size=3), rng.normal(scale=0.1, size=3)
    T = rng.uniform(-200, 200)
    y = GAINS.K_xi * (xi - xi_bar)
    p = R @ (MODEL.M_diag * V)
    alpha = alpha_r(MODEL, R, v_bar)
    alpha_dot = alpha_r_rate(MODEL, R, Omega, v_bar, a_bar)
    f_bar = apparent_force(MODEL, GAINS, p, v_bar, a_bar, y)
    # thrust_command inverts T̃_p = −e1ᵀRᵀf̄_p; T̃_p of an arbitrary T follows by linearity.
    T_tilde_p = -(R[:, 0] @ f_bar) + (T - thrust_command(MODEL, GAINS, R, V, f_bar, alpha, alpha_dot, v_bar, y))
    V_tilde = V - R.T @ v_bar
    P_tilde = MODEL.M_diag * V_tilde
    fb = position_feedback(GAINS.K_xi, y, GAINS.eta)
    e1 = np.array([1.0, 0.0, 0.0])
    rhs36 = (-cross(Omega, P_tilde) - K_P * P_tilde - (R.T @ fb) / MODEL.M_diag
             - MODEL.beta_dq * (V_tilde @ V_tilde + 2 * V_tilde @ (R.T @ v_bar))
             / (np.linalg.norm(V) + np.linalg.norm(v_bar)) * (P_tilde + m2 * R.T @ v_bar)
             + alpha * cross(e1, Omega) + R.T @ f_bar + T_tilde_p * e1)
    model_side = _p_tilde_dot_model(R, V, Omega, T, v_bar, a_bar)
    # printed T_p = T̄ − α̇_r + β_dq(|V| − |v̄_r|)α_r: the same applied T means a T̃_p larger by
    # 2β_dq(|V| − |v̄_r|)α_r; printed f_p with −β_dl P (P = M V, body frame) instead of −β_dl p
    printed_sign = 2.0 * MODEL.beta_dq * (np.linalg.norm(V) - np.linalg.norm(v_bar)) * alpha * e1
    printed_P = R.T @ (MODEL.beta_dl * (p - MODEL.M_diag * V))
    tol = 1e-8 * (1 + abs(T) + np.abs(f_bar).max())
    return rhs36, model_side, printed_sign, printed_P, tol


def test_rewriting_36_is_exact_with_the_corrected_sign():
    """C1 and C2 (docs/controller.md): with T_p = T̄ − α̇_r − β_dq(|V| − |v̄_r|)α_r and −β_dl p
    in f_p, (33) → (36) is an identity of the control model (4a)."""
    rng = np.random.default_rng(5)
    for _ in range(200):
        rhs36, model_side, _, _, tol = _rewriting_36_point(rng)
        np.testing.assert_allclose(rhs36, model_side, atol=tol)
    assert MODEL.m1 < MODEL.m2


def test_rewriting_36_fails_with_the_printed_sign_or_the_printed_P():
    rng = np.random.default_rng(6)
    broken_sign = broken_P = 0
    for _ in range(200):
        rhs36, model_side, printed_sign, printed_P, tol = _rewriting_36_point(rng)
        broken_sign += np.abs(rhs36 + printed_sign - model_side).max() > 1e3 * tol
        broken_P += np.abs(rhs36 + printed_P - model_side).max() > 1e3 * tol
    assert broken_sign > 190, f"the printed sign of T_p only broke (36) at {broken_sign} of 200 states"
    assert broken_P > 190, f"the printed −β_dl P only broke (36) at {broken_P} of 200 states"


def test_inner_loop_closes_on_the_control_model():
    """C3: with the feed-forward Ĵ Ω̇_d of (14), the control model's rotational dynamics
    Ĵ Ω̇ = (ĴΩ) × Ω + (M̂V) × V + Γ̂_g + Γ give Ĵ Ω̃̇ = (ĴΩ) × Ω̃ − K1 Ω̃ − K2 I_Ω̃ exactly."""
    rng = np.random.default_rng(8)
    model = control_model(**{**{k: getattr(MODEL, k) for k in BASE_MODEL_FIELDS}, "r_G": [0.002, -0.001, 0.01]})
    inner = PARAMS.inner
    for _ in range(200):
        R = random_rotation(rng)
        V, Omega, Omega_d = rng.normal(size=3), rng.normal(scale=0.3, size=3), rng.normal(scale=0.3, size=3)
        Omega_d_dot, I_Omega = rng.normal(scale=0.3, size=3), rng.normal(scale=0.1, size=3)
        Gamma, Omega_tilde = inner_torque(model, inner, R, V, Omega, Omega_d, Omega_d_dot, I_Omega)
        J = model.J
        Gamma_g = model.m * model.g * cross(model.r_G, R[2, :])
        J_Omega_dot = cross(J * Omega, Omega) + cross(model.M_diag * V, V) + Gamma_g + Gamma
        np.testing.assert_allclose(J_Omega_dot - J * Omega_d_dot,
                                   cross(J * Omega, Omega_tilde) - inner.K1 * Omega_tilde - inner.K2 * I_Omega,
                                   atol=1e-9 * (1 + np.abs(Gamma).max()))
        np.testing.assert_array_equal(Omega_tilde, Omega - Omega_d)


# -- analytic derivatives against central finite differences -----------------------------
def _nominal_trajectory_point(rng):
    """A state, its time derivative along the control model (4a)/(1), and a circle reference."""
    R = random_rotation(rng)
    V = np.array([1.0, 0.0, 0.0]) + rng.normal(scale=0.2, size=3)
    Omega = rng.normal(scale=0.2, size=3)
    T = rng.uniform(-150, 150)
    return R, V, Omega, T


def _advance(R, V, Omega, T, s):
    """(R, V) after s seconds of (4a) with Ω held (second order in s is enough for a central
    difference), so that ṗ matches the control model exactly."""
    M = MODEL.M_diag
    V_dot = (cross(M * V, Omega) + drag_force(MODEL, V) + np.array([T, 0.0, 0.0])) / M
    Ox = np.array([[0, -Omega[2], Omega[1]], [Omega[2], 0, -Omega[0]], [-Omega[1], Omega[0], 0]])
    R_s = R @ (np.eye(3) + s * Ox + 0.5 * s * s * Ox @ Ox)
    V_s = V + s * V_dot
    return R_s, V_s, R @ V * s


def test_apparent_force_rate_and_alpha_rate_match_finite_differences():
    rng = np.random.default_rng(21)
    ref = CircleReference()
    for _ in range(30):
        R, V, Omega, T = _nominal_trajectory_point(rng)
        xi = rng.normal(scale=3, size=3)
        t = rng.uniform(0, 100)

        def quantities(s):
            R_s, V_s, dxi = _advance(R, V, Omega, T, s)
            r = ref.sample(t + s)
            p = R_s @ (MODEL.M_diag * V_s)
            y = GAINS.K_xi * (xi + dxi - r.xi)
            return apparent_force(MODEL, GAINS, p, r.v, r.a, y), alpha_r(MODEL, R_s, r.v)

        hs = 1e-5
        (fp, ap), (fm, am) = quantities(hs), quantities(-hs)
        r = ref.sample(t)
        p = R @ (MODEL.M_diag * V)
        y = GAINS.K_xi * (xi - r.xi)
        y_dot = GAINS.K_xi * (R @ V - r.v)
        f_dot = apparent_force_rate(MODEL, GAINS, p, momentum_rate(MODEL, R, V, T), r.v, r.a, r.j, y, y_dot)
        np.testing.assert_allclose(f_dot, (fp - fm) / (2 * hs), rtol=1e-4, atol=1e-3)
        assert alpha_r_rate(MODEL, R, Omega, r.v, r.a) == pytest.approx((ap - am) / (2 * hs), rel=1e-4, abs=1e-4)


@pytest.mark.parametrize("law", ["proposed", "simple"])
def test_omega_d_rate_matches_finite_difference(law):
    rng = np.random.default_rng(4)
    ref = CircleReference()
    for _ in range(30):
        R, V, Omega, T = _nominal_trajectory_point(rng)
        xi = rng.normal(scale=0.5, size=3)
        t = rng.uniform(0, 100)
        u0 = -np.array([1.0, 0.0, 0.0]) + rng.normal(scale=0.1, size=3)
        u0 /= np.linalg.norm(u0)

        def at(s, u):
            R_s, V_s, dxi = _advance(R, V, Omega, T, s)
            r = ref.sample(t + s)
            p = R_s @ (MODEL.M_diag * V_s)
            y = GAINS.K_xi * (xi + dxi - r.xi)
            y_dot = GAINS.K_xi * (R_s @ V_s - r.v)
            f = apparent_force(MODEL, GAINS, p, r.v, r.a, y)
            f_dot = apparent_force_rate(MODEL, GAINS, p, momentum_rate(MODEL, R_s, V_s, T), r.v, r.a, r.j, y, y_dot)
            a = alpha_r(MODEL, R_s, r.v)
            a_dot = alpha_r_rate(MODEL, R_s, Omega, r.v, r.a)
            if law == "simple":
                return simple_attitude(GAINS, R_s, Omega, f, f_dot, a, a_dot) + (np.zeros(3),)
            Od, Od_dot, Ou, _ = proposed_attitude(GAINS, R_s, Omega, f, f_dot, a, a_dot, u)
            return Od, Od_dot, Ou

        Od, Od_dot, Ou = at(0.0, u0)
        hs = 1e-5
        u_p, u_m = _rotate_on_sphere(u0, Ou, hs), _rotate_on_sphere(u0, Ou, -hs)
        fd = (at(hs, u_p)[0] - at(-hs, u_m)[0]) / (2 * hs)
        np.testing.assert_allclose(Od_dot, fd, rtol=2e-3, atol=2e-4)


# -- saturation and anti-windup ---------------------------------------------------------
def test_saturation_clips_and_flags():
    T, G, flags = saturate(250.0, np.array([-170.0, 10.0, 160.0]), PARAMS.limits)
    assert T == 200.0 and list(G) == [-160.0, 10.0, 160.0]
    assert list(flags) == [1, -1, 0, 0]
    T, G, flags = saturate(-300.0, np.array([0.0, 161.0, -1e9]), PARAMS.limits)
    assert T == -200.0 and list(flags) == [-1, 0, 1, -1]


def test_inner_integrator_freezes_only_in_the_saturating_direction():
    I = np.array([1.0, 1.0, 1.0])
    Omega_tilde = np.array([-0.5, 0.5, -0.5])
    flags = np.array([0, 1, 1, 0], dtype=np.int8)
    out = inner_integrator_step(I, Omega_tilde, flags, 0.1, True)
    # axis 0: Γ clipped high and Ω̃ < 0 would raise −K2 I further → frozen
    # axis 1: Γ clipped high but Ω̃ > 0 lowers the integral's push → integrates
    # axis 2: free → integrates
    np.testing.assert_allclose(out, [1.0, 1.05, 0.95])
    np.testing.assert_allclose(inner_integrator_step(I, Omega_tilde, flags, 0.1, False), [0.95, 1.05, 0.95])


# -- gain conditions ---------------------------------------------------------------------
def test_paper_gains_satisfy_38_at_the_paper_speed_and_not_beyond():
    assert check_gain_conditions(PARAMS, 1.0) == []
    violations = check_gain_conditions(PARAMS, 1.5)
    assert [v.gain for v in violations] == ["k_p1", "k_p2"]
    assert "(38)" in violations[0].message and "k_p1" in violations[0].message
    speed = max_admissible_speed(PARAMS)
    assert speed > 1.0 and speed < 1.1, f"the paper gains admit up to {speed:.4f} m/s, wanted just over 1 m/s"
    assert check_gain_conditions(PARAMS._replace(gains=PARAMS.gains._replace(k_p1=5.5)), 1.0)[0].gain == "k_p1"


def test_geometry_quaternion_derivative_matches_rotation_kinematics():
    rng = np.random.default_rng(2)
    q = quat_normalize(rng.normal(size=4))
    Omega = rng.normal(size=3)
    R = quat_to_rot(q)
    dt = 1e-7
    R2 = quat_to_rot(quat_normalize(q + dt * quat_derivative(q, Omega)))
    Ox = np.array([[0, -Omega[2], Omega[1]], [Omega[2], 0, -Omega[0]], [-Omega[1], Omega[0], 0]])
    np.testing.assert_allclose((R2 - R) / dt, R @ Ox, atol=1e-5)  # Ṙ = R Ω× (1)


def test_sat_is_a_norm_saturation():
    x = np.array([3.0, 4.0, 0.0])
    np.testing.assert_allclose(sat(x, 1.0), [0.6, 0.8, 0.0])
    np.testing.assert_allclose(sat(x, 10.0), x)


def test_one_sided_sigma_keeps_the_sign_of_forward_flight():
    eps = 150.0
    assert sigma(-400.0, eps, True) == -400.0      # ahead along the reference: unchanged
    assert sigma(-100.0, eps, True) == -eps
    assert sigma(300.0, eps, True) == -eps         # facing away: still treated as forward
    assert sigma(300.0, eps, False) == 300.0       # the printed σ keeps the tail-first sign


def test_omega_max_bounds_the_commanded_rate():
    bounded = PARAMS._replace(gains=GAINS._replace(omega_max=0.05))
    ref = CircleReference().sample(0.0)
    R = quat_to_rot(quat_normalize(np.array([0.3, 0.0, 0.0, 0.95])))   # facing far off the reference
    meas = Measurement(np.array([-20.0, 15.0, 10.0]), R, np.zeros(3), np.zeros(3))
    rates = []
    for params in (PARAMS, bounded):
        c = TrackingController(params)
        _, _, diag = c.step(c.initial_state(), meas, ref, 0.01)
        rates.append(np.linalg.norm([diag["Omega_d_x"], diag["Omega_d_y"], diag["Omega_d_z"]]))
    assert rates[0] > 0.05, f"the unbounded law should ask for more than 0.05 rad/s here, asked {rates[0]:.3f}"
    assert rates[1] <= 0.05 + 1e-12


# -- the augmented reference (30)/(31) with the integrator (29): C4 -------------------------
def _f_bar_and_rate(controller, state, meas, ref):
    """f̄_p and the analytic ḟ̄_p the outer loop computed, read from the "hybrid" filter state:
    unprimed, it starts at f̄_p and moves by dt·ḟ̄_p in one tick."""
    _, s0, _ = controller.outer(state, meas, ref, 0.0)
    _, s1, _ = controller.outer(state, meas, ref, 1.0)
    return s0.f_filt.copy(), s1.f_filt - s0.f_filt


def test_augmented_reference_is_differentiated_consistently():
    """C4: with Ï of (29) in v̄̇_r and ṽ̄ = ṽ + K_I İ in (31), the outer loop's analytic ḟ̄_p
    (integral term on) is the time derivative of its f̄_p along the control model (4a), the
    reference and the integrator's own motion."""
    c = TrackingController(PARAMS._replace(derivatives=DerivativeOptions(f_p_dot=2, tau=1e12)))
    rng = np.random.default_rng(13)
    reference = CircleReference()
    hs = 1e-5
    for _ in range(30):
        R, V, Omega, _ = _nominal_trajectory_point(rng)
        t = rng.uniform(0, 100)
        ref = reference.sample(t)
        xi = ref.xi + rng.normal(scale=0.3, size=3)
        I, I_dot = rng.normal(scale=0.1, size=3), rng.normal(scale=0.05, size=3)
        x = c.initial_state().x.copy()
        x[STATE.slice("I")], x[STATE.slice("I_dot")] = I, I_dot
        out, _, _ = c.outer(ControllerState(x), Measurement(xi, R, V, Omega), ref, 0.0)
        T = float(np.clip(out.thrust, -PARAMS.limits.thrust_max, PARAMS.limits.thrust_max))
        I_ddot = integrator_accel(I, I_dot, xi - ref.xi, INTEG)
        f_bar, f_bar_dot = _f_bar_and_rate(c, ControllerState(x), Measurement(xi, R, V, Omega), ref)

        def f_at(s):
            R_s, V_s, dxi = _advance(R, V, Omega, T, s)
            x_s = x.copy()
            x_s[STATE.slice("I")], x_s[STATE.slice("I_dot")] = I + s * I_dot, I_dot + s * I_ddot
            return _f_bar_and_rate(c, ControllerState(x_s), Measurement(xi + dxi, R_s, V_s, Omega),
                                   reference.sample(t + s))[0]

        np.testing.assert_allclose(f_bar_dot, (f_at(hs) - f_at(-hs)) / (2 * hs), rtol=1e-4, atol=1e-3)
        assert np.abs(f_bar).max() > 1.0


# -- outer() then inner() is step() ------------------------------------------------------------
def _control_model_flight(controller, n, dt):
    """Measurements along a flight of the control model (4a)/(4b) under the controller's own
    saturated commands, from Section IV's start (27 m off, 75° yaw, at rest): saturated thrust
    and torque, the join and the integrator at work. Yields (t, measurement, reference)."""
    model = controller.params.model
    M, J = model.M_diag, model.J
    ref = CircleReference()
    xi, R = np.array([-20.0, 15.0, 10.0]), euler_to_rot(0.0, 0.0, np.radians(75.0))
    V, Omega = np.zeros(3), np.zeros(3)
    state = controller.initial_state()
    for k in range(n):
        t = k * dt
        meas, r = Measurement(xi.copy(), R.copy(), V.copy(), Omega.copy()), ref.sample(t)
        yield t, meas, r
        cmd, state, _ = controller.step(state, meas, r, dt)
        V_dot = (cross(M * V, Omega) + drag_force(model, V) + model.beta_gb * R[2, :]
                 + np.array([cmd.thrust, 0.0, 0.0])) / M
        Omega_dot = (cross(J * Omega, Omega) + cross(M * V, V) + cmd.torque) / J
        xi = xi + dt * (R @ V)
        angle = np.linalg.norm(Omega) * dt
        if angle > 0.0:
            k_ = Omega / np.linalg.norm(Omega)
            K = np.array([[0, -k_[2], k_[1]], [k_[2], 0, -k_[0]], [-k_[1], k_[0], 0]])
            R = R @ (np.eye(3) + np.sin(angle) * K + (1 - np.cos(angle)) * K @ K)
        V, Omega = V + dt * V_dot, Omega + dt * Omega_dot


SPLIT_CASES = {
    "proposed": {},
    "simple": {"law": "simple"},
    "proposed, join": {"join": JoinParams(enabled=True)},
    "simple, join": {"law": "simple", "join": JoinParams(enabled=True)},
    "proposed, no integral": {"use_integral": False},
    "simple, no integral": {"law": "simple", "use_integral": False},
    "proposed, filtered": {"derivatives": DerivativeOptions(f_p_dot=1, tau=0.1)},
    "proposed, hybrid": {"derivatives": DerivativeOptions(f_p_dot=2, tau=0.5)},
    "tuned": None,
}


@pytest.mark.parametrize("case", list(SPLIT_CASES))
def test_outer_then_inner_is_step(case):
    """Running TrackingController.outer then .inner at one rate (same dt) gives the command,
    next state and diagnostics of .step, tick by tick along a flight."""
    params = load_profile("tuned").params if SPLIT_CASES[case] is None else PARAMS._replace(**SPLIT_CASES[case])
    c = TrackingController(params)
    dt = 0.01
    s_step = s_split = c.initial_state()
    saturated = joined = 0
    for t, meas, ref in _control_model_flight(c, 300, dt):
        cmd, s_step, diag = c.step(s_step, meas, ref, dt)
        setpoint, s_mid, diag_split = c.outer(s_split, meas, ref, dt)
        cmd_split, s_split = c.inner(s_mid, meas, setpoint, dt, diag_split)
        assert cmd_split.thrust == cmd.thrust, f"{case}, t = {t:.2f} s: T"
        np.testing.assert_array_equal(cmd_split.torque, cmd.torque, err_msg=f"{case}, t = {t:.2f} s: Γ")
        np.testing.assert_array_equal(cmd_split.flags, cmd.flags, err_msg=f"{case}, t = {t:.2f} s: flags")
        np.testing.assert_array_equal(s_split.x, s_step.x, err_msg=f"{case}, t = {t:.2f} s: state")
        np.testing.assert_array_equal(diag_split.values, diag.values, err_msg=f"{case}, t = {t:.2f} s: diagnostics")
        saturated += bool(np.any(cmd.flags))
        joined += s_step.join_phase == 1
    assert saturated > 50, f"{case}: only {saturated} of 300 ticks saturated; the flight should exercise the limits"
    assert np.any(s_step.I != 0.0) == params.use_integral
    assert (joined > 0) == params.join.enabled


# -- the corrections table of docs/controller.md -----------------------------------------------
def test_each_correction_cited_in_the_code_is_numbered_in_the_docs_with_an_existing_test():
    root = Path(__file__).resolve().parents[2]
    rows = re.findall(r"^\| (C\d+) \|(.*)$", (root / "docs" / "controller.md").read_text(), re.M)
    numbers = [n for n, _ in rows]
    assert numbers == [f"C{i}" for i in range(1, len(rows) + 1)], numbers
    tests = "\n".join(p.read_text() for p in (root / "tests").rglob("test_*.py"))
    for number, row in rows:
        named = re.findall(r"`(?:[\w/.]+::)?(test_\w+)`", row)
        assert named or "the same" in row, f"{number} names no test"
        for name in named:
            assert f"def {name}(" in tests, f"{number} cites {name}, which no test defines"
    cited = set()
    for folder in ("autopilot", "simulator", "auv_tools", "config"):
        for p in (root / folder).rglob("*"):
            if p.suffix in (".py", ".toml"):
                for line in p.read_text().splitlines():
                    if "correction" in line.lower() or "docs/controller.md" in line or "#" in line:
                        cited |= {f"C{n}" for n in re.findall(r"\bC(\d+)\b", line)}
    assert cited and cited <= set(numbers), f"the code cites {sorted(cited)}, docs/controller.md numbers {numbers}"
