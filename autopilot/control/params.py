"""Typed parameter sets of the control laws (pure data; loaded from TOML in autopilot.config).

They are NamedTuples so the numba-compiled laws can read them field by field
(`g.k_p1`), which keeps the law's code in the paper's symbols at native speed.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from autopilot.control.join import JoinParams


class ControlModel(NamedTuple):
    """The control model's estimates (Section IV): axisymmetric, diagonal, no current.

    m1 = m + m̂_a1, m2 = m + m̂_a2, m12 = m1 − m2 (< 0 for a slender body), β_dl = k̂_dl2/m2,
    β_dq = k̂_dq2/m2 (5).
    """

    m: float              # kg
    m1: float             # kg
    m2: float             # kg
    k_dl1: float          # kg/s
    k_dl2: float          # kg/s
    k_dq1: float          # kg/m
    k_dq2: float          # kg/m
    beta_gb: float        # N, m g − F_b
    J: np.ndarray         # kg·m², diagonal of Ĵ = Ĵ0 + Ĵa
    r_G: np.ndarray       # m, r̂_G for Γ̂_g (zero: the paper gives none)
    g: float              # m/s²

    @property
    def m12(self) -> float:
        return self.m1 - self.m2

    @property
    def beta_dl(self) -> float:
        return self.k_dl2 / self.m2

    @property
    def beta_dq(self) -> float:
        return self.k_dq2 / self.m2

    @property
    def M_diag(self) -> np.ndarray:
        return np.array([self.m1, self.m2, self.m2])


class OuterGains(NamedTuple):
    """Gains of the outer loop, eq. (39), plus k_λ on the roll term (NOTES.md)."""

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


class ControllerParams(NamedTuple):
    """Everything one controller instance needs; `law` is "proposed" or "simple"."""

    model: ControlModel
    gains: OuterGains
    integrator: IntegratorParams
    inner: InnerGains
    limits: Limits
    derivatives: DerivativeOptions
    law: str = "proposed"
    use_integral: bool = True
    join: JoinParams = JoinParams()
