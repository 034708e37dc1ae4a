"""The tracking controller: one control tick of the cascade, as a pure function.

    reference (ξ_r, v_r, v̇_r, v̈_r) → integrator (29) → augmented reference (30)
    → outer loop (25)/(27) or (21) → (T, Ω_d, Ω̇_d) → rate bound, attitude guard
    → inner loop (14) → saturation → (T, Γ, flags) → integrator updates (anti-windup from the flags)

With the start and rejoin strategy on ([join], autopilot.control.rejoin) the reference the
law sees is the virtual ξ_v of the turn leg and the join instead of ξ_r.

`TrackingController.step(state, measurement, reference, dt)` returns the command, the next
state and diagnostics, so the same object runs in a unit test, in `auv paper`, and in the
real-time autopilot; it holds no clock, no I/O and no mutable state of its own.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.inner import inner_integrator_step, inner_torque
from autopilot.control.integrator import integrator_accel, integrator_jerk, integrator_step, sat, sat_rate
from autopilot.control.attitude import attitude_guard
from autopilot.control.join import read_join
from autopilot.control.layout import Layout
from autopilot.control.outer import (alpha_r, alpha_r_rate, apparent_force, apparent_force_rate,
                                     momentum_rate, proposed_attitude, simple_attitude,
                                     thrust_command)
from autopilot.control.params import (LAW_SIMPLE, LAWS, PARAMS, ControllerParams, check_model,
                                      read_attitude, read_derivatives, read_gains, read_inner,
                                      read_integrator, read_limits, read_model)
from autopilot.control.reference import ReferenceSample
from autopilot.control.allocation import NONE as NO_ALLOCATION
from autopilot.control.rejoin import JOIN, joining, virtual_reference
from autopilot.control.saturation import clip_axis, flags_array, saturation_stage, store_flags
from autopilot.geometry import quat_to_rot
from autopilot.vec3 import (as_vec3, finite3, load3, rot, rot_t, store3, to_array, vcross as cross,
                            vdot as dot3, vec3, vnorm as norm)

DIAG = Layout([
    ("xi_tilde", 3, "m"),              # ξ − ξ_r
    ("alpha_r", 1, "kg·m/s"),          # (34)
    ("f_p_bar_norm", 1, "N"),          # |f̄_p| (37)
    ("Omega_d", 3, "rad/s"),           # (27)/(21)
    ("Omega_d_dot", 3, "rad/s²"),
    ("Omega_tilde", 3, "rad/s"),       # Ω − Ω_d
    ("T_cmd", 1, "N"),                 # before saturation
    ("Gamma_cmd", 3, "N·m"),           # before saturation
    ("I", 3, "m"),                     # I_ξ̃ (29)
    ("gamma_err", 1, ""),              # 1 − uᵀRᵀγ (Lemma 2's L1); 0 for "simple"
    ("join_offset", 1, "m"),           # |ξ_v − ξ_r| of the start and rejoin strategy (rejoin.py)
])
"""Per-tick internals (Diagnostics), one float each in the order of DIAG_FIELDS."""
DIAG_FIELDS = DIAG.columns
N_DIAG = DIAG.size

STATE = Layout([
    ("I", 3, "m"),                     # I_ξ̃ (29)
    ("I_dot", 3, "m/s"),               # İ_ξ̃
    ("u", 3, ""),                      # u ∈ S² (22)
    ("I_Omega", 3, "rad"),             # I_Ω̃ (14)
    ("f_filt", 3, "N"),                # low-passed f̄_p ("filtered", "hybrid")
    ("f_primed", 1, ""),               # 1 once f_filt holds a value
    ("join", JOIN),
])
"""ControllerState.x."""
STATE_SIZE = STATE.size
JOIN_STATE = STATE.slice("join")
"""The start and rejoin strategy's part of ControllerState.x (rejoin.JOIN)."""

_P = PARAMS.indices()
_S = STATE.indices()
_SO = STATE.offsets()
_D = DIAG.indices()
_DO = DIAG.offsets()


class Measurement(NamedTuple):
    """What the controller reads of the vehicle: ξ (m, NED), R (body→NED), V (m/s, body, over
    ground), Ω (rad/s, body)."""

    xi: np.ndarray
    R: np.ndarray
    V: np.ndarray
    Omega: np.ndarray


