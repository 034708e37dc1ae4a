"""Unit tier: the supervisor acting on the vehicle's limits (depth, range fence, loss of
control): the mode it takes, what it tells, what the operator may do while a breach lasts,
and the missions and GUIDED targets it refuses before flight. Real control core and mission
runner, a fake vehicle view, no process or socket (tests/unit/test_supervisor.py's helpers)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from autopilot.geometry import euler_to_quat
from autopilot.frames import StateFrame
from autopilot.mission.items import Mission, waypoint_item
from autopilot.requests import Arm, Disarm, GuidedPosition, SetMode, Severity, StartMission
from autopilot.vehicle.modes import Mode
from autopilot.vehicle.supervisor import Supervisor
from test_supervisor import CONFIG, ORIGIN, make, texts

LEVEL = euler_to_quat(0.0, 0.0, 0.0)


def tick(sup: Supervisor, view, t: float, xi, q=LEVEL) -> None:
    """One state and one control tick on it, as the runtime's loops run them."""
    gap = None if view.frame is None else t - view.frame.time_usec * 1e-6
    view.frame = StateFrame(int(round(t * 1e6)), 7, np.array(xi, dtype=float), np.asarray(q, dtype=float),
                            np.array([0.8, 0.0, 0.0]), np.zeros(3))
    view.link = view.state = 0.0
    sup.on_state(view.frame, new_epoch=False, gap=gap)
    sup.core.tick(view.frame, 0.01)
    sup.after_tick()


def with_failsafes(**values):
    return CONFIG.with_values({f"failsafe.{k}": v for k, v in values.items()})


def armed(config=CONFIG, mode=Mode.LOITER, xi=(0.0, 0.0, 10.0)):
    sup, view, events = make(config)
    tick(sup, view, 0.0, xi)
    assert sup.handle(Arm()).accepted
    assert sup.handle(SetMode(int(mode))).accepted
    return sup, view, events


def failsafe_texts(events) -> list[str]:
    return [e.text for e in events if getattr(e, "severity", None) == Severity.CRITICAL]


def test_deeper_than_the_limit_surfaces_once_and_holds_until_back_within_it():
    sup, view, events = armed(with_failsafes(depth_max=20.0))
    tick(sup, view, 1.0, (1.0, 0.0, 19.9))
    assert sup.mode is Mode.LOITER and not sup.critical and sup.failsafe_name == "none"
    tick(sup, view, 2.0, (2.0, 0.0, 20.5))
    assert sup.mode is Mode.SURFACE, "FS_DEPTH_ACT surface"
    assert failsafe_texts(events) == ["FAILSAFE depth: 20.50 m deep, beyond FS_DEPTH_MAX 20 m; action surface"]
    assert "mode LOITER -> SURFACE (depth)" in texts(events)
    assert sup.critical and sup.failsafe_name == "depth"
    assert sup.core.reference.sample(2.0 + 600.0).xi[2] == pytest.approx(0.0, abs=1e-6), "SURFACE climbs to 0 m"
    for k in range(20):                               # sinking on in SURFACE: no second trip
        tick(sup, view, 3.0 + k, (3.0, 0.0, 21.0 + k))
    assert len(failsafe_texts(events)) == 1 and sup.mode is Mode.SURFACE

    out = sup.handle(SetMode(int(Mode.GUIDED)))
    assert not out.accepted and "failsafe active (depth): only STANDBY, LOITER, SURFACE" in out.reason, out
    assert sup.handle(SetMode(int(Mode.LOITER))).accepted, "LOITER is allowed while the breach lasts"
    assert sup.failsafe_name == "none" and sup.critical, "acknowledged, but still beyond the limit: CRITICAL"
    assert not sup.handle(SetMode(int(Mode.AUTO))).accepted
    tick(sup, view, 30.0, (3.0, 0.0, 15.0))
    assert "depth failsafe: back within the limit" in texts(events) and not sup.critical
    assert sup.handle(SetMode(int(Mode.GUIDED))).accepted, "any mode once the breach has ended"
    tick(sup, view, 31.0, (3.0, 0.0, 20.2))
    assert sup.mode is Mode.SURFACE and len(failsafe_texts(events)) == 2, "a new breach trips again"


