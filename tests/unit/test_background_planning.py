"""Unit tier: a mission planned off the event loop (autopilot.mission.planning) — the
supervisor's state machine driven with a planner that finishes when the test says, and the
GCS service's answer to a command that plans (COMMAND_ACK IN_PROGRESS, then the final ACK).

What must hold: while the plan is built the vehicle keeps its mode and reference; an upload,
a mode change, a disarm or a failsafe in between supersedes it, and a superseded plan is never
flown; the mission flown is the one planned."""

from __future__ import annotations

import math

import numpy as np

from autopilot.guidance import PlanError
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.service import IN_PROGRESS_REPEAT, PROGRESS_PERIOD, GcsService
from autopilot.links.gcs.telemetry import Snapshot
from autopilot.mission.items import Mission, waypoint_item
from autopilot.mission.planning import run_job
from autopilot.requests import Arm, ChangeSpeed, Disarm, GuidedPosition, Outcome, Pending, SetMode, StartMission
from autopilot.vehicle.core import Failsafe
from autopilot.vehicle.modes import Mode
from gcs_fakes import M, FakeLink, QuietVehicle, wire
from test_supervisor import CONFIG, ORIGIN, make, texts


class LaterPlanner:
    """Keeps each job; `finish()` plans the oldest one kept and delivers it, as the worker would."""

    background = True

    def __init__(self):
        self.jobs: list = []

    def submit(self, job, done, progress=None) -> None:
        self.jobs.append((job, done, progress))

    def finish(self, index: int = 0) -> None:
        job, done, progress = self.jobs.pop(index)
        done(run_job(job, progress))

    def close(self) -> None:
        pass


def mission(east: float = 0.0) -> Mission:
    return Mission.of([waypoint_item(0, [40.0, east, 5.0], ORIGIN), waypoint_item(1, [40.0, 40.0 + east, 5.0], ORIGIN)])


def armed(mode: Mode = Mode.GUIDED):
    sup, view, events = make()
    sup.planner = planner = LaterPlanner()
    sup.runner.items = mission()
    view.receive(sup, 0.0)
    assert sup.handle(Arm()).accepted
    assert sup.handle(SetMode(int(mode))).accepted
    return sup, view, events, planner


def test_mission_start_answers_in_progress_keeps_the_mode_then_flies_the_plan():
    sup, view, events, planner = armed()
    before = sup.core.reference
    out = sup.handle(StartMission(0))
    assert out.pending is not None and not out.accepted, out
    assert sup.mode is Mode.GUIDED and sup.core.reference is before, "the vehicle must keep its mode meanwhile"
    again = sup.handle(StartMission(0))
    assert again.pending is out.pending and len(planner.jobs) == 1, "a repeated start is the same request"
    view.receive(sup, 0.1)                          # the loops run on while the worker plans
    planner.jobs[0][2](0.5)
    assert out.pending.progress == 0.5, "the worker's progress reaches the pending answer"
    planner.finish()
    assert out.pending.outcome == Outcome.ok()
    assert sup.mode is Mode.AUTO and sup.core.reference is sup.runner.progress.plan.reference
    assert any("GUIDED -> AUTO" in t for t in texts(events))


def test_a_plan_that_cannot_be_made_is_refused_with_the_reason_and_the_mode_kept():
    sup, view, events, planner = armed()
    out = sup.handle(SetMode(int(Mode.AUTO)))
    job, done, _ = planner.jobs.pop()
    done(PlanError("no path from here"))
    assert not out.pending.outcome.accepted and "no path from here" in out.pending.outcome.reason
    assert sup.mode is Mode.GUIDED and sup.runner.progress is None


def _never_flown(sup, planner, mode):
    planner.finish()                                # the stale plan arrives after all
    assert sup.mode is mode and sup.runner.progress is None, f"a superseded plan was flown ({sup.mode})"


def test_an_upload_while_planning_supersedes_the_plan():
    sup, view, events, planner = armed()
    out = sup.handle(StartMission(0))
    assert sup.runner._on_accept(mission(east=20.0)) is None
    assert not out.pending.outcome.accepted and "superseded" in out.pending.outcome.reason, out.pending.outcome
    _never_flown(sup, planner, Mode.GUIDED)


def test_a_mode_change_a_disarm_or_a_failsafe_while_planning_supersedes_the_plan():
    for interrupt, mode in ((lambda s: s.handle(SetMode(int(Mode.LOITER))), Mode.LOITER),
                            (lambda s: s.handle(Disarm()), Mode.STANDBY),
                            (lambda s: s.enter_failsafe(Failsafe.LINK_LOST, "test"), Mode.SURFACE),
                            (lambda s: s.gcs_lost("test"), Mode.GUIDED),
                            (lambda s: s.enter_failsafe(Failsafe.STALE_STATE, "test", long=False), Mode.GUIDED)):
        sup, view, events, planner = armed()
        out = sup.handle(StartMission(0))
        interrupt(sup)
        if mode is Mode.GUIDED:     # FS_GCS_ACT continue, a short stale state: the mode stays, so does the plan
            assert out.pending.outcome is None
            planner.finish()
            assert sup.mode is Mode.AUTO
            continue
        assert not out.pending.outcome.accepted and "superseded" in out.pending.outcome.reason
        _never_flown(sup, planner, mode)


