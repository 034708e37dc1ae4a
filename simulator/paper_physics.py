"""The paper's right-hand side, eq. (1)–(3) (Leonard's formulation), as compiled kernels.

State x (13): ξ (NED position of B, m) | q (body→NED, scalar first) | P_h (N·s) | Π_h (N·m·s).
Input u (4): T (N) | Γ (N·m, body FRD). The parameters travel packed in one float64 array P
(PAPER_P below) so that the one RK4 of simulator.integrator can step every vehicle's dynamics
with the same signature `rhs(x, u, v_f, P, dx)`.
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.geometry import add_in_body, cross, norm, quat_derivative, quat_to_rot

N_STATE = 13

# Offsets of the packed parameters P: [[M, Dᵀ], [D, J]]⁻¹ row by row (36), β_gb, m g r_G,
# K_dl, K_dq, K_Ωl, K_Ωq (diagonals).
_MINV, _BETA, _MGRG, _KDL, _KDQ, _KOL, _KOQ = 0, 36, 37, 40, 43, 46, 49
P_SIZE = 52


def pack(Minv6, beta_gb, mg_rG, K_dl, K_dq, K_Ol, K_Oq) -> np.ndarray:
    """The packed parameter array P of the kernels below."""
    return np.concatenate([np.asarray(Minv6, dtype=float).ravel(), [float(beta_gb)], mg_rG, K_dl, K_dq,
                           K_Ol, K_Oq]).astype(np.float64)


@njit(cache=True)
def _minv(P):
    return P[_MINV:_MINV + 36].copy().reshape((6, 6))


@njit(cache=True)
def _velocities(x, v_f, Minv6):
    """(V_h, Ω, V, R) from the momenta: [V_h; Ω] = [[M, Dᵀ], [D, J]]⁻¹ [P_h; Π_h] (2)."""
    R = quat_to_rot(x[3:7])
    nu = Minv6 @ x[7:13]
    V_h = nu[0:3].copy()
    Omega = nu[3:6].copy()
    V_f = R.T @ v_f                      # V_f = Rᵀ v_f
    V = V_h + V_f                        # velocity over ground, body frame
    return V_h, Omega, V, R


@njit(cache=True)
def rhs_into(x, u, v_f, P, dx):
    """ẋ of (1)–(3) written into dx, in scalar arithmetic: no temporaries and no BLAS calls
    on 3-vectors, which would cost more than the physics itself."""
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    # R (body → NED) of q; row 2 of R is (Rᵀ e3)ᵀ, the gravity direction in the body frame
    r00 = 1.0 - 2.0 * (qy * qy + qz * qz)
    r01 = 2.0 * (qx * qy - qw * qz)
    r02 = 2.0 * (qx * qz + qw * qy)
    r10 = 2.0 * (qx * qy + qw * qz)
    r11 = 1.0 - 2.0 * (qx * qx + qz * qz)
    r12 = 2.0 * (qy * qz - qw * qx)
    r20 = 2.0 * (qx * qz - qw * qy)
    r21 = 2.0 * (qy * qz + qw * qx)
    r22 = 1.0 - 2.0 * (qx * qx + qy * qy)
    # [V_h; Ω] = [[M, Dᵀ], [D, J]]⁻¹ [P_h; Π_h] (2)
    nu0 = nu1 = nu2 = nu3 = nu4 = nu5 = 0.0
    for j in range(6):
        m = x[7 + j]
        nu0 += P[_MINV + j] * m
        nu1 += P[_MINV + 6 + j] * m
        nu2 += P[_MINV + 12 + j] * m
        nu3 += P[_MINV + 18 + j] * m
        nu4 += P[_MINV + 24 + j] * m
        nu5 += P[_MINV + 30 + j] * m
    vh0, vh1, vh2 = nu0, nu1, nu2            # V_h, relative to the water
    w0, w1, w2 = nu3, nu4, nu5               # Ω
    # V = V_h + V_f with V_f = Rᵀ v_f: the kinematics use the velocity over ground
    V0 = vh0 + r00 * v_f[0] + r10 * v_f[1] + r20 * v_f[2]
    V1 = vh1 + r01 * v_f[0] + r11 * v_f[1] + r21 * v_f[2]
    V2 = vh2 + r02 * v_f[0] + r12 * v_f[1] + r22 * v_f[2]
    # ξ̇ = R V (1)
    dx[0] = r00 * V0 + r01 * V1 + r02 * V2
    dx[1] = r10 * V0 + r11 * V1 + r12 * V2
    dx[2] = r20 * V0 + r21 * V1 + r22 * V2
    # q̇ = ½ q ⊗ (0, Ω), the quaternion form of Ṙ = R Ω× (1)
    dx[3] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)
    dx[4] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dx[5] = 0.5 * (qw * w1 + qz * w0 - qx * w2)
    dx[6] = 0.5 * (qw * w2 + qx * w1 - qy * w0)
    P0, P1, P2 = x[7], x[8], x[9]
    Pi0, Pi1, Pi2 = x[10], x[11], x[12]
    nvh = math.sqrt(vh0 * vh0 + vh1 * vh1 + vh2 * vh2)
    nw = math.sqrt(w0 * w0 + w1 * w1 + w2 * w2)
    beta_gb = P[_BETA]
    # Ṗ_h = P_h × Ω + β_gb Rᵀe3 − K_dl V_h − |V_h| K_dq V_h + T e1 (3), first row
    dx[7] = P1 * w2 - P2 * w1 + beta_gb * r20 - (P[_KDL] + nvh * P[_KDQ]) * vh0 + u[0]
    dx[8] = P2 * w0 - P0 * w2 + beta_gb * r21 - (P[_KDL + 1] + nvh * P[_KDQ + 1]) * vh1
    dx[9] = P0 * w1 - P1 * w0 + beta_gb * r22 - (P[_KDL + 2] + nvh * P[_KDQ + 2]) * vh2
    # Π̇_h = Π_h × Ω + P_h × V_h + m g r_G × Rᵀe3 − K_Ωl Ω − K_Ωq |Ω| Ω + Γ (3), second row
    g0, g1, g2 = P[_MGRG], P[_MGRG + 1], P[_MGRG + 2]
    dx[10] = (Pi1 * w2 - Pi2 * w1 + P1 * vh2 - P2 * vh1 + g1 * r22 - g2 * r21
              - (P[_KOL] + nw * P[_KOQ]) * w0 + u[1])
    dx[11] = (Pi2 * w0 - Pi0 * w2 + P2 * vh0 - P0 * vh2 + g2 * r20 - g0 * r22
              - (P[_KOL + 1] + nw * P[_KOQ + 1]) * w1 + u[2])
    dx[12] = (Pi0 * w1 - Pi1 * w0 + P0 * vh1 - P1 * vh0 + g0 * r21 - g1 * r20
              - (P[_KOL + 2] + nw * P[_KOQ + 2]) * w2 + u[3])


@njit(cache=True)
def rhs(x, u, v_f, P):
    dx = np.empty(13)
    rhs_into(x, u, v_f, P, dx)
    return dx


@njit(cache=True)
def rhs_reference(x, u, v_f, P):
    """(1)–(3) in vector form, line for line as printed: the readable twin of rhs_into,
    kept so a test can check the fast version against it."""
    Minv6 = _minv(P)
    beta_gb = P[_BETA]
    mg_rG = P[_MGRG:_MGRG + 3].copy()
    K_dl, K_dq = P[_KDL:_KDL + 3].copy(), P[_KDQ:_KDQ + 3].copy()
    K_Ol, K_Oq = P[_KOL:_KOL + 3].copy(), P[_KOQ:_KOQ + 3].copy()
    V_h, Omega, V, R = _velocities(x, v_f, Minv6)
    P_h = x[7:10]
    Pi_h = x[10:13]
    g_b = R[2, :].copy()                 # Rᵀ e3, gravity direction in the body frame
    F_gb = beta_gb * g_b                 # F_gb = β_gb Rᵀe3
    Gamma_g = cross(mg_rG, g_b)          # Γ_g = m g r_G× Rᵀe3
    F_d = -K_dl * V_h - norm(V_h) * K_dq * V_h            # F_d(V_h)
    Gamma_d = -K_Ol * Omega - K_Oq * norm(Omega) * Omega  # Γ_d = −K_Ωl Ω − K_Ωq |Ω| Ω
    thrust = np.array([u[0], 0.0, 0.0])                   # T e1
    dx = np.empty(13)
    dx[0:3] = R @ V                                       # ξ̇ = R V (1)
    dx[3:7] = quat_derivative(x[3:7], Omega)              # Ṙ = R Ω× (1)
    dx[7:10] = cross(P_h, Omega) + F_gb + F_d + thrust    # (3), first row
    dx[10:13] = cross(Pi_h, Omega) + cross(P_h, V_h) + Gamma_g + Gamma_d + u[1:4]  # (3), second row
    return dx


@njit(cache=True)
def body_velocity(x, v_f, P):
    """[V; Ω] (V over ground, body) of one state, in scalar arithmetic for the SITL loop."""
    out = np.zeros(6)
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += P[_MINV + 6 * i + j] * x[7 + j]
        out[i] = acc
    add_in_body(out, x[3:7], v_f)                         # V = V_h + Rᵀ v_f
    return out


@njit(cache=True)
def observe_series(states, VF, P):
    """(N, 6) body [V; Ω] (V over ground) of each state row, with the current VF[i] of that row."""
    Minv6 = _minv(P)
    n = states.shape[0]
    out = np.empty((n, 6))
    for i in range(n):
        V_h, Omega, V, _ = _velocities(states[i], VF[i], Minv6)
        out[i, 0:3] = V
        out[i, 3:6] = Omega
    return out


@njit(cache=True)
def velocities(x, v_f, P):
    """(V_h, Ω, V, R) of one state (Python callers: VehicleModel.observe)."""
    return _velocities(x, v_f, _minv(P))
