"""The autopilot process's side of the ground segment: modes, arming and references.

`GcsBridge` implements `VehicleControl` for the GCS service on top of the running app: it
owns the mode machine, runs the pre-arm checks, turns a mode into the reference the control
core flies (starting where the vehicle is, at the vehicle time of the latest state), applies
new parameters to the controller, and fills telemetry snapshots. The service never touches
the control core; the core never sees MAVLink.
"""

from __future__ import annotations

import logging
import math
import time
from typing import TYPE_CHECKING

import numpy as np

from autopilot.config import AutopilotConfig
from autopilot.control.conditions import check_gain_conditions, max_admissible_speed
from autopilot.control.params import ControllerParams
from autopilot.config.profiles import controller_for
from autopilot.geometry import quat_to_euler
from autopilot.guidance import PlanError, guided_to, guided_velocity, loiter_at, surface_from
from autopilot.mission.plan import build_mission_plan
from autopilot.links.gcs.service import Outcome
from autopilot.links.gcs.telemetry import Snapshot
from autopilot.mission.items import GeodeticOrigin, Mission, mavlink2
from autopilot.mission.progress import MissionProgress, ProgressKind
from autopilot.mission.protocol import MissionProtocol
from autopilot.mission.store import MissionStore
from autopilot.mission.validation import validate
from autopilot.vehicle.core import Failsafe
from autopilot.vehicle.modes import Decision, EndAction, FailsafeAction, Mode, ModeMachine

if TYPE_CHECKING:
    from autopilot.runtime.app import AutopilotApp

log = logging.getLogger("auv.autopilot")
M = mavlink2
_POS_IGNORE = M.POSITION_TARGET_TYPEMASK_X_IGNORE | M.POSITION_TARGET_TYPEMASK_Y_IGNORE | M.POSITION_TARGET_TYPEMASK_Z_IGNORE
_VEL_IGNORE = M.POSITION_TARGET_TYPEMASK_VX_IGNORE | M.POSITION_TARGET_TYPEMASK_VY_IGNORE | M.POSITION_TARGET_TYPEMASK_VZ_IGNORE


