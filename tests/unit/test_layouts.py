"""Unit tests of the packed layouts: each packed array (parameters, controller and baseline
state, diagnostics, tick-log row) round-trips through the compiled readers and writers the
control ticks use, so an off-by-one, an overlap or a field left out fails here. No sockets."""

from __future__ import annotations

import itertools
import re
from pathlib import Path

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import load_profile
from autopilot.control import baseline, controller
from autopilot.control.baseline import BASELINE_PARAMS, BASELINE_STATE, BaselineController, BaselineParams
from autopilot.control.controller import (DIAG, DIAG_FIELDS, JOIN_STATE, STATE, ControllerState,
                                          Diagnostics, Measurement, TrackingController, pack_params)
from autopilot.control.layout import Field, Layout
from autopilot.control.params import (BASE_MODEL_FIELDS, LAWS, PARAMS, ControllerParams, check_model,
                                      control_model)
from autopilot.control.reference import CircleReference, ReferenceSample
from autopilot.geometry import euler_to_rot
from autopilot.runtime.tick_log import COLUMNS, ROW, TickLogWriter, read_tick_log

CONFIG = load_autopilot_config().controller
DOCS = Path(__file__).resolve().parents[2] / "docs"


# -- the Layout type -----------------------------------------------------------------------
def test_offsets_follow_the_field_list():
    lay = Layout([("a", 1, "s"), ("v", 3, "m"), ("sub", Layout([("p", 1), ("w", 2)])), ("b", 1)])
    assert lay.size == 1 + 3 + 3 + 1
    assert lay.slice("v") == slice(1, 4) and lay.index("v") == slice(1, 4)
    assert lay.index("a") == 0 and lay.index("b") == 7
    assert lay.slice("sub") == slice(4, 7) and lay.offset("sub.w") == 5 and lay.index("sub.p") == 4
    ix = lay.indices()
    assert (ix.a, ix.v, ix.sub, ix.b) == (0, slice(1, 4), slice(4, 7), 7)
    assert lay.indices("sub") == (4, slice(5, 7))           # offsets into the whole array
    assert lay.columns == ("a", "v_x", "v_y", "v_z", "sub.p", "sub.w_0", "sub.w_1", "b")
    assert lay.units[:4] == ("s", "m", "m", "m") and lay.column("sub.w_1") == 6


def test_layout_errors_name_the_field():
    with pytest.raises(ValueError, match="'a' is declared twice"):
        Layout([("a", 1), ("a", 3)])
    lay = Layout([("a", 1), ("v", 3)])
    with pytest.raises(ValueError, match="'v' holds 3 values"):
        lay.pack({"a": 1.0, "v": [1.0, 2.0]})
    with pytest.raises(KeyError, match="'w'"):
        lay.slice("w")
    with pytest.raises(ValueError, match="packs 4 values"):
        lay.unpack(np.zeros(5))
    with pytest.raises(ValueError, match="2 column names for 3 values"):
        Field("v", 3, columns=("x", "y"))


# -- parameters ----------------------------------------------------------------------------
def _distinct(layout: Layout, values, flag: bool, law: str):
    """An instance of layout.cls whose every float is distinct (and none is 0, 1 or 2, the
    values a bool, an int or a choice can take)."""
    out = {}
    for f in layout.fields:
        if f.layout is not None:
            out[f.name] = _distinct(f.layout, values, flag, law)
        elif isinstance(f.kind, tuple):
            out[f.name] = law
        elif f.kind is bool:
            out[f.name] = flag
        elif f.kind is int:
            out[f.name] = 2
        elif f.size == 1:
            out[f.name] = next(values)
        else:
            out[f.name] = np.array([next(values) for _ in range(f.size)])
    return layout.cls(**out)


def _floats():
    return (10.25 + 1.5 * k for k in itertools.count())


def _compiled_params(P: np.ndarray) -> ControllerParams:
    """ControllerParams rebuilt from what the compiled _unpack reads out of P."""
    model, gains, integ, inner, limits, deriv, join, guard, simple, use_integral = controller._unpack(P)
    return ControllerParams(model=model, gains=gains, integrator=integ, inner=inner, limits=limits,
                            derivatives=deriv, law="simple" if simple else "proposed",
                            use_integral=use_integral, join=join, attitude=guard)


def _flips(P: np.ndarray):
    """P with one element changed, for each element (0 ↔ non-zero flips bools and choices too)."""
    for i in range(len(P)):
        Q = P.copy()
        Q[i] = 0.0 if P[i] != 0.0 else 1.0
        yield i, Q