def test_the_latch_stays_after_the_breach_until_the_operator_selects_a_mode():
    sup, view, events = armed(with_failsafes(depth_max=20.0))
    tick(sup, view, 1.0, (0.0, 0.0, 20.5))
    tick(sup, view, 2.0, (0.0, 0.0, 12.0))
    assert "depth failsafe: back within the limit; select a mode to clear it" in texts(events)
    assert sup.mode is Mode.SURFACE and sup.critical and sup.failsafe_name == "depth", \
        "the vehicle keeps surfacing, the failsafe shows until the operator acts"
    tick(sup, view, 3.0, (0.0, 0.0, 20.5))
    assert len(failsafe_texts(events)) == 1, "not acknowledged: the same failsafe does not trip again"
    assert sup.handle(SetMode(int(Mode.SURFACE))).accepted, "selecting the mode it is in acknowledges"
    assert sup.failsafe_name == "none"


def test_shallower_than_the_minimum_while_diving_trips_the_depth_failsafe():
    sup, view, events = armed(mode=Mode.GUIDED, xi=(0.0, 0.0, 0.8))
    assert sup.handle(GuidedPosition(np.array([80.0, 0.0, 10.0]))).accepted
    tick(sup, view, 1.0, (0.8, 0.0, 0.8))
    assert sup.mode is Mode.GUIDED, "still below FS_DEPTH_MIN 0.5 m"
    t = 1.0
    while sup.mode is Mode.GUIDED and t < 120.0:
        t += 1.0
        tick(sup, view, t, (t, 0.0, 0.3))             # the vehicle will not go down
    assert sup.mode is Mode.SURFACE, "the dive was commanded and the vehicle stayed at 0.3 m"
    assert failsafe_texts(events)[0].startswith("FAILSAFE depth: 0.30 m deep while diving to 1.5"), \
        failsafe_texts(events)
    assert t < 20.0, f"the dive reaches 1.5 m within seconds at 15 deg, the trip came at {t:g} s"


def test_range_fence_with_rtl_runs_home_shown_as_loiter():
    sup, view, events = armed(with_failsafes(range_max=30.0, range_action="rtl"), mode=Mode.GUIDED)
    home = sup.home_ned.copy()
    tick(sup, view, 10.0, (25.0, 10.0, 10.0))
    assert sup.mode is Mode.GUIDED
    tick(sup, view, 20.0, (28.0, 12.0, 10.0))
    assert sup.mode is Mode.LOITER and "returning to launch" in texts(events)
    assert failsafe_texts(events) == ["FAILSAFE range: 30.5 m from home, beyond FS_RANGE_MAX 30 m; action rtl"]
    ref = sup.core.reference
    closest = min(np.linalg.norm(ref.sample(20.0 + s).xi - home) for s in np.arange(0.0, 200.0, 0.5))
    assert closest < 1.0, f"the RTL reference passes {closest:.1f} m from home"
    assert sup.failsafe_name == "range"


def test_continue_only_reports_and_latches():
    sup, view, events = armed(with_failsafes(depth_max=20.0, depth_action="continue"))
    tick(sup, view, 1.0, (0.0, 0.0, 22.0))
    assert sup.mode is Mode.LOITER and failsafe_texts(events)[0].endswith("action continue")
    assert sup.critical and sup.failsafe_name == "depth"


def _follow(sup, view, t0: float, t1: float, offset=(0.0, 0.0, 0.0)) -> float:
    """Ticks at 10 Hz with the vehicle on the reference (plus `offset`) from t0 to t1."""
    t = t0
    while t < t1 - 1e-9:
        t = round(t + 0.1, 6)
        xi = sup.core.reference.sample(t - (sup.core.time_origin or 0.0)).xi + np.asarray(offset)
        tick(sup, view, t, xi)
    return t


def test_tracking_error_growing_after_the_track_was_reached_is_a_loss_of_control():
    sup, view, events = armed()
    t = _follow(sup, view, 0.0, 12.0)                # 12 s on the track: reached after 10 s
    assert sup.limits.track.tracked and sup.mode is Mode.LOITER
    t = _follow(sup, view, t, t + 0.5, offset=(0.0, 4.5, 0.0))
    assert sup.mode is Mode.LOITER, "4.5 m of growth is within FS_XI_GROW 5 m"
    _follow(sup, view, t, t + 0.5, offset=(0.0, 5.5, 0.0))
    assert sup.mode is Mode.SURFACE and sup.failsafe_name == "loss_of_control"
    assert len(failsafe_texts(events)) == 1 and "beyond FS_XI_GROW 5 m; action surface" in failsafe_texts(events)[0]
    assert not sup.limits.track.tracked, "SURFACE is a new reference: the watch starts again"


