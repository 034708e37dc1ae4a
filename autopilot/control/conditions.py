"""Gain conditions of Lemma 1 (19) and Proposition 2 (38), checked at start-up and on PARAM_SET.

    k_p1 > (1 + m2/(2 m1))² β_dq S,   k_p2 > (1 − m2/m1)² β_dq S,
    S = sup|v_r|                       (19), without the integral term
    S = sup|v_r| + K_I Ï_max/(2 k_vI)  (38), with it (C5, docs/controller.md: |v̄_r| carries K_I)
"""

from __future__ import annotations

from typing import NamedTuple

from autopilot.control.params import ControllerParams


class GainViolation(NamedTuple):
    condition: str     # "(19)" or "(38)"
    gain: str          # "k_p1" or "k_p2"
    value: float
    bound: float

    @property
    def message(self) -> str:
        return (f"gain condition {self.condition} violated: {self.gain} = {self.value:g} must exceed "
                f"{self.bound:.4g} for the reference speed in use")


def speed_bound(params: ControllerParams, max_ref_speed: float) -> float:
    """S of (19)/(38): the largest |v̄_r| the outer loop may see."""
    if not params.use_integral:
        return max_ref_speed
    K_I = float(max(params.gains.K_I))
    i = params.integrator
    return max_ref_speed + K_I * i.I_ddot_max / (2.0 * i.k_vI)


def _coefficients(params: ControllerParams) -> tuple[float, float]:
    """(1 + m2/(2 m1))² β_dq and (1 − m2/m1)² β_dq."""
    m = params.model
    return (1.0 + m.m2 / (2.0 * m.m1)) ** 2 * m.beta_dq, (1.0 - m.m2 / m.m1) ** 2 * m.beta_dq


def gain_bounds(params: ControllerParams, max_ref_speed: float) -> tuple[float, float]:
    """Lower bounds on (k_p1, k_p2) from (19)/(38)."""
    c1, c2 = _coefficients(params)
    S = speed_bound(params, max_ref_speed)
    return c1 * S, c2 * S


def check_gain_conditions(params: ControllerParams, max_ref_speed: float) -> list[GainViolation]:
    """Every violated condition (empty when the gains are admissible for this reference speed)."""
    cond = "(38)" if params.use_integral else "(19)"
    b1, b2 = gain_bounds(params, max_ref_speed)
    out = []
    if not params.gains.k_p1 > b1:
        out.append(GainViolation(cond, "k_p1", params.gains.k_p1, b1))
    if not params.gains.k_p2 > b2:
        out.append(GainViolation(cond, "k_p2", params.gains.k_p2, b2))
    return out


def max_admissible_speed(params: ControllerParams) -> float:
    """The largest sup|v_r| for which the gains satisfy (19)/(38) (for mission speed checks)."""
    c1, c2 = _coefficients(params)
    extra = speed_bound(params, 0.0)
    return min(params.gains.k_p1 / c1, params.gains.k_p2 / c2) - extra
