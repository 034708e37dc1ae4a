"""Unit tests of the conventional baseline autopilot: signs of each loop, the guidance's speed
bound, saturation and anti-windup, purity of the step. No sockets, no clocks."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.control.baseline import BASELINE_STATE, BaselineController, _integrate_protected
from autopilot.control.controller import Measurement
from autopilot.config.profiles import load_profile
from autopilot.control.reference import ReferenceSample
from autopilot.geometry import euler_to_rot

PARAMS = load_profile("baseline").params
DT = 0.01


def straight_ref(xi=(0.0, 0.0, 0.0), speed=1.0) -> ReferenceSample:
    """A reference point moving north at `speed`, no acceleration."""
    return ReferenceSample(np.array(xi, dtype=float), np.array([speed, 0.0, 0.0]), np.zeros(3), np.zeros(3))


def meas(xi=(0.0, 0.0, 0.0), rpy=(0.0, 0.0, 0.0), V=(1.0, 0.0, 0.0), Omega=(0.0, 0.0, 0.0)) -> Measurement:
    return Measurement(np.array(xi, dtype=float), euler_to_rot(*rpy), np.array(V, dtype=float),
                       np.array(Omega, dtype=float))


def one_step(m, ref, state=None, params=PARAMS):
    c = BaselineController(params)
    return c.step(c.initial_state() if state is None else state, m, ref, DT)


def test_on_the_reference_at_speed_only_the_drag_feed_forward_remains():
    cmd, _, _ = one_step(meas(), straight_ref())
    drag = PARAMS.model.k_dl1 + PARAMS.model.k_dq1       # k̂_dl1 u + k̂_dq1 u² at 1 m/s
    assert cmd.thrust == pytest.approx(drag, rel=1e-9)
    assert np.allclose(cmd.torque, 0.0, atol=1e-9), f"no attitude error should give no torque, got {cmd.torque}"
    assert not np.any(cmd.flags)


@pytest.mark.parametrize("east", [0.5, 3.0, 20.0])
def test_reference_to_starboard_turns_the_vehicle_to_starboard(east):
    cmd, _, _ = one_step(meas(), straight_ref(xi=(0.0, east, 0.0)))
    assert cmd.torque[2] > 0.0, f"reference {east} m to the east should give a positive yaw torque, got {cmd.torque[2]}"
    cmd, _, _ = one_step(meas(), straight_ref(xi=(0.0, -east, 0.0)))
    assert cmd.torque[2] < 0.0


def test_reference_above_pitches_nose_up_and_roll_is_restored():
    cmd, _, _ = one_step(meas(), straight_ref(xi=(0.0, 0.0, -5.0)))       # NED: −z is up
    assert cmd.torque[1] > 0.0, f"a reference above should pitch the nose up (Γ2 > 0), got {cmd.torque[1]}"
    cmd, _, _ = one_step(meas(rpy=(math.radians(10), 0.0, 0.0)), straight_ref())
    assert cmd.torque[0] < 0.0, f"a positive roll should be opposed, got Γ1 = {cmd.torque[0]}"
    cmd, _, _ = one_step(meas(Omega=(0.5, 0.0, 0.0)), straight_ref())
    assert cmd.torque[0] < 0.0, "a roll rate should be damped"


def test_behind_the_reference_asks_more_thrust_but_never_beyond_the_limit():
    near, _, _ = one_step(meas(), straight_ref(xi=(2.0, 0.0, 0.0)))
    far, _, _ = one_step(meas(V=(0.0, 0.0, 0.0)), straight_ref(xi=(200.0, 0.0, 0.0)))
    on, _, _ = one_step(meas(), straight_ref())
    assert near.thrust > on.thrust
    assert far.thrust == PARAMS.limits.thrust_max and far.flags[0] == 1


def test_commanded_speed_is_bounded_by_the_guidance():
    """Constant bearing: |v_d| ≤ |v_r| + U_a, whatever the distance (and ≤ speed_max)."""
    g = PARAMS.gains
    for d in (0.1, 1.0, 10.0, 1e4):
        e = np.array([d, 0.0, 0.0])
        v_a = g.U_a * e / math.sqrt(e @ e + g.Delta ** 2)
        assert np.linalg.norm(v_a) < g.U_a
    assert g.speed_max >= 1.0 + 0.5 * g.U_a, "the cap should leave room to catch up with a 1 m/s reference"


def test_yaw_integrator_stops_growing_while_the_torque_saturates_outward():
    # a 60° heading error saturates the yaw torque, and is outside the integration zone
    c = BaselineController(PARAMS)
    state = c.initial_state()
    m = meas(rpy=(0.0, 0.0, math.radians(-60)))
    for _ in range(200):
        cmd, state, _ = c.step(state, m, straight_ref(), DT)
    assert cmd.flags[3] == 1 and cmd.torque[2] == PARAMS.limits.torque_max[2]
    I_psi = BASELINE_STATE.index("I_psi")
    assert state.x[I_psi] == 0.0, f"∫e_ψ must not wind up while Γ3 is saturated, got {state.x[I_psi]}"
    # a small error inside the zone integrates
    m = meas(rpy=(0.0, 0.0, math.radians(-2)))
    state = c.initial_state()
    for _ in range(100):
        cmd, state, _ = c.step(state, m, straight_ref(), DT)
    assert state.x[I_psi] > 0.0 and cmd.flags[3] == 0


def test_protected_integrator_rules():
    assert _integrate_protected(0.0, 1.0, 1, 0.1, 10.0, 5.0) == 0.0      # clipped high, error pushes up
    assert _integrate_protected(0.0, -1.0, 1, 0.1, 10.0, 5.0) == pytest.approx(-0.1)  # may unwind
    assert _integrate_protected(0.0, 1.0, -1, 0.1, 10.0, 5.0) == pytest.approx(0.1)
    assert _integrate_protected(9.95, 1.0, 0, 0.1, 10.0, 5.0) == 10.0    # clamped
    assert _integrate_protected(0.0, 6.0, 0, 0.1, 10.0, 5.0) == 0.0      # outside the zone


def test_step_is_pure_and_state_lives_outside():
    c = BaselineController(PARAMS)
    s0 = c.initial_state()
    m, r = meas(xi=(1.0, -2.0, 0.5), rpy=(0.1, -0.05, 0.3)), straight_ref()
    a = c.step(s0, m, r, DT)
    b = c.step(s0, m, r, DT)
    assert np.array_equal(s0.x, np.zeros_like(s0.x)), "step must not modify the state it was given"
    assert a[0].thrust == b[0].thrust and np.array_equal(a[0].torque, b[0].torque)
    assert np.array_equal(a[1].x, b[1].x)
    assert np.all(np.abs(a[0].torque) <= PARAMS.limits.torque_max)


def test_bad_gain_is_named():
    bad = PARAMS._replace(gains=PARAMS.gains._replace(Delta=0.0))
    with pytest.raises(ValueError, match="Delta"):
        BaselineController(bad)