class ControllerState(NamedTuple):
    """Integrator states, kept outside the controller object (as Drake's context), packed in
    one array laid out by STATE so a control tick passes a single buffer to compiled code."""

    x: np.ndarray

    @property
    def I(self) -> np.ndarray:
        return self.x[STATE.slice("I")]

    @property
    def I_dot(self) -> np.ndarray:
        return self.x[STATE.slice("I_dot")]

    @property
    def u(self) -> np.ndarray:
        return self.x[STATE.slice("u")]

    @property
    def I_Omega(self) -> np.ndarray:
        return self.x[STATE.slice("I_Omega")]

    @property
    def f_filt(self) -> np.ndarray:
        return self.x[STATE.slice("f_filt")]

    @property
    def join_phase(self) -> int:
        return int(self.x[STATE.offset("join.phase")])


class ActuatorCommand(NamedTuple):
    """Saturated command: T (N), Γ (N·m, body FRD), flags (−1/0/+1 for T, Γ1..3); for a vehicle
    with an actuator model (allocation.py), T and Γ are what its actuators achieve and
    `actuators` their commands (n rpm, δ_top, δ_bottom, δ_port, δ_starboard rad)."""

    thrust: float
    torque: np.ndarray
    flags: np.ndarray
    actuators: np.ndarray | None = None


class Diagnostics:
    """Per-tick internals laid out by DIAG; `diag["alpha_r"]` reads one column by name."""

    __slots__ = ("values",)

    def __init__(self, values: np.ndarray):
        self.values = values

    def __getitem__(self, name: str) -> float:
        return float(self.values[DIAG.column(name)])




@njit(cache=True, inline="always")
def _unpack_state(S):
    """The blocks of a packed ControllerState: I, İ, u, I_Ω̃, f_filt (Vec3), primed, join (a view)."""
    return (load3(S, _SO.I), load3(S, _SO.I_dot), load3(S, _SO.u), load3(S, _SO.I_Omega),
            load3(S, _SO.f_filt), S[_S.f_primed] != 0.0, S[_S.join])


@njit(cache=True, inline="always")
def _pack_state(I, I_dot, u, I_Omega, f_filt, f_primed, J):
    """A packed ControllerState from its blocks (the inverse of _unpack_state)."""
    S = np.empty(STATE_SIZE)
    store3(S, _SO.I, I)
    store3(S, _SO.I_dot, I_dot)
    store3(S, _SO.u, u)
    store3(S, _SO.I_Omega, I_Omega)
    store3(S, _SO.f_filt, f_filt)
    S[_S.f_primed] = 1.0 if f_primed else 0.0
    S[_S.join] = J
    return S


@njit(cache=True, inline="always")
def _diag_outer(diag, xi_tilde, alpha, f_bar_norm, Omega_d, Omega_d_dot, T_cmd, I, gamma_err,
                join_offset_norm):
    """Write the outer loop's fields of DIAG."""
    store3(diag, _DO.xi_tilde, xi_tilde)
    diag[_D.alpha_r] = alpha
    diag[_D.f_p_bar_norm] = f_bar_norm
    store3(diag, _DO.Omega_d, Omega_d)
    store3(diag, _DO.Omega_d_dot, Omega_d_dot)
    diag[_D.T_cmd] = T_cmd
    store3(diag, _DO.I, I)
    diag[_D.gamma_err] = gamma_err
    diag[_D.join_offset] = join_offset_norm


@njit(cache=True, inline="always")
def _diag_inner(diag, Omega_tilde, Gamma_cmd):
    """Write the inner loop's fields of DIAG."""
    store3(diag, _DO.Omega_tilde, Omega_tilde)
    store3(diag, _DO.Gamma_cmd, Gamma_cmd)


@njit(cache=True, inline="always")
def _rotate_on_sphere(u, Omega_u, dt):
    """u(t+dt) for u̇ = u × Ω_u with Ω_u held: a rotation by −Ω_u dt (Rodrigues), so u stays on S²."""
    w = -Omega_u
    angle = norm(w) * dt
    if angle < 1e-12:
        out = u + dt * cross(u, Omega_u)
    else:
        k = w / norm(w)
        out = u * np.cos(angle) + cross(k, u) * np.sin(angle) + k * dot3(k, u) * (1.0 - np.cos(angle))
    return out / norm(out)