class GcsBridge:
    def __init__(self, app: "AutopilotApp"):
        self.app = app
        self.modes = ModeMachine()
        self.home_ned: np.ndarray | None = None
        self._boot = time.monotonic()
        self._speed: float | None = None       # m/s set by DO_CHANGE_SPEED (None: the mission's)
        # missions over MAVLink (autopilot.mission): store, protocol, the plan flown and its progress
        self.store: MissionStore | None = None
        self.protocol: MissionProtocol | None = None
        self.items = Mission()                 # the accepted MAVLink mission (empty: none)
        self.start_seq = 0
        self.progress: MissionProgress | None = None
        self._guided_key: tuple | None = None   # the last GUIDED setpoint flown (repeats are ignored)
        self._goto: np.ndarray | None = None    # where the reference runs to (GUIDED position, RTL home)

    def make_mission_protocol(self, store_path, sysid: int, compid: int) -> MissionProtocol:
        """The mission developer's protocol on the persisted store; a mission accepted over MAVLink
        replaces the start-up TOML trajectory for AUTO."""
        self.store = MissionStore(store_path) if store_path is not None else None
        if self.store is not None:
            self.items = self.store.load()
            if self.store.load_error:
                self.app.event(f"WARNING {self.store.load_error}")
            elif self.items:
                self.app.event(f"mission of {len(self.items)} items loaded from {self.store.path}")
        self.protocol = MissionProtocol(self._validate, self.items, on_accept=self._on_accept,
                                        on_set_current=self._on_set_current, system_id=sysid, component_id=compid)
        return self.protocol

    @property
    def origin(self) -> GeodeticOrigin:
        g = self.config.geodetic
        return GeodeticOrigin(g.lat_deg, g.lon_deg, g.alt_m)

    def law_params(self) -> ControllerParams | None:
        """The paper-law parameters of the controller flown (the profile's, not config.controller's,
        when `tuned` flies); None for the baseline, which has no gain condition (38)."""
        params = getattr(self.app.core.controller, "params", None)
        return params if isinstance(params, ControllerParams) else None

    def envelope(self):
        params = self.law_params()
        return self.config.mission.limited_by(max_admissible_speed(params)) if params else self.config.mission

    def _validate(self, items):
        return validate(items, self.envelope(), self.origin)

    def _on_accept(self, mission: Mission) -> str | None:
        if self.store is not None:
            try:
                if mission:
                    self.store.save(mission)
                else:
                    self.store.clear()
            except OSError as exc:
                return f"cannot save the mission to {self.store.path}: {exc.strerror}"
        self.items = mission
        self.start_seq = 0
        if self.modes.mode is Mode.AUTO:          # a new mission while flying one: fly it from its start
            self._replan_or_loiter("new mission")
        return None

    def _on_set_current(self, seq: int) -> str | None:
        self.start_seq = seq
        if self.modes.mode is Mode.AUTO:
            return self._fly(Mode.AUTO)
        return None

    def _replan_or_loiter(self, why: str) -> None:
        problem = self._fly(Mode.AUTO) if self.items or self.app.mission else "no mission"
        if problem:
            self.modes.mode = Mode.LOITER
            self._fly(Mode.LOITER)
            self.app.event(f"WARNING {why}: {problem}; mode LOITER")

    # -- helpers -------------------------------------------------------------------------------
    @property
    def config(self) -> AutopilotConfig:
        return self.app.config

    def _now_vehicle(self) -> float | None:
        f = self.app.frame
        return f.time_usec * 1e-6 if f is not None else None

    def _fresh_state(self) -> str | None:
        """None when the state is fresh enough to arm, else why not."""
        app = self.app
        if app.frame is None:
            return "no vehicle state received yet"
        if app.link_watchdog.age() > app.opt.link_timeout:
            return f"no frame from the vehicle for {app.link_watchdog.age():.1f} s"
        if not app.opt.lockstep and app.stale_watchdog.age() > app.opt.stale_timeout:
            return f"vehicle state is {app.stale_watchdog.age():.2f} s old"
        if app.core.failsafe is not Failsafe.NONE and app.core.failsafe is not Failsafe.CONTROLLER:
            return f"failsafe {app.core.failsafe.value} active"
        return None

    def mission_valid(self) -> bool:
        return bool(self.items) or self.app.mission is not None

    def planned_speed(self) -> float | None:
        """The largest reference speed the vehicle is about to fly (for the gain conditions)."""
        speeds = []
        ref = self.app.core.reference
        if ref is not None:
            speeds.append(ref.max_speed)
        if self.app.mission is not None:
            speeds.append(self.app.mission.reference.max_speed)
        if self._speed is not None:
            speeds.append(self._speed)
        return max(speeds) if speeds else None

    # -- VehicleControl ---------------------------------------------------------------------------
    def max_ref_speed(self) -> float | None:
        return self.planned_speed()

    def arm(self) -> Outcome:
        problems = []
        stale = self._fresh_state()
        if stale:
            problems.append(stale)
        speed = self.planned_speed()
        params = self.law_params()
        if speed is not None and params is not None:
            problems += [f"{v.message} ({speed:g} m/s)" for v in check_gain_conditions(params, speed)]
        decision = self.modes.arm(problems)
        if not decision.accepted:
            return Outcome.of(False, f"Arm refused: {decision.reason}")
        if not self.app.core.armed:
            self.app.core.reset()
            self.app.core.arm()
            self.app.core.retarget(None, None)
            self.home_ned = np.array(self.app.frame.xi, dtype=float)
            self.app.event("armed (STANDBY): set a mode or start the mission")
        return Outcome.of(True)

    def disarm(self) -> Outcome:
        was = self.app.core.armed
        self.modes.disarm()
        self.app.core.disarm()
        self.app.core.retarget(None, None)
        if was:
            self.app.event("disarmed")
        return Outcome.of(True)

    def set_mode(self, mode: Mode) -> Outcome:
        before = self.modes.mode
        if mode.flying and self.app.frame is None:
            return Outcome.of(False, f"Mode refused: {mode.name} needs a vehicle state")
        decision = self.modes.request(mode, self.mission_valid())
        if not decision.accepted:
            return Outcome.of(False, f"Mode refused: {decision.reason}")
        if decision.mode is not before:
            problem = self._fly(decision.mode)
            if problem:
                self.modes.mode = before
                return Outcome.of(False, f"Mode refused: {problem}")
            self.app.event(f"mode {before.name} -> {decision.mode.name}")
        return Outcome.of(True)

    def mission_start(self, first: int) -> Outcome:
        """MAV_CMD_MISSION_START: AUTO from item `first` (from the start when AUTO is entered anew)."""
        if not self.mission_valid():
            return Outcome.of(False, "Mode refused: no mission to start")
        if self.items and not 0 <= first < len(self.items):
            return Outcome.of(False, f"Mission start refused: item {first} is not in the mission of {len(self.items)}")
        self.start_seq = first
        if self.modes.mode is Mode.AUTO:
            problem = self._fly(Mode.AUTO)
            return Outcome.of(problem is None, f"Mission start refused: {problem}" if problem else "")
        return self.set_mode(Mode.AUTO)

    def change_speed(self, speed: float) -> Outcome:
        if not math.isfinite(speed) or speed <= 0:
            return Outcome.of(False, f"Speed refused: {speed:g} m/s (need > 0)")
        params = self.law_params()
        limit = max_admissible_speed(params) if params else self.config.mission.max_speed
        if speed > limit:
            why = "(38)" if params else "the mission envelope"
            return Outcome.of(False, f"Speed refused: {speed:g} m/s exceeds {limit:.3g} m/s allowed by {why}")
        self._speed = speed
        self.app.event(f"speed set to {speed:g} m/s")
        if self._goto is not None and self.modes.mode in (Mode.GUIDED, Mode.LOITER):
            xi, heading, t = self._pose()       # a GUIDED position or RTL: on to the same point
            self.app.core.retarget(guided_to(xi, heading, self._goto, self.envelope(), speed=speed, t0=t), 0.0)
        elif self.modes.mode in (Mode.AUTO, Mode.LOITER, Mode.SURFACE):
            self._fly(self.modes.mode)          # replan from here at the new speed
        return Outcome.of(True)

    def return_to_launch(self) -> Outcome:
        """Run to the launch point (home) at its depth and loiter through it; shown as LOITER."""
        if self.home_ned is None or self.app.frame is None:
            return Outcome.of(False, "RTL refused: no home position yet")
        outcome = self.set_mode(Mode.LOITER)
        if outcome.result != M.MAV_RESULT_ACCEPTED:
            return outcome
        xi, heading, t = self._pose()
        self.app.core.retarget(guided_to(xi, heading, self.home_ned, self.envelope(), speed=self._speed, t0=t), 0.0)
        self._goto = np.array(self.home_ned, dtype=float)
        self.app.event("returning to launch")
        return outcome

    def guided_target(self, msg) -> Outcome:
        """SET_POSITION_TARGET_LOCAL_NED in GUIDED: a position (LOCAL_NED, or LOCAL_OFFSET_NED from
        here) → run there and loiter through it; else a velocity → hold that course and climb
        angle. Acceleration fields are not used: the builders make the reference smooth."""
        if self.modes.mode is not Mode.GUIDED:
            return Outcome.of(False, "GUIDED target ignored: not in GUIDED")
        if msg.coordinate_frame not in (M.MAV_FRAME_LOCAL_NED, M.MAV_FRAME_LOCAL_OFFSET_NED):
            return Outcome.of(False, f"GUIDED target ignored: frame {msg.coordinate_frame} (use LOCAL_NED)")
        mask = msg.type_mask
        xi, heading, t = self._pose()
        env = self.envelope()
        if not mask & _POS_IGNORE:
            target = np.array([msg.x, msg.y, msg.z], dtype=float)
            if msg.coordinate_frame == M.MAV_FRAME_LOCAL_OFFSET_NED:
                target = target + xi
            key = ("pos", *np.round(target, 2))
            build = lambda: guided_to(xi, heading, target, env, speed=self._speed, t0=t)  # noqa: E731
        elif not mask & _VEL_IGNORE:
            velocity = np.array([msg.vx, msg.vy, msg.vz], dtype=float)
            key = ("vel", *np.round(velocity, 3))
            build = lambda: guided_velocity(xi, heading, velocity, env, t0=t)  # noqa: E731
        else:
            return Outcome.of(False, "GUIDED target ignored: neither position nor velocity given")
        if not np.all(np.isfinite(key[1:])):
            return Outcome.of(False, "GUIDED target ignored: non-finite values")
        if key == self._guided_key:
            return Outcome.of(True)
        try:
            ref = build()
        except (PlanError, ValueError) as exc:
            return Outcome.of(False, f"GUIDED target refused: {exc}")
        self._guided_key = key
        self._goto = target if key[0] == "pos" else None
        self.app.core.retarget(ref, 0.0)
        return Outcome.of(True)

    def apply_config(self, config: AutopilotConfig) -> None:
        app = self.app
        # -- controller profile (CTL_PROFILE, only accepted disarmed): a new controller, fresh state
        old_profile = app.config.profile
        app.config = config
        if config.profile != old_profile:
            app.core.set_controller(controller_for(config))
            app.event(f"controller profile {old_profile} -> {config.profile}")
        else:
            app.core.set_params(controller_for(config))
        # -- end controller profile
        app.opt.stale_timeout = config.failsafes.stale_state_timeout
        app.opt.link_timeout = config.failsafes.link_timeout
        app.stale_watchdog.timeout = config.failsafes.stale_state_timeout
        app.link_watchdog.timeout = config.failsafes.link_timeout

    def gcs_lost(self, why: str) -> None:
        action = FailsafeAction(self.config.gcs.loss_action)
        self.app.event(f"FAILSAFE gcs_lost: {why}; action {action.value}")
        self._failsafe_mode("gcs_lost", action)

    def gcs_regained(self) -> None:
        self.app.event("GCS heartbeat regained")
        if self.modes.failsafe_hold == "gcs_lost":
            self.modes.clear_failsafe()

    # -- failsafes and mission end from the app ----------------------------------------------------
    def vehicle_failsafe(self, reason: Failsafe) -> None:
        """The core's failsafe fired: a controller fault disarms; a stale state or lost link
        aborts to SURFACE (flown once fresh state is back)."""
        if reason is Failsafe.CONTROLLER:
            self.modes.disarm()
            self.app.core.retarget(None, None)
            return
        self._failsafe_mode(reason.value, FailsafeAction.SURFACE)

    def vehicle_recovered(self) -> None:
        """Fresh state after a stale/lost failsafe: fly the current mode from where we are."""
        if self.modes.mode.flying:
            self._fly(self.modes.mode)
        if self.modes.failsafe_hold in (Failsafe.STALE_STATE.value, Failsafe.LINK_LOST.value):
            self.modes.clear_failsafe()

    def mission_finished(self) -> None:
        """The plan already flies the end action (loiter at the last item, surface, or run home
        and loiter): only the mode changes, the reference goes on."""
        action = EndAction(self.progress.plan.end_action if self.progress else self.config.mission.end_action)
        decision = self.modes.mission_finished(action)
        if decision.accepted:
            self.app.event(f"{decision.reason}: mode {decision.mode.name}")

    def on_state(self, frame) -> None:
        """Each accepted state: home at the first one, mission progress in AUTO."""
        if self.home_ned is None:
            self.home_ned = np.array(frame.xi, dtype=float)
        if self.progress is None or self.modes.mode is not Mode.AUTO:
            return
        gcs = self.app.gcs
        for ev in self.progress.update(frame.time_usec * 1e-6, frame.xi):
            if ev.kind is ProgressKind.REACHED:
                self.app.event(f"mission item {ev.seq} reached")
                if gcs is not None:
                    gcs.broadcast([M.MAVLink_mission_item_reached_message(ev.seq)])
            elif ev.kind is ProgressKind.MISSED:
                self.app.event(f"WARNING mission item {ev.seq} missed (not within its acceptance radius); skipped")
            elif ev.kind is ProgressKind.CURRENT:
                if self.protocol is not None:
                    self.protocol.current_seq = ev.seq
                if gcs is not None:
                    gcs.broadcast([self._mission_current()])
            elif ev.kind is ProgressKind.COMPLETE:
                self.mission_finished()
                if gcs is not None:
                    gcs.broadcast([self._mission_current()])

    def _mission_state(self) -> tuple[int, int, int]:
        """(seq, total, MISSION_STATE) for MISSION_CURRENT."""
        total = len(self.items)
        if not total:
            return 0, 0, M.MISSION_STATE_NO_MISSION
        if self.progress is None:
            return self.start_seq, total, M.MISSION_STATE_NOT_STARTED
        if self.progress.finished:
            return self.progress.current_seq, total, M.MISSION_STATE_COMPLETE
        state = M.MISSION_STATE_ACTIVE if self.modes.mode is Mode.AUTO else M.MISSION_STATE_PAUSED
        return self.progress.current_seq, total, state

    def _mission_current(self):
        seq, total, state = self._mission_state()
        return M.MAVLink_mission_current_message(seq, total, state, 0)

    def _failsafe_mode(self, why: str, action: FailsafeAction) -> Decision:
        before = self.modes.mode
        decision = self.modes.failsafe(why, action)
        if decision.accepted and decision.mode is not before:
            self._fly(decision.mode)
            self.app.event(f"mode {before.name} -> {decision.mode.name} ({why})")
        return decision

    # -- references ----------------------------------------------------------------------------------
    def _pose(self) -> tuple[np.ndarray, float, float]:
        """(ξ NED, heading rad from north, vehicle time s) of the latest state."""
        f = self.app.frame
        return np.array(f.xi, dtype=float), float(quat_to_euler(np.asarray(f.q, dtype=float))[2]), f.time_usec * 1e-6

    def _fly(self, mode: Mode) -> str | None:
        """Point the core at the reference of `mode`, built from where the vehicle is now; a
        sentence when that cannot be done (the caller keeps the previous mode)."""
        core = self.app.core
        self._guided_key = None
        self._goto = None
        if mode is Mode.STANDBY:
            core.retarget(None, None)
            return None
        if self.app.frame is None:
            return "no vehicle state yet"
        xi, heading, t = self._pose()
        env = self.envelope()
        if mode is Mode.AUTO:
            if self.items:
                try:
                    plan = build_mission_plan(self.items, env, xi, heading, origin=self.origin, home=self.home_ned,
                                              t0=t, start_seq=self.start_seq, speed=self._speed)
                except PlanError as exc:
                    return f"cannot plan the mission from here: {exc}"
                self.progress = MissionProgress(plan)
                if self.protocol is not None:
                    self.protocol.current_seq = self.progress.current_seq
                core.retarget(plan.reference, 0.0)
                return None
            m = self.app.mission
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

    # -- telemetry -------------------------------------------------------------------------------------
    def snapshot(self) -> Snapshot:
        app = self.app
        core = app.core
        f = app.frame
        r = core.last_result
        fs = core.failsafe is not Failsafe.NONE or self.modes.failsafe_hold is not None
        s = Snapshot(time_boot_ms=int((time.monotonic() - self._boot) * 1e3) & 0xFFFFFFFF,
                     mode=self.modes.mode, armed=core.armed, critical=fs, home_ned=self.home_ned)
        s.mission_seq, s.mission_total, s.mission_state = self._mission_state()
        if f is not None:
            s.xi, s.q, s.V, s.Omega, s.time_usec = f.xi, f.q, f.V, f.Omega, f.time_usec
        if r is not None:
            lim = core.limits
            s.actuators = np.concatenate([[r.command.thrust / lim.thrust_max],
                                          np.asarray(r.command.torque) / np.asarray(lim.torque_max)])
            flags = np.asarray(r.command.flags)
            s.named["sat"] = float(sum(1 << i for i in range(len(flags)) if flags[i] != 0))
            if r.reference is not None:
                s.ref_xi, s.ref_v, s.ref_a = r.reference.xi, r.reference.v, r.reference.a
                if f is not None:
                    s.named["xi_err"] = float(np.linalg.norm(np.asarray(f.xi) - r.reference.xi))
            if r.diag is not None:
                s.named["alpha_r"] = r.diag["alpha_r"]
        stats = app.scheduler.stats()
        s.named["late_p99"] = float(max(st.lateness_p99 for st in stats) * 1e6)
        s.named["overruns"] = float(sum(st.overruns for st in stats))
        c = app.state_input.counters
        s.drop_rate = c.lost / max(1, c.lost + c.accepted)
        s.errors_comm = c.invalid + int(app.transport.stats.get("malformed", 0)) if app.transport else c.invalid
        return s