def test_in_auto_a_new_mission_is_flown_only_once_planned_and_only_the_newest():
    sup, view, events, planner = armed()
    sup.handle(StartMission(0))
    planner.finish()
    flying = sup.core.reference
    first, second = mission(east=20.0), mission(east=60.0)
    sup.runner._on_accept(first)
    assert sup.mode is Mode.AUTO and sup.core.reference is flying, "the old plan flies on while the new is built"
    sup.runner._on_accept(second)                   # replaced again before the first re-plan came back
    assert len(planner.jobs) == 2
    planner.finish(0)                               # the plan of `first` comes back: dropped
    assert sup.core.reference is flying
    planner.finish(0)
    assert sup.runner.progress.plan.reference is sup.core.reference
    assert sup.runner.items is second and planner.jobs == []
    goal = sup.runner.progress.plan.items[0].point
    assert np.allclose(goal[:2], [40.0, 60.0], atol=0.5), f"the plan flown is not the newest mission's: {goal}"


def test_a_speed_change_while_planning_plans_again_at_that_speed():
    sup, view, events, planner = armed()
    sup.handle(GuidedPosition(np.array([20.0, 10.0, 5.0])))     # GUIDED runs to a point meanwhile
    out = sup.handle(StartMission(0))
    assert sup.handle(ChangeSpeed(0.5)).accepted
    assert len(planner.jobs) == 2 and planner.jobs[1][0].speed == 0.5
    planner.finish(0)                               # the job at the old speed: dropped
    assert sup.mode is Mode.GUIDED and out.pending.outcome is None
    planner.finish(0)
    assert out.pending.outcome == Outcome.ok() and sup.mode is Mode.AUTO
    assert math.isclose(sup.core.reference.max_speed, 0.5, rel_tol=0.05), sup.core.reference.max_speed


def test_lockstep_plans_inline_and_answers_at_once():
    sup, view, events = make(lockstep=True)
    sup.runner.items = mission()
    view.receive(sup, 0.0)
    sup.handle(Arm())
    out = sup.handle(StartMission(0))
    assert out.accepted and out.pending is None and sup.mode is Mode.AUTO


class PlanningVehicle(QuietVehicle):
    """Answers every request later, through `pending`."""

    def __init__(self):
        self.pending = Pending()

    def handle(self, request):
        return Outcome.in_progress(self.pending)


def test_the_service_acks_in_progress_repeats_it_then_sends_the_final_ack():
    vehicle = PlanningVehicle()
    link, other = FakeLink(pack=True), FakeLink(pack=True)
    snap = Snapshot(time_boot_ms=1, custom_mode=0, armed=True, critical=False, flying=False)
    service = GcsService([link, other], CONFIG, ParamTable(CONFIG), vehicle, lambda: snap, lambda c: None,
                         sysid=1, compid=1, params_path=None)
    service.handle(link, wire(M.MAVLink_command_long_message(1, 1, M.MAV_CMD_MISSION_START, 0, 0, 0, 0, 0, 0, 0, 0)),
                   10.0)
    acks = link.of("COMMAND_ACK")
    assert [(a.command, a.result, a.progress) for a in acks] == [(M.MAV_CMD_MISSION_START, M.MAV_RESULT_IN_PROGRESS, 255)]
    service.poll(10.0 + IN_PROGRESS_REPEAT + 0.01)
    assert [a.result for a in link.of("COMMAND_ACK")] == [M.MAV_RESULT_IN_PROGRESS] * 2, "no repeat while running"
    vehicle.pending.progress = 0.42
    service.poll(10.0 + IN_PROGRESS_REPEAT + 0.05)
    assert len(link.of("COMMAND_ACK")) == 2, "a new progress went out sooner than PROGRESS_PERIOD"
    service.poll(10.0 + IN_PROGRESS_REPEAT + PROGRESS_PERIOD + 0.02)
    assert link.of("COMMAND_ACK")[-1].progress == 42, [a.progress for a in link.of("COMMAND_ACK")]
    vehicle.pending.finish(Outcome.refused("Mission start refused: superseded while planning (disarmed)"))
    final = link.of("COMMAND_ACK")[-1]
    assert (final.result, final.target_system) == (M.MAV_RESULT_FAILED, 255), final
    assert any("superseded" in t for t in link.texts()), link.texts()
    assert not other.of("COMMAND_ACK"), "the answers go to the asking link only"
    service.poll(20.0)
    assert len(link.of("COMMAND_ACK")) == 4, "IN_PROGRESS repeated after the final ACK"