@njit(cache=True, inline="always")
def _outer(model, gains, integ, limits, deriv_mode, tau, simple, use_integral, join, guard,
           I, I_dot, u, f_filt, f_init, J, xi, R, V, Omega, xi_r_true, v_r, a_r, j_r, dt):
    """Outer loop and its state updates: (T, Ω_d, Ω̇_d) and the next I_ξ̃, İ_ξ̃, u, f_filt, join.
    Vectors are Vec3 (the measurement and the reference may arrive as arrays); the start and
    rejoin strategy, while it shapes the reference, works on arrays."""
    if joining(join, J):
        xi_v, v_v, a_v, j_v, J_next, join_offset_norm = virtual_reference(
            join, model, limits, J, to_array(xi), R, to_array(V), to_array(xi_r_true), to_array(v_r),
            to_array(a_r), to_array(j_r), dt)
        xi_r, v_r, a_r, j_r = as_vec3(xi_v), as_vec3(v_v), as_vec3(a_v), as_vec3(j_v)
    else:
        xi_r, v_r, a_r, j_r, J_next, join_offset_norm = (as_vec3(xi_r_true), as_vec3(v_r), as_vec3(a_r),
                                                         as_vec3(j_r), J, 0.0)
    xi, V, Omega = as_vec3(xi), as_vec3(V), as_vec3(Omega)
    v = rot(R, V)
    xi_tilde = xi - xi_r                                        # (6)
    xi_tilde_dot = v - v_r
    if use_integral:
        I_ddot = integrator_accel(I, I_dot, xi_tilde, integ)                      # (29)
        I_dddot = integrator_jerk(I, I_dot, I_ddot, xi_tilde, xi_tilde_dot, integ)
    else:
        I_ddot = vec3(0.0, 0.0, 0.0)
        I_dddot = vec3(0.0, 0.0, 0.0)
    K_I = gains.K_I
    xi_bar = xi_r - K_I * I                                     # (30)
    v_bar = v_r - K_I * I_dot
    a_bar = a_r - K_I * I_ddot
    j_bar = j_r - K_I * I_dddot
    y_bar = gains.K_xi * (xi - xi_bar)                          # ȳ = K_ξ ξ̄̃ (31), (36)
    y_bar_dot = gains.K_xi * (v - v_bar)                        # ṽ̄ = ṽ + K_I İ (31), C4
    p = rot(R, model.M_diag * V)                                # p = R M V
    alpha = alpha_r(model, R, v_bar)                            # (34)
    alpha_dot = alpha_r_rate(model, R, Omega, v_bar, a_bar)
    f_bar = apparent_force(model, gains, p, v_bar, a_bar, y_bar)  # (37)
    T_cmd = thrust_command(model, gains, R, V, f_bar, alpha, alpha_dot, v_bar, y_bar)  # (25)
    T_applied, _ = clip_axis(T_cmd, limits.thrust_max)
    if not f_init:
        f_filt = f_bar
    if deriv_mode == 1:
        f_bar_dot = (f_bar - f_filt) / tau                      # dirty derivative of f̄_p
        f_filt = f_filt + (1.0 - np.exp(-dt / tau)) * (f_bar - f_filt)
    else:
        p_dot = momentum_rate(model, R, V, T_applied)           # (4a), applied thrust
        f_bar_dot = apparent_force_rate(model, gains, p, p_dot, v_bar, a_bar, j_bar, y_bar, y_bar_dot)
        if deriv_mode == 2:
            correction = (f_bar - f_filt) / tau                 # what the model did not predict
            f_filt = f_filt + dt * (f_bar_dot + correction)     # f̂ runs on the model's rate
            f_bar_dot = f_bar_dot + correction
    if simple:
        Omega_d, Omega_d_dot = simple_attitude(gains, R, Omega, f_bar, f_bar_dot, alpha, alpha_dot)
        u_next = u
        gamma_err = 0.0
    else:
        Omega_d, Omega_d_dot, Omega_u, Omega_gamma = proposed_attitude(
            gains, R, Omega, f_bar, f_bar_dot, alpha, alpha_dot, u)
        gamma_err = 1.0 - dot3(u, rot_t(R, f_bar / max(norm(f_bar), 1e-9)))
        u_next = _rotate_on_sphere(u, Omega_u, dt)              # (22)
    if gains.omega_max > 0.0:
        # A bound on the commanded rate, as PX4's and ArduPilot's rate limits: it keeps a hard
        # turn (Ω_d grows as 1/(1 + uᵀRᵀγ) near the antipode) from saturating every torque.
        Omega_d_dot = sat_rate(Omega_d, Omega_d_dot, gains.omega_max)
        Omega_d = sat(Omega_d, gains.omega_max)
    Omega_d, Omega_d_dot = attitude_guard(guard, R, Omega, Omega_d, Omega_d_dot)
    if use_integral:
        I_next, I_dot_next = integrator_step(I, I_dot, I_ddot, dt)
    else:
        I_next, I_dot_next = I, I_dot
    diag = np.zeros(N_DIAG)
    _diag_outer(diag, xi - as_vec3(xi_r_true), alpha, norm(f_bar), Omega_d, Omega_d_dot, T_cmd, I,
                gamma_err, join_offset_norm)
    return T_cmd, Omega_d, Omega_d_dot, I_next, I_dot_next, u_next, f_filt, J_next, diag


