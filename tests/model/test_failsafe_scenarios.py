"""Model tier: the scenarios that provoke the failsafes do what their files say, flown by the
default controller in the offline loop (the per-frame code of the autopilot, no supervisor):
the downwelling and the upwelling overwhelm the vehicle's depth keeping, the current step sweeps a vehicle that
was on its track off it, the knockdown rolls it past 45 deg before it rights itself; and the
default limits leave the paper's own flight alone. tests/sitl/test_failsafes.py flies the
scenarios with the failsafes on."""

from __future__ import annotations

import math

import numpy as np

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import load_profiles
from autopilot.geometry import quat_to_euler
from autopilot.vehicle.limits import LimitMonitor, Sample
from auv_tools.offline.closed_loop import reference_for, run_closed_loop
from simulator.scenario import SCENARIO_DIR, load_scenario
from simulator.vehicle import load_vehicle

CONFIG = load_autopilot_config()


def _fly(name: str, duration: float):
    scenario = load_scenario(SCENARIO_DIR / f"{name}.toml")
    controller = load_profiles().controller_for(CONFIG)
    return run_closed_loop(controller, load_vehicle(), scenario, duration=duration,
                           reference=reference_for(scenario))


def _at(rec, t: float) -> int:
    return int(np.searchsorted(rec.t, t))


def test_the_downwelling_sinks_the_vehicle_below_any_track_it_flies():
    rec = _fly("downwelling", 30.0)
    depth = rec.xi[:, 2]
    assert abs(depth[0] - 10.0) < 1e-6 and rec.err[0] < 1e-6, "the vehicle starts on its 10 m track"
    assert depth[_at(rec, 10.0)] > 20.0, f"depth at 10 s: {depth[_at(rec, 10.0)]:.1f} m, wanted below 20 m"
    assert depth[-1] > depth[_at(rec, 10.0)] + 3.0, \
        f"the vehicle should go on sinking: {depth[_at(rec, 10.0)]:.1f} m at 10 s, {depth[-1]:.1f} m at 30 s"


def test_the_upwelling_carries_the_vehicle_above_half_a_metre_while_its_track_is_at_10_m():
    rec = _fly("upwelling", 10.0)
    depth = rec.xi[:, 2]
    above = np.flatnonzero(depth < 0.5)
    assert above.size and rec.t[above[0]] < 8.0, "carried above 0.5 m within 8 s"
    assert np.all(rec.xi_r[: above[0] + 1, 2] > 9.9), "while the track it flies is at 10 m"


def test_the_current_step_sweeps_a_tracking_vehicle_off_its_track():
    rec = _fly("current_step", 25.0)
    before = rec.err[(rec.t >= 5.0) & (rec.t < 15.0)]
    assert before.max() < 0.5, f"before the step the vehicle tracks: |xi~| up to {before.max():.2f} m"
    after = rec.err[_at(rec, 20.0)]
    assert after > before.min() + 5.0, f"|xi~| {after:.2f} m 5 s after the step, wanted 5 m more than before"


def test_the_knockdown_rolls_the_vehicle_past_45_deg_and_it_rights_itself():
    rec = _fly("knockdown", 5.0)
    euler = np.degrees(np.array([quat_to_euler(q) for q in rec.q]))
    roll, pitch = np.abs(euler[:, 0]), np.abs(euler[:, 1])
    past = np.flatnonzero(roll > 45.0)
    assert past.size and rec.t[past[0]] < 0.5, "past 45 deg of roll within half a second"
    assert rec.t[past[-1]] < 2.0 and roll[-1] < 10.0, \
        f"righted: back within 45 deg at {rec.t[past[-1]]:.2f} s, roll {roll[-1]:.1f} deg at 5 s"
    assert pitch.max() < math.degrees(1.0) and rec.err.max() < 1.0, \
        "a roll, nothing else: level in pitch, on the track (no other limit is near)"


def test_no_limit_trips_with_the_defaults_on_the_papers_flight_whatever_the_profile():
    """The defaults leave room: every profile flies Section IV (the large initial error, the
    current) for 100 s, the monitor watching from home at the start, without a trip."""
    profiles = load_profiles()
    scenario = load_scenario(SCENARIO_DIR / "paper.toml")
    for name in profiles.names:
        rec = run_closed_loop(profiles.controller_for(CONFIG, name), load_vehicle(), scenario, duration=100.0,
                              reference=reference_for(scenario))
        monitor = LimitMonitor(CONFIG.failsafes)
        home = rec.xi[0].copy()
        trips = [trip.text for i in range(len(rec.t))
                 for trip in monitor.check(Sample(rec.t[i], rec.xi[i], rec.q[i], rec.xi_r[i], 1, home, True)).trips]
        assert not trips, f"{name}: {trips}"
        assert monitor.track.tracked, f"{name}: the track is reached, so the |xi~| watch was on"
