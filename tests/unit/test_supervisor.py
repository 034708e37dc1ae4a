"""Unit tier: the supervisor's rules — arming, modes, failsafes, references — with no process,
no socket and no clock: a fake vehicle view hands it states and ages."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from autopilot.config import load_autopilot_config
from autopilot.control.controller import TrackingController
from autopilot.control.reference import CircleReference
from autopilot.frames import StateFrame
from autopilot.guidance import PlanError
from autopilot.links.gcs.params import ParamTable
from autopilot.mission.items import GeodeticOrigin, Mission, waypoint_item
from autopilot.mission.planning import InlinePlanner
from autopilot.mission.progress import ProgressEvent, ProgressKind
from autopilot.mission.runner import MissionRunner
from autopilot.mission.trajectory_file import TrajectoryMission
from autopilot.requests import (Arm, ChangeSpeed, Disarm, Event, GuidedPosition, GuidedVelocity, ReturnToLaunch,
                                SetMode, Severity, StartMission)
from autopilot.vehicle.core import ControlCore, Failsafe
from autopilot.vehicle.modes import Mode
from autopilot.vehicle.supervisor import Supervisor

CONFIG = load_autopilot_config()
ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)


class View:
    """The supervisor's VehicleView, set by hand."""

    def __init__(self, lockstep: bool = False):
        self.lockstep = lockstep
        self.frame: StateFrame | None = None
        self.link = math.inf
        self.state = math.inf

    def link_age(self) -> float:
        return self.link

    def state_age(self) -> float:
        return self.state

    def receive(self, sup: Supervisor, t: float, xi=(0.0, 0.0, 5.0), *, epoch: int = 7, new_epoch: bool = False):
        gap = None if self.frame is None or new_epoch else t - self.frame.time_usec * 1e-6
        self.frame = StateFrame(int(round(t * 1e6)), epoch, np.array(xi, dtype=float),
                                np.array([1.0, 0.0, 0.0, 0.0]), np.array([0.8, 0.0, 0.0]), np.zeros(3))
        self.link = self.state = 0.0
        sup.on_state(self.frame, new_epoch=new_epoch, gap=gap)


def make(config=CONFIG, *, lockstep: bool = False, trajectory: TrajectoryMission | None = None,
         arm_at_start: bool = False):
    controller_for = lambda c: TrackingController(c.controller)  # noqa: E731
    core = ControlCore(controller_for(config), None, config.controller.limits)
    view = View(lockstep)
    runner = MissionRunner(None, lambda: sup.envelope(), ORIGIN)
    events: list = []
    sup = Supervisor(core, view, config, runner, controller_for, events.append, trajectory=trajectory,
                     arm_at_start=arm_at_start)
    return sup, view, events


def texts(events) -> list[str]:
    return [e.text for e in events if isinstance(e, Event)]


CIRCLE = TrajectoryMission("circle", CircleReference(), 0.0, "<test>")


def test_arming_needs_a_fresh_state_and_starts_in_standby():
    sup, view, events = make()
    out = sup.handle(Arm())
    assert not out.accepted and "no vehicle state" in out.reason, out
    view.receive(sup, 1.0)
    view.state = 0.5                                    # real time: older than the 0.25 s stale timeout
    out = sup.handle(Arm())
    assert not out.accepted and "0.50 s old" in out.reason, out
    view.state = 0.0
    assert sup.handle(Arm()).accepted
    assert sup.armed and sup.mode is Mode.STANDBY and sup.core.reference is None
    assert np.allclose(sup.home_ned, [0.0, 0.0, 5.0]), "home is where the vehicle was armed"
    assert "armed (STANDBY): set a mode or start the mission" in texts(events)
    assert sup.handle(Disarm()).accepted and not sup.armed and "disarmed" in texts(events)


def test_modes_need_arming_then_fly_a_reference_from_where_the_vehicle_is():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 2.0, xi=(10.0, -4.0, 6.0))
    out = sup.handle(SetMode(int(Mode.LOITER)))
    assert not out.accepted and "armed" in out.reason, out
    sup.handle(Arm())
    assert sup.handle(SetMode(int(Mode.LOITER))).accepted and sup.mode is Mode.LOITER
    assert sup.core.active, "an armed vehicle in LOITER flies"
    start = sup.core.reference.sample(2.0)             # the reference runs on the vehicle's clock
    assert np.allclose(start.xi, [10.0, -4.0, 6.0], atol=1e-9), "the loiter starts at the vehicle"
    assert "mode STANDBY -> LOITER" in texts(events)
    assert sup.handle(SetMode(int(Mode.AUTO))).accepted and sup.core.reference is CIRCLE.reference
    out = sup.handle(SetMode(9))
    assert not out.accepted and "unknown custom mode 9" in out.reason and "4 SURFACE" in out.reason, out
    assert sup.mode is Mode.AUTO, "a refused request leaves the mode as it was"


