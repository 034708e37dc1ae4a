"""Model tier: the REMUS 100 plug-in against the published equations, its four-fin mixer, its
actuators and `auv-sim replay --vehicle remus100`.

The reference is tests/model/fossen_remus100.py, a plain transcription of Fossen's
PythonVehicleSimulator `remus100.dynamics` (newest version) and lib/gnc.py: Euler angles,
lumped rudder and stern plane, forward Euler. Compared here: (1) ν̇ at random states, to
rounding; (2) remus100.py's own step input (δ_r = 5°, δ_s = −5°, n = 1525 rpm, the stern
plane back to 0 after 10 s) through the replay, to the integration error of Euler at 5 ms
against RK4 at 200 Hz.
"""

from __future__ import annotations

import math

import fossen_remus100 as fossen
import numpy as np
import pytest

from autopilot.frames import ActuatorFrame
from autopilot.geometry import euler_to_quat, quat_to_euler
from simulator.cli import main
from simulator.remus100 import Remus100Model, mix
from simulator.replay import replay
from simulator.scenario import Current, load_scenario
from simulator.vehicle import load_vehicle

REMUS = load_vehicle("remus100")
MODEL = Remus100Model(REMUS)


def state(eta, nu, fins=(0, 0, 0, 0), n=0.0, v_f=np.zeros(3)):
    x = MODEL.state_from(eta[0:3], euler_to_quat(*eta[3:6]), nu[0:3], nu[3:6], v_f)
    x[13:17] = fins
    x[17] = n
    return x


def test_the_derived_figures_are_the_published_ones():
    p = REMUS
    assert p.m == pytest.approx(fossen.m) and p.m == pytest.approx(31.03, abs=0.01)   # 4/3 π ρ a b²
    np.testing.assert_allclose(p.M, fossen.M, rtol=1e-12)
    assert math.degrees(p.fin_max) == pytest.approx(15.0) and p.fin_time_constant == 0.1 and p.rpm_max == 1525.0


def test_the_acceleration_is_the_published_models_at_random_states():
    # symmetric fins (top = bottom = δ_r, port = starboard = δ_s) are the lumped rudder and
    # stern plane of remus100.py; the current enters as ν_r = ν − ν_c in both (level attitude:
    # remus100.py rotates the current by the yaw angle only)
    rng = np.random.default_rng(7)
    for k in range(300):
        level = k % 2 == 0
        eta = np.r_[rng.normal(size=3), 0.0 if level else rng.uniform(-0.6, 0.6),
                    0.0 if level else rng.uniform(-0.6, 0.6), rng.uniform(-3, 3)]
        nu = np.r_[rng.uniform(-0.5, 2.6), rng.normal(size=2) * 0.3, rng.normal(size=3) * 0.3]
        d_r, d_s, n = rng.uniform(-0.26, 0.26), rng.uniform(-0.26, 0.26), rng.uniform(-300, 1525)
        V_c, beta_c = (rng.uniform(0, 0.3), rng.uniform(-math.pi, math.pi)) if level else (0.0, 0.0)
        v_f = np.array([V_c * math.cos(beta_c), V_c * math.sin(beta_c), 0.0])
        want, _ = fossen.nu_r_dot(eta, nu, [d_r, d_s, n], V_c, beta_c)
        x = state(eta, nu, (d_r, d_r, d_s, d_s), n, v_f)
        got = MODEL.derivative(x, [n, d_r, d_r, d_s, d_s], v_f)[7:13]
        np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12, err_msg=f"state {k}")


def test_the_published_step_input_gives_the_published_response(tmp_path):
    # remus100.stepInput, shortened: δ_r = 5°, δ_s = −5°, n = 1525 rpm from rest; δ_s back to 0 at 10 s
    def command(t):
        return [math.radians(5), -math.radians(5) if t < 10.0 else 0.0, 1525.0]
    T, E, V = fossen.step_response(command, 30.0, 0.005)
    t = np.arange(0.0, 30.0, 0.01)
    rows = [mix(c[2], c[0], c[1], 0.0)[0] for c in map(command, t)]
    calm = load_scenario("config/scenarios/calm.toml")
    at_rest = calm.__class__(**{**calm.__dict__, "xi0": np.zeros(3), "q0": np.array([1.0, 0, 0, 0]),
                                "current": Current(np.zeros(3))})
    table = replay(MODEL, at_rest, t, np.array(rows), physics_hz=200.0)
    for when in (5.0, 10.0, 20.0, 30.0):
        i, j = int(round(when / 0.005)), int(round(when / 0.01))
        yaw = quat_to_euler(table[j, 4:8])[2]
        ours = np.r_[table[j, 8:11], table[j, 13], table[j, 3], math.remainder(yaw - E[i, 5], 2 * math.pi)]
        theirs = np.r_[V[i, 0:3], V[i, 5], E[i, 2], 0.0]
        # u, v, w, r to 0.1 % (2e-4 m/s, rad/s near zero); depth and yaw drift with Euler's O(dt) error
        np.testing.assert_allclose(ours[:4], theirs[:4], rtol=1e-3, atol=2e-4, err_msg=f"ν at {when} s")
        assert abs(ours[4] - theirs[4]) < 5e-3 + 2e-4 * when, f"depth at {when} s: {ours[4]} vs {theirs[4]}"
        assert abs(ours[5]) < 2e-3, f"yaw at {when} s differs by {ours[5]} rad"