def test_controller_params_layout_is_the_namedtuples_fields():
    assert [f.name for f in PARAMS.fields] == list(ControllerParams._fields)
    for f in PARAMS.fields:
        if f.layout is not None:
            assert [g.name for g in f.layout.fields] == list(f.layout.cls._fields), f.name
    assert PARAMS.field("law").kind == LAWS


@pytest.mark.parametrize("flag,law", [(True, "simple"), (False, "proposed")])
def test_params_round_trip_through_the_compiled_unpack(flag, law):
    p = _distinct(PARAMS, _floats(), flag, law)
    P = PARAMS.pack(p)
    assert len(set(P[P > 2.0])) == int(np.sum(P > 2.0)), "the floats of the test are not distinct"
    back = _compiled_params(P)
    for section in ControllerParams._fields:
        want, got = getattr(p, section), getattr(back, section)
        if isinstance(want, tuple):
            for name in want._fields:
                np.testing.assert_array_equal(getattr(got, name), getattr(want, name), err_msg=f"{section}.{name}")
        else:
            assert got == want, section
    np.testing.assert_array_equal(PARAMS.pack(back), P)
    # every single element reaches the field the layout says, and only that one
    for i, Q in _flips(P):
        np.testing.assert_array_equal(PARAMS.pack(_compiled_params(Q)), Q, err_msg=f"element {i}: {PARAMS.columns[i]}")


def test_params_round_trip_in_python():
    for p in (CONFIG, load_profile("tuned").params):
        back = PARAMS.unpack(pack_params(p))
        assert type(back) is ControllerParams and back.law == p.law and back.join == p.join
        np.testing.assert_array_equal(PARAMS.pack(back), pack_params(p))


def test_baseline_params_round_trip_through_the_compiled_unpack():
    p = _distinct(BASELINE_PARAMS, _floats(), False, "")
    P = BASELINE_PARAMS.pack(p)
    for i, Q in itertools.chain([(-1, P)], _flips(P)):
        np.testing.assert_array_equal(BASELINE_PARAMS.pack(BaselineParams(*baseline._unpack_baseline(Q))), Q,
                                      err_msg=f"element {i}")


# -- the control model's derived quantities ------------------------------------------------
def test_control_model_computes_the_derived_quantities_once():
    m = CONFIG.model
    assert m.m12 == m.m1 - m.m2 < 0.0
    assert m.beta_dl == m.k_dl2 / m.m2 and m.beta_dq == m.k_dq2 / m.m2
    np.testing.assert_array_equal(m.M_diag, [m.m1, m.m2, m.m2])
    np.testing.assert_array_equal(m.K_dl, [m.k_dl1, m.k_dl2, m.k_dl2])
    np.testing.assert_array_equal(m.K_dq, [m.k_dq1, m.k_dq2, m.k_dq2])
    check_model(m)


def test_a_replaced_estimate_with_stale_derived_fields_is_refused():
    stale = CONFIG._replace(model=CONFIG.model._replace(m2=600.0))
    with pytest.raises(ValueError, match="m12 .* does not follow from the estimates"):
        TrackingController(stale)
    fresh = control_model(**{**{k: getattr(CONFIG.model, k) for k in BASE_MODEL_FIELDS}, "m2": 600.0})
    assert fresh.beta_dq == CONFIG.model.k_dq2 / 600.0
    TrackingController(CONFIG._replace(model=fresh))


# -- controller state ------------------------------------------------------------------------
def test_state_round_trips_through_the_compiled_readers_and_writers():
    for primed in (0.0, 1.0):
        S = 10.25 + 1.5 * np.arange(STATE.size)
        S[STATE.index("f_primed")] = primed
        I, I_dot, u, I_Omega, f_filt, f_primed, J = controller._unpack_state(S)
        values = STATE.unpack(S)
        for name, got in (("I", I), ("I_dot", I_dot), ("u", u), ("I_Omega", I_Omega), ("f_filt", f_filt)):
            np.testing.assert_array_equal(got, values[name], err_msg=name)
        assert f_primed == bool(primed)
        np.testing.assert_array_equal(J, S[JOIN_STATE])
        np.testing.assert_array_equal(controller._pack_state(I, I_dot, u, I_Omega, f_filt, f_primed, J), S)
    for i, Q in _flips(S):
        np.testing.assert_array_equal(controller._pack_state(*controller._unpack_state(Q)), Q, err_msg=f"element {i}")


