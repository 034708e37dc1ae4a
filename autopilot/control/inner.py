"""Inner loop: the torque law (14) with an integrator on Ω̃ protected against windup.

    Γ = −K1 Ω̃ − K2 I_Ω̃ + Ĵ Ω̇_d − (ĴΩ) × Ω_d − (M̂V) × V − Γ̂_g − Γ̂_d       (14)

with correction C3 (docs/controller.md): the feed-forward is Ĵ Ω̇_d, not Ĵ Ω̃̇_d as printed.
With Γ̂_d = 0 (as in the paper) and Γ̂_g = m g r̂_G × Rᵀe3 (zero with r̂_G = 0). The closed
loop is Ĵ Ω̃̇ = (ĴΩ) × Ω̃ − K1 Ω̃ − K2 I_Ω̃ on the control model.
"""

from __future__ import annotations

from numba import njit

from autopilot.vec3 import as_vec3, row3, vcross as cross, vec3


@njit(cache=True, inline="always")
def inner_torque(model, gains, R, V, Omega, Omega_d, Omega_d_dot, I_Omega):
    """Γ of (14) before saturation, and Ω̃ = Ω − Ω_d."""
    Omega_tilde = as_vec3(Omega) - Omega_d
    J = model.J
    Gamma_g = model.m * model.g * cross(model.r_G, row3(R, 2))
    Gamma = (-gains.K1 * Omega_tilde - gains.K2 * I_Omega + J * Omega_d_dot
             - cross(J * Omega, Omega_d) - cross(model.M_diag * V, V) - Gamma_g)
    return Gamma, Omega_tilde


@njit(cache=True, inline="always")
def inner_integrator_step(I_Omega, Omega_tilde, flags, dt, anti_windup):
    """I_Ω̃ += Ω̃ dt, except on an axis whose torque saturated this tick in the direction the
    integral would push it further (flags[1:] from the saturation stage), as PX4's rate
    controller and ArduPilot's AC_PID::update_i do."""
    return vec3(_integrate_axis(I_Omega[0], Omega_tilde[0], flags[1], dt, anti_windup),
                _integrate_axis(I_Omega[1], Omega_tilde[1], flags[2], dt, anti_windup),
                _integrate_axis(I_Omega[2], Omega_tilde[2], flags[3], dt, anti_windup))


@njit(cache=True, inline="always")
def _integrate_axis(I, Omega_tilde, flag, dt, anti_windup):
    """One axis of inner_integrator_step."""
    if anti_windup and flag != 0 and flag * Omega_tilde < 0.0:
        return I
    return I + dt * Omega_tilde