def test_the_full_rpm_straight_run_is_the_published_top_speed():
    x = state(np.zeros(6), np.zeros(6))
    x = MODEL.integrate(x, [1525.0, 0, 0, 0, 0], np.zeros(3), 120.0, 200.0)
    assert x[7] == pytest.approx(2.55, abs=0.01)     # the model's; REMUS 100: 2.5 m/s at 1525 rpm
    assert x[17] == pytest.approx(1525.0)


@pytest.mark.parametrize("surface,axis,sign", [("rudder", 5, +1), ("elevator", 4, -1), ("aileron", 3, +1)])
def test_the_mixer_signs(surface, axis, sign):
    # at 1.5 m/s straight and level, a 5° virtual surface gives its moment with the published
    # sign and none on the other two axes
    d = {"rudder": 0.0, "elevator": 0.0, "aileron": 0.0, surface: math.radians(5)}
    fins = mix(0.0, d["rudder"], d["elevator"], d["aileron"])[0, 1:]
    x = state(np.zeros(6), np.array([1.5, 0, 0, 0, 0, 0]), fins)
    tau0 = MODEL.forces(state(np.zeros(6), np.array([1.5, 0, 0, 0, 0, 0])), np.zeros(3))
    dtau = MODEL.forces(x, np.zeros(3)) - tau0
    assert sign * dtau[axis] > 0.01, dtau
    for other in {3, 4, 5} - {axis}:
        assert abs(dtau[other]) < 1e-12, (other, dtau)


def test_fins_lag_and_stop_at_their_limit_and_the_bus_reads_the_wiring():
    frame = ActuatorFrame(0, 0.0, np.zeros(3), outputs=np.array([0.5, 2.0, -0.2, 0.0, 0.1]))
    u = MODEL.command(frame)
    np.testing.assert_allclose(u, [762.5, math.radians(15), -0.2 * math.radians(15), 0, 0.1 * math.radians(15)])
    assert not MODEL.command(ActuatorFrame(0, 0.0, np.zeros(3), armed=False, outputs=np.ones(5))).any()
    assert not MODEL.command(ActuatorFrame(0, 0.0, np.zeros(3), outputs=np.array([np.nan, 1, 1, 1, 1]))).any()
    x = state(np.zeros(6), np.array([1.5, 0, 0, 0, 0, 0]))
    x = MODEL.advance(x, u, np.zeros(3), 0.1, 20)            # one time constant
    assert x[13] == pytest.approx(math.radians(15) * (1 - math.exp(-1)), rel=1e-4)
    assert x[17] == pytest.approx(762.5 * (1 - math.exp(-0.1)), rel=1e-4)


def test_a_reversed_servo_and_other_channels_follow_the_wiring(tmp_path):
    text = open(REMUS.source).read().replace('\nreversed = []', '\nreversed = ["fin_port"]')
    text = text.replace("propeller = 1\nfin_top = 2", "propeller = 2\nfin_top = 1")
    f = tmp_path / "remus.toml"
    f.write_text(text)
    model = Remus100Model(load_vehicle(f))
    u = model.command(ActuatorFrame(0, 0.0, np.zeros(3), outputs=np.array([0.1, 0.5, 0, 0.2, 0])))
    np.testing.assert_allclose(u, [762.5, 0.1 * math.radians(15), 0, -0.2 * math.radians(15), 0])


def _replay(tmp_path, text, *extra):
    inputs = tmp_path / "in.csv"
    inputs.write_text(text)
    out = tmp_path / "out.csv"
    return main(["replay", str(inputs), "-o", str(out), "--vehicle", "remus100", *extra]), out


def test_replay_takes_the_mixer_or_per_fin_columns_alike(tmp_path):
    rows = [(0.0, 1200.0, 0.05, -0.03, 0.02), (2.0, 1300.0, -0.08, 0.04, -0.01), (4.0, 1300.0, 0.0, 0.0, 0.0)]
    mixer = "t,n_rpm,rudder,elevator,aileron\n" + "".join(",".join(map(str, r)) + "\n" for r in rows)
    fins = mix(*np.array(rows)[:, 1:].T)
    per_fin = "t,n_rpm,delta_top,delta_bottom,delta_port,delta_starboard\n" + "".join(
        f"{r[0]},{','.join(map(str, f))}\n" for r, f in zip(rows, fins))
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    (a, out_a), (b, out_b) = _replay(tmp_path / "a", mixer), _replay(tmp_path / "b", per_fin)
    assert a == b == 0
    ta, tb = np.loadtxt(out_a, delimiter=",", skiprows=1), np.loadtxt(out_b, delimiter=",", skiprows=1)
    assert ta.shape == (4, 14)
    np.testing.assert_array_equal(ta, tb)
    assert out_a.read_text().splitlines()[0] == "t,x,y,z,qw,qx,qy,qz,u,v,w,p,q,r"


@pytest.mark.parametrize("text,needle", [
    ("t,thrust,tau_x,tau_y,tau_z\n0,1,0,0,0\n1,1,0,0,0\n", "missing column"),
    ("t,n_rpm,rudder,elevator\n0,1,0,0\n", "in.csv:1: missing column aileron (the header must name "
                                           "t,n_rpm,delta_top,delta_bottom,delta_port,delta_starboard or "
                                           "t,n_rpm,rudder,elevator,aileron)"),
    ("t,n_rpm,rudder,elevator,aileron\n0,1,0,0,0\n0.1,1,x,0,0\n", "in.csv:3: column rudder: not a number"),
])
def test_bad_remus_input_is_refused_with_line_and_column(tmp_path, capsys, text, needle):
    code, out = _replay(tmp_path, text)
    assert code == 1
    assert needle in capsys.readouterr().err
    assert not out.exists()