@njit(cache=True, inline="always")
def _inner(model, inner, limits, A, I_Omega, R, V, Omega, T_cmd, Omega_d, Omega_d_dot, dt, diag):
    """Inner loop (14), saturation (and allocation, with an actuator model A) and the
    anti-windup update of I_Ω̃; fills diag's inner fields. Vectors are Vec3."""
    Gamma_cmd, Omega_tilde = inner_torque(model, inner, R, V, Omega, Omega_d, Omega_d_dot, I_Omega)
    T, Gamma, flags, act = saturation_stage(T_cmd, Gamma_cmd, limits, A, V)
    I_Omega_next = inner_integrator_step(I_Omega, Omega_tilde, flags, dt, inner.anti_windup)
    _diag_inner(diag, Omega_tilde, Gamma_cmd)
    return T, Gamma, flags, I_Omega_next, act


def pack_params(p: ControllerParams) -> np.ndarray:
    """ControllerParams as one float64 array laid out by PARAMS: numba unboxes an array in well
    under a µs, a tuple of NamedTuples in tens of µs, which would dominate a control tick."""
    check_model(p.model)
    return PARAMS.pack(p)


@njit(cache=True, inline="always")
def _unpack(P):
    """The NamedTuples of a packed ControllerParams, and its law and integral flags."""
    return (read_model(P[_P.model]), read_gains(P[_P.gains]), read_integrator(P[_P.integrator]),
            read_inner(P[_P.inner]), read_limits(P[_P.limits]), read_derivatives(P[_P.derivatives]),
            read_join(P[_P.join]), read_attitude(P[_P.attitude]), P[_P.law] == LAW_SIMPLE,
            P[_P.use_integral] != 0.0)


@njit(cache=True)
def _tick(P, A, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt):
    """Outer and inner loop at one rate in one compiled call (TrackingController.step)."""
    T_cmd, Omega_d, Omega_d_dot, S_outer, diag = _outer_step(P, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt)
    T, Gamma, flags, S_next, finite, act = _inner_step(P, A, S_outer, R, V, Omega, T_cmd, Omega_d, Omega_d_dot,
                                                       dt, diag)
    return T, to_array(Gamma), flags_array(flags), S_next, diag, finite, act


@njit(cache=True)
def _outer_step(P, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt):
    """The outer loop on a packed state: T, Ω_d, Ω̇_d (Vec3), the next state (I_Ω̃ as it was), diag.
    A call, not inlined: `_tick`, `_outer_packed` and `outer_inner_into` share one compiled
    copy of the law (inlined in each, it was compiled three times: 17 s more of a cold start)."""
    model, gains, integ, inner, limits, deriv, join, guard, simple, use_integral = _unpack(P)
    I, I_dot, u, I_Omega, f_filt, f_primed, J = _unpack_state(S)
    T_cmd, Omega_d, Omega_d_dot, I_next, I_dot_next, u_next, f_filt, J_next, diag = _outer(
        model, gains, integ, limits, deriv.f_p_dot, deriv.tau, simple, use_integral, join, guard,
        I, I_dot, u, f_filt, f_primed, J, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt)
    S_next = _pack_state(I_next, I_dot_next, u_next, I_Omega, f_filt, True, J_next)
    return T_cmd, Omega_d, Omega_d_dot, S_next, diag


