"""A plain transcription of the published REMUS 100 equations, for the model tests only.

T. I. Fossen, PythonVehicleSimulator, src/python_vehicle_simulator/vehicles/remus100.py
(`remus100.dynamics`, the newest version: 15° fins, T_δ = 0.1 s, T_yaw = 1 s, the eight Munk
entries of C_A zeroed, roll torque K_prop/10, M = −x_s Z_s) and lib/gnc.py (`m2c`,
`crossFlowDrag`, `forceLiftDrag`, `gvect`, `Hmtrx`, `Hoerner`, `attitudeEuler`), written
again with numpy in their own symbols: Euler angles, the lumped rudder δ_r (area 2 S_fin) and
stern plane δ_s (area 2 S_fin), forward Euler. Independent of simulator/remus_physics.py
(quaternions, four fins, RK4), so the tests compare two codings of one published model.
"""

from __future__ import annotations

import math

import numpy as np

D2R = math.pi / 180.0
RHO = 1026.0
G = 9.81
L, DIAM = 1.6, 0.19
A, B_ = L / 2.0, DIAM / 2.0
S = 0.7 * L * DIAM
CD_0 = 0.42 * math.pi * B_ ** 2 / S
R_BG = np.array([0.0, 0.0, 0.02])
R_BB = np.zeros(3)
S_FIN = 0.00665
DELTA_MAX = 15.0 * D2R
N_MAX = 1525.0
T_DELTA, T_N = 0.1, 1.0


def smtrx(a):
    return np.array([[0.0, -a[2], a[1]], [a[2], 0.0, -a[0]], [-a[1], a[0], 0.0]])


def hmtrx(r):
    H = np.eye(6)
    H[0:3, 3:6] = smtrx(r).T
    return H


def m2c(M, nu):
    M = 0.5 * (M + M.T)
    d1 = M[0:3, 0:3] @ nu[0:3] + M[0:3, 3:6] @ nu[3:6]
    d2 = M[3:6, 0:3] @ nu[0:3] + M[3:6, 3:6] @ nu[3:6]
    C = np.zeros((6, 6))
    C[0:3, 3:6] = -smtrx(d1)
    C[3:6, 0:3] = -smtrx(d1)
    C[3:6, 3:6] = -smtrx(d2)
    return C


def hoerner(B, T):
    x = [0.0109, 0.1766, 0.3530, 0.4519, 0.4728, 0.4929, 0.4933, 0.5585, 0.6464, 0.8336, 0.9880, 1.3081, 1.6392,
         1.8600, 2.3129, 2.6000, 3.0088, 3.4508, 3.7379, 4.0031]
    y = [1.9661, 1.9657, 1.8976, 1.7872, 1.5837, 1.2786, 1.2108, 1.0836, 0.9986, 0.8796, 0.8284, 0.7599, 0.6914,
         0.6571, 0.6307, 0.5962, 0.5868, 0.5859, 0.5599, 0.5593]
    return np.interp(B / (2 * T), x, y)


def cross_flow_drag(L, B, T, nu_r):
    n = 20
    dx = L / 20
    cd = hoerner(B, T)
    Yh = Nh = 0.0
    xL = -L / 2
    for _ in range(0, n + 1):
        v_r, r = nu_r[1], nu_r[5]
        Ucf = abs(v_r + xL * r) * (v_r + xL * r)
        Yh -= 0.5 * RHO * T * cd * Ucf * dx
        Nh -= 0.5 * RHO * T * cd * xL * Ucf * dx
        xL += dx
    return np.array([0, Yh, 0, 0, 0, Nh], float)


def force_lift_drag(b, S, CD_0, alpha, U_r):
    e = 0.7
    AR = b ** 2 / S
    CL_alpha = math.pi * AR / (1 + math.sqrt(1 + (AR / 2) ** 2))
    CL = CL_alpha * alpha
    CD = CD_0 + CL ** 2 / (math.pi * e * AR)
    F_drag = 0.5 * RHO * U_r ** 2 * S * CD
    F_lift = 0.5 * RHO * U_r ** 2 * S * CL
    return np.array([math.cos(alpha) * (-F_drag) - math.sin(alpha) * (-F_lift), 0,
                     math.sin(alpha) * (-F_drag) + math.cos(alpha) * (-F_lift), 0, 0, 0])


