"""REMUS 100 right-hand side (Fossen 2021, §8.4.2; PythonVehicleSimulator's remus100.py and
the four-fin torpedo.py), as a compiled kernel over packed parameters.

    M ν̇_r = τ_fins + τ_prop + τ_liftdrag + τ_crossflow − (C_RB(ν_r) + C_A(ν_r) + D(ν_r)) ν_r − g(η)

State x (18): ξ (3, m, NED) | q (4, body→NED) | ν_r = ν − ν_c (6: relative velocity, body, and
rates) | δ (4, rad, fin angles: top, bottom, port, starboard) | n (1, rpm, propeller).
Input u (5): n_c (rpm) | δ_c (4, rad), already within the actuators' limits.
The current v_f (NED, constant over the step) gives ν_c = [Rᵀ v_f; 0]: ν̇ = ν̇_r + ν̇_c, and
ν̇_c = −Ω × ν_c is the published Dν_c (remus100.py, generalised from yaw to any rotation).

Parameters P: laid out by PARAMS below (simulator.remus100 fills them from the vehicle file).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

from autopilot.geometry import add_in_body, quat_to_rot

N_STATE = 18
N_INPUT = 5
N_FINS = 4

# -- packed parameters: (name, size) in order; the offsets below are module constants -------
PARAMS = (
    ("M", 36),          # M = M_RB + M_A at CO, row by row
    ("MINV", 36),       # M⁻¹
    ("MRB", 36),        # M_RB at CO (C_RB = m2c(M_RB, ν_r))
    ("MA", 36),         # M_A at CO (C_A = m2c(M_A, ν_r), Munk terms zeroed)
    ("D", 6),           # linear damping diagonal at low speed
    ("FADE", 1),        # D_11, D_22 scaled by exp(−FADE U_r)
    ("RHO", 1),         # kg/m³
    ("W", 1),           # N, weight
    ("B", 1),           # N, buoyancy
    ("RBG", 3),         # m, CG w.r.t. CO
    ("RBB", 3),         # m, CB w.r.t. CO
    ("L", 1),           # m, hull length
    ("DIAM", 1),        # m, hull diameter
    ("S", 1),           # m², hull reference area (0.7 L diam)
    ("CD0", 1),         # parasitic drag coefficient on S
    ("OSWALD", 1),      # Oswald efficiency of the hull's lift/drag
    ("CDCF", 1),        # Hoerner's 2-D cross-flow coefficient
    ("STRIPS", 1),      # cross-flow strips
    ("FIN_AREA", 4),    # m², per fin (top, bottom, port, starboard)
    ("FIN_CL", 4),      # lift slope per fin, 1/rad
    ("FIN_POS", 12),    # m, centre of pressure of each fin, body (x, y, z)
    ("FIN_KIND", 4),    # 0 = rudder (lift along −y, speed in the x–y plane), 1 = stern plane (−z, x–z)
    ("FIN_TAU", 1),     # s, fin servo time constant
    ("PROP_D", 1),      # m
    ("PROP_T", 1),      # thrust deduction t
    ("PROP_WAKE", 1),   # V_a / U
    ("KT0", 1),
    ("KQ0", 1),
    ("KTMAX", 1),
    ("KQMAX", 1),
    ("JMAX", 1),
    ("PROP_TAU", 1),    # s, rpm time constant
    ("KQ_FACTOR", 1),   # the published roll torque is K_prop / 10
)
OFFSET = {}
_o = 0
for _name, _size in PARAMS:
    OFFSET[_name] = _o
    _o += _size
P_SIZE = _o
(_M, _MINV, _MRB, _MA, _D, _FADE, _RHO, _W, _B, _RBG, _RBB, _L, _DIAM, _S, _CD0, _OSWALD, _CDCF, _STRIPS,
 _FIN_AREA, _FIN_CL, _FIN_POS, _FIN_KIND, _FIN_TAU, _PROP_D, _PROP_T, _PROP_WAKE, _KT0, _KQ0, _KTMAX, _KQMAX,
 _JMAX, _PROP_TAU, _KQ_FACTOR) = (OFFSET[name] for name, _ in PARAMS)


@njit(cache=True)
def _hull_lift_drag(diam, S, CD_0, oswald, alpha, U_r, rho, tau):
    """Beard & McLain's wing-profile lift and drag of the hull over α (Fossen's forceLiftDrag),
    added to tau: CL = CL_α α, CD = CD_0 + CL²/(π e AR), AR = b²/S."""
    AR = diam * diam / S
    CL_alpha = math.pi * AR / (1.0 + math.sqrt(1.0 + (AR / 2.0) ** 2))
    CL = CL_alpha * alpha
    CD = CD_0 + CL * CL / (math.pi * oswald * AR)
    F_drag = 0.5 * rho * U_r * U_r * S * CD
    F_lift = 0.5 * rho * U_r * U_r * S * CL
    tau[0] += math.cos(alpha) * (-F_drag) - math.sin(alpha) * (-F_lift)
    tau[2] += math.sin(alpha) * (-F_drag) + math.cos(alpha) * (-F_lift)


@njit(cache=True)
def _cross_flow(L, diam, cd_2D, strips, v_r, r, rho, tau):
    """Cross-flow drag by strip theory (Fossen's crossFlowDrag): stations at x = −L/2 + i L/n,
    i = 0..n (the published code sums n + 1 stations), each −½ ρ T C_d |v + x r| (v + x r) dx."""
    n = int(strips)
    dx = L / n
    Y = 0.0
    N = 0.0
    xL = -L / 2.0
    for _ in range(n + 1):
        w = v_r + xL * r
        ucf = abs(w) * w
        Y -= 0.5 * rho * diam * cd_2D * ucf * dx
        N -= 0.5 * rho * diam * cd_2D * xL * ucf * dx
        xL += dx
    tau[1] += Y
    tau[5] += N


@njit(cache=True, inline="always")
def _sym(Mflat, off, i, j):
    """Entry (i, j) of the symmetric part ½ (M + Mᵀ) of the 6×6 matrix packed row by row at off."""
    return 0.5 * (Mflat[off + 6 * i + j] + Mflat[off + 6 * j + i])


@njit(cache=True, inline="always")
def _c_entry(i, j, a0, a1, a2, b0, b1, b2, munk_free):
    """C[i, j] of C(ν) = [[0, −S(d1)], [−S(d1), −S(d2)]] (Fossen 2021, (3.46)), d1 = (a0, a1, a2),
    d2 = (b0, b1, b2); with `munk_free` the added-mass entries C[4][0], C[0][4], C[4][2],
    C[2][4], C[5][0], C[0][5], C[5][1], C[1][5] are zero (see _coriolis_into)."""
    if munk_free and ((i == 4 and (j == 0 or j == 2)) or (j == 4 and (i == 0 or i == 2))
                      or (i == 5 and (j == 0 or j == 1)) or (j == 5 and (i == 0 or i == 1))):
        return 0.0
    if i < 3 and j < 3:
        return 0.0
    if i < 3:                                   # −S(d1) at rows 0..2, columns 3..5
        x, y, z, r, c = a0, a1, a2, i, j - 3
    elif j < 3:                                 # −S(d1) at rows 3..5, columns 0..2
        x, y, z, r, c = a0, a1, a2, i - 3, j
    else:                                       # −S(d2)
        x, y, z, r, c = b0, b1, b2, i - 3, j - 3
    if r == 0:
        return z if c == 1 else (-y if c == 2 else 0.0)
    if r == 1:
        return -z if c == 0 else (x if c == 2 else 0.0)
    return y if c == 0 else (-x if c == 1 else 0.0)


@njit(cache=True)
def _coriolis_into(Mflat, off, nu, out, munk_free):
    """out += C(ν) ν with C = m2c(M, ν) (Fossen 2021, (3.46)); with `munk_free` the added-mass
    entries C[4][0], C[0][4], C[4][2], C[2][4], C[5][0], C[0][5], C[5][1], C[1][5] are zero,
    the published model's choice (no Munk moment without quadratic rotational damping). In
    scalars, with no 6×6 matrix built: the same products and sums in the same order as
    forming M = sym(M), d1, d2 and C and then C ν (each row summed over all six columns)."""
    a0 = a1 = a2 = b0 = b1 = b2 = 0.0            # d1 = M11 ν1 + M12 ν2, d2 = M21 ν1 + M22 ν2
    for j in range(3):
        a0 += _sym(Mflat, off, 0, j) * nu[j] + _sym(Mflat, off, 0, 3 + j) * nu[3 + j]
        a1 += _sym(Mflat, off, 1, j) * nu[j] + _sym(Mflat, off, 1, 3 + j) * nu[3 + j]
        a2 += _sym(Mflat, off, 2, j) * nu[j] + _sym(Mflat, off, 2, 3 + j) * nu[3 + j]
        b0 += _sym(Mflat, off, 3, j) * nu[j] + _sym(Mflat, off, 3, 3 + j) * nu[3 + j]
        b1 += _sym(Mflat, off, 4, j) * nu[j] + _sym(Mflat, off, 4, 3 + j) * nu[3 + j]
        b2 += _sym(Mflat, off, 5, j) * nu[j] + _sym(Mflat, off, 5, 3 + j) * nu[3 + j]
    for i in range(6):
        acc = 0.0
        for j in range(6):
            acc += _c_entry(i, j, a0, a1, a2, b0, b1, b2, munk_free) * nu[j]
        out[i] += acc


@njit(cache=True)
def propeller(P, n, U):
    """(X, K): thrust (N, before the thrust deduction) and roll torque (N·m, before the
    published factor) of the propeller at n rpm and vehicle speed U (remus100.py: linear
    K_T(J_a), K_Q(J_a) for n > 0, their J = 0 values in reverse)."""
    rho, D = P[_RHO], P[_PROP_D]
    n_rps = n / 60.0
    Va = P[_PROP_WAKE] * U
    if n_rps > 0.0:
        X = rho * D ** 4 * (P[_KT0] * abs(n_rps) * n_rps
                            + (P[_KTMAX] - P[_KT0]) / P[_JMAX] * (Va / D) * abs(n_rps))
        K = rho * D ** 5 * (P[_KQ0] * abs(n_rps) * n_rps
                            + (P[_KQMAX] - P[_KQ0]) / P[_JMAX] * (Va / D) * abs(n_rps))
    else:
        X = rho * D ** 4 * P[_KT0] * abs(n_rps) * n_rps
        K = rho * D ** 5 * P[_KQ0] * abs(n_rps) * n_rps
    return X, K


@njit(cache=True)
def fin_forces_into(P, nu_r, delta, tau):
    """tau += the four fins' forces and moments: per fin, lift ½ ρ U² S C_Lδ δ against the
    fin's lift direction and induced drag −½ ρ U² S C_Lδ δ² along x, U the relative speed in
    the fin's plane (√(u_r² + v_r²) for a rudder, √(u_r² + w_r²) for a stern plane), applied
    at the fin's centre of pressure r: τ = [F; r × F]."""
    rho = P[_RHO]
    for j in range(N_FINS):
        kind = P[_FIN_KIND + j]
        lateral = nu_r[1] if kind == 0.0 else nu_r[2]
        U2 = nu_r[0] * nu_r[0] + lateral * lateral
        k = 0.5 * rho * U2 * P[_FIN_AREA + j] * P[_FIN_CL + j]
        d = delta[j]
        X = -k * d * d
        Y = -k * d if kind == 0.0 else 0.0
        Z = -k * d if kind != 0.0 else 0.0
        x, y, z = P[_FIN_POS + 3 * j], P[_FIN_POS + 3 * j + 1], P[_FIN_POS + 3 * j + 2]
        tau[0] += X
        tau[1] += Y
        tau[2] += Z
        tau[3] += y * Z - z * Y
        tau[4] += z * X - x * Z
        tau[5] += x * Y - y * X


@njit(cache=True)
def forces(x, v_f, P):
    """(τ_sum, ν over ground, R) of state x: the right-hand side's generalised force."""
    R = quat_to_rot(x[3:7])
    nu_r = x[7:13]
    nu = nu_r.copy()
    add_in_body(nu, x[3:7], v_f)        # ν = ν_r + ν_c, ν_c = [Rᵀ v_f; 0]
    U = math.sqrt(nu[0] * nu[0] + nu[1] * nu[1] + nu[2] * nu[2])           # over ground
    U_r = math.sqrt(nu_r[0] * nu_r[0] + nu_r[1] * nu_r[1] + nu_r[2] * nu_r[2])
    alpha = math.atan2(nu_r[2], nu_r[0])                                    # angle of attack
    tau = np.zeros(6)
    # actuators: fins at their actual angles, the propeller at its actual rpm
    fin_forces_into(P, nu_r, x[13:17], tau)
    X_prop, K_prop = propeller(P, x[17], U)
    tau[0] += (1.0 - P[_PROP_T]) * X_prop
    tau[3] += P[_KQ_FACTOR] * K_prop
    # hull: lift and drag over α, cross-flow drag
    _hull_lift_drag(P[_DIAM], P[_S], P[_CD0], P[_OSWALD], alpha, U_r, P[_RHO], tau)
    _cross_flow(P[_L], P[_DIAM], P[_CDCF], P[_STRIPS], nu_r[1], nu_r[5], P[_RHO], tau)
    # − C(ν_r) ν_r: rigid body, and added mass without the Munk terms
    C_nu = np.zeros(6)
    _coriolis_into(P, _MRB, nu_r, C_nu, False)
    _coriolis_into(P, _MA, nu_r, C_nu, True)
    # − D(ν_r) ν_r: linear damping, surge and sway faded at speed (quadratic terms dominate)
    fade = math.exp(-P[_FADE] * U_r)
    for i in range(6):
        d = P[_D + i]
        if i < 2:
            d *= fade
        tau[i] -= C_nu[i] + d * nu_r[i]
    # − g(η): restoring, with Rᵀe3 the gravity direction in the body frame
    k0, k1, k2 = R[2, 0], R[2, 1], R[2, 2]
    W, B = P[_W], P[_B]
    tau[0] += (W - B) * k0
    tau[1] += (W - B) * k1
    tau[2] += (W - B) * k2
    rw0 = W * P[_RBG] - B * P[_RBB]
    rw1 = W * P[_RBG + 1] - B * P[_RBB + 1]
    rw2 = W * P[_RBG + 2] - B * P[_RBB + 2]
    tau[3] += rw1 * k2 - rw2 * k1        # (W r_g − B r_b) × Rᵀe3
    tau[4] += rw2 * k0 - rw0 * k2
    tau[5] += rw0 * k1 - rw1 * k0
    return tau, nu, R


@njit(cache=True)
def rhs_into(x, u, v_f, P, dx):
    """ẋ: kinematics on the velocity over ground, M ν̇_r = τ_sum, the actuator lags."""
    tau, nu, R = forces(x, v_f, P)
    for i in range(3):                   # ξ̇ = R ν₁ (over ground)
        dx[i] = R[i, 0] * nu[0] + R[i, 1] * nu[1] + R[i, 2] * nu[2]
    qw, qx, qy, qz = x[3], x[4], x[5], x[6]
    w0, w1, w2 = nu[3], nu[4], nu[5]
    dx[3] = 0.5 * (-qx * w0 - qy * w1 - qz * w2)      # q̇ = ½ q ⊗ (0, Ω)
    dx[4] = 0.5 * (qw * w0 + qy * w2 - qz * w1)
    dx[5] = 0.5 * (qw * w1 + qz * w0 - qx * w2)
    dx[6] = 0.5 * (qw * w2 + qx * w1 - qy * w0)
    for i in range(6):                   # ν̇_r = M⁻¹ τ_sum
        acc = 0.0
        for j in range(6):
            acc += P[_MINV + 6 * i + j] * tau[j]
        dx[7 + i] = acc
    for j in range(N_FINS):              # first-order servo lags
        dx[13 + j] = (u[1 + j] - x[13 + j]) / P[_FIN_TAU]
    dx[17] = (u[0] - x[17]) / P[_PROP_TAU]


@njit(cache=True)
def body_velocity(x, v_f, P):
    """[V; Ω] (6,): ν over ground of state x."""
    out = x[7:13].copy()
    add_in_body(out, x[3:7], v_f)
    return out


@njit(cache=True)
def observe_series(states, VF, P):
    """(N, 6) ν over ground of each state row, with the current of that row."""
    n = states.shape[0]
    out = np.empty((n, 6))
    for i in range(n):
        out[i] = body_velocity(states[i], VF[i], P)
    return out
