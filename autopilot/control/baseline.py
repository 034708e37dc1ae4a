"""The conventional autopilot the paper's law is compared with: constant-bearing guidance
toward the moving reference point, PID on yaw and pitch, PD on roll, PI on speed.

It is the kind of autopilot ArduSub or Fossen's textbook would fly (Fossen, *Handbook of
Marine Craft Hydrodynamics and Motion Control*, 2011: constant-bearing guidance §10.3.2,
PID pole placement §12.2), written as a real competitor:

    guidance  v_d = v_r + U_a (ξ_r − ξ) / √(|ξ_r − ξ|² + Δ²)            (constant bearing)
              speed u_d = |v_d|, course χ_d = atan2(v_d,E, v_d,N),
              climb γ_d = atan2(−v_d,D, |v_d,NE|)
    current   ψ_d = χ_d − β_c,  θ_d = γ_d + α_c                           (measured drift angles)
              β_c = χ − ψ (crab), α_c = θ − γ (angle of attack over ground), low-passed
    speed     T = k̂_dl1 u_d + k̂_dq1 u_d² + m̂1 (k_pu ũ + k_iu ∫ũ), ũ = u_d − |v|  (PI + drag feed-forward)
    yaw       Γ3 = Ĵ3 (ω_ψ² e_ψ + 2ζ_ψ ω_ψ (r_d − r) + k_iψ ω_ψ² ∫e_ψ) + N̂_Munk
    pitch     Γ2 = Ĵ2 (ω_θ² e_θ − 2ζ_θ ω_θ q + k_iθ ω_θ² ∫e_θ) + M̂_Munk
    roll      Γ1 = Ĵ1 (−ω_φ² φ − 2ζ_φ ω_φ p)

The Munk terms are the optional feed-forward −((M̂V) × V)_i of the control model (the same
term as in the inner loop (14)); they cancel most of the slender body's destabilising moment.
Saturation goes through `saturation.saturation_stage` (with an actuator model, the allocation
to the fins and propeller, whose shortfall the flags report), and each integrator stops growing while its
actuator is clipped in the direction the error pushes (conditional integration, as
ArduPilot's AC_PID::update_i), is clamped, and only integrates inside its error zone.

Pure code: `BaselineController(params).step(state, measurement, reference, dt)` has the same
contract as `TrackingController.step`; the state lives outside the object.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.controller import DIAG, N_DIAG, ActuatorCommand, Diagnostics, Measurement
from autopilot.control.layout import Layout
from autopilot.control.params import ControlModel, Limits, check_model, read_limits, read_model
from autopilot.control.reference import ReferenceSample
from autopilot.control.allocation import NONE as NO_ALLOCATION
from autopilot.control.saturation import flags_array, saturation_stage
from autopilot.geometry import dot3, mat_vec, norm
from autopilot.vec3 import to_array


class BaselineGains(NamedTuple):
    """Gains of the conventional autopilot (units on each line; ω in rad/s, ζ dimensionless)."""

    U_a: float            # m/s, largest approach speed of the constant-bearing guidance
    Delta: float          # m, distance at which the approach speed is U_a/√2
    speed_max: float      # m/s, cap on the commanded speed |v_d|
    k_pu: float           # 1/s, speed loop proportional gain (on m̂1)
    k_iu: float           # 1/s², speed loop integral gain
    I_u_max: float        # m, clamp of ∫ũ dt
    omega_psi: float      # rad/s, heading loop natural frequency
    zeta_psi: float
    k_ipsi: float         # 1/s, integral gain relative to ω_ψ²
    I_psi_max: float      # rad·s, clamp of ∫e_ψ dt
    zone_psi: float       # rad, ∫e_ψ only integrates while |e_ψ| < zone
    omega_theta: float    # rad/s, pitch loop natural frequency
    zeta_theta: float
    k_itheta: float       # 1/s
    I_theta_max: float    # rad·s
    zone_theta: float     # rad
    theta_max: float      # rad, |θ_d| limit
    omega_phi: float      # rad/s, roll PD natural frequency
    zeta_phi: float
    tau_drift: float      # s, low-pass time constant of the measured drift angles
    drift_max: float      # rad, |β_c|, |α_c| used for compensation
    munk_feedforward: bool  # add −(M̂V) × V to the yaw and pitch torques


class BaselineParams(NamedTuple):
    """Everything one baseline instance needs: control-model estimates, gains and limits."""

    model: ControlModel
    gains: BaselineGains
    limits: Limits


BASELINE_PARAMS = Layout.of(BaselineParams)
"""The packed BaselineParams of the compiled tick, from the NamedTuples' own fields."""

BASELINE_STATE = Layout([
    ("I_u", 1, "m"),                   # ∫ũ dt
    ("I_theta", 1, "rad·s"),           # ∫e_θ dt
    ("I_psi", 1, "rad·s"),             # ∫e_ψ dt
    ("beta_c", 1, "rad"),              # crab angle, low-passed
    ("alpha_c", 1, "rad"),             # angle of attack over ground, low-passed
    ("primed", 1, ""),                 # 1 after the first tick
])
"""BaselineState.x."""
N_STATE = BASELINE_STATE.size

