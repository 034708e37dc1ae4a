"""Inner loop: the torque law (14) with an integrator on Ω̃ protected against windup.

    Γ = −K1 Ω̃ − K2 I_Ω̃ + Ĵ Ω̇_d − (ĴΩ) × Ω_d − (M̂V) × V − Γ̂_g − Γ̂_d       (14)

with correction C3 (docs/controller.md): the feed-forward is Ĵ Ω̇_d, not Ĵ Ω̃̇_d as printed.
With Γ̂_d = 0 (as in the paper) and Γ̂_g = m g r̂_G × Rᵀe3 (zero with r̂_G = 0). The closed
loop is Ĵ Ω̃̇ = (ĴΩ) × Ω̃ − K1 Ω̃ − K2 I_Ω̃ on the control model.
"""

from __future__ import annotations

from numba import njit

from autopilot.geometry import cross


@njit(cache=True, inline="always")
def inner_torque(model, gains, R, V, Omega, Omega_d, Omega_d_dot, I_Omega):
    """Γ of (14) before saturation, and Ω̃ = Ω − Ω_d."""
    Omega_tilde = Omega - Omega_d
    J = model.J
    Gamma_g = model.m * model.g * cross(model.r_G, R[2, :].copy())
    Gamma = (-gains.K1 * Omega_tilde - gains.K2 * I_Omega + J * Omega_d_dot
             - cross(J * Omega, Omega_d) - cross(model.M_diag * V, V) - Gamma_g)
    return Gamma, Omega_tilde


@njit(cache=True, inline="always")
def inner_integrator_step(I_Omega, Omega_tilde, flags, dt, anti_windup):
    """I_Ω̃ += Ω̃ dt, except on an axis whose torque saturated this tick in the direction the
    integral would push it further (flags[1:] from the saturation stage), as PX4's rate
    controller and ArduPilot's AC_PID::update_i do."""
    out = I_Omega.copy()
    for i in range(3):
        f = flags[i + 1]
        if anti_windup and f != 0 and f * Omega_tilde[i] < 0.0:
            continue
        out[i] += dt * Omega_tilde[i]
    return out