def gvect(W, B, theta, phi, r_bg, r_bb):
    sth, cth, sphi, cphi = math.sin(theta), math.cos(theta), math.sin(phi), math.cos(phi)
    return np.array([
        (W - B) * sth,
        -(W - B) * cth * sphi,
        -(W - B) * cth * cphi,
        -(r_bg[1] * W - r_bb[1] * B) * cth * cphi + (r_bg[2] * W - r_bb[2] * B) * cth * sphi,
        (r_bg[2] * W - r_bb[2] * B) * sth + (r_bg[0] * W - r_bb[0] * B) * cth * cphi,
        -(r_bg[0] * W - r_bb[0] * B) * cth * sphi - (r_bg[1] * W - r_bb[1] * B) * sth])


def rzyx(phi, theta, psi):
    cphi, sphi, cth, sth, cpsi, spsi = (math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta),
                                        math.cos(psi), math.sin(psi))
    return np.array([[cpsi * cth, -spsi * cphi + cpsi * sth * sphi, spsi * sphi + cpsi * cphi * sth],
                     [spsi * cth, cpsi * cphi + sphi * sth * spsi, -cpsi * sphi + sth * spsi * cphi],
                     [-sth, cth * sphi, cth * cphi]])


def tzyx(phi, theta):
    cphi, sphi, cth, sth = math.cos(phi), math.sin(phi), math.cos(theta), math.sin(theta)
    return np.array([[1, sphi * sth / cth, cphi * sth / cth], [0, cphi, -sphi], [0, sphi / cth, cphi / cth]])


# -- the vehicle's constant matrices, as remus100.__init__ builds them ------------------------------
m = 4 / 3 * math.pi * RHO * A * B_ ** 2
Ix = 2 / 5 * m * B_ ** 2
Iy = 1 / 5 * m * (A ** 2 + B_ ** 2)
MRB = hmtrx(R_BG).T @ np.diag([m, m, m, Ix, Iy, Iy]) @ hmtrx(R_BG)
W = m * G
BUOY = W
_e = math.sqrt(1 - (B_ / A) ** 2)
_alpha0 = (2 * (1 - _e ** 2) / _e ** 3) * (0.5 * math.log((1 + _e) / (1 - _e)) - _e)
_beta0 = 1 / _e ** 2 - (1 - _e ** 2) / (2 * _e ** 3) * math.log((1 + _e) / (1 - _e))
k1 = _alpha0 / (2 - _alpha0)
k2 = _beta0 / (2 - _beta0)
k_prime = _e ** 4 * (_beta0 - _alpha0) / ((2 - _e ** 2) * (2 * _e ** 2 - (2 - _e ** 2) * (_beta0 - _alpha0)))
MA = np.diag([m * k1, m * k2, m * k2, 0.3 * Ix, k_prime * Iy, k_prime * Iy])
M = MRB + MA
MINV = np.linalg.inv(M)
W_ROLL = math.sqrt(W * (R_BG[2] - R_BB[2]) / M[3][3])
W_PITCH = math.sqrt(W * (R_BG[2] - R_BB[2]) / M[4][4])
CL_R, A_R, X_R = 0.5, 2 * S_FIN, -A
CL_S, A_S, X_S = 0.7, 2 * S_FIN, -A