@njit(cache=True)
def _inner_step(P, A, S, R, V, Omega, T_cmd, Omega_d, Omega_d_dot, dt, diag):
    """The inner loop on a packed state: T, Γ (Vec3), flags (4-tuple), the next state, finite,
    actuators. Ω_d and Ω̇_d are Vec3 from every caller, so it is compiled once (as `_outer_step`)."""
    model, gains, integ, inner, limits, deriv, join, guard, simple, use_integral = _unpack(P)
    T, Gamma, flags, I_Omega_next, act = _inner(model, inner, limits, A, load3(S, _SO.I_Omega), R, as_vec3(V),
                                                as_vec3(Omega), T_cmd, Omega_d, Omega_d_dot, dt, diag)
    S_next = S.copy()
    store3(S_next, _SO.I_Omega, I_Omega_next)
    finite = math.isfinite(T) and finite3(Gamma)
    return T, Gamma, flags, S_next, finite, act


@njit(cache=True)
def _outer_packed(P, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt):
    T_cmd, Omega_d, Omega_d_dot, S_next, diag = _outer_step(P, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt)
    return T_cmd, to_array(Omega_d), to_array(Omega_d_dot), S_next, diag


@njit(cache=True)
def _inner_packed(P, A, S, R, V, Omega, T_cmd, Omega_d, Omega_d_dot, dt, diag):
    T, Gamma, flags, S_next, finite, act = _inner_step(P, A, S, R, V, Omega, T_cmd, as_vec3(Omega_d),
                                                       as_vec3(Omega_d_dot), dt, diag)
    return T, to_array(Gamma), flags_array(flags), S_next, finite, act


TICK = Layout([
    ("T_cmd", 1, "N"),                 # the outer loop's T, before saturation (OuterOutput)
    ("Omega_d", 3, "rad/s"),           # its Ω_d and Ω̇_d
    ("Omega_d_dot", 3, "rad/s²"),
    ("thrust", 1, "N"),                # the saturated (and allocated) command (ActuatorCommand)
    ("torque", 3, "N·m"),
    ("thrust_n", 1, ""),               # T / T_max and Γ_i / Γ_max,i: the ActuatorFrame's
    ("torque_n", 3, ""),
])
"""What `outer_inner_into` writes for the caller, besides the state, DIAG, flags and actuators."""
_T = TICK.indices()
_TO = TICK.offsets()


@njit(cache=True)
def outer_inner_into(P, A, S, xi, q, V, Omega, xi_r, v_r, a_r, j_r, dt_outer, dt_inner, since_outer,
                     thrust_max, torque_max, out, diag, flags, act):
    """The outer tick, then the inner tick and the saturation stage of one frame, in one
    compiled call: the kernels of `_outer_packed` then `_inner_packed` as ControlCore.outer_tick
    and inner_tick call them (Ω_d carried forward by `since_outer`), so the numbers are theirs.
    It writes into the caller's preallocated arrays: S (in place: the state after both loops,
    or after the outer loop alone when the command is not finite), `out` (laid out by TICK),
    diag (DIAG), flags (int8) and act; True when the command is finite."""
    R = quat_to_rot(q)
    T_cmd, Omega_d, Omega_d_dot, S_outer, d = _outer_step(P, S, xi, R, V, Omega, xi_r, v_r, a_r, j_r, dt_outer)
    T, Gamma, fl, S_inner, finite, a = _inner_step(P, A, S_outer, R, V, Omega, T_cmd,
                                                   Omega_d + Omega_d_dot * since_outer, Omega_d_dot,
                                                   dt_inner, d)
    S[:] = S_inner if finite else S_outer
    out[_T.T_cmd] = T_cmd
    store3(out, _TO.Omega_d, Omega_d)
    store3(out, _TO.Omega_d_dot, Omega_d_dot)
    out[_T.thrust] = T
    store3(out, _TO.torque, Gamma)
    out[_T.thrust_n] = T / thrust_max
    store3(out, _TO.torque_n, Gamma / torque_max)
    diag[:] = d
    store_flags(flags, fl)
    act[:] = a
    return finite


