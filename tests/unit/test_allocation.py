"""Unit tier: control allocation for a finned vehicle (autopilot/control/allocation.py) and the
saturation stage and output channels around it — exact when unsaturated, bounded and optimal
when saturated, continuous, nothing below the minimum speed, the propeller map's inverse."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy.optimize import lsq_linear

from autopilot.config import load_autopilot_config
from autopilot.config_io import ConfigError
from autopilot.control.allocation import (FinActuators, allocate, allocate_fins, deflection_limit, effectiveness,
                                          propeller_rpm, propeller_thrust, torque_bound)
from autopilot.control.controller import Measurement, OuterOutput, TrackingController
from autopilot.control.outputs import DEFAULT_MAP, Actuators, ChannelMap, Servo
from autopilot.control.params import Limits
from autopilot.control.saturation import saturate, saturation_stage
from autopilot.vehicle_file import read_vehicle_file

REMUS = read_vehicle_file("remus100")
CONFIG = load_autopilot_config(REMUS.autopilot)
ACT = CONFIG.actuators
A = ACT.packed
FINS = ACT.fins
CRUISE = np.array([1.5, 0.0, 0.0])
RNG = np.random.default_rng(12)


def test_the_effectiveness_has_the_published_signs_and_grows_with_speed_squared():
    B = effectiveness(A, CRUISE)
    # rudders (0, 1) give yaw, stern planes (2, 3) pitch; roll from the differential of each pair
    assert B[2, 0] > 0 and B[2, 1] > 0 and B[2, 2] == 0 and B[2, 3] == 0      # δ_r > 0: N > 0
    assert B[1, 2] < 0 and B[1, 3] < 0 and B[1, 0] == 0 and B[1, 1] == 0      # δ_s > 0: M < 0
    assert B[0, 0] < 0 < B[0, 1] and B[0, 3] < 0 < B[0, 2]
    np.testing.assert_allclose(effectiveness(A, 2 * CRUISE), 4 * B)
    k = 0.5 * 1026 * 1.5 ** 2 * 0.00665 * 0.5
    assert B[2, 0] == pytest.approx(0.8 * k)                                   # N = x Y, Y = −k δ


def test_exact_when_unsaturated():
    for _ in range(500):
        V = np.array([RNG.uniform(0.7, 2.5), RNG.normal() * 0.1, RNG.normal() * 0.1])
        bound = torque_bound(A, V)
        Gamma = RNG.uniform(-0.3, 0.3, 3) * bound      # well inside what the fins can do together
        delta, got, B = allocate_fins(A, Gamma, V)
        np.testing.assert_allclose(B @ delta, Gamma, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(got, Gamma, rtol=1e-9, atol=1e-12)
        assert np.all(np.abs(delta) <= FINS.delta_max + 1e-15)
        # and the minimum-norm solution: nothing in B's null space (no fin fights another)
        np.testing.assert_allclose(delta, np.linalg.pinv(B) @ Gamma, atol=1e-9 * np.abs(delta).max())
        T, G, flags, act = allocate(A, 10.0, Gamma, V)
        assert not flags[1:].any(), flags


def test_saturated_respects_the_limits_and_is_the_weighted_least_squares_optimum():
    W = np.diag(FINS.weights)
    for _ in range(200):
        V = np.array([RNG.uniform(0.7, 2.5), 0.0, 0.0])
        Gamma = RNG.uniform(-2.5, 2.5, 3) * torque_bound(A, V)
        delta, got, B = allocate_fins(A, Gamma, V)
        lim = deflection_limit(A, V[0])
        assert np.all(np.abs(delta) <= lim * (1 + 1e-12))
        ref = lsq_linear(W @ B, W @ Gamma, bounds=(-lim, lim), method="bvls", tol=1e-14)
        ours = np.linalg.norm(W @ (B @ delta - Gamma))
        best = np.linalg.norm(W @ (B @ ref.x - Gamma))
        assert ours <= best * (1 + 1e-6) + 1e-9 * np.linalg.norm(W @ Gamma), (ours, best)


def test_when_saturated_the_heavier_weighted_torques_are_kept():
    # ask for more roll and yaw than the rudders can give together: yaw (weight 1) is kept
    # closer than roll (weight 0.3)
    bound = torque_bound(A, CRUISE)
    Gamma = np.array([bound[0], 0.0, bound[2]])
    _, got, _ = allocate_fins(A, Gamma, CRUISE)
    assert abs(got[2] - Gamma[2]) / bound[2] < abs(got[0] - Gamma[0]) / bound[0]
    T, G, flags, _ = allocate(A, 10.0, Gamma, CRUISE)
    assert flags[1] == 1 and flags[3] == 1, flags      # both fall short, and say so


def test_continuous_in_the_torque_and_the_speed():
    V = CRUISE
    bound = torque_bound(A, V)
    a, b = np.array([-1.5, 0.7, -2.0]) * bound, np.array([1.8, -1.2, 1.6]) * bound
    s = np.linspace(0.0, 1.0, 4001)
    path = np.array([allocate_fins(A, a + si * (b - a), V)[0] for si in s])
    jumps = np.abs(np.diff(path, axis=0)).max()
    assert jumps < 50 * np.abs(path[-1] - path[0]).max() / len(s), jumps
    speeds = np.linspace(0.0, 1.2, 2401)
    Gamma = np.array([0.05, 0.4, 0.3])
    path = np.array([allocate_fins(A, Gamma, np.array([u, 0.0, 0.0]))[0] for u in speeds])
    assert np.abs(np.diff(path, axis=0)).max() < 0.01, "fin angles must not jump with the speed"


@pytest.mark.parametrize("u", [0.0, 0.1, FINS.speed_min, -0.5, -1.5])
def test_no_allocation_below_the_minimum_speed_nor_astern(u):
    V = np.array([u, 0.0, 0.0])
    T, Gamma, flags, act = allocate(A, 10.0, np.array([0.1, -0.2, 0.3]), V)
    assert not act[1:].any() and not Gamma.any()
    assert list(flags[1:]) == [1, -1, 1], "every torque is reported unachieved, with its sign"


def test_the_deflection_limit_ramps_from_the_minimum_speed():
    assert deflection_limit(A, FINS.speed_min) == 0.0
    assert deflection_limit(A, 0.5 * (FINS.speed_min + FINS.speed_full)) == pytest.approx(FINS.delta_max / 2)
    assert deflection_limit(A, FINS.speed_full) == deflection_limit(A, 2.0) == FINS.delta_max


def test_the_propeller_map_is_inverted():
    for U in (0.0, 0.5, 1.5, 2.5):
        V = np.array([U, 0.0, 0.0])
        for n in np.linspace(0.0, FINS.rpm_max, 61):
            T = propeller_thrust(A, n, V)
            if n >= propeller_rpm(A, -1e9, V):              # the rising branch
                assert propeller_rpm(A, T, V) == pytest.approx(n, abs=1e-6)
        assert propeller_rpm(A, 1e6, V) == FINS.rpm_max            # clipped at full rpm
        top = propeller_thrust(A, FINS.rpm_max, V)
        T, _, flags, act = allocate(A, top + 5.0, np.zeros(3), V)
        assert T == pytest.approx(top) and flags[0] == 1 and act[0] == FINS.rpm_max
    # bollard: n = 60 sqrt(T / ((1 − t) ρ D⁴ K_T0))
    k = 0.9 * 1026 * 0.14 ** 4 * 0.4566
    assert propeller_rpm(A, 50.0, np.zeros(3)) == pytest.approx(60 * math.sqrt(50.0 / k))
    # continuous in the thrust: n(T) = (−b + √(b² + 4 a T)) / 2a, steepest (a square root) where
    # the thrust is least, so a step ΔT moves n by at most √(ΔT / a)
    Ts = np.linspace(-5.0, 60.0, 3001)
    ns = np.array([propeller_rpm(A, T, CRUISE) for T in Ts])
    a = k / 3600.0
    assert np.abs(np.diff(ns)).max() <= 1.01 * math.sqrt((Ts[1] - Ts[0]) / a)
    fine = np.array([propeller_rpm(A, T, CRUISE) for T in np.linspace(-5.0, 60.0, 48001)])
    assert np.abs(np.diff(fine)).max() < 0.3 * np.abs(np.diff(ns)).max(), "finer steps, smaller jumps"


def test_the_torque_vehicles_saturation_stage_is_the_box_limits():
    limits = Limits(200.0, np.full(3, 160.0))
    for _ in range(50):
        T, G = RNG.uniform(-400, 400), RNG.uniform(-300, 300, 3)
        a, b = saturate(T, G, limits), saturation_stage(T, G, limits, np.zeros(0), CRUISE)
        assert a[0] == b[0] and np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])
        assert not b[3].any()


def test_the_inner_loops_anti_windup_sees_fin_saturation():
    controller = TrackingController(CONFIG.controller, ACT)
    state = controller.initial_state()
    R = np.eye(3)
    # below the minimum speed nothing is allocated: a rate error the fins cannot correct must not
    # wind the integral up; at cruise with a small error it integrates
    for u, grows in ((0.1, False), (1.5, True)):
        meas = Measurement(np.zeros(3), R, np.array([u, 0.0, 0.0]), np.zeros(3))
        setpoint = OuterOutput(10.0, np.array([0.0, 0.0, 0.02]), np.zeros(3))
        s = state
        for _ in range(10):
            command, s = controller.inner(s, meas, setpoint, 0.01)
        moved = np.abs(s.I_Omega).max() > 0
        assert moved == grows, (u, s.I_Omega, command.flags)
        assert command.actuators is not None and command.actuators.shape == (5,)


def test_the_channel_map_and_its_rules():
    m = DEFAULT_MAP
    c = np.array([0.5, 0.2, -0.4, 1.0, -1.0])
    np.testing.assert_allclose(m.outputs(c)[:5], c)
    rev = Servo("fin_port", reversed=True, trim=0.1, min=-0.8, max=0.9)
    assert rev.output(0.0) == pytest.approx(0.1) and rev.output(1.0) == pytest.approx(-0.8)
    assert rev.output(-1.0) == pytest.approx(0.9) and rev.output(0.5) == pytest.approx(0.1 - 0.5 * 0.9)
    twice = ChannelMap(m.servos[:5] + (Servo("fin_top"),) + m.servos[6:])
    assert any("second time" in p for _, p in twice.problems())
    missing = ChannelMap((Servo(),) + m.servos[1:])
    assert any("propeller without an output channel" in p for _, p in missing.problems())
    act = Actuators(FINS)
    out = act.outputs(np.array([762.5, FINS.delta_max, 0, 0, -FINS.delta_max / 2]))
    np.testing.assert_allclose(out[:5], [0.5, 1.0, 0, 0, -0.5])


def _remus_config(tmp_path, old, new):
    text = REMUS.autopilot.read_text()
    assert old in text, old
    f = tmp_path / "autopilot.toml"
    f.write_text(text.replace(old, new))
    return f


def line_of(f, start):
    return next(n for n, line in enumerate(f.read_text().splitlines(), 1) if line.startswith(start))


def test_a_fin_assigned_twice_or_left_out_is_refused_at_start_naming_the_key(tmp_path):
    f = _remus_config(tmp_path, '[servo.5]\nfunction = "fin_starboard"', '[servo.5]\nfunction = "fin_port"')
    with pytest.raises(ConfigError) as info:
        load_autopilot_config(f)
    text = str(info.value)
    assert "servo.5.function" in text and "fin_port a second time" in text, text
    assert text.startswith(f"{f}:{line_of(f, '[servo.5]') + 1}:"), text
    g = _remus_config(tmp_path, '[servo.5]\nfunction = "fin_starboard"', '[servo.5]\nfunction = "none"')
    with pytest.raises(ConfigError, match="leaves fin_starboard without an output channel"):
        load_autopilot_config(g)


def test_missions_are_no_slower_than_the_fins_steer(tmp_path):
    f = _remus_config(tmp_path, "min_speed = 1.0 ", "min_speed = 0.4 ")
    with pytest.raises(ConfigError, match=r"mission.min_speed must be at least the speed at which the fins steer"):
        load_autopilot_config(f)
    assert load_autopilot_config().actuators is None, "the paper's vehicle has torque actuators"
