"""Outer loop: thrust and desired angular velocity from the apparent force (Section III).

Each function is one equation (or a small group) of the paper, in its symbols, for the
augmented variables of Section III-C: the caller passes ξ̄_r, v̄_r, ... of (30); with the
integrator off they equal ξ_r, v_r, ... and the formulas are those of Section III-B.
Corrections to the printed paper (docs/controller.md): C1, the sign of the β_dq term in T_p
(11)/(13)/(35); C2, −β_dl p (not P) in f_p. The model's derived quantities (m12, β_dl, β_dq,
the diagonals of M̂, K̂_dl, K̂_dq) are fields of ControlModel, computed once by control_model.
The 3-vectors are autopilot.vec3's Vec3 values (arrays work too: tests pass arrays).
"""

from __future__ import annotations

import math

from numba import njit

from autopilot.geometry import col_dot
from autopilot.vec3 import add_x, row3, rot, rot_t, vcross as cross, vdot as dot3, vec3, vnorm as norm

_TINY = 1e-9


@njit(cache=True, inline="always")
def h(s, eta):
    """h(s) = 1/√(1 + s/η²) of (39): h(|y|²)|y| < η."""
    return 1.0 / math.sqrt(1.0 + s / (eta * eta))


@njit(cache=True, inline="always")
def h_prime(s, eta):
    return -0.5 / (eta * eta) * (1.0 + s / (eta * eta)) ** -1.5


@njit(cache=True, inline="always")
def sigma(x, eps, forward=False):
    """σ of (28): keeps |α_r| ≥ ε in the divisions of (27).

    `forward`: the one-sided variant min(α_r, −ε). With m12 < 0, α_r < 0 means moving ahead
    along the reference (Remark 2); a vehicle that faces away has α_r > 0, and the printed σ
    then lets the law settle on the tail-first equilibrium. The one-sided σ keeps the sign
    of forward flight, so the term |f̄_p|/σ e1 × u turns the vehicle round instead."""
    if forward:
        return min(x, -eps)
    if abs(x) > eps:
        return x
    if x > 0.0:
        return eps
    return -eps


@njit(cache=True, inline="always")
def sigma_slope(x, eps, forward=False):
    if forward:
        return 1.0 if x < -eps else 0.0
    return 1.0 if abs(x) > eps else 0.0


@njit(cache=True, inline="always")
def position_feedback(K_xi, y, eta):
    """K_ξ h(|ȳ|²) ȳ, the bounded position term of (15)/(36)."""
    return K_xi * (h(dot3(y, y), eta) * y)


@njit(cache=True, inline="always")
def position_feedback_rate(K_xi, y, y_dot, eta):
    s = dot3(y, y)
    return K_xi * (h_prime(s, eta) * 2.0 * dot3(y, y_dot) * y + h(s, eta) * y_dot)


@njit(cache=True, inline="always")
def drag_force(model, V):
    """F_d(V) = −K̂_dl V − |V| K̂_dq V (control model, diagonal, axisymmetric)."""
    return -model.K_dl * V - norm(V) * model.K_dq * V


@njit(cache=True, inline="always")
def momentum_rate(model, R, V, thrust):
    """ṗ = d/dt (R M V) from (4a) with Δ_F = 0: β_gb e3 + R (F_d(V) + T e1); free of Ω."""
    F = add_x(drag_force(model, V), thrust)
    out = rot(R, F)
    return vec3(out[0], out[1], out[2] + model.beta_gb)


@njit(cache=True, inline="always")
def alpha_r(model, R, v_bar):
    """α_r = m12 e1ᵀ Rᵀ v̄_r (34)."""
    return model.m12 * col_dot(R, 0, v_bar)


@njit(cache=True, inline="always")
def alpha_r_rate(model, R, Omega, v_bar, a_bar):
    """α̇_r = m12 e1ᵀ (Rᵀv̄_r × Ω + Rᵀ v̄̇_r), from Ṙᵀ = −Ω× Rᵀ."""
    w = rot_t(R, v_bar)
    return model.m12 * (w[1] * Omega[2] - w[2] * Omega[1] + col_dot(R, 0, a_bar))


@njit(cache=True, inline="always")
def apparent_force(model, gains, p, v_bar, a_bar, y_bar):
    """f̄_p of (37) built on f_p of (35) (inertial frame)."""
    m2 = model.m2
    f_p = -model.beta_dl * p - model.beta_dq * norm(v_bar) * p - m2 * a_bar   # (35), C2
    f_p = vec3(f_p[0], f_p[1], f_p[2] + model.beta_gb)
    return f_p + gains.k_p1 * (p - m2 * v_bar) + position_feedback(gains.K_xi, y_bar, gains.eta) / m2  # (37)


@njit(cache=True, inline="always")
def apparent_force_rate(model, gains, p, p_dot, v_bar, a_bar, j_bar, y_bar, y_bar_dot):
    """ḟ̄_p, term by term from (35)/(37), with ṗ from the control model (4a)."""
    m2 = model.m2
    speed = max(norm(v_bar), _TINY)
    speed_dot = dot3(v_bar, a_bar) / speed
    f_p_dot = -model.beta_dl * p_dot - model.beta_dq * (speed_dot * p + speed * p_dot) - m2 * j_bar
    return (f_p_dot + gains.k_p1 * (p_dot - m2 * a_bar)
            + position_feedback_rate(gains.K_xi, y_bar, y_bar_dot, gains.eta) / m2)