def test_auto_needs_a_mission_and_a_refused_mode_keeps_the_previous_one():
    sup, view, _ = make()
    view.receive(sup, 0.0)
    sup.handle(Arm())
    out = sup.handle(SetMode(int(Mode.AUTO)))
    assert not out.accepted and "mission" in out.reason and sup.mode is Mode.STANDBY, out
    out = sup.handle(StartMission(0))
    assert not out.accepted and "no mission" in out.reason, out


def test_link_lost_surfaces_and_fresh_state_flies_the_surface_mode_again():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    view.link = 0.5
    assert not sup.check_link(), "within the 1 s link timeout nothing happens"
    view.link = 1.5
    assert sup.check_link() and sup.core.failsafe is Failsafe.LINK_LOST
    assert sup.mode is Mode.SURFACE and sup.critical and not sup.core.active
    critical = [e for e in events if isinstance(e, Event) and e.severity is Severity.CRITICAL]
    assert len(critical) == 1 and critical[0].text.startswith("FAILSAFE link_lost"), critical
    sup.check_link()
    assert len([e for e in events if isinstance(e, Event) and e.severity is Severity.CRITICAL]) == 1, \
        "a failsafe already in force is not announced again"
    out = sup.handle(SetMode(int(Mode.AUTO)))
    assert not out.accepted and "failsafe active" in out.reason, out
    view.receive(sup, 2.0)
    assert sup.core.failsafe is Failsafe.NONE and sup.modes.failsafe_hold is None and sup.core.active
    assert sup.mode is Mode.SURFACE, "the vehicle keeps surfacing after a lost link"
    assert any(t.startswith("fresh state again: leaving the link_lost failsafe") for t in texts(events))


def test_no_link_failsafe_before_the_first_frame():
    sup, view, _ = make()
    assert not sup.check_link() and sup.core.failsafe is Failsafe.NONE
    sup.check_state_age()
    assert sup.core.failsafe is Failsafe.NONE


def test_real_time_stale_state_stops_the_output():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    view.state = 0.3
    sup.check_state_age()
    assert sup.core.failsafe is Failsafe.STALE_STATE, "zero output at once"
    assert sup.mode is Mode.AUTO, "a short stale state keeps the mode"
    assert any(t.startswith("FAILSAFE stale_state: no fresh state for 0.300 s") and "AUTO resumes" in t
               for t in texts(events))
    view.state = 1.2                                    # beyond FS_LINK_TMO (1 s): the long failsafe
    sup.check_state_age()
    assert sup.core.failsafe is Failsafe.STALE_STATE and sup.mode is Mode.SURFACE


def test_a_short_stale_state_resumes_the_mission_when_state_is_back():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    reference = sup.core.reference
    sup.core.state.x[0] = 1.0                         # an integrator that has run
    view.state = 0.4
    sup.check_state_age()
    view.receive(sup, 0.4)
    assert sup.core.failsafe is Failsafe.NONE and sup.mode is Mode.AUTO
    assert sup.core.reference is reference, "the mission's reference goes on, not planned again"
    assert sup.core.state.x[0] == 1.0, "the controller goes on where it was (a restarted join costs seconds)"
    assert any("leaving the stale_state failsafe" in t for t in texts(events))


def test_lockstep_time_gap_is_a_stale_state_cleared_by_the_same_fresh_state():
    sup, view, events = make(lockstep=True, trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    view.state = 5.0
    sup.check_state_age()
    assert sup.core.failsafe is Failsafe.NONE, "in lockstep the state's age is the vehicle's, not the wall's"
    view.receive(sup, 0.5)                          # 0.5 s of vehicle time between two states
    assert any("state gap of 0.500 s" in t for t in texts(events))
    assert sup.core.failsafe is Failsafe.NONE and sup.mode is Mode.AUTO, "short: the mission goes on"
    view.receive(sup, 2.0)                          # 1.5 s: beyond FS_LINK_TMO
    assert sup.core.failsafe is Failsafe.NONE and sup.mode is Mode.SURFACE


def test_new_epoch_resets_the_controller():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 5.0)
    sup.handle(Arm())
    sup.core.state.x[0] = 1.0                        # an integrator that has run
    view.receive(sup, 0.0, epoch=8, new_epoch=True)
    assert sup.core.state.x[0] == 0.0
    assert any("vehicle clock restarted (epoch 8)" in t for t in texts(events))