def test_a_roll_beyond_the_limit_in_surface_does_not_change_the_mode_or_repeat():
    sup, view, events = armed(with_failsafes(loc_action="loiter"), mode=Mode.SURFACE)
    rolled = euler_to_quat(math.radians(70.0), 0.0, 0.0)
    for k in range(10):
        tick(sup, view, 1.0 + k, (k, 0.0, 9.0), q=rolled)
    assert sup.mode is Mode.SURFACE, "a loiter failsafe never takes a surfacing vehicle back down"
    assert failsafe_texts(events) == ["FAILSAFE loss_of_control: roll 70.0 deg, beyond FS_ROLL_MAX 45 deg; action loiter"]


def test_a_new_reference_is_a_new_epoch_for_the_watch():
    sup, view, _ = armed()
    before = sup.core.reference_epoch
    assert sup.handle(SetMode(int(Mode.GUIDED))).accepted
    assert sup.core.reference_epoch > before
    e = sup.core.reference_epoch
    assert sup.handle(GuidedPosition(np.array([60.0, 20.0, 10.0]))).accepted and sup.core.reference_epoch > e


def test_arming_below_the_depth_limit_is_refused():
    sup, view, _ = make(with_failsafes(depth_max=20.0))
    tick(sup, view, 0.0, (0.0, 0.0, 25.0))
    out = sup.handle(Arm())
    assert not out.accepted and "25.00 m deep, beyond FS_DEPTH_MAX 20 m" in out.reason, out
    tick(sup, view, 1.0, (0.0, 0.0, 19.0))
    assert sup.handle(Arm()).accepted


def test_disarming_clears_every_limit_failsafe():
    sup, view, _ = armed(with_failsafes(depth_max=20.0))
    tick(sup, view, 1.0, (0.0, 0.0, 21.0))
    assert sup.critical
    sup.handle(Disarm())
    assert not sup.critical and sup.failsafe_name == "none" and sup.limits.holding == ()


def test_guided_targets_beyond_the_fence_are_refused():
    sup, view, _ = armed(with_failsafes(range_max=100.0), mode=Mode.GUIDED)
    out = sup.handle(GuidedPosition(np.array([95.0, 0.0, 10.0])))
    assert not out.accepted and "beyond the range fence FS_RANGE_MAX 100 m" in out.reason, \
        "95 m plus the 8 m loiter circle through it leaves a 100 m fence"
    out = sup.handle(GuidedPosition(np.array([40.0, 0.0, 70.0])))
    assert not out.accepted and "deeper than the depth limit FS_DEPTH_MAX 60 m" in out.reason, out
    assert sup.handle(GuidedPosition(np.array([80.0, 0.0, 10.0]))).accepted


def test_auto_refuses_a_stored_mission_past_a_fence_lowered_after_it_was_accepted():
    sup, view, events = make()
    sup.runner.items = Mission.of([waypoint_item(0, [40.0, 0.0, 5.0], ORIGIN),
                                   waypoint_item(1, [120.0, 40.0, 5.0], ORIGIN)])
    tick(sup, view, 0.0, (0.0, 0.0, 5.0))
    sup.handle(Arm())
    sup.apply_config(with_failsafes(range_max=100.0))
    out = sup.handle(StartMission(0))
    assert not out.accepted and out.reason == ("Mode refused: the mission leaves the vehicle's limits: item 1: "
                                               "126.5 m from home, beyond the range fence FS_RANGE_MAX 100 m"), out
    assert sup.mode is Mode.STANDBY
    sup.apply_config(with_failsafes(range_max=200.0))
    assert sup.handle(StartMission(0)).accepted and sup.mode is Mode.AUTO


def test_a_clean_flight_raises_no_limit():
    sup, view, events = armed()
    _follow(sup, view, 0.0, 60.0)
    assert not failsafe_texts(events) and sup.failsafe_name == "none" and not sup.critical
