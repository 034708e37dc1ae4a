"""The supervisor: modes, arming and failsafe rules, and the reference each mode flies.

It decides every operator request (autopilot.requests) and every automatic transition (a
failsafe, a recovery, the end of a mission), turns the mode into the reference the control
core flies — built from where the vehicle is, at the vehicle time of the latest state — and
says what happened through events. It reads the vehicle through a narrow `VehicleView`
(latest state, its age, the link's age, lockstep or not) and is pure otherwise: no clock, no
socket, no MAVLink; ages and frames are handed in, so every rule runs in a unit test.

Failsafes (docs/gcs.md, "Failsafes"):
- stale state (no fresh state for `stale_state_timeout` on the clock in use; in lockstep a
  gap in the vehicle's time stamps) and link lost (no frame at all for `link_timeout`, wall
  clock): zero output, mode SURFACE latched; flown once fresh state is back;
- a non-finite controller command: zero output, disarmed;
- GCS heartbeat lost: the configured action (continue, loiter, surface);
- the vehicle's limits (autopilot.vehicle.limits: depth, range from home, loss of control),
  checked after every control tick: the configured action (continue, loiter, surface, rtl),
  latched until the operator selects a mode; while the breach lasts only LOITER, SURFACE
  and STANDBY may be selected. Missions and GUIDED targets beyond the depth limit or the
  range fence are refused before they are flown.

Planning a mission (AUTO by MISSION_START or a mode change, and every re-plan while AUTO
flies) goes to a `Planner` (autopilot.mission.planning): in real time a worker process, so
the control loop keeps its rate. Meanwhile the vehicle keeps its mode and reference, and the
request is answered `Outcome.in_progress`; the plan is flown only if nothing superseded it —
a new mission, another mode, a disarm or a failsafe (docs/autopilot.md, "Commands that plan").
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Callable, Protocol

import numpy as np

from autopilot.config import AutopilotConfig
from autopilot.config.schema import PARAM
from autopilot.control.conditions import check_gain_conditions, max_admissible_speed
from autopilot.control.params import ControllerParams
from autopilot.frames import StateFrame
from autopilot.geometry import quat_to_euler
from autopilot.guidance import Envelope, Fence, PlanError, guided_to, guided_velocity, loiter_at, surface_from
from autopilot.mission.items import GeodeticOrigin, Mission
from autopilot.mission.plan import MissionPlan
from autopilot.mission.planning import InlinePlanner, Planner
from autopilot.mission.progress import ProgressEvent, ProgressKind
from autopilot.mission.runner import MissionRunner
from autopilot.mission.trajectory_file import TrajectoryMission
from autopilot.mission.validation import fence_problem, mission_fence_problem
from autopilot.requests import (Arm, ChangeSpeed, Disarm, Event, GuidedPosition, GuidedVelocity, Outcome, Pending,
                                Request, ReturnToLaunch, SetMode, StartMission)
from autopilot.vehicle.core import ControlCore, Failsafe
from autopilot.vehicle.limits import Limit, LimitMonitor
from autopilot.vehicle.modes import FAILSAFE_EXITS, Decision, EndAction, FailsafeAction, Mode, ModeMachine

Emit = Callable[[Event | ProgressEvent], None]
ControllerFor = Callable[[AutopilotConfig], object]
LIMIT_EXITS = FAILSAFE_EXITS | {Mode.SURFACE}
"""What the operator may select while a limit's breach lasts (surfacing is always allowed)."""
_ACTION_KEY = {Limit.DEPTH: "depth_action", Limit.RANGE: "range_action", Limit.LOSS_OF_CONTROL: "loc_action"}


def _law_params(controller) -> ControllerParams | None:
    """The paper-law parameters of a controller; None for the baseline."""
    params = getattr(controller, "params", None)
    return params if isinstance(params, ControllerParams) else None


@dataclass(eq=False)
class _Planning:
    """A mission plan being built: from which item, of which mission (the object in force when
    it was asked), whether it enters AUTO (else AUTO flies on and switches to it), and who
    waits for the answer."""

    first: int
    mission: Mission
    start: bool
    prefix: str                       # the answer's first words ("Mode refused", ...)
    on_fail: str = "keep"             # a re-plan that fails: "keep" the plan flown, or "loiter"
    pending: Pending = field(default_factory=Pending)