def nu_r_dot(eta, nu, u_actual, V_c=0.0, beta_c=0.0):
    """M⁻¹ τ_sum of remus100.dynamics (so ν̇ = Dν_c + this), u_actual = [δ_r, δ_s, n]."""
    u_c = V_c * math.cos(beta_c - eta[5])
    v_c = V_c * math.sin(beta_c - eta[5])
    nu_c = np.array([u_c, v_c, 0, 0, 0, 0], float)
    nu_r = nu - nu_c
    alpha = math.atan2(nu_r[2], nu_r[0])
    U = math.sqrt(nu[0] ** 2 + nu[1] ** 2 + nu[2] ** 2)
    U_r = math.sqrt(nu_r[0] ** 2 + nu_r[1] ** 2 + nu_r[2] ** 2)
    delta_r, delta_s, n = u_actual
    if abs(delta_r) >= DELTA_MAX:
        delta_r = np.sign(delta_r) * DELTA_MAX
    if abs(delta_s) >= DELTA_MAX:
        delta_s = np.sign(delta_s) * DELTA_MAX
    if abs(n) >= N_MAX:
        n = np.sign(n) * N_MAX
    D_prop, t_prop = 0.14, 0.1
    n_rps = n / 60
    Va = 0.944 * U
    Ja_max = 0.6632
    KT_0, KQ_0, KT_max, KQ_max = 0.4566, 0.0700, 0.1798, 0.0312
    if n_rps > 0:
        X_prop = RHO * D_prop ** 4 * (KT_0 * abs(n_rps) * n_rps + (KT_max - KT_0) / Ja_max * (Va / D_prop) * abs(n_rps))
        K_prop = RHO * D_prop ** 5 * (KQ_0 * abs(n_rps) * n_rps + (KQ_max - KQ_0) / Ja_max * (Va / D_prop) * abs(n_rps))
    else:
        X_prop = RHO * D_prop ** 4 * KT_0 * abs(n_rps) * n_rps
        K_prop = RHO * D_prop ** 5 * KQ_0 * abs(n_rps) * n_rps
    CRB = m2c(MRB, nu_r)
    CA = m2c(MA, nu_r)
    for i, j in ((4, 0), (0, 4), (4, 2), (2, 4), (5, 0), (0, 5), (5, 1), (1, 5)):
        CA[i][j] = 0
    C = CRB + CA
    D = np.diag([M[0][0] / 20, M[1][1] / 20, M[2][2] / 20, M[3][3] * 2 * 0.3 * W_ROLL,
                 M[4][4] * 2 * 0.8 * W_PITCH, M[5][5] / 1])
    D[0][0] *= math.exp(-3 * U_r)
    D[1][1] *= math.exp(-3 * U_r)
    tau_liftdrag = force_lift_drag(DIAM, S, CD_0, alpha, U_r)
    tau_crossflow = cross_flow_drag(L, DIAM, DIAM, nu_r)
    g = gvect(W, BUOY, eta[4], eta[3], R_BG, R_BB)
    U_rh = math.sqrt(nu_r[0] ** 2 + nu_r[1] ** 2)
    U_rv = math.sqrt(nu_r[0] ** 2 + nu_r[2] ** 2)
    X_r = -0.5 * RHO * U_rh ** 2 * A_R * CL_R * delta_r ** 2
    X_s = -0.5 * RHO * U_rv ** 2 * A_S * CL_S * delta_s ** 2
    Y_r = -0.5 * RHO * U_rh ** 2 * A_R * CL_R * delta_r
    Z_s = -0.5 * RHO * U_rv ** 2 * A_S * CL_S * delta_s
    tau = np.array([(1 - t_prop) * X_prop + X_r + X_s, Y_r, Z_s, K_prop / 10, -1 * X_S * Z_s, X_R * Y_r], float)
    tau_sum = tau + tau_liftdrag + tau_crossflow - (C + D) @ nu_r - g
    return MINV @ tau_sum, np.array([nu[5] * v_c, -nu[5] * u_c, 0, 0, 0, 0], float)


def step_response(u_control, duration, dt, eta0=None, nu0=None):
    """remus100's main loop (PythonVehicleSimulator mainLoop.simulate): ν, u_actual, then η
    by forward Euler at sample time dt; u_control(t) -> [δ_r, δ_s, n] commanded. Returns
    (t, η (N, 6), ν (N, 6)) at every step."""
    eta = np.zeros(6) if eta0 is None else np.array(eta0, float)
    nu = np.zeros(6) if nu0 is None else np.array(nu0, float)
    u_actual = np.zeros(3)
    steps = int(round(duration / dt))
    T, E, V = [0.0], [eta.copy()], [nu.copy()]
    for k in range(steps):
        t = k * dt
        uc = u_control(t)
        acc, dnu_c = nu_r_dot(eta, nu, u_actual)
        rate = np.array([(uc[0] - u_actual[0]) / T_DELTA, (uc[1] - u_actual[1]) / T_DELTA, (uc[2] - u_actual[2]) / T_N])
        nu = nu + dt * (dnu_c + acc)
        u_actual = u_actual + dt * rate
        eta[0:3] += dt * rzyx(eta[3], eta[4], eta[5]) @ nu[0:3]
        eta[3:6] += dt * tzyx(eta[3], eta[4]) @ nu[3:6]
        T.append(t + dt)
        E.append(eta.copy())
        V.append(nu.copy())
    return np.array(T), np.array(E), np.array(V)
