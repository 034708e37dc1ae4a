"""SITL tier: the autopilot process flies the selected controller profile (issue 6, §1).

Real processes on loopback, started like tests/sitl/test_gcs.py (its `Pair` and `Gcs`):
`auv-autopilot --profile baseline` flies the paper circle in lockstep for 30 s with the error
shrinking (the baseline has only step(), so the core runs it at the outer rate), and the
MAVLink parameter CTL_PROFILE switches the profile while disarmed, is refused while armed
(the old value echoed, a STATUSTEXT saying why) and persists across a restart.
"""

from __future__ import annotations

import math

import numpy as np

from test_gcs import ROOT, M, Pair  # the same processes and ground station

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import PROFILE_NAMES, controller_for
from auv_tools.offline.closed_loop import run_closed_loop
from auv_tools.offline.logs import read_log_record, read_tick_log
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle

FLIGHT_S = 30.0
MISSION = ROOT / "config" / "missions" / "paper_circle.toml"


def test_baseline_profile_flies_the_paper_circle_in_lockstep(tmp_path):
    log = tmp_path / "baseline.auvlog"
    pair = Pair(tmp_path, "--profile", "baseline", "--mission", str(MISSION), "--arm",
                "--duration", f"{FLIGHT_S:g}", "--log", str(log))
    try:
        code = pair.ap.wait(timeout=180)
    finally:
        pair.close()
    out = pair.ap_out.read_text()
    assert code == 0, f"auv-autopilot --profile baseline exited with {code}: {out[-2000:]}"
    assert "profile baseline" in out, f"the start-up line should name the profile: {out[:1000]}"
    header, cols = read_tick_log(log)
    assert header["meta"]["profile"] == "baseline" and header["meta"]["law"] == "baseline", header["meta"]
    record, summary = read_log_record(log)
    assert summary.epochs == 1 and len(record.t) >= FLIGHT_S * 100 - 1, (
        f"wanted one epoch of ~{FLIGHT_S * 100:.0f} active rows, got {summary.epochs} epoch(s), {len(record.t)} rows")
    err = record.err
    print(f"baseline in the process: |ξ̃| {err[0]:.2f} m at t=0 → {err[-1]:.3f} m at {record.t[-1]:.2f} s")
    assert err[-1] < 0.5 * err[0], f"|ξ̃| should shrink: {err[0]:.2f} m → {err[-1]:.2f} m in {FLIGHT_S:g} s"
    assert np.all(np.isfinite(record.thrust)) and np.max(np.abs(record.thrust)) > 0.0
    # A quantity the baseline does not have is NaN in the log, not a made-up zero.
    assert np.all(np.isnan(cols["alpha_r"][cols["active"] == 1])), "alpha_r of the baseline should be NaN"

    # The same controller and plant in one process: the two-process loop reproduces it.
    config = load_autopilot_config()
    ref = run_closed_loop(controller_for(config, "baseline"), load_vehicle(), load_scenario(),
                          duration=record.t[-1] + 0.01, rates=config.rates)
    n = min(len(ref.err), len(err))
    diff = np.abs(ref.err[:n] - err[:n])
    assert diff.max() < 1e-3, (f"lockstep baseline should match the in-process run within 1 mm, largest "
                               f"difference {diff.max():.2e} m at t = {record.t[diff.argmax()]:.2f} s")


def test_ctl_profile_switches_disarmed_refused_armed_and_persists(tmp_path):
    pair = Pair(tmp_path)
    try:
        g = pair.gcs
        assert g.recv("HEARTBEAT", 10.0) is not None, "no HEARTBEAT"
        values = g.params()
        assert values["CTL_PROFILE"][0] == PROFILE_NAMES.index("tuned"), values.get("CTL_PROFILE")  # the default

        baseline = float(PROFILE_NAMES.index("baseline"))
        echo = g.set_param("CTL_PROFILE", baseline)
        assert echo is not None and echo.param_value == baseline, f"disarmed: wanted {baseline} echoed, got {echo}"
        assert echo.param_type == M.MAV_PARAM_TYPE_REAL32
        announced = any(m.get_type() == "STATUSTEXT" and "tuned -> baseline" in m.text for m in g.seen)
        assert announced or g.statustext("tuned -> baseline", 3.0) is not None, \
            "no STATUSTEXT announcing the profile switch"

        echo = g.set_param("CTL_PROFILE", 1.5)
        assert echo is not None and echo.param_value == baseline, f"CTL_PROFILE=1.5 must be refused, got {echo}"

        ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 1, timeout=10.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"arm: {ack}"
        echo = g.set_param("CTL_PROFILE", float(PROFILE_NAMES.index("paper")))
        assert echo is not None and echo.param_value == baseline, f"armed: wanted the old {baseline} echoed, got {echo}"
        text = g.statustext("CTL_PROFILE", 3.0)
        assert text is not None and "armed" in text.text, f"armed: wanted a STATUSTEXT saying why, got {text}"
        ack = g.command(M.MAV_CMD_COMPONENT_ARM_DISARM, 0, timeout=10.0)
        assert ack is not None and ack.result == M.MAV_RESULT_ACCEPTED, f"disarm: {ack}"

        pair.stop_autopilot()
        assert '"CTL_PROFILE": 3.0' in pair.params.read_text(), f"not persisted: {pair.params.read_text()!r}"
    finally:
        pair.close()

    again = Pair(tmp_path)
    try:
        assert again.gcs.recv("HEARTBEAT", 10.0) is not None
        assert math.isclose(again.gcs.params()["CTL_PROFILE"][0], baseline), "CTL_PROFILE lost across a restart"
        assert "profile baseline" in again.ap_out.read_text()
    finally:
        again.close()