_P = BASELINE_PARAMS.indices()
_G = Layout.of(BaselineGains).indices()
_S = BASELINE_STATE.indices()
_D = DIAG.indices()
_OMEGA_D_Y = DIAG.column("Omega_d_y")
_OMEGA_D_Z = DIAG.column("Omega_d_z")


def pack_baseline(p: BaselineParams) -> np.ndarray:
    """BaselineParams as one float64 array laid out by BASELINE_PARAMS (one cheap argument for
    the compiled tick)."""
    check_model(p.model)
    return BASELINE_PARAMS.pack(p)


@njit(cache=True, inline="always")
def read_baseline_gains(B):
    """The BaselineGains packed in the block B."""
    return BaselineGains(
        U_a=B[_G.U_a], Delta=B[_G.Delta], speed_max=B[_G.speed_max], k_pu=B[_G.k_pu],
        k_iu=B[_G.k_iu], I_u_max=B[_G.I_u_max], omega_psi=B[_G.omega_psi], zeta_psi=B[_G.zeta_psi],
        k_ipsi=B[_G.k_ipsi], I_psi_max=B[_G.I_psi_max], zone_psi=B[_G.zone_psi],
        omega_theta=B[_G.omega_theta], zeta_theta=B[_G.zeta_theta], k_itheta=B[_G.k_itheta],
        I_theta_max=B[_G.I_theta_max], zone_theta=B[_G.zone_theta], theta_max=B[_G.theta_max],
        omega_phi=B[_G.omega_phi], zeta_phi=B[_G.zeta_phi], tau_drift=B[_G.tau_drift],
        drift_max=B[_G.drift_max], munk_feedforward=B[_G.munk_feedforward] != 0.0)


@njit(cache=True, inline="always")
def _unpack_baseline(P):
    return read_model(P[_P.model]), read_baseline_gains(P[_P.gains]), read_limits(P[_P.limits])




@njit(cache=True, inline="always")
def _wrap(a):
    """Angle in (−π, π]."""
    return math.atan2(math.sin(a), math.cos(a))


@njit(cache=True, inline="always")
def _clamp(x, lo, hi):
    return lo if x < lo else (hi if x > hi else x)


@njit(cache=True, inline="always")
def _integrate_protected(I, e, flag, dt, limit, zone):
    """I + e dt, unless the actuator is clipped (flag ≠ 0) in the direction e pushes, or e is
    outside the integration zone; then clamped to ±limit."""
    if flag != 0 and flag * e > 0.0:
        return I
    if abs(e) >= zone:
        return I
    return _clamp(I + e * dt, -limit, limit)