def test_a_non_finite_command_disarms_once():
    sup, view, events = make(trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    sup.core.failsafe = Failsafe.CONTROLLER           # what inner_tick latches on a FloatingPointError
    sup.after_tick()
    sup.after_tick()
    assert sup.mode is Mode.STANDBY and not sup.modes.armed and sup.core.reference is None
    assert [t for t in texts(events) if t.startswith("FAILSAFE controller")] == \
        ["FAILSAFE controller produced a non-finite command: zero thrust and torque until re-armed"]


def test_gcs_loss_takes_the_configured_action_and_regaining_releases_it():
    config = dataclasses.replace(CONFIG, gcs=dataclasses.replace(CONFIG.gcs, loss_action="loiter"))
    sup, view, events = make(config, trajectory=CIRCLE)
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    sup.gcs_lost("no GCS heartbeat for 5.1 s")
    assert sup.mode is Mode.LOITER and sup.modes.failsafe_hold == "gcs_lost"
    assert not sup.handle(SetMode(int(Mode.AUTO))).accepted
    sup.gcs_regained()
    assert sup.modes.failsafe_hold is None and sup.handle(SetMode(int(Mode.AUTO))).accepted


def test_change_speed_is_bounded_by_38_and_replans():
    sup, view, events = make()
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.LOITER)))
    out = sup.handle(ChangeSpeed(5.0))
    assert not out.accepted and "(38)" in out.reason, out
    assert not sup.handle(ChangeSpeed(math.nan)).accepted
    before = sup.core.reference
    assert sup.handle(ChangeSpeed(0.5)).accepted and sup.core.reference is not before
    assert abs(np.linalg.norm(sup.core.reference.sample(200.0).v) - 0.5) < 1e-6, "the loiter flies the new speed"


def test_gains_that_admit_no_envelope_speed_refuse_arming_and_are_refused_armed():
    """CTL_KP1 = 1 admits about 0.15 m/s by (38), below the 0.31 m/s that min_speed needs on the
    steepest climb: no reference can meet it. Set disarmed: a warning, then arming is refused;
    set armed (in STANDBY, no reference speed to check it against): refused, gains unchanged."""
    sup, view, _ = make()
    view.receive(sup, 0.0)
    table = ParamTable(CONFIG)
    weak = table.propose("CTL_KP1", 1.0, armed=False, max_ref_speed=None, gain_problem=sup.gain_problem)
    assert weak.accepted and "(38)" in weak.reason and "arming will be refused" in weak.reason, weak
    sup.apply_config(weak.config)
    out = sup.handle(Arm())
    assert not out.accepted and "(38)" in out.reason and "mission.min_speed" in out.reason, out
    assert sup.envelope().max_speed == sup.config.mission.least_max_speed, "the envelope stays one that flies"
    table = ParamTable(CONFIG)
    sup.apply_config(CONFIG)
    assert sup.handle(Arm()).accepted
    refused = table.propose("CTL_KP1", 1.0, armed=True, max_ref_speed=sup.max_ref_speed(),
                            gain_problem=sup.gain_problem)
    assert not refused.accepted and "refused while armed" in refused.reason, refused
    assert table.config is CONFIG and refused.value == table.value("CTL_KP1") != 1.0
    assert sup.handle(ReturnToLaunch()).accepted and sup.mode is Mode.LOITER


def test_guided_setpoints_only_in_guided_and_repeats_are_ignored():
    sup, view, _ = make()
    view.receive(sup, 0.0)
    sup.handle(Arm())
    out = sup.handle(GuidedPosition(np.array([60.0, 0.0, 5.0])))
    assert not out.accepted and "not in GUIDED" in out.reason
    sup.handle(SetMode(int(Mode.GUIDED)))
    assert sup.handle(GuidedPosition(np.array([60.0, 0.0, 5.0]))).accepted
    first = sup.core.reference
    assert sup.handle(GuidedPosition(np.array([60.0, 0.0, 5.0]))).accepted and sup.core.reference is first
    assert sup.handle(GuidedPosition(np.array([0.0, 60.0, 0.0]), relative=True)).accepted
    end = sup.core.reference
    assert end is not first
    assert not sup.handle(GuidedVelocity(np.array([math.nan, 0.0, 0.0]))).accepted
    assert sup.handle(GuidedVelocity(np.array([0.0, 0.8, 0.0]))).accepted and sup.core.reference is not end


