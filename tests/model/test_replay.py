"""Model tier: the simulator's open-loop replay — a hand-computed first step, the output layout,
and rejected inputs."""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.geometry import quat_to_rot
from simulator.cli import main
from simulator.model import VehicleModel
from simulator.replay import OUTPUT_COLUMNS
from simulator.scenario import SCENARIO_DIR, load_scenario

CALM = str(SCENARIO_DIR / "calm.toml")
from simulator.vehicle import load_vehicle

HEADER = "t,thrust,tau_x,tau_y,tau_z\n"


def run(tmp_path, text, *extra):
    inputs = tmp_path / "in.csv"
    inputs.write_text(text)
    out = tmp_path / "out.csv"
    code = main(["replay", str(inputs), "-o", str(out), *extra])
    return code, out


def read(out):
    lines = out.read_text().splitlines()
    assert lines[0] == ",".join(OUTPUT_COLUMNS)
    return np.loadtxt(out, delimiter=",", skiprows=1, ndmin=2)


def test_first_step_from_rest_matches_a_hand_computation(tmp_path):
    # From rest in calm water, level, one 1 ms step of T = 100 N: every term of (3) but T e1
    # vanishes at t = 0, so ΔP_h = T Δt e1 + O(Δt²) and [V_h; Ω] = [[M, Dᵀ], [D, J]]⁻¹ ΔP.
    code, out = run(tmp_path, HEADER + "0,100,0,0,0\n0.001,100,0,0,0\n",
                    "--scenario", CALM, "--physics-hz", "1000")
    assert code == 0
    table = read(out)
    assert table.shape == (3, 14)
    np.testing.assert_allclose(table[:, 0], [0.0, 0.001, 0.002])
    p = load_vehicle()
    nu = np.linalg.solve(p.generalized_mass, np.array([100.0 * 0.001, 0, 0, 0, 0, 0]))
    R0 = quat_to_rot(load_scenario(CALM).q0)
    np.testing.assert_allclose(table[1, 8:11], nu[0:3], rtol=1e-4, atol=1e-9)
    np.testing.assert_allclose(table[1, 11:14], nu[3:6], rtol=1e-3, atol=1e-10)
    # position moves by ½ a Δt² along the body axis, rotated into NED
    dxi = R0 @ (0.5 * nu[0:3] * 0.001)
    np.testing.assert_allclose(table[1, 1:4] - table[0, 1:4], dxi, rtol=1e-3, atol=1e-12)
    np.testing.assert_allclose(table[0, 1:4], [-20.0, 15.0, 10.0])


def test_output_matches_the_model_and_the_actuator_limit_applies(tmp_path):
    code, out = run(tmp_path, HEADER + "0,500,0,0,0\n0.5,200,0,0,-400\n1.0,200,0,0,-160\n")
    assert code == 0
    table = read(out)
    np.testing.assert_allclose(table[:, 0], [0.0, 0.5, 1.0, 1.5])
    model = VehicleModel(load_vehicle())
    sc = load_scenario()
    x = sc.initial_state(model)
    for thrust, tau_z in ((200.0, 0.0), (200.0, -160.0), (200.0, -160.0)):
        x = model.integrate(x, thrust, [0, 0, tau_z], sc.current.velocity, 0.5, 200.0)
    obs = model.observe(x, sc.current.velocity)
    np.testing.assert_allclose(table[-1, 1:4], obs.xi, rtol=1e-9)
    np.testing.assert_allclose(table[-1, 8:11], obs.V, rtol=1e-9)


def test_until_sets_the_final_time(tmp_path):
    code, out = run(tmp_path, HEADER + "0,10,0,0,0\n", "--until", "2.5")
    assert code == 0
    np.testing.assert_allclose(read(out)[:, 0], [0.0, 2.5])


@pytest.mark.parametrize("text,needle", [
    ("t,thrust,tau_x,tau_y\n0,1,0,0\n", "in.csv:1: missing column tau_z"),
    (HEADER + "0,1,0,0,0\n0.1,abc,0,0,0\n", "in.csv:3: column thrust: not a number: 'abc'"),
    (HEADER + "0,1,0,0,0\n0.1,1,0,nan,0\n", "in.csv:3: column tau_y: must be finite"),
    (HEADER + "0,1,0,0,0\n0.2,1,0,0,0\n0.2,1,0,0,0\n", "in.csv:4: column t: time must increase strictly"),
    (HEADER + "0,1,0,0,0\n0.1,1,0,0\n", "in.csv:3: expected 5 fields"),
    (HEADER, "no data rows"),
    (HEADER + "0,1,0,0,0\n", "needs --until"),
])
def test_bad_input_is_rejected_with_line_and_column_and_no_output(tmp_path, capsys, text, needle):
    if needle == "needs --until":
        (tmp_path / "out.csv").write_text("stale output from an earlier run\n")
    code, out = run(tmp_path, text)
    assert code != 0
    err = capsys.readouterr().err
    assert needle in err, err
    if needle == "needs --until":
        assert out.read_text() == "stale output from an earlier run\n"
    else:
        assert not out.exists()
    assert not list(tmp_path.glob(".out.csv.*")), "a temporary file was left behind"
