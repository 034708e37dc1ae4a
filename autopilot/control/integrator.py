"""The bounded nonlinear second-order integrator of the position error, eq. (29).

    Ï = −2 k_vI İ + sat_{Ï_max/2}( k_pI (−I + sat_{δ_I}(I + ξ̃)) )        (29)

with correction C4 (docs/controller.md): the left side is Ï, the damping −2 k_vI İ.
Saturations act on the vector norm. Ultimately |İ| ≤ Ï_max/(4 k_vI) (correction C6) and
|Ï| ≤ Ï_max. The third derivative I⃛ is exact (given ξ̃̇) so that the augmented reference
(30) and its derivatives stay analytic.
"""

from __future__ import annotations

from numba import njit

from autopilot.vec3 import as_vec3, vdot as dot3, vnorm as norm


@njit(cache=True, inline="always")
def sat(x, limit):
    """sat_limit(x) = x min(1, limit/|x|): saturation of the vector norm."""
    n = norm(x)
    if n <= limit:
        return as_vec3(x)
    return as_vec3(x) * (limit / n)


@njit(cache=True, inline="always")
def sat_rate(x, x_dot, limit):
    """d/dt sat_limit(x) for a given ẋ (the projection of ẋ tangent to the sphere when saturated)."""
    n = norm(x)
    if n <= limit:
        return as_vec3(x_dot)
    xhat = as_vec3(x) / n
    return (limit / n) * (as_vec3(x_dot) - xhat * dot3(xhat, x_dot))


@njit(cache=True, inline="always")
def integrator_accel(I, I_dot, xi_tilde, p):
    """Ï of (29)."""
    inner = p.k_pI * (-I + sat(I + xi_tilde, p.delta_I))
    return -2.0 * p.k_vI * I_dot + sat(inner, 0.5 * p.I_ddot_max)


@njit(cache=True, inline="always")
def integrator_jerk(I, I_dot, I_ddot, xi_tilde, xi_tilde_dot, p):
    """I⃛ = d/dt of (29), with ξ̃̇ = v − v_r."""
    s = I + xi_tilde
    inner = p.k_pI * (-I + sat(s, p.delta_I))
    inner_dot = p.k_pI * (-I_dot + sat_rate(s, I_dot + xi_tilde_dot, p.delta_I))
    return -2.0 * p.k_vI * I_ddot + sat_rate(inner, inner_dot, 0.5 * p.I_ddot_max)


@njit(cache=True, inline="always")
def integrator_step(I, I_dot, I_ddot, dt):
    """One semi-implicit Euler step of (29) over a control period with ξ̃ held."""
    I_dot_new = I_dot + dt * I_ddot
    return I + dt * I_dot_new, I_dot_new


def ultimate_bounds(p) -> tuple[float, float, float]:
    """Ultimate bounds of |I|, |İ|, |Ï| as stated with (29), |İ| with correction C6 (docs/controller.md)."""
    return (p.delta_I + p.I_ddot_max / (2.0 * p.k_vI ** 2),
            p.I_ddot_max / (4.0 * p.k_vI),
            p.I_ddot_max)