def test_state_properties_and_the_join_block_read_the_layout():
    x = 10.25 + 1.5 * np.arange(STATE.size)
    s = ControllerState(x)
    I, I_dot, u, I_Omega, f_filt, _, J = controller._unpack_state(x)     # what the kernels read
    for name, want in (("I", I), ("I_dot", I_dot), ("u", u), ("I_Omega", I_Omega), ("f_filt", f_filt)):
        np.testing.assert_array_equal(getattr(s, name), want, err_msg=name)
    assert s.join_phase == int(J[controller.JOIN.index("phase")])
    c = TrackingController(CONFIG)
    before, after = STATE.unpack(x), STATE.unpack(c.rejoin(s).x)
    for name in before:
        if name == "join":
            assert all(np.all(v == 0.0) for v in after["join"].values())
        else:
            np.testing.assert_array_equal(after[name], before[name], err_msg=name)
    np.testing.assert_array_equal(c.initial_state().u, [-1.0, 0.0, 0.0])


def test_baseline_state_slots_hold_what_the_tick_integrates():
    """On the reference at its speed, pitched up 0.03 rad and yawed 0.05 rad: no speed error,
    no drift angles, and the pitch and yaw integrators take e_θ dt and e_ψ dt."""
    assert BASELINE_STATE.size == baseline.N_STATE == 6
    c = BaselineController(load_profile("baseline").params)
    ref = ReferenceSample(np.zeros(3), np.array([1.0, 0.0, 0.0]), np.zeros(3), np.zeros(3))
    meas = Measurement(np.zeros(3), euler_to_rot(0.0, 0.03, 0.05), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    cmd, s, _ = c.step(c.initial_state(), meas, ref, 0.01)
    assert not np.any(cmd.flags)
    x = BASELINE_STATE.unpack(s.x)
    assert x["I_theta"] == pytest.approx(-0.03 * 0.01, rel=1e-9)
    assert x["I_psi"] == pytest.approx(-0.05 * 0.01, rel=1e-9)
    assert abs(x["I_u"]) < 1e-12 and abs(x["beta_c"]) < 1e-12 and abs(x["alpha_c"]) < 1e-12
    assert x["primed"] == 1.0


# -- diagnostics -------------------------------------------------------------------------------
def test_diagnostics_round_trip_through_the_compiled_writers():
    floats = _floats()
    v = {f.name: (next(floats) if f.size == 1 else np.array([next(floats) for _ in range(f.size)]))
         for f in DIAG.fields}
    diag = np.full(DIAG.size, np.nan)
    controller._diag_outer(diag, v["xi_tilde"], v["alpha_r"], v["f_p_bar_norm"], v["Omega_d"],
                           v["Omega_d_dot"], v["T_cmd"], v["I"], v["gamma_err"], v["join_offset"])
    controller._diag_inner(diag, v["Omega_tilde"], v["Gamma_cmd"])
    assert not np.any(np.isnan(diag)), f"fields no writer fills: {[DIAG_FIELDS[i] for i in np.flatnonzero(np.isnan(diag))]}"
    back = DIAG.unpack(diag)
    for name, want in v.items():
        np.testing.assert_array_equal(back[name], want, err_msg=name)
    d = Diagnostics(diag)
    assert d["alpha_r"] == v["alpha_r"] and d["Gamma_cmd_y"] == v["Gamma_cmd"][1] and d["I_z"] == v["I"][2]


def test_diag_fields_keep_their_names_and_order():
    assert DIAG_FIELDS == (
        "xi_tilde_x", "xi_tilde_y", "xi_tilde_z", "alpha_r", "f_p_bar_norm",
        "Omega_d_x", "Omega_d_y", "Omega_d_z", "Omega_d_dot_x", "Omega_d_dot_y", "Omega_d_dot_z",
        "Omega_tilde_x", "Omega_tilde_y", "Omega_tilde_z", "T_cmd", "Gamma_cmd_x", "Gamma_cmd_y",
        "Gamma_cmd_z", "I_x", "I_y", "I_z", "gamma_err", "join_offset")


def test_the_step_reports_what_it_computed_under_each_name():
    c = TrackingController(CONFIG)
    ref = CircleReference().sample(0.0)
    meas = Measurement(np.array([-2.0, 1.0, 0.5]), np.eye(3), np.array([0.8, 0.1, 0.0]), np.array([0.0, 0.0, 0.1]))
    state = c.initial_state()
    state = ControllerState(state.x + np.r_[0.01 * np.ones(3), np.zeros(STATE.size - 3)])
    cmd, _, diag = c.step(state, meas, ref, 0.01)
    np.testing.assert_array_equal([diag["xi_tilde_x"], diag["xi_tilde_y"], diag["xi_tilde_z"]], meas.xi - ref.xi)
    np.testing.assert_array_equal([diag["I_x"], diag["I_y"], diag["I_z"]], state.I)
    assert diag["alpha_r"] == pytest.approx(CONFIG.model.m12 * ref.v[0])     # (34) with R = I, v̄_r ≈ v_r
    Omega_d = np.array([diag["Omega_d_x"], diag["Omega_d_y"], diag["Omega_d_z"]])
    np.testing.assert_array_equal([diag["Omega_tilde_x"], diag["Omega_tilde_y"], diag["Omega_tilde_z"]],
                                  meas.Omega - Omega_d)
    T_max = CONFIG.limits.thrust_max
    assert np.clip(diag["T_cmd"], -T_max, T_max) == cmd.thrust


def test_baseline_fills_its_own_diagnostics_and_nan_elsewhere():
    params = load_profile("baseline").params
    c = BaselineController(params)
    ref = CircleReference().sample(0.0)
    meas = Measurement(np.array([-2.0, 1.0, 0.5]), np.eye(3), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    cmd, _, diag = c.step(c.initial_state(), meas, ref, 0.01)
    np.testing.assert_array_equal([diag["xi_tilde_x"], diag["xi_tilde_y"], diag["xi_tilde_z"]], meas.xi - ref.xi)
    T_max = params.limits.thrust_max
    assert np.clip(diag["T_cmd"], -T_max, T_max) == cmd.thrust
    assert np.isfinite(diag["Omega_d_y"]) and np.isfinite(diag["Gamma_cmd_z"])
    for name in ("alpha_r", "f_p_bar_norm", "Omega_d_x", "Omega_tilde_x", "I_x", "gamma_err", "join_offset"):
        assert np.isnan(diag[name]), name


# -- the tick-log row ----------------------------------------------------------------------
def test_tick_log_columns_are_the_documented_ones():
    """docs/logs.md's column table, expanded ("xi_tilde_x, _y, _z" → three names), is ROW."""
    table = re.findall(r"^\| (\d+)(?:–(\d+))? \| ([^|]+) \|", (DOCS / "logs.md").read_text(), re.M)
    documented = []
    for first, last, names in table:
        parts = [n.strip() for n in names.split(",")]
        stem = parts[0].rsplit("_", 1)[0]
        expanded = [parts[0]] + [stem + n if n.startswith("_") else n for n in parts[1:]]
        assert len(expanded) == int(last or first) - int(first) + 1, names
        assert ROW.column(expanded[0]) == int(first), names
        documented += expanded
    assert tuple(documented) == ROW.columns == tuple(c for c, _ in COLUMNS)
    assert ROW.columns[ROW.slice("diag")] == DIAG_FIELDS


def test_tick_log_rows_written_by_named_slices_read_back_by_name(tmp_path):
    path = tmp_path / "run.auvlog"
    log = TickLogWriter(path, {"name": "test"})
    for k in range(3):
        row = log.row
        row[:] = np.nan
        row[ROW.index("t")] = 0.01 * k
        row[ROW.slice("xi")] = (1.0 + k, 2.0, 3.0)
        row[ROW.slice("q")] = (1.0, 0.0, 0.0, 0.0)
        row[ROW.slice("flags")] = (1, -1, 0, 0)
        row[ROW.slice("frames")] = (k, 0, 0, 7, 0, 3)
        row[ROW.slice("diag")] = np.arange(DIAG.size)
        log.commit()
    log.close()
    header, cols = read_tick_log(path)
    assert header["columns"] == list(ROW.columns) and header["units"] == list(ROW.units)
    np.testing.assert_array_equal(cols["t"], [0.0, 0.01, 0.02])
    np.testing.assert_array_equal(cols["x"], [1.0, 2.0, 3.0])
    assert cols["qw"][0] == 1.0 and cols["sat_x"][1] == -1.0 and cols["invalid"][2] == 7.0
    assert cols["lost"][2] == 2.0 and cols["malformed"][1] == 3.0 and cols["alpha_r"][0] == DIAG.column("alpha_r")
    assert np.isnan(cols["x_r"]).all()
