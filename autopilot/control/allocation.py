"""Control allocation for a finned vehicle: the law's (T, Γ) → propeller rpm and four fin angles.

No torpedo has torque actuators: it has a propeller and fins whose force grows with the square
of the speed through the water. This stage sits in the saturation stage, after the box limits
of `saturation.saturate`, and turns the command into actuator commands with the autopilot's own
model of its actuators (`FinActuators`, from [actuators] of the configuration, never the
simulator's truth), then reports what the actuators actually achieve, so that the saturation
flags — and the inner loop's anti-windup that reads them — see fin saturation and the
speed-dependent torque bound:

    fins        Γ = B(U) δ,  B's column j = r_j × (lift direction of fin j) ½ ρ U_j² S_j C_Lδ,j
                U_j² = u² + v² (rudders: lift along −y) or u² + w² (stern planes: along −z)
    allocation  δ = argmin ‖W (B δ − Γ)‖² + ε ‖P_N δ‖²  subject to |δ_j| ≤ δ_lim(u)
    propeller   T = (1 − t) ρ D⁴ (K_T0 n² + (K_Tmax − K_T0)/J_max · (V_a/D) n),  V_a = w U,  n in rps
                inverted on its rising branch, 0 ≤ n_min ≤ n ≤ n_max

Speed. u, v, w are the body velocity over ground, the only velocity the navigation measures
(StateFrame.V); the speed through the water differs by the current, which the autopilot does
not estimate separately (the bounded integrator (29) holds the force the current costs, not its
velocity). At the campaigns' currents (≤ 0.3 m/s against 1.5 m/s) U² is off by at most
(1 ± 0.2)² — a fin-gain error of −36 %…+44 % on the torque loop, which its integral absorbs —
and the propeller's advance speed uses the speed over ground too, as the published REMUS model
does. Using it keeps the allocation a function of measured quantities only.

Minimum speed. Below `speed_min` (surge u, so also when going astern: the published lift model
does not describe a fin in reversed flow) nothing is allocated: the fins stay centred and every
torque is reported unachievable. Between speed_min and speed_full the deflection limit δ_lim
ramps from 0 to δ_max, so the allocation is continuous in the speed as well as in (T, Γ).

Weights. W = diag(w_roll, w_pitch, w_yaw): when the fins cannot give all of Γ, the weighted
least squares keeps what matters for tracking. Pitch and yaw steer the velocity, hence the
position error; roll only keeps the fins' planes upright, and a bottom-heavy torpedo rights
itself (its restoring moment, m g z_G ≈ 6 N·m per radian on REMUS, dwarfs the fins' roll
authority), so roll is weighted down (config: [actuators.fins] weights).

Exactness. Whenever the fins can give Γ within their limits they do, exactly (B δ = Γ), with
the least-norm δ that does: δ = B⁺Γ + z n along B's null vector n (four fins, three torques),
z the value of the interval the limits leave that is closest to 0 (so no fin fights another
unless a limit makes it). Otherwise the weighted least-squares problem, made strictly convex by
ε P_N (P_N = n nᵀ/|n|², the projector on B's null space, ε = 1e-9 of BᵀW²B's scale: it does
not bias the torque), is solved exactly by enumerating the active sets of the four fins (3⁴
cases, fewest active first, first that satisfies the KKT conditions). Both are continuous in
(Γ, U), and they meet where the exact interval closes (up to ε).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.layout import Layout
from autopilot.geometry import dot, mat_mul, mat_t_vec, mat_vec

N_FINS = 4
FIN_NAMES = ("top", "bottom", "port", "starboard")
ACTUATOR_NAMES = ("propeller", "fin_top", "fin_bottom", "fin_port", "fin_starboard")
"""Order of the actuator command vector (ActuatorCommand.actuators): n (rpm), then δ (rad)."""
N_ACTUATORS = len(ACTUATOR_NAMES)

ALLOCATION = Layout([
    ("rho", 1, "kg/m^3"),
    ("fin_area", N_FINS, "m^2"),
    ("lift_slope", N_FINS, "1/rad"),
    ("fin_position", 3 * N_FINS, "m"),        # (x, y, z) of each fin's centre of pressure
    ("fin_kind", N_FINS),                     # 0 rudder (lift along −y), 1 stern plane (−z)
    ("delta_max", 1, "rad"),
    ("speed_min", 1, "m/s"),
    ("speed_full", 1, "m/s"),
    ("weights", 3),                           # roll, pitch, yaw
    ("regularisation", 1),                    # ε relative to the mean of diag(BᵀW²B)
    ("prop_diameter", 1, "m"),
    ("thrust_deduction", 1),
    ("advance_ratio", 1),
    ("KT_0", 1),
    ("KT_max", 1),
    ("J_max", 1),
    ("rpm_min", 1, "rpm"),
    ("rpm_max", 1, "rpm"),
])
"""The packed actuator model the compiled saturation stage reads (FinActuators.pack)."""
_A = ALLOCATION.indices()
NONE = np.zeros(0)
"""The packed model of a torque vehicle: no allocation (saturation.saturate_stage)."""


class FinActuators(NamedTuple):
    """The autopilot's model of a propeller and four fins (estimates, [actuators] of the
    configuration). Fins: 0 top rudder, 1 bottom rudder, 2 port stern plane, 3 starboard."""

    fin_area: np.ndarray          # (4,) m²
    lift_slope: np.ndarray        # (4,) 1/rad
    fin_x: float                  # m, centre of pressure (negative: aft)
    fin_radius: float             # m, from the axis
    delta_max: float              # rad
    speed_min: float              # m/s, no allocation below
    speed_full: float             # m/s, full deflection from here
    weights: np.ndarray           # (3,) roll, pitch, yaw
    prop_diameter: float          # m
    thrust_deduction: float
    advance_ratio: float          # V_a / U
    KT_0: float
    KT_max: float
    J_max: float
    rpm_min: float
    rpm_max: float
    rho: float = 1026.0           # kg/m³
    regularisation: float = 1e-9

    @property
    def fin_position(self) -> np.ndarray:
        x, c = self.fin_x, self.fin_radius
        return np.array([[x, 0.0, -c], [x, 0.0, c], [x, -c, 0.0], [x, c, 0.0]])

    def pack(self) -> np.ndarray:
        if not self.speed_full > self.speed_min >= 0.0:
            raise ValueError(f"speed_full ({self.speed_full}) must exceed speed_min ({self.speed_min}) >= 0")
        if not 0.0 <= self.rpm_min < self.rpm_max:
            raise ValueError(f"the propeller needs 0 <= rpm_min < rpm_max, got {self.rpm_min}, {self.rpm_max}")
        return ALLOCATION.pack({
            "rho": self.rho, "fin_area": np.asarray(self.fin_area, float), "lift_slope": np.asarray(self.lift_slope, float),
            "fin_position": self.fin_position.ravel(), "fin_kind": np.array([0.0, 0.0, 1.0, 1.0]),
            "delta_max": self.delta_max, "speed_min": self.speed_min, "speed_full": self.speed_full,
            "weights": np.asarray(self.weights, float), "regularisation": self.regularisation,
            "prop_diameter": self.prop_diameter, "thrust_deduction": self.thrust_deduction,
            "advance_ratio": self.advance_ratio, "KT_0": self.KT_0, "KT_max": self.KT_max, "J_max": self.J_max,
            "rpm_min": self.rpm_min, "rpm_max": self.rpm_max})


# -- fins -----------------------------------------------------------------------------------------
@njit(cache=True)
def effectiveness(A, V):
    """B (3×4): body torque (K, M, N) per radian of each fin at body velocity V (over ground)."""
    B = np.zeros((3, N_FINS))
    for j in range(N_FINS):
        rudder = A[_A.fin_kind][j] == 0.0
        lateral = V[1] if rudder else V[2]
        k = 0.5 * A[_A.rho] * (V[0] * V[0] + lateral * lateral) * A[_A.fin_area][j] * A[_A.lift_slope][j]
        x = A[_A.fin_position][3 * j]
        y = A[_A.fin_position][3 * j + 1]
        z = A[_A.fin_position][3 * j + 2]
        Fy = -k if rudder else 0.0
        Fz = 0.0 if rudder else -k
        B[0, j] = y * Fz - z * Fy          # r × F
        B[1, j] = -x * Fz
        B[2, j] = x * Fy
    return B


@njit(cache=True)
def deflection_limit(A, u):
    """δ_lim(u): 0 below speed_min, ramping to δ_max at speed_full."""
    lo, hi = A[_A.speed_min], A[_A.speed_full]
    if u <= lo:
        return 0.0
    if u >= hi:
        return A[_A.delta_max]
    return A[_A.delta_max] * (u - lo) / (hi - lo)


def _patterns(n: int) -> np.ndarray:
    """Every assignment of n variables to free (0), lower (−1) or upper (+1) bound, fewest
    bounds first: the order in which box_qp tries the active sets."""
    codes = []
    for code in range(3 ** n):
        digits, c = [], code
        for _ in range(n):
            digits.append((0, -1, 1)[c % 3])
            c //= 3
        codes.append(digits)
    codes.sort(key=lambda d: sum(1 for v in d if v))
    return np.array(codes, dtype=np.int64)


_PATTERNS = _patterns(N_FINS)


@njit(cache=True)
def _solve_small(H, rhs, free, m, out):
    """out[:m] = H[free, free]⁻¹ rhs[:m] for m ≤ 4 by Gaussian elimination with partial pivoting
    (no allocation, no LAPACK call: this runs up to 80 times per allocation). False if singular."""
    a = np.empty((4, 5))
    for i in range(m):
        for j in range(m):
            a[i, j] = H[free[i], free[j]]
        a[i, m] = rhs[i]
    for col in range(m):
        piv = col
        for r in range(col + 1, m):
            if abs(a[r, col]) > abs(a[piv, col]):
                piv = r
        if a[piv, col] == 0.0:
            return False
        if piv != col:
            for j in range(m + 1):
                a[col, j], a[piv, j] = a[piv, j], a[col, j]
        for r in range(col + 1, m):
            factor = a[r, col] / a[col, col]
            for j in range(col, m + 1):
                a[r, j] -= factor * a[col, j]
    for i in range(m - 1, -1, -1):
        acc = a[i, m]
        for j in range(i + 1, m):
            acc -= a[i, j] * out[j]
        out[i] = acc / a[i, i]
    return True


@njit(cache=True)
def box_qp(H, f, lim):
    """argmin ½ dᵀH d − fᵀd subject to |d_j| ≤ lim, H (4×4) positive definite: the active set
    found by enumeration (fewest active bounds first; the first KKT point is the unique
    minimum). Returns (d, number of active bounds)."""
    n = f.shape[0]
    scale = 1e-10 * (np.max(np.abs(f)) + np.max(np.abs(H)) * lim) + 1e-300
    cand = np.zeros(n)
    free = np.empty(n, dtype=np.int64)
    rhs = np.empty(n)
    sol = np.empty(n)
    g = np.empty(n)
    best = np.zeros(n)
    best_cost = 0.0                                   # the cost of d = 0, always feasible
    for p in range(_PATTERNS.shape[0]):
        s = _PATTERNS[p]
        m = 0
        for j in range(n):
            if s[j] == 0:
                free[m] = j
                m += 1
                cand[j] = 0.0
            else:
                cand[j] = lim * s[j]
        for a in range(m):
            acc = f[free[a]]
            for j in range(n):
                if s[j] != 0:
                    acc -= H[free[a], j] * cand[j]
            rhs[a] = acc
        if m > 0:
            if not _solve_small(H, rhs, free, m, sol):
                continue
            ok = True
            for a in range(m):
                if abs(sol[a]) > lim * (1.0 + 1e-12):
                    ok = False
                    break
                cand[free[a]] = sol[a]
            if not ok:
                continue
        kkt = True
        for i in range(n):
            acc = -f[i]
            for j in range(n):
                acc += H[i, j] * cand[j]
            g[i] = acc
            if (s[i] == 1 and acc > scale) or (s[i] == -1 and acc < -scale):
                kkt = False                           # moving off this bound would lower the cost
        if kkt:
            return cand.copy(), n - m
        cost = 0.5 * dot(cand, mat_vec(H, cand)) - dot(f, cand)
        if cost < best_cost:
            best, best_cost = cand.copy(), cost
    return best, n                                    # numerically degenerate: the best feasible point


@njit(cache=True)
def _null_vector(B):
    """(n, |n|²): B's null vector for B (3×4) of rank 3, the generalised cross product of its
    rows (n_j = (−1)^j det of B without column j); |n|² ≈ 0 when B has a lower rank."""
    nvec = np.empty(N_FINS)
    for j in range(N_FINS):
        a = 1 if j == 0 else 0
        b = 2 if j <= 1 else 1
        c = 3 if j <= 2 else 2
        det = (B[0, a] * (B[1, b] * B[2, c] - B[1, c] * B[2, b])
               - B[0, b] * (B[1, a] * B[2, c] - B[1, c] * B[2, a])
               + B[0, c] * (B[1, a] * B[2, b] - B[1, b] * B[2, a]))
        nvec[j] = det if j % 2 == 0 else -det
    return nvec, dot(nvec, nvec)


@njit(cache=True)
def _exact(B, Gamma, lim, nvec, nn):
    """(δ, True) with B δ = Γ and |δ_j| ≤ lim, the one of least norm, when one exists (rank 3):
    δ = B⁺Γ + z n over the interval of z the limits leave, z closest to 0; else (·, False)."""
    G = mat_mul(B, B.T)                                # B⁺ = Bᵀ (B Bᵀ)⁻¹ at rank 3, by Cramer's rule
    det = (G[0, 0] * (G[1, 1] * G[2, 2] - G[1, 2] * G[2, 1]) - G[0, 1] * (G[1, 0] * G[2, 2] - G[1, 2] * G[2, 0])
           + G[0, 2] * (G[1, 0] * G[2, 1] - G[1, 1] * G[2, 0]))
    y = np.empty(3)
    for k in range(3):
        M = G.copy()
        M[:, k] = Gamma
        y[k] = (M[0, 0] * (M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]) - M[0, 1] * (M[1, 0] * M[2, 2] - M[1, 2] * M[2, 0])
                + M[0, 2] * (M[1, 0] * M[2, 1] - M[1, 1] * M[2, 0])) / det
    d0 = mat_t_vec(B, y)
    lo, hi = -np.inf, np.inf
    for j in range(N_FINS):
        if nvec[j] > 0.0:
            lo = max(lo, (-lim - d0[j]) / nvec[j])
            hi = min(hi, (lim - d0[j]) / nvec[j])
        elif nvec[j] < 0.0:
            lo = max(lo, (lim - d0[j]) / nvec[j])
            hi = min(hi, (-lim - d0[j]) / nvec[j])
        elif abs(d0[j]) > lim:
            return d0, False
    if lo > hi:
        return d0, False
    z = min(max(0.0, lo), hi)
    d = d0 + z * nvec
    for j in range(N_FINS):                            # rounding at an interval's end
        d[j] = min(max(d[j], -lim), lim)
    return d, True


@njit(cache=True)
def allocate_fins(A, Gamma, V):
    """(δ (4), Γ achieved = B δ (3), B) for the torque Γ at body velocity V (module doc)."""
    lim = deflection_limit(A, V[0])
    B = effectiveness(A, V)
    if lim <= 0.0:
        return np.zeros(N_FINS), np.zeros(3), B
    nvec, nn = _null_vector(B)
    size = 0.0
    for i in range(3):
        for j in range(N_FINS):
            size = max(size, abs(B[i, j]))
    rank3 = nn > 1e-18 * size ** 6
    if rank3:
        delta, ok = _exact(B, Gamma, lim, nvec, nn)
        if ok:
            return delta, mat_vec(B, delta), B
        P_N = np.outer(nvec, nvec) / nn               # projector on the null space of B
    else:
        P_N = np.eye(N_FINS) - np.linalg.pinv(B) @ B
    W2 = A[_A.weights] * A[_A.weights]
    BtW2 = B.T * W2                                   # Bᵀ W²
    H0 = mat_mul(BtW2, B)
    eps = A[_A.regularisation] * max(np.trace(H0) / N_FINS, 1e-300)
    delta, _ = box_qp(H0 + eps * P_N, mat_vec(BtW2, Gamma), lim)
    return delta, mat_vec(B, delta), B


# -- propeller ----------------------------------------------------------------------------------------
@njit(cache=True)
def _prop_coefficients(A, V):
    """(a, b): surge force (1 − t) X(n) = a n² + b n for n ≥ 0 in rpm (module doc)."""
    U = math.sqrt(V[0] * V[0] + V[1] * V[1] + V[2] * V[2])
    D = A[_A.prop_diameter]
    k = (1.0 - A[_A.thrust_deduction]) * A[_A.rho] * D ** 4
    a = k * A[_A.KT_0] / 3600.0
    b = k * (A[_A.KT_max] - A[_A.KT_0]) / A[_A.J_max] * (A[_A.advance_ratio] * U / D) / 60.0
    return a, b


@njit(cache=True)
def propeller_thrust(A, n, V):
    """T (N, after the thrust deduction) at n rpm ≥ 0 and body velocity V."""
    a, b = _prop_coefficients(A, V)
    return a * n * n + b * n


@njit(cache=True)
def propeller_rpm(A, T, V):
    """n (rpm) for the thrust T: the rising branch of T(n) (n ≥ −b/2a, where T is least),
    within [rpm_min, rpm_max]. Continuous in T and V."""
    a, b = _prop_coefficients(A, V)
    disc = b * b + 4.0 * a * T
    n = (-b + math.sqrt(disc)) / (2.0 * a) if disc > 0.0 else -b / (2.0 * a)
    return min(max(n, A[_A.rpm_min]), A[_A.rpm_max])


# -- the stage ---------------------------------------------------------------------------------------
@njit(cache=True)
def _flag(cmd, got, tol):
    d = cmd - got
    if d > tol:
        return 1
    if d < -tol:
        return -1
    return 0


@njit(cache=True)
def allocate(A, thrust, torque, V):
    """The allocation stage: (T, Γ achieved, flags, actuators) for the command (T, Γ) at body
    velocity V. flags (int8, order T, Γ1..3): +1 the actuators give less than commanded, −1
    more, 0 what was commanded; actuators = [n (rpm), δ_top, δ_bottom, δ_port, δ_starboard (rad)]."""
    flags = np.zeros(4, dtype=np.int8)
    act = np.zeros(N_ACTUATORS)
    n = propeller_rpm(A, thrust, V)
    T = propeller_thrust(A, n, V)
    flags[0] = _flag(thrust, T, 1e-9 + 1e-9 * abs(thrust))
    act[0] = n
    delta, Gamma, B = allocate_fins(A, torque, V)
    for i in range(3):
        reach = 0.0
        for j in range(N_FINS):
            reach += abs(B[i, j])
        flags[i + 1] = _flag(torque[i], Gamma[i], 1e-12 + 1e-7 * reach * A[_A.delta_max])
    for j in range(N_FINS):
        act[1 + j] = delta[j]
    return T, Gamma, flags, act


@njit(cache=True)
def torque_bound(A, V):
    """(3,) the largest |Γ_i| each axis can have alone at body velocity V: Σ_j |B_ij| δ_lim."""
    lim = deflection_limit(A, V[0])
    B = effectiveness(A, V)
    out = np.zeros(3)
    for i in range(3):
        for j in range(N_FINS):
            out[i] += abs(B[i, j]) * lim
    return out