@njit(cache=True)
def _baseline_tick(P, A, S, xi, R, V, Omega, xi_r, v_r, a_r, dt):
    """One tick of the conventional autopilot; returns (T, Γ, flags, S_next, diag, actuators)."""
    model, g, limits = _unpack_baseline(P)
    m1, m2, k_dl1, k_dq1, J = model.m1, model.m2, model.k_dl1, model.k_dq1, model.J
    U_a, Delta, speed_max, theta_max = g.U_a, g.Delta, g.speed_max, g.theta_max
    w_psi, z_psi, ki_psi = g.omega_psi, g.zeta_psi, g.k_ipsi
    w_th, z_th, ki_th = g.omega_theta, g.zeta_theta, g.k_itheta
    w_phi, z_phi = g.omega_phi, g.zeta_phi

    # attitude (ZYX Euler angles of R) and velocity over ground
    phi = math.atan2(R[2, 1], R[2, 2])
    theta = -math.asin(_clamp(R[2, 0], -1.0, 1.0))
    psi = math.atan2(R[1, 0], R[0, 0])
    v = mat_vec(R, V)
    # constant-bearing guidance toward the moving reference point
    e = xi_r - xi
    v_d = v_r + U_a * e / math.sqrt(dot3(e, e) + Delta * Delta)
    speed_d = norm(v_d)
    if speed_d > speed_max:
        v_d = v_d * (speed_max / speed_d)
        speed_d = speed_max
    vh_d = math.hypot(v_d[0], v_d[1])
    chi_d = math.atan2(v_d[1], v_d[0])
    gamma_d = math.atan2(-v_d[2], vh_d)
    # measured drift angles (crab β_c = χ − ψ, angle of attack α_c = θ − γ), low-passed;
    # they are only meaningful while the vehicle moves
    vh = math.hypot(v[0], v[1])
    beta_f, alpha_f = S[_S.beta_c], S[_S.alpha_c]
    a = 1.0 - math.exp(-dt / g.tau_drift)
    if vh > 0.3:
        beta = _clamp(_wrap(math.atan2(v[1], v[0]) - psi), -g.drift_max, g.drift_max)
        alpha = _clamp(theta - math.atan2(-v[2], vh), -g.drift_max, g.drift_max)
    else:
        beta, alpha = 0.0, 0.0
    beta_f = beta_f + a * (beta - beta_f)
    alpha_f = alpha_f + a * (alpha - alpha_f)
    psi_d = chi_d - beta_f
    theta_d = _clamp(gamma_d + alpha_f, -theta_max, theta_max)
    # heading rate feed-forward: the reference's turn rate χ̇_r = (v_r × a_r)_D / |v_r,NE|²
    vrh2 = v_r[0] * v_r[0] + v_r[1] * v_r[1]
    r_d = (v_r[0] * a_r[1] - v_r[1] * a_r[0]) / vrh2 if vrh2 > 1e-6 else 0.0

    # speed: PI on the speed over ground |v| (what the guidance commands; the surge speed
    # alone would miss the crab angle's share) with a drag feed-forward
    e_u = speed_d - norm(v)
    T_cmd = k_dl1 * speed_d + k_dq1 * speed_d * speed_d + m1 * (g.k_pu * e_u + g.k_iu * S[_S.I_u])
    # attitude: PID on yaw and pitch, PD on roll, derivative on the measured rates
    e_psi = _wrap(psi_d - psi)
    e_th = theta_d - theta
    Gamma = np.empty(3)
    Gamma[0] = J[0] * (-w_phi * w_phi * phi - 2.0 * z_phi * w_phi * Omega[0])
    Gamma[1] = J[1] * (w_th * w_th * (e_th + ki_th * S[_S.I_theta]) - 2.0 * z_th * w_th * Omega[1])
    Gamma[2] = J[2] * (w_psi * w_psi * (e_psi + ki_psi * S[_S.I_psi]) + 2.0 * z_psi * w_psi * (r_d - Omega[2]))
    if g.munk_feedforward:
        # −(M̂V) × V on the pitch and yaw axes, M̂ = diag(m1, m2, m2) (as in (14))
        Gamma[1] -= (m2 * V[2] * V[0] - m1 * V[0] * V[2])
        Gamma[2] -= (m1 * V[0] * V[1] - m2 * V[1] * V[0])
    T, Gamma_sat, flags, act = saturation_stage(T_cmd, Gamma, limits, A, V)

    S_next = np.empty(N_STATE)
    S_next[_S.I_u] = _integrate_protected(S[_S.I_u], e_u, flags[0], dt, g.I_u_max, 1e9)
    S_next[_S.I_theta] = _integrate_protected(S[_S.I_theta], e_th, flags[2], dt, g.I_theta_max, g.zone_theta)
    S_next[_S.I_psi] = _integrate_protected(S[_S.I_psi], e_psi, flags[3], dt, g.I_psi_max, g.zone_psi)
    S_next[_S.beta_c] = beta_f
    S_next[_S.alpha_c] = alpha_f
    S_next[_S.primed] = 1.0
    diag = np.full(N_DIAG, np.nan)          # NaN: a quantity the baseline does not have
    diag[_D.xi_tilde] = -e                  # ξ̃ = ξ − ξ_r
    diag[_OMEGA_D_Y] = (theta_d - theta) * w_th   # a rate demand of the pitch loop, for the logs
    diag[_OMEGA_D_Z] = r_d
    diag[_D.T_cmd] = T_cmd
    diag[_D.Gamma_cmd] = Gamma
    return T, to_array(Gamma_sat), flags_array(flags), S_next, diag, act


class BaselineState(NamedTuple):
    """Integrators and filters of the baseline, outside the object, laid out by BASELINE_STATE."""

    x: np.ndarray


class BaselineController:
    """The conventional LOS/constant-bearing + PID autopilot behind the controller interface."""

    law = "baseline"

    def __init__(self, params: BaselineParams, actuators=None):
        """`actuators`: the vehicle's actuator model (allocation.Actuators), None: torque actuators."""
        g = params.gains
        for name in ("U_a", "Delta", "speed_max", "omega_psi", "omega_theta", "omega_phi", "tau_drift"):
            if not getattr(g, name) > 0:
                raise ValueError(f"baseline gain {name} must be > 0, got {getattr(g, name)!r}")
        self.params = params
        self._P = pack_baseline(params)
        self.actuators = actuators
        self._A = actuators.packed if actuators is not None else NO_ALLOCATION

    def initial_state(self) -> BaselineState:
        """Integrators at zero, drift angles at zero."""
        return BaselineState(np.zeros(N_STATE))

    def step(self, state: BaselineState, meas: Measurement, ref: ReferenceSample,
             dt: float) -> tuple[ActuatorCommand, BaselineState, Diagnostics]:
        T, Gamma, flags, S, diag, act = _baseline_tick(self._P, self._A, state.x, meas.xi, meas.R, meas.V,
                                                       meas.Omega, ref.xi, ref.v, ref.a, dt)
        if not (math.isfinite(T) and np.all(np.isfinite(Gamma))):
            raise FloatingPointError("baseline controller produced a non-finite command")
        return (ActuatorCommand(T, Gamma, flags, act if self.actuators is not None else None), BaselineState(S),
                Diagnostics(diag))