class VehicleView(Protocol):
    """What the supervisor may read of the vehicle link (the runtime's VehicleLink)."""

    lockstep: bool

    @property
    def frame(self) -> StateFrame | None: ...     # latest accepted state

    def link_age(self) -> float: ...               # s, wall clock, since any frame (inf: none yet)

    def state_age(self) -> float: ...              # s, clock in use, since a fresh state (inf: none yet)


class Supervisor:
    def __init__(self, core: ControlCore, view: VehicleView, config: AutopilotConfig, runner: MissionRunner,
                 controller_for: ControllerFor, emit: Emit, *, trajectory: TrajectoryMission | None = None,
                 arm_at_start: bool = False, planner: Planner | None = None):
        self.core = core
        self.view = view
        self.config = config
        self.runner = runner
        self.controller_for = controller_for
        self.emit = emit
        self.trajectory = trajectory            # the start-up TOML mission (--mission), flown in AUTO
        self.modes = ModeMachine()
        self.home_ned: np.ndarray | None = None
        self._speed: float | None = None        # m/s set by DO_CHANGE_SPEED (None: the mission's)
        self._guided_key: tuple | None = None   # the last GUIDED setpoint flown (repeats are ignored)
        self._goto: np.ndarray | None = None    # where the reference runs to (GUIDED position, RTL home)
        self._arm_pending = arm_at_start
        self._last_failsafe = Failsafe.NONE
        self.limits = LimitMonitor(config.failsafes)
        self.planner: Planner = planner if planner is not None else InlinePlanner()
        self.planning: _Planning | None = None   # the plan being built (None: none)
        self._plan_token: object | None = None   # its latest submission (a re-submitted one drops the earlier)
        runner.on_change = self._on_mission_change
        core.retarget(None, None)

    # -- what the ground segment reads ---------------------------------------------------------
    @property
    def mode(self) -> Mode:
        return self.modes.mode

    @property
    def armed(self) -> bool:
        return self.core.armed

    @property
    def critical(self) -> bool:
        """A failsafe is active (HEARTBEAT MAV_STATE_CRITICAL)."""
        return (self.core.failsafe is not Failsafe.NONE or self.modes.failsafe_hold is not None
                or bool(self.limits.latched) or bool(self.limits.holding))

    @property
    def failsafe_name(self) -> str:
        """The failsafe the status line and the log show: the output failsafe (stale_state,
        link_lost, controller) if any, else the latest limit latched, else "none"."""
        if self.core.failsafe is not Failsafe.NONE:
            return self.core.failsafe.value
        latched = self.limits.latched
        return latched[-1].value if latched else "none"

    @property
    def origin(self) -> GeodeticOrigin:
        g = self.config.geodetic
        return GeodeticOrigin(g.lat_deg, g.lon_deg, g.alt_m)

    def law_params(self) -> ControllerParams | None:
        """The paper-law parameters of the controller flown (the profile's, not config.controller's,
        when `tuned` flies); None for the baseline, which has no gain condition (38)."""
        return _law_params(self.core.controller)

    def envelope(self) -> Envelope:
        """The mission envelope, its speed capped by what (38) admits for the controller flown,
        bounded by the vehicle's depth limit and range fence around home."""
        params = self.law_params()
        env = self.config.mission.limited_by(max_admissible_speed(params)) if params else self.config.mission
        fs = self.config.failsafes
        home = (float(self.home_ned[0]), float(self.home_ned[1])) if self.home_ned is not None else None
        return replace(env, fence=Fence(depth_max=fs.depth_max, range_max=fs.range_max, home=home))

    def gain_problem(self, config: AutopilotConfig | None = None) -> str | None:
        """A sentence when the gains of the law flown (for `config`: the law it would fly) admit
        no speed the mission envelope allows (38); None for the baseline."""
        if config is None:
            params, env = self.law_params(), self.config.mission
        else:
            params, env = _law_params(self.controller_for(config)), config.mission
        return env.speed_problem(max_admissible_speed(params)) if params is not None else None

    def mission_valid(self) -> bool:
        return bool(self.runner.items) or self.trajectory is not None

    def max_ref_speed(self) -> float | None:
        """The largest reference speed the vehicle is about to fly (for the gain conditions)."""
        speeds = []
        if self.core.reference is not None:
            speeds.append(self.core.reference.max_speed)
        if self.trajectory is not None:
            speeds.append(self.trajectory.reference.max_speed)
        if self._speed is not None:
            speeds.append(self._speed)
        return max(speeds) if speeds else None

    def mission_state(self) -> tuple[int, int, int]:
        """(seq, total, MISSION_STATE) for MISSION_CURRENT."""
        return self.runner.mission_state(active=self.modes.mode is Mode.AUTO)

    # -- operator requests -----------------------------------------------------------------------
    def handle(self, request: Request) -> Outcome:
        """Decide one operator request (docs/gcs.md, "Commands")."""
        match request:
            case Arm():
                return self.arm()
            case Disarm():
                return self.disarm()
            case SetMode(custom_mode=number):
                if number not in Mode._value2member_map_:
                    return Outcome.refused(f"Mode refused: unknown custom mode {number} "
                                           f"({', '.join(f'{m.value} {m.name}' for m in Mode)})")
                return self.set_mode(Mode(number))
            case StartMission(first=first):
                return self.mission_start(first)
            case ChangeSpeed(speed=speed):
                return self.change_speed(speed)
            case ReturnToLaunch():
                return self.return_to_launch()
            case GuidedPosition() | GuidedVelocity():
                return self.guided(request)
        raise TypeError(f"not an operator request: {request!r}")

    def arm(self) -> Outcome:
        problems = []
        stale = self._stale_reason()
        if stale:
            problems.append(stale)
        speed = self.max_ref_speed()
        params = self.law_params()
        if speed is not None and params is not None:
            problems += [f"{v.message} ({speed:g} m/s)" for v in check_gain_conditions(params, speed)]
        if (gains := self.gain_problem()) is not None:
            problems.append(gains)
        depth_max = self.config.failsafes.depth_max
        if not stale and depth_max > 0 and self.view.frame.xi[2] > depth_max:
            problems.append(f"{self.view.frame.xi[2]:.2f} m deep, beyond {PARAM['failsafe.depth_max'].mavlink} "
                            f"{depth_max:g} m")
        if self.config.actuators is not None:     # a finned vehicle's output channel map (SERVOn_*)
            problems += [f"output channel map: {p}" for p in self.config.actuators.problems]
        decision = self.modes.arm(problems)
        if not decision.accepted:
            return Outcome.refused(f"Arm refused: {decision.reason}")
        if not self.core.armed:
            self.core.reset()
            self.core.arm()
            self.core.retarget(None, None)
            self.limits.reset()
            self.home_ned = np.array(self.view.frame.xi, dtype=float)
            self._event("armed (STANDBY): set a mode or start the mission")
        return Outcome.ok()

    def disarm(self) -> Outcome:
        was = self.core.armed
        self._supersede("disarmed")
        self.modes.disarm()
        self.core.disarm()
        self.core.retarget(None, None)
        self.limits.reset()
        if was:
            self._event("disarmed")
        return Outcome.ok()

    def set_mode(self, mode: Mode) -> Outcome:
        """The operator selects a mode; accepted (the same mode included), it acknowledges the
        limit failsafes latched (autopilot.vehicle.limits)."""
        before = self.modes.mode
        if mode.flying and self.view.frame is None:
            return Outcome.refused(f"Mode refused: {mode.name} needs a vehicle state")
        holding = self.limits.holding
        if holding and mode is not before and mode not in LIMIT_EXITS:
            return Outcome.refused(f"Mode refused: failsafe active ({', '.join(h.value for h in holding)}): "
                                   f"only {', '.join(m.name for m in sorted(LIMIT_EXITS))}")
        decision = self.modes.check(mode, self.mission_valid())
        if not decision.accepted:
            return Outcome.refused(f"Mode refused: {decision.reason}")
        if mode is Mode.AUTO and before is not Mode.AUTO and self.runner.items:
            if self.planning is not None and self.planning.start:
                return Outcome.in_progress(self.planning.pending)     # a repeat: the same answer
            return self._plan_mission(self.runner.start_seq, start=True, prefix="Mode refused")
        if mode is not Mode.AUTO:
            self._supersede(f"mode {mode.name} selected")
        if decision.mode is not before:
            problem = self._fly(decision.mode)
            if problem:
                return Outcome.refused(f"Mode refused: {problem}")
            self.modes.enter(decision)
            self._event(f"mode {before.name} -> {decision.mode.name}")
        self.limits.acknowledge()
        return Outcome.ok()

    def mission_start(self, first: int) -> Outcome:
        """MAV_CMD_MISSION_START: AUTO from item `first`. While AUTO already flies the mission
        from that item it goes on (as ArduPilot's default MIS_RESTART = 0 resumes): a ground
        station's "start" after its "mode AUTO" must not fly the first legs again."""
        if not self.mission_valid():
            return Outcome.refused("Mode refused: no mission to start")
        if self.modes.mode is Mode.AUTO and self.runner.flying_from(first) and self.planning is None:
            self.limits.acknowledge()
            return Outcome.ok()
        if self.planning is not None and self.planning.first == first:
            return Outcome.in_progress(self.planning.pending)         # a repeat: the same answer
        problem = self.runner.select(first)
        if problem:
            return Outcome.refused(f"Mission start refused: {problem}")
        if self.modes.mode is Mode.AUTO:
            if not self.runner.items:
                problem = self._fly(Mode.AUTO)
                if problem:
                    return Outcome.refused(f"Mission start refused: {problem}")
                self.limits.acknowledge()
                return Outcome.ok()
            return self._plan_mission(first, start=False, prefix="Mission start refused")
        return self.set_mode(Mode.AUTO)

    def change_speed(self, speed: float) -> Outcome:
        if not math.isfinite(speed) or speed <= 0:
            return Outcome.refused(f"Speed refused: {speed:g} m/s (need > 0)")
        params = self.law_params()
        limit = max_admissible_speed(params) if params else self.config.mission.max_speed
        if speed > limit:
            why = "(38)" if params else "the mission envelope"
            return Outcome.refused(f"Speed refused: {speed:g} m/s exceeds {limit:.3g} m/s allowed by {why}")
        self._speed = speed
        self._event(f"speed set to {speed:g} m/s")
        if self._goto is not None and self.modes.mode in (Mode.GUIDED, Mode.LOITER):
            xi, heading, t = self._pose()       # a GUIDED position or RTL: on to the same point
            self.core.retarget(guided_to(xi, heading, self._goto, self.envelope(), speed=speed, t0=t), 0.0)
        elif self.modes.mode in (Mode.LOITER, Mode.SURFACE) or (self.modes.mode is Mode.AUTO and self.planning is None):
            self._fly(self.modes.mode)          # replan from here at the new speed
        if self.planning is not None:
            self._replan(self.planning)         # the plan being built: again, at the new speed
        return Outcome.ok()

    def return_to_launch(self) -> Outcome:
        """Run to the launch point (home) at its depth and loiter through it; shown as LOITER."""
        if self.home_ned is None or self.view.frame is None:
            return Outcome.refused("RTL refused: no home position yet")
        outcome = self.set_mode(Mode.LOITER)
        if not outcome.accepted:
            return outcome
        self._run_home()
        return outcome

    def _run_home(self) -> None:
        """In LOITER: the reference runs to home at its depth and loiters through it (RTL)."""
        xi, heading, t = self._pose()
        self.core.retarget(guided_to(xi, heading, self.home_ned, self.envelope(), speed=self._speed, t0=t), 0.0)
        self._goto = np.array(self.home_ned, dtype=float)
        self._event("returning to launch")

    def guided(self, request: GuidedPosition | GuidedVelocity) -> Outcome:
        """In GUIDED: a position → run there and loiter through it; a velocity → hold that course
        and climb angle. The builders make the reference smooth."""
        if self.modes.mode is not Mode.GUIDED:
            return Outcome.refused("GUIDED target ignored: not in GUIDED")
        xi, heading, t = self._pose()
        env = self.envelope()
        if isinstance(request, GuidedPosition):
            target = np.asarray(request.target, dtype=float) + (xi if request.relative else 0.0)
            outside = fence_problem(target, env.fence, env.min_turn_radius_m) if np.all(np.isfinite(target)) else None
            if outside:
                return Outcome.refused(f"GUIDED target refused: {outside}")
            key = ("pos", *np.round(target, 2))
            build = lambda: guided_to(xi, heading, target, env, speed=self._speed, t0=t)  # noqa: E731
        else:
            velocity = np.asarray(request.velocity, dtype=float)
            key = ("vel", *np.round(velocity, 3))
            build = lambda: guided_velocity(xi, heading, velocity, env, t0=t)  # noqa: E731
        if not np.all(np.isfinite(key[1:])):
            return Outcome.refused("GUIDED target ignored: non-finite values")
        if key == self._guided_key:
            return Outcome.ok()
        try:
            ref = build()
        except (PlanError, ValueError) as exc:
            return Outcome.refused(f"GUIDED target refused: {exc}")
        self._guided_key = key
        self._goto = target if key[0] == "pos" else None
        self.core.retarget(ref, 0.0)
        return Outcome.ok()

    # -- parameters ---------------------------------------------------------------------------------
    def apply_config(self, config: AutopilotConfig) -> None:
        """A new parameter set: a profile switch (only accepted disarmed) brings a new controller,
        started fresh; other changes keep the controller state (same layout)."""
        old_profile = self.config.profile
        self.config = config
        self.limits.failsafes = config.failsafes
        if config.profile != old_profile:
            self.core.set_controller(self.controller_for(config))
            self._event(f"controller profile {old_profile} -> {config.profile}")
        else:
            self.core.set_params(self.controller_for(config))

    # -- the vehicle link: states, timeouts, the controller's own failsafe -------------------------
    def on_state(self, frame: StateFrame, *, new_epoch: bool, gap: float | None) -> None:
        """A fresh state, accepted by the state input, before the loops run on it. `gap`: the
        vehicle time since the previous state of the same epoch (s), None for the first."""
        if new_epoch:
            self._event(f"vehicle clock restarted (epoch {frame.epoch}); controller and mission clock reset")
            self.core.reset()
        elif self.view.lockstep and gap is not None and gap > self.config.failsafes.stale_state_timeout:
            self.enter_failsafe(Failsafe.STALE_STATE, f"state gap of {gap:.3f} s",
                                long=gap > self.config.failsafes.link_timeout)
        if self.home_ned is None:
            self.home_ned = np.array(frame.xi, dtype=float)
        if self.modes.mode is Mode.AUTO:
            for ev in self.runner.update(frame.time_usec * 1e-6, frame.xi):
                self._progress(ev)
        if self.core.failsafe in (Failsafe.STALE_STATE, Failsafe.LINK_LOST):
            self._event(f"fresh state again: leaving the {self.core.failsafe.value} failsafe")
            self.core.clear_failsafe()
            self._recovered()
        if self._arm_pending:          # --arm: arm at the first state, into AUTO if a mission is loaded
            self._arm_pending = False
            outcome = self.arm()
            if outcome.accepted and self.trajectory is not None:
                outcome = self.set_mode(Mode.AUTO)
            if outcome.reason:
                self._event(outcome.reason)

    def check_state_age(self) -> None:
        """Real time, before each inner tick: a state older than the stale timeout stops the output."""
        if self.view.lockstep:
            return               # stale state in lockstep is a gap in the vehicle's time stamps (on_state)
        age = self.view.state_age()
        fs = self.config.failsafes
        if math.isfinite(age) and age > fs.stale_state_timeout:
            self.enter_failsafe(Failsafe.STALE_STATE, f"no fresh state for {age:.3f} s", long=age > fs.link_timeout)

    def check_link(self) -> bool:
        """Wall-clock housekeeping: True while the link is lost (the caller keeps sending zeros)."""
        age = self.view.link_age()
        if math.isfinite(age) and age > self.config.failsafes.link_timeout:
            self.enter_failsafe(Failsafe.LINK_LOST, f"no frame from the vehicle for {age:.2f} s")
            return True
        return False

    def after_tick(self) -> None:
        """After an inner tick: a non-finite command latched the controller failsafe → disarm;
        then the vehicle's limits, on the state and reference of that tick."""
        failsafe = self.core.failsafe
        if failsafe is Failsafe.CONTROLLER and self._last_failsafe is not Failsafe.CONTROLLER:
            self.emit(Event.critical("FAILSAFE controller produced a non-finite command: "
                                     "zero thrust and torque until re-armed"))
            self._supersede("controller failsafe")
            self.modes.disarm()
            self.core.retarget(None, None)
        self._last_failsafe = failsafe
        self._check_limits()

    def _check_limits(self) -> None:
        r = self.core.last_result
        if r is None or r.state is None:
            return
        f = r.state
        mode = self.modes.mode
        report = self.limits.check_tick(
            f.time_usec * 1e-6, np.asarray(f.xi, dtype=float), np.asarray(f.q, dtype=float),
            np.asarray(r.reference.xi, dtype=float) if r.reference is not None else None,
            self.core.reference_epoch, self.home_ned, self.core.armed and mode.flying, mode is Mode.SURFACE)
        for trip in report.trips:
            action = FailsafeAction(getattr(self.config.failsafes, _ACTION_KEY[trip.limit]))
            self.emit(Event.critical(f"FAILSAFE {trip.limit.value}: {trip.text}; action {action.value}"))
            self._failsafe_mode(trip.limit.value, action, hold=False)
            if action is FailsafeAction.RTL and self.modes.mode is Mode.LOITER and self.home_ned is not None:
                self._run_home()
        for limit in report.ended:
            if limit is Limit.LOSS_OF_CONTROL:
                continue        # its new reference restarts the watch at once: nothing to tell
            self._event(f"{limit.value} failsafe: back within the limit"
                        + ("; select a mode to clear it" if limit in self.limits.latched else ""))

    def enter_failsafe(self, reason: Failsafe, why: str, long: bool = True) -> None:
        """Zero output at once. A short stale state keeps the mode, flown again from where the
        vehicle is when fresh state returns (a hiccup of the state feed must not abort a survey);
        a long one (beyond FS_LINK_TMO) or a lost link aborts to SURFACE, latched: ArduPlane's
        short and long failsafes, PX4's loss delay."""
        if long:                 # a short stale state keeps the mode: a plan being built goes on too
            self._supersede(f"{reason.value} failsafe")
        if self.core.failsafe is not reason:
            kept = "" if long else (f"; {self.modes.mode.name} resumes if state is back within "
                                    f"{self.config.failsafes.link_timeout:g} s")
            self.emit(Event.critical(f"FAILSAFE {reason.value}: {why}; zero thrust and torque{kept}"))
        if long and self.modes.failsafe_hold is None:
            self._failsafe_mode(reason.value, FailsafeAction.SURFACE)
        self.core.set_failsafe(reason)

    def _recovered(self) -> None:
        """Fresh state after a stale/lost failsafe. After a long one the controller starts afresh
        and the failsafe's mode (SURFACE) is flown from where the vehicle is now. After a short
        one everything goes on as it was (reference, integrators, the join under way): a
        restarted join would cost seconds, and planning again could itself stall the loop
        past the stale timeout."""
        if self.modes.failsafe_hold in (Failsafe.STALE_STATE.value, Failsafe.LINK_LOST.value):
            self.core.reset()
            if self.modes.mode.flying:
                self._fly(self.modes.mode)
            self.modes.clear_failsafe()

    # -- the ground station's heartbeat --------------------------------------------------------------
    def gcs_lost(self, why: str) -> None:
        action = FailsafeAction(self.config.gcs.loss_action)
        self.emit(Event.critical(f"FAILSAFE gcs_lost: {why}; action {action.value}"))
        self._failsafe_mode("gcs_lost", action)

    def gcs_regained(self) -> None:
        self._event("GCS heartbeat regained")
        if self.modes.failsafe_hold == "gcs_lost":
            self.modes.clear_failsafe()

    # -- missions ---------------------------------------------------------------------------------------
    def _on_mission_change(self, what: str) -> str | None:
        """The runner installed a new mission or current item: while AUTO flies, fly it from here
        (a new mission that cannot be flown: LOITER). A plan being built of the mission replaced
        is never flown; a new current item re-plans the one being built from there."""
        if what == "mission":
            self._supersede("a new mission was accepted")
        elif self.planning is not None:
            planning = self.planning
            planning.first = self.runner.start_seq
            outcome = self._replan(planning)
            return outcome.reason or None
        if self.modes.mode is not Mode.AUTO:
            return None
        if not self.runner.items:
            return self._fly(Mode.AUTO)
        if what == "current":
            return self._plan_mission(self.runner.start_seq, start=False, prefix="New current item").reason or None
        self._plan_mission(0, start=False, prefix="WARNING new mission", on_fail="loiter")
        return None

    def _progress(self, ev: ProgressEvent) -> None:
        if ev.kind is ProgressKind.REACHED:
            self._event(f"mission item {ev.seq} reached")
        elif ev.kind is ProgressKind.MISSED:
            self.emit(Event.warning(f"WARNING mission item {ev.seq} missed (not within its acceptance radius); "
                                    "skipped"))
        elif ev.kind is ProgressKind.COMPLETE:
            self._mission_finished()
        self.emit(ev)

    def _mission_finished(self) -> None:
        """The plan already flies the end action (loiter at the last item, surface, or run home
        and loiter): only the mode changes, the reference goes on."""
        action = EndAction(self.runner.end_action or self.config.mission.end_action)
        decision = self.modes.mission_finished(action)
        if decision.accepted:
            self._event(f"{decision.reason}: mode {decision.mode.name}")

    # -- planning a mission ---------------------------------------------------------------------------
    def _plan_mission(self, first: int, *, start: bool, prefix: str, on_fail: str = "keep") -> Outcome:
        """Plan the mission in force from item `first`, starting at the vehicle; flown (and AUTO
        entered when `start`) once planned, unless superseded meanwhile. The answer is final when
        the planner is inline or the mission leaves the limits, else in progress."""
        outside = mission_fence_problem(self.runner.items, self.envelope(), self.runner.origin)
        if outside:
            return self._plan_failed(_Planning(first, self.runner.items, start, prefix, on_fail),
                                     f"the mission leaves the vehicle's limits: {outside}")
        self._supersede("a new plan was asked for")
        return self._replan(_Planning(first, self.runner.items, start, prefix, on_fail))

    def _replan(self, planning: _Planning) -> Outcome:
        """Submit `planning` from where the vehicle is now (again, when it was being built: the
        earlier result is then dropped); its answer, final or in progress."""
        xi, heading, t = self._pose()
        job = self.runner.job(planning.first, xi, heading, t, self.envelope(), self.home_ned, self._speed)
        self.planning = planning
        token = object()
        self._plan_token = token
        self.planner.submit(job, lambda result: self._planned(planning, token, result),
                            lambda fraction: self._plan_progress(planning, token, fraction))
        if planning.pending.outcome is not None:
            return planning.pending.outcome
        if planning.start:
            self._event(f"planning the mission from item {planning.first} ({len(planning.mission)} items); "
                        f"{self.modes.mode.name} meanwhile")
        return Outcome.in_progress(planning.pending)

    def _planned(self, planning: _Planning, token: object, result: MissionPlan | PlanError) -> None:
        """A plan is ready (or could not be made). Flown only if it is still the one wanted, of
        the mission in force, and (entering AUTO) AUTO may still be entered."""
        if self.planning is not planning or self._plan_token is not token:
            return                                   # superseded or re-submitted: never flown
        self.planning = None
        if isinstance(result, PlanError):
            self._plan_failed(planning, f"cannot plan the mission from here: {result}")
            return
        if self.runner.items is not planning.mission:
            self._plan_failed(planning, "the mission was replaced while it was planned")
            return
        if planning.start:
            decision = self.modes.check(Mode.AUTO, self.mission_valid())
            if not decision.accepted:
                self._plan_failed(planning, decision.reason)
                return
        elif self.modes.mode is not Mode.AUTO:
            self._plan_failed(planning, f"AUTO was left ({self.modes.mode.name}) while it was planned")
            return
        before = self.modes.mode
        self._guided_key = None
        self._goto = None
        self.core.retarget(self.runner.install(result), 0.0)
        if planning.start:
            self.modes.enter(decision)
            self._event(f"mode {before.name} -> AUTO")
        if planning.start or planning.prefix.startswith("Mission"):
            self.limits.acknowledge()
        planning.pending.finish(Outcome.ok())

    def _plan_progress(self, planning: _Planning, token: object, fraction: float) -> None:
        if self.planning is planning and self._plan_token is token:
            planning.pending.progress = fraction

    def _plan_failed(self, planning: _Planning, why: str) -> Outcome:
        """The answer to a plan that will not be flown; a new mission AUTO cannot fly: LOITER."""
        outcome = Outcome.refused(f"{planning.prefix}: {why}")
        if planning.on_fail == "loiter" and self.modes.mode is Mode.AUTO:
            self.modes.mission_unflyable()
            self._fly(Mode.LOITER)
            self.emit(Event.warning(f"{outcome.reason}; mode LOITER"))
        elif not planning.start and self.planner.background and not planning.prefix.startswith("Mission"):
            self.emit(Event.warning(f"WARNING {outcome.reason}; the plan flown goes on"))
        planning.pending.finish(outcome)
        return outcome

    def _supersede(self, why: str) -> None:
        """Drop the plan being built (its result will never be flown) and answer its request."""
        planning = self.planning
        if planning is None:
            return
        self.planning = None
        self._plan_token = None
        planning.pending.finish(Outcome.refused(f"{planning.prefix}: superseded while planning ({why})"))

    # -- helpers ----------------------------------------------------------------------------------------
    def _event(self, text: str) -> None:
        self.emit(Event(text))

    def _stale_reason(self) -> str | None:
        """None when the state is fresh enough to arm, else why not."""
        view, fs = self.view, self.config.failsafes
        if view.frame is None:
            return "no vehicle state received yet"
        if view.link_age() > fs.link_timeout:
            return f"no frame from the vehicle for {view.link_age():.1f} s"
        if not view.lockstep and view.state_age() > fs.stale_state_timeout:
            return f"vehicle state is {view.state_age():.2f} s old"
        if self.core.failsafe is not Failsafe.NONE and self.core.failsafe is not Failsafe.CONTROLLER:
            return f"failsafe {self.core.failsafe.value} active"
        return None

    def _failsafe_mode(self, why: str, action: FailsafeAction, hold: bool = True) -> Decision:
        before = self.modes.mode
        decision = self.modes.failsafe(why, action, hold=hold)
        if decision.accepted and decision.mode is not before:
            self._supersede(f"{why} failsafe")
            self._fly(decision.mode)
            self._event(f"mode {before.name} -> {decision.mode.name} ({why})")
        return decision

    def _pose(self) -> tuple[np.ndarray, float, float]:
        """(ξ NED, heading rad from north, vehicle time s) of the latest state."""
        f = self.view.frame
        return np.array(f.xi, dtype=float), float(quat_to_euler(np.asarray(f.q, dtype=float))[2]), f.time_usec * 1e-6

    def _fly(self, mode: Mode) -> str | None:
        """Point the core at the reference of `mode`, built from where the vehicle is now; a
        sentence when that cannot be done (the caller keeps the previous mode)."""
        core = self.core
        self._guided_key = None
        self._goto = None
        if mode is Mode.STANDBY:
            core.retarget(None, None)
            return None
        if self.view.frame is None:
            return "no vehicle state yet"
        xi, heading, t = self._pose()
        env = self.envelope()
        if mode is Mode.AUTO:
            if self.runner.items:        # resumed after a failsafe: re-planned, AUTO flies on meanwhile
                outcome = self._plan_mission(self.runner.start_seq, start=False, prefix="AUTO")
                return outcome.reason if not outcome.accepted and outcome.pending is None else None
            m = self.trajectory
            if m is None:
                return "no mission"
            core.retarget(m.reference, m.time_origin if m.time_origin is not None else t)
            return None
        if mode is Mode.LOITER or mode is Mode.GUIDED:     # GUIDED holds a loiter until a setpoint comes
            core.retarget(loiter_at(xi, heading, env, speed=self._speed, t0=t), 0.0)
            return None
        if mode is Mode.SURFACE:
            core.retarget(surface_from(xi, heading, env, speed=self._speed, t0=t), 0.0)
            return None
        return f"no reference for {mode.name}"