class OuterOutput(NamedTuple):
    """What the outer loop hands the inner loop: T (N, unsaturated), Ω_d (rad/s), Ω̇_d (rad/s²)."""

    thrust: float
    Omega_d: np.ndarray
    Omega_d_dot: np.ndarray


class TrackingController:
    """The paper's controller ("proposed", Prop. 2) or the comparison law ("simple", (21))."""

    def __init__(self, params: ControllerParams, actuators=None):
        """`actuators`: the vehicle's actuator model (allocation.Actuators, from [actuators] of
        the configuration) for the saturation stage to allocate to; None: torque actuators."""
        if params.law not in LAWS:
            raise ValueError(f"unknown control law {params.law!r}: choose one of {', '.join(LAWS)}")
        self.params = params
        self._P = pack_params(params)
        self.actuators = actuators
        self._A = actuators.packed if actuators is not None else NO_ALLOCATION

    def initial_state(self) -> ControllerState:
        """I_ξ̃ = İ_ξ̃ = 0 (inside the bounds of (29)), u(0) = −e1 (22), I_Ω̃ = 0."""
        x = np.zeros(STATE_SIZE)
        x[STATE.slice("u")] = (-1.0, 0.0, 0.0)
        return ControllerState(x)

    def rejoin(self, state: ControllerState) -> ControllerState:
        """`state` with the start and rejoin strategy restarted: the next tick plans a turn leg
        and a join to the (new) reference from where the vehicle is and where it points (a
        mode change or a new mission hands over a new reference)."""
        x = state.x.copy()
        x[JOIN_STATE] = 0.0
        return ControllerState(x)

    def outer(self, state: ControllerState, meas: Measurement, ref: ReferenceSample,
              dt: float) -> tuple[OuterOutput, ControllerState, Diagnostics]:
        """The outer loop at its rate (dt = outer period); I_Ω̃ passes through unchanged."""
        T_cmd, Omega_d, Omega_d_dot, S, diag = _outer_packed(
            self._P, state.x, meas.xi, meas.R, meas.V, meas.Omega, ref.xi, ref.v, ref.a, ref.j, dt)
        return OuterOutput(T_cmd, Omega_d, Omega_d_dot), ControllerState(S), Diagnostics(diag)

    def inner(self, state: ControllerState, meas: Measurement, setpoint: OuterOutput, dt: float,
              diag: Diagnostics | None = None, since_outer: float = 0.0
              ) -> tuple[ActuatorCommand, ControllerState]:
        """The inner loop at its rate (dt = inner period). Between outer ticks Ω_d is carried
        forward with its feed-forward rate: Ω_d + Ω̇_d·since_outer."""
        Omega_d = setpoint.Omega_d + setpoint.Omega_d_dot * since_outer
        scratch = diag.values if diag is not None else np.zeros(N_DIAG)
        T, Gamma, flags, S, finite, act = _inner_packed(self._P, self._A, state.x, meas.R, meas.V, meas.Omega,
                                                        setpoint.thrust, Omega_d, setpoint.Omega_d_dot,
                                                        dt, scratch)
        if not finite:
            raise FloatingPointError("controller produced a non-finite command")
        return ActuatorCommand(T, Gamma, flags, act if self.actuators is not None else None), ControllerState(S)

    def step(self, state: ControllerState, meas: Measurement, ref: ReferenceSample,
             dt: float) -> tuple[ActuatorCommand, ControllerState, Diagnostics]:
        """Outer and inner loop at one rate: one control tick."""
        T, Gamma, flags, S, diag, finite, act = _tick(self._P, self._A, state.x, meas.xi, meas.R, meas.V,
                                                      meas.Omega, ref.xi, ref.v, ref.a, ref.j, dt)
        if not finite:
            raise FloatingPointError("controller produced a non-finite command")
        return (ActuatorCommand(T, Gamma, flags, act if self.actuators is not None else None), ControllerState(S),
                Diagnostics(diag))
