"""Model tier: invariants of eq. (3) with the full Table I matrices (no sockets, no control code)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import brentq

from autopilot.geometry import euler_to_quat, quat_to_euler, quat_to_rot
from simulator.model import VehicleModel, _rhs, _rhs_reference
from simulator.vehicle import load_vehicle

TABLE_I = load_vehicle()


def undamped(params):
    zeros = np.zeros(3)
    return params.with_(r_G=zeros, F_b=params.m * params.g, K_dl=zeros, K_dq=zeros,
                        K_Omega_l=zeros, K_Omega_q=zeros)


def test_table_i_matrices_are_the_full_non_diagonal_ones():
    assert TABLE_I.J0[0, 2] == 2.0 and TABLE_I.M_a[1, 0] == 3.0 and TABLE_I.J_a[2, 1] == 8.0
    assert TABLE_I.beta_gb == 0.0


def test_fast_right_hand_side_matches_the_printed_vector_form():
    model = VehicleModel(TABLE_I)
    rng = np.random.default_rng(1)
    for _ in range(200):
        x = rng.normal(size=13) * 3.0
        x[3:7] /= np.linalg.norm(x[3:7])
        u = rng.normal(size=4) * 100.0
        v_f = rng.normal(size=3) * 0.3
        fast = _rhs(x, u, v_f, model._P)
        ref = _rhs_reference(x, u, v_f, model._P)
        np.testing.assert_allclose(fast, ref, rtol=1e-12, atol=1e-12)


def test_kinetic_energy_is_conserved_without_damping_inputs_or_gravity():
    model = VehicleModel(undamped(TABLE_I))
    x = model.state_from([0, 0, 0], euler_to_quat(0.3, -0.2, 1.0), [1.0, 0.3, -0.2], [0.2, -0.1, 0.15], np.zeros(3))
    e0 = model.kinetic_energy(x)
    energies = []
    for _ in range(100):
        x = model.integrate(x, 0.0, np.zeros(3), np.zeros(3), 1.0, 200.0)
        energies.append(model.kinetic_energy(x))
    drift = max(abs(e - e0) for e in energies) / e0
    assert drift < 1e-6, f"kinetic energy drifted by {drift:.2e} (relative) over 100 s; wanted < 1e-6"
    assert abs(np.linalg.norm(x[3:7]) - 1.0) < 1e-12


def attitude_hold(model, x, v_f, kp=3000.0, kd=1000.0):
    """A PD on roll, pitch, yaw and the body rates, to hold the attitude level (test only).
    Its stiffness leaves < 0.01 rad against the Munk moment of Table I's off-diagonal M_a."""
    obs = model.observe(x, v_f)
    roll, pitch, yaw = quat_to_euler(obs.q)
    return -kp * np.array([roll, pitch, yaw]) - kd * obs.Omega


@pytest.mark.parametrize("thrust", [20.0, 100.0, 200.0])
def test_steady_surge_is_the_root_of_the_axial_drag_balance(thrust):
    model = VehicleModel(TABLE_I)
    p = TABLE_I
    x = model.state_from([0, 0, 0], [1, 0, 0, 0], [0, 0, 0], [0, 0, 0], np.zeros(3))
    for _ in range(6000):   # 60 s at 100 Hz: ~10 surge time constants at the lowest thrust
        torque = attitude_hold(model, x, np.zeros(3))
        x = model.integrate(x, thrust, torque, np.zeros(3), 0.01, 200.0)
    obs = model.observe(x, np.zeros(3))
    k_dl1, k_dq1 = p.K_dl[0], p.K_dq[0]
    expected = brentq(lambda u: k_dl1 * u + k_dq1 * u * u - thrust, 0.0, 100.0)
    assert obs.V[0] == pytest.approx(expected, rel=1e-3), (
        f"surge speed {obs.V[0]:.5f} m/s with T = {thrust} N; T = k_dl1 u + k_dq1 u² gives {expected:.5f}")
    assert np.max(np.abs(obs.V[1:])) < 1e-3, f"sway/heave {obs.V[1:]} m/s; wanted a straight surge"
    assert np.max(np.abs(quat_to_euler(obs.q))) < 0.015, f"attitude {quat_to_euler(obs.q)} rad; wanted level"


@pytest.mark.parametrize("axis,angle", [(0, 0.2), (0, -0.3), (1, 0.2), (1, -0.3)])
def test_gravity_torque_restores_roll_and_pitch(axis, angle):
    model = VehicleModel(TABLE_I)
    euler = [0.0, 0.0, 0.4]
    euler[axis] = angle
    x = model.state_from([0, 0, 0], euler_to_quat(*euler), [0, 0, 0], [0, 0, 0], np.zeros(3))
    dx = model.derivative(x, 0.0, np.zeros(3), np.zeros(3))
    gamma_g_body = dx[10:13]          # at rest every other term of (3) vanishes
    assert gamma_g_body[axis] * angle < 0, f"Γ_g = {gamma_g_body} does not oppose angle {angle} on axis {axis}"
    for _ in range(120):
        x = model.integrate(x, 0.0, np.zeros(3), np.zeros(3), 1.0, 100.0)
    tilt = abs(quat_to_euler(x[3:7])[axis])
    assert tilt < 0.5 * abs(angle), f"after 120 s the tilt is {tilt:.3f} rad from {abs(angle)} rad; wanted it damped back"


def test_vehicle_drifts_with_the_current_when_unforced():
    model = VehicleModel(TABLE_I)
    v_f = np.array([-0.1, 0.2, 0.05])
    x = model.state_from([-20, 15, 10], euler_to_quat(0, 0, math.radians(75)), [0, 0, 0], [0, 0, 0], v_f)
    for _ in range(300):
        x = model.integrate(x, 0.0, np.zeros(3), v_f, 1.0, 100.0)
    obs = model.observe(x, v_f)
    V_h = obs.V - quat_to_rot(obs.q).T @ v_f
    assert np.linalg.norm(V_h) < 2e-3, f"|V_h| = {np.linalg.norm(V_h):.2e} m/s after 300 s; the vehicle should move with the water"
    np.testing.assert_allclose(obs.v, v_f, atol=2e-3)


def test_actuator_limit_is_physical():
    model = VehicleModel(TABLE_I)
    np.testing.assert_array_equal(model.limit(500.0, [-300.0, 10.0, 161.0]), [200.0, -160.0, 10.0, 160.0])
    np.testing.assert_array_equal(model.limit(float("nan"), [1.0, 2.0, 3.0]), [0.0, 0.0, 0.0, 0.0])
