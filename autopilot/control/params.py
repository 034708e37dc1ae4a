"""Typed parameter sets of the control laws (pure data; loaded from TOML in autopilot.config).

They are NamedTuples so the numba-compiled laws can read them field by field
(`g.k_p1`), which keeps the law's code in the paper's symbols at native speed. The compiled
tick receives them packed in one float64 array laid out by PARAMS (autopilot.control.layout),
which is built from these classes' own fields; the `read_*` kernels below rebuild each one
from its block of that array.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit

from autopilot.control.join import JoinParams
from autopilot.control.layout import Layout
from autopilot.vec3 import load3

LAWS = ("proposed", "simple")
LAW_SIMPLE = LAWS.index("simple")


class ControlModel(NamedTuple):
    """The control model's estimates (Section IV): axisymmetric, diagonal, no current.

    Build it with `control_model(...)`, which computes the derived fields once:
    m12 = m1 − m2 (< 0 for a slender body), β_dl = k̂_dl2/m2, β_dq = k̂_dq2/m2 (5), and the
    diagonals of M̂, K̂_dl and K̂_dq.
    """

    m: float              # kg
    m1: float             # kg, m + m̂_a1
    m2: float             # kg, m + m̂_a2
    k_dl1: float          # kg/s
    k_dl2: float          # kg/s
    k_dq1: float          # kg/m
    k_dq2: float          # kg/m
    beta_gb: float        # N, m g − F_b
    J: np.ndarray         # kg·m², diagonal of Ĵ = Ĵ0 + Ĵa
    r_G: np.ndarray       # m, r̂_G for Γ̂_g (zero: the paper gives none)
    g: float              # m/s²
    m12: float            # kg, m1 − m2
    beta_dl: float        # 1/s, k̂_dl2/m2
    beta_dq: float        # 1/m, k̂_dq2/m2
    M_diag: np.ndarray    # kg, diagonal of M̂ = [m1, m2, m2]
    K_dl: np.ndarray      # kg/s, diagonal of K̂_dl = [k_dl1, k_dl2, k_dl2]
    K_dq: np.ndarray      # kg/m, diagonal of K̂_dq = [k_dq1, k_dq2, k_dq2]


BASE_MODEL_FIELDS = ControlModel._fields[:ControlModel._fields.index("m12")]
"""The estimates themselves; the fields after them are derived by control_model."""


def control_model(m: float, m1: float, m2: float, k_dl1: float, k_dl2: float, k_dq1: float,
                  k_dq2: float, beta_gb: float, J, r_G, g: float) -> ControlModel:
    """The ControlModel of these estimates, with its derived quantities computed here, once."""
    return ControlModel(m=m, m1=m1, m2=m2, k_dl1=k_dl1, k_dl2=k_dl2, k_dq1=k_dq1, k_dq2=k_dq2,
                        beta_gb=beta_gb, J=np.array(J, dtype=np.float64),
                        r_G=np.array(r_G, dtype=np.float64), g=g,
                        m12=m1 - m2, beta_dl=k_dl2 / m2, beta_dq=k_dq2 / m2,
                        M_diag=np.array([m1, m2, m2]), K_dl=np.array([k_dl1, k_dl2, k_dl2]),
                        K_dq=np.array([k_dq1, k_dq2, k_dq2]))


def check_model(model: ControlModel) -> None:
    """Raise ValueError if the derived fields disagree with the estimates (a `_replace` of an
    estimate does not recompute them)."""
    fresh = control_model(**{k: getattr(model, k) for k in BASE_MODEL_FIELDS})
    for name in ControlModel._fields:
        if not np.array_equal(getattr(model, name), getattr(fresh, name)):
            raise ValueError(f"ControlModel.{name} = {getattr(model, name)!r} does not follow from the "
                             f"estimates (expected {getattr(fresh, name)!r}): build the model with "
                             f"control_model(...), not _replace")


class OuterGains(NamedTuple):
    """Gains of the outer loop, eq. (39), plus k_λ on the roll term (a choice: docs/controller.md)."""

    k_p1: float           # 1/s
    k_p2: float           # 1/s
    K_xi: np.ndarray      # diagonal of K_ξ
    K_I: np.ndarray       # diagonal of K_I
    eta: float            # bound of h(|y|²)|y| (kg·m/s² scale)
    k_u: float            # 1/s
    epsilon: float        # σ regularisation of α_r (28), kg·m/s
    k_lambda: float       # 1/s, λ = k_λ e1ᵀ(e3 × Rᵀe3)
    sigma_forward: bool = False  # one-sided σ = min(α_r, −ε): forward flight only (outer.sigma)
    omega_max: float = 0.0       # rad/s, bound on |Ω_d| (0: none, as printed)


class IntegratorParams(NamedTuple):
    """Bounded second-order integrator (29)."""

    I_ddot_max: float     # m/s², Ï_max
    delta_I: float        # m, δ_I
    k_pI: float           # 1/s²
    k_vI: float           # 1/s


class InnerGains(NamedTuple):
    """Inner torque loop (14)."""

    K1: np.ndarray        # N·m·s, diagonal
    K2: np.ndarray        # N·m, diagonal
    anti_windup: bool     # freeze I_Ω̃ per axis while that torque saturates outward


class Limits(NamedTuple):
    """Actuator full scale used by the saturation stage and the bus normalisation."""

    thrust_max: float     # N
    torque_max: np.ndarray  # N·m


DERIVATIVE_MODES = ("model", "filtered", "hybrid")


class DerivativeOptions(NamedTuple):
    """How ḟ̄_p is obtained for Ω_γ (23), an index into DERIVATIVE_MODES:
    0 "model": analytic, with ṗ from the control model (4a) and the applied thrust;
    1 "filtered": dirty derivative (f̄_p − f_f)/τ of the measured f̄_p;
    2 "hybrid": the model's ḟ̄_p plus a low-passed correction (f̄_p − f̂)/τ, where f̂ is
       f̄_p predicted with the model's rate: no lag on what the model knows, and the
       unmodelled part (current drag, quasi-axisymmetry) learnt from the measurements."""

    f_p_dot: int
    tau: float            # s, filter time constant ("filtered", "hybrid")


class AttitudeGuard(NamedTuple):
    """Roll and pitch limits of the attitude protection (autopilot.control.attitude); 0: off."""

    roll_max: float = 0.0     # rad, |φ| the commanded rates never drive beyond
    pitch_max: float = 0.0    # rad, |θ| likewise
    k_roll: float = 1.0       # 1/s, barrier rate: |φ̇_d| towards the limit ≤ k_roll (φ_max − |φ|)
    k_pitch: float = 1.0      # 1/s, likewise for θ


class ControllerParams(NamedTuple):
    """Everything one controller instance needs; `law` is one of LAWS."""

    model: ControlModel
    gains: OuterGains
    integrator: IntegratorParams
    inner: InnerGains
    limits: Limits
    derivatives: DerivativeOptions
    law: str = "proposed"
    use_integral: bool = True
    join: JoinParams = JoinParams()
    attitude: AttitudeGuard = AttitudeGuard()


PARAMS = Layout.of(ControllerParams, choices={"law": LAWS})
"""The packed ControllerParams of the compiled tick: its fields in order, nested tuples inline."""

_M = Layout.of(ControlModel).indices()
_MO = Layout.of(ControlModel).offsets()
_G = Layout.of(OuterGains).indices()
_GO = Layout.of(OuterGains).offsets()
_I = Layout.of(IntegratorParams).indices()
_N = Layout.of(InnerGains).indices()
_NO = Layout.of(InnerGains).offsets()
_L = Layout.of(Limits).indices()
_LO = Layout.of(Limits).offsets()
_D = Layout.of(DerivativeOptions).indices()
_A = Layout.of(AttitudeGuard).indices()


@njit(cache=True, inline="always")
def read_model(B):
    """The ControlModel packed in the block B (PARAMS' "model" block or the baseline's). In the
    read_* the 3-vectors are Vec3 (autopilot.vec3): values, so the law's parameter tuples hold
    no array to count references to."""
    return ControlModel(m=B[_M.m], m1=B[_M.m1], m2=B[_M.m2], k_dl1=B[_M.k_dl1], k_dl2=B[_M.k_dl2],
                        k_dq1=B[_M.k_dq1], k_dq2=B[_M.k_dq2], beta_gb=B[_M.beta_gb],
                        J=load3(B, _MO.J), r_G=load3(B, _MO.r_G), g=B[_M.g], m12=B[_M.m12],
                        beta_dl=B[_M.beta_dl], beta_dq=B[_M.beta_dq], M_diag=load3(B, _MO.M_diag),
                        K_dl=load3(B, _MO.K_dl), K_dq=load3(B, _MO.K_dq))


@njit(cache=True, inline="always")
def read_gains(B):
    return OuterGains(k_p1=B[_G.k_p1], k_p2=B[_G.k_p2], K_xi=load3(B, _GO.K_xi), K_I=load3(B, _GO.K_I),
                      eta=B[_G.eta], k_u=B[_G.k_u], epsilon=B[_G.epsilon], k_lambda=B[_G.k_lambda],
                      sigma_forward=B[_G.sigma_forward] != 0.0, omega_max=B[_G.omega_max])


@njit(cache=True, inline="always")
def read_integrator(B):
    return IntegratorParams(I_ddot_max=B[_I.I_ddot_max], delta_I=B[_I.delta_I], k_pI=B[_I.k_pI],
                            k_vI=B[_I.k_vI])


@njit(cache=True, inline="always")
def read_inner(B):
    return InnerGains(K1=load3(B, _NO.K1), K2=load3(B, _NO.K2), anti_windup=B[_N.anti_windup] != 0.0)


@njit(cache=True, inline="always")
def read_limits(B):
    return Limits(thrust_max=B[_L.thrust_max], torque_max=load3(B, _LO.torque_max))


@njit(cache=True, inline="always")
def read_derivatives(B):
    return DerivativeOptions(f_p_dot=int(B[_D.f_p_dot]), tau=B[_D.tau])


@njit(cache=True, inline="always")
def read_attitude(B):
    return AttitudeGuard(roll_max=B[_A.roll_max], pitch_max=B[_A.pitch_max], k_roll=B[_A.k_roll],
                         k_pitch=B[_A.k_pitch])