@njit(cache=True, inline="always")
def thrust_command(model, gains, R, V, f_bar, alpha, alpha_dot, v_bar, y_bar):
    """T from T̃_p = −e1ᵀRᵀf̄_p (25), unwinding (37), (35) with correction C1, and T̄ of (5)."""
    m1, m2, m12 = model.m1, model.m2, model.m12
    T_tilde_p = -col_dot(R, 0, f_bar)                                     # (25)
    P_tilde_1 = m1 * (V[0] - col_dot(R, 0, v_bar))                        # (31): P̃ = M Ṽ
    fb = position_feedback(gains.K_xi, y_bar, gains.eta)
    T_p = (T_tilde_p + gains.k_p1 * alpha - gains.k_p2 * P_tilde_1
           + m12 / (m1 * m2) * col_dot(R, 0, fb))                         # (37)
    speed = norm(V)
    T_bar = T_p + alpha_dot + model.beta_dq * (speed - norm(v_bar)) * alpha   # (35), C1
    return (T_bar + (model.k_dl1 - m1 * model.beta_dl) * V[0]
            + (model.k_dq1 - m1 * model.beta_dq) * speed * V[0])          # (5)


@njit(cache=True, inline="always")
def roll_term(R, Omega, k_lambda):
    """λ = k_λ e1ᵀ(e3 × Rᵀe3) (39) and λ̇ (with d/dt Rᵀe3 = Rᵀe3 × Ω)."""
    g3 = row3(R, 2)
    lam = -k_lambda * g3[1]
    lam_dot = -k_lambda * (g3[2] * Omega[0] - g3[0] * Omega[2])
    return lam, lam_dot


@njit(cache=True, inline="always")
def proposed_attitude(gains, R, Omega, f_bar, f_bar_dot, alpha, alpha_dot, u):
    """Ω_d, Ω̇_d and Ω_u of (27) with Ω_γ of (23); Ω̇_d is exact given ḟ̄_p and α̇_r.

    Returns (Omega_d, Omega_d_dot, Omega_u, Omega_gamma).
    """
    e1 = vec3(1.0, 0.0, 0.0)
    nf = max(norm(f_bar), _TINY)
    gamma = f_bar / nf
    Omega_gamma = -cross(f_bar, f_bar_dot) / (nf * nf)                    # (23)
    g = rot_t(R, gamma)                                                   # Rᵀγ
    s = sigma(alpha, gains.epsilon, gains.sigma_forward)
    a = nf / s                                                            # |f̄_p| / σ(α_r)
    e1u = cross(e1, u)
    denom = max(1.0 + dot3(u, g), _TINY)
    w = cross(g, u) / denom
    lam, lam_dot = roll_term(R, Omega, gains.k_lambda)
    Omega_d = add_x(a * e1u - gains.k_u * w, lam)                         # (27), first row
    RtOg = rot_t(R, Omega_gamma)
    Omega_u = a * e1u + (RtOg - u * dot3(u, RtOg)) + lam * (e1 - u * u[0])   # (27), second row
    u_dot = cross(u, Omega_u)                                             # (22)
    # Ω̇_d: differentiate each factor of the first row of (27).
    a_dot = dot3(f_bar, f_bar_dot) / nf / s - nf * sigma_slope(alpha, gains.epsilon, gains.sigma_forward) * alpha_dot / (s * s)
    g_dot = cross(g, Omega + RtOg)
    w_dot = (cross(g_dot, u) + cross(g, u_dot)) / denom - w * (dot3(u_dot, g) + dot3(u, g_dot)) / denom
    Omega_d_dot = add_x(a_dot * e1u + a * cross(e1, u_dot) - gains.k_u * w_dot, lam_dot)
    return Omega_d, Omega_d_dot, Omega_u, Omega_gamma


@njit(cache=True, inline="always")
def simple_attitude(gains, R, Omega, f_bar, f_bar_dot, alpha, alpha_dot):
    """Ω_d of the simple controller (21), with σ(α_r) and the roll term λ e1; Ω̇_d exact."""
    gf = rot_t(R, f_bar)
    gf_dot = cross(gf, Omega) + rot_t(R, f_bar_dot)
    s = sigma(alpha, gains.epsilon, gains.sigma_forward)
    s_dot = sigma_slope(alpha, gains.epsilon, gains.sigma_forward) * alpha_dot
    lam, lam_dot = roll_term(R, Omega, gains.k_lambda)
    Omega_d = vec3(lam, -gf[2] / s, gf[1] / s)                             # (21)
    Omega_d_dot = vec3(lam_dot,
                            -gf_dot[2] / s + gf[2] * s_dot / (s * s),
                       gf_dot[1] / s - gf[1] * s_dot / (s * s))
    return Omega_d, Omega_d_dot