def test_return_to_launch_runs_home_shown_as_loiter():
    sup, view, events = make()
    assert not sup.handle(ReturnToLaunch()).accepted, "no home before the first state"
    view.receive(sup, 0.0, xi=(0.0, 0.0, 5.0))
    sup.handle(Arm())
    view.receive(sup, 60.0, xi=(80.0, 30.0, 5.0))
    assert sup.handle(ReturnToLaunch()).accepted and sup.mode is Mode.LOITER
    assert "returning to launch" in texts(events)


def _waypoints():
    return Mission.of([waypoint_item(0, [40.0, 0.0, 5.0], ORIGIN), waypoint_item(1, [40.0, 40.0, 5.0], ORIGIN)])


def test_auto_flies_the_uploaded_mission_and_reports_progress():
    sup, view, events = make()
    sup.runner.items = _waypoints()
    view.receive(sup, 0.0, xi=(0.0, 0.0, 5.0))
    sup.handle(Arm())
    assert sup.handle(SetMode(int(Mode.AUTO))).accepted
    plan_item = sup.runner.progress.plan.items[0]
    assert sup.mission_state()[0] == 0
    view.receive(sup, plan_item.t + 1.0, xi=plan_item.point)       # the vehicle at item 0's point
    progress = [e for e in events if isinstance(e, ProgressEvent)]
    assert progress == [ProgressEvent(ProgressKind.REACHED, 0), ProgressEvent(ProgressKind.CURRENT, 1)], progress
    assert "mission item 0 reached" in texts(events) and sup.mission_state()[0] == 1
    end = sup.runner.progress.plan.items[1]
    view.receive(sup, end.t + 1.0, xi=end.point)
    assert ProgressEvent(ProgressKind.COMPLETE, 1) in events and sup.mode is Mode.LOITER
    assert "mission complete: loiter: mode LOITER" in texts(events)


def test_mission_start_in_auto_goes_on_from_the_same_item_and_restarts_from_another():
    sup, view, events = make()
    sup.runner.items = _waypoints()
    view.receive(sup, 0.0, xi=(0.0, 0.0, 5.0))
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))
    flying = sup.core.reference
    view.receive(sup, 20.0, xi=(16.0, 0.0, 5.0))
    assert sup.handle(StartMission(0)).accepted and sup.core.reference is flying, \
        "start after mode AUTO resumes (MIS_RESTART = 0), it does not fly the first leg again"
    assert sup.handle(StartMission(1)).accepted and sup.core.reference is not flying
    assert sup.runner.progress.plan.start_seq == 1
    out = sup.handle(StartMission(7))
    assert not out.accepted and "item 7 is not in the mission of 2" in out.reason, out


def test_a_new_mission_that_cannot_be_planned_falls_back_to_loiter():
    sup, view, events = make()
    sup.runner.items = _waypoints()
    view.receive(sup, 0.0)
    sup.handle(Arm())
    sup.handle(SetMode(int(Mode.AUTO)))

    def unplannable(job):
        raise PlanError("no turn-then-straight path reaches the goal from here")

    sup.planner = InlinePlanner(unplannable)
    assert sup.runner._on_accept(_waypoints()) is None, "the upload itself is accepted"
    assert sup.mode is Mode.LOITER and sup.core.active
    assert any(t.startswith("WARNING new mission: cannot plan the mission from here") for t in texts(events))


def test_arm_at_start_arms_at_the_first_state_and_flies_the_trajectory():
    sup, view, events = make(trajectory=CIRCLE, arm_at_start=True)
    view.receive(sup, 0.0)
    assert sup.armed and sup.mode is Mode.AUTO and sup.core.reference is CIRCLE.reference


def test_a_profile_switch_brings_a_fresh_controller():
    sup, view, events = make()
    view.receive(sup, 0.0)
    sup.core.state.x[0] = 1.0
    sup.apply_config(dataclasses.replace(CONFIG, profile="paper"))
    assert sup.core.state.x[0] == 0.0 and "controller profile tuned -> paper" in texts(events)
    sup.core.state.x[0] = 2.0
    sup.apply_config(dataclasses.replace(CONFIG, profile="paper"))
    assert sup.core.state.x[0] == 2.0, "new gains keep the controller's state"


def test_handle_refuses_what_is_not_a_request():
    sup, _, _ = make()
    with pytest.raises(TypeError):
        sup.handle("arm")
