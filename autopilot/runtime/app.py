"""The autopilot process: vehicle link, scheduler, control core, failsafes and the tick log.

Everything here is the edge around the pure core (autopilot.vehicle.core): it reads state
frames from the transport (asyncio add_reader on its fd), lets the scheduler run the outer
and inner loops (on state arrivals in lockstep, on wall-clock deadlines in real time),
answers with actuator frames, watches the timeouts on the right clocks, and logs each tick.

Timeouts: `stale_state` on the clock in use (the vehicle's time stamps in lockstep, the wall
clock in real time); `link_lost` always on the wall clock (in lockstep the vehicle's time
stops with the link, so only the wall clock can tell).
"""

from __future__ import annotations

import asyncio
import json
import logging
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from autopilot.config import AutopilotConfig
from autopilot.control.conditions import check_gain_conditions
from autopilot.control.controller import TrackingController
from autopilot.config.profiles import controller_for
from autopilot.control.reference import CircleReference
from autopilot.links.factory import open_transport
from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.vehicle_bus import Transport
from autopilot.mission.trajectory_file import TrajectoryMission
from autopilot.links.gcs.link import GcsLink, Tlog
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.service import GcsService
from autopilot.runtime.clock import LockstepClock, WallClock, Watchdog
from autopilot.runtime.gcs_bridge import GcsBridge
from autopilot.runtime.scheduler import LockstepScheduler, RealTimeScheduler, Tick
from autopilot.runtime.tick_log import FAILSAFE_CODES, TickLogWriter
from autopilot.vehicle.core import ControlCore, Failsafe, TickResult
from autopilot.vehicle.modes import Mode
from autopilot.vehicle.state_input import StateInput, Verdict

log = logging.getLogger("auv.autopilot")


@dataclass
class AppOptions:
    vehicle_link: str
    transport: str = "mavlink"
    lockstep: bool = False
    vehicle_id: int = 1
    arm: bool = False
    log_path: Path | None = None
    status_interval: float = 1.0       # s wall between status lines on stdout (0: none)
    duration: float | None = None      # s of vehicle time after which the process exits
    stale_timeout: float = 0.25        # s on the clock in use
    link_timeout: float = 1.0          # s wall
    events: list[str] = field(default_factory=list)
    # ground segment (docs/gcs.md)
    gcs_urls: list[str] = field(default_factory=lambda: ["udpout:127.0.0.1:14550"])
    sysid: int | None = None           # MAVLink system id toward the GCS (default: vehicle_id)
    compid: int = 1                    # MAV_COMP_ID_AUTOPILOT1: MAVSDK only takes component 1 as an autopilot
    tlog_path: Path | None = None
    params_path: Path | None = None    # where PARAM_SET values persist (None: not saved)
    mission_store: Path | None = None  # where a mission accepted over MAVLink persists (None: not saved)


class AutopilotApp:
    def __init__(self, config: AutopilotConfig, mission: TrajectoryMission | None, options: AppOptions,
                 param_table: ParamTable | None = None):
        self.config, self.mission, self.opt = config, mission, options
        controller = controller_for(config)          # [controller] profile / --profile / CTL_PROFILE
        params = controller.params
        self.core = ControlCore(controller, mission.reference if mission else None,
                                params.limits, mission.time_origin if mission else 0.0)
        self.state_input = StateInput(period=config.rates.control_dt)
        self.wall = WallClock()
        if options.lockstep:
            self.clock = LockstepClock()
            self.scheduler = LockstepScheduler(self.clock)
        else:
            self.clock = self.wall
            self.scheduler = RealTimeScheduler(self.wall)
        self.scheduler.add("outer", config.rates.control_dt, self._outer)
        self.scheduler.add("inner", 1.0 / config.rates.inner_hz, self._inner)
        self.link_watchdog = Watchdog(self.wall, options.link_timeout)
        self.stale_watchdog = Watchdog(self.clock, options.stale_timeout)
        self.transport: Transport | None = None
        self.frame: StateFrame | None = None       # latest accepted state
        self._answered_usec: int | None = None
        self._last_answer: ActuatorFrame | None = None
        self._outer_time = 0.0
        self._log: TickLogWriter | None = None
        self._stop = asyncio.Event()
        self._fd: int | None = None
        self._status_ticks = 0
        self._last_failsafe = Failsafe.NONE
        self._work_start: float | None = None   # perf_counter at the start of this tick's work
        self.exit_code = 0
        # -- ground segment: modes start in STANDBY (no reference) until armed and told to fly
        self.params = param_table if param_table is not None else ParamTable(config)
        self.bridge = GcsBridge(self)
        self.gcs: GcsService | None = None
        self._gcs_links: list[GcsLink] = []
        self._gcs_fds: dict[int, GcsLink] = {}
        self._tlog: Tlog | None = None
        self._arm_pending = options.arm
        self.core.retarget(None, None)
        # -- end ground segment
        if mission is not None and isinstance(controller, TrackingController):
            for v in check_gain_conditions(params, mission.reference.max_speed):
                self.event(f"WARNING {v.message} ({mission.reference.max_speed:g} m/s)")

    # -- events ---------------------------------------------------------------------------
    def event(self, text: str) -> None:
        """An operator-visible event: a log line now, a STATUSTEXT once a GCS link exists."""
        self.opt.events.append(text)
        log.warning(text) if text.startswith(("WARNING", "FAILSAFE")) else log.info(text)
        if self.gcs is not None:
            self.gcs.statustext(text)

    # -- frames in ------------------------------------------------------------------------
    def _on_readable(self) -> None:
        transport = self.transport
        while True:
            frame = transport.recv(0.0)
            if frame is None:
                break
            if isinstance(frame, StateFrame):
                self._on_state(frame)
        fd = transport.fileno()
        if fd != self._fd:  # tcpin: the listening socket became the accepted connection
            self._watch(fd)

    def _watch(self, fd: int | None) -> None:
        loop = asyncio.get_running_loop()
        if self._fd is not None:
            loop.remove_reader(self._fd)
        self._fd = fd
        if fd is not None:
            loop.add_reader(fd, self._on_readable)

    def _on_state(self, frame: StateFrame) -> None:
        verdict, frame = self.state_input.classify(frame)
        if frame is None:
            return
        self.link_watchdog.feed()
        if verdict is Verdict.DUPLICATE:
            if self.opt.lockstep and self._last_answer is not None and self._answered_usec == frame.time_usec:
                self._send(self._last_answer)   # the vehicle did not get our answer: repeat it
            return
        t = frame.time_usec * 1e-6
        if verdict is Verdict.NEW_EPOCH:
            self.event(f"vehicle clock restarted (epoch {frame.epoch}); controller and mission clock reset")
            self.core.reset()
            if self.opt.lockstep:
                self.scheduler.new_epoch(t)
            self.stale_watchdog.reset()
        elif self.opt.lockstep and self.frame is not None and \
                t - self.frame.time_usec * 1e-6 > self.opt.stale_timeout:
            self._enter_failsafe(Failsafe.STALE_STATE, f"state gap of {t - self.frame.time_usec * 1e-6:.3f} s")
        self.frame = frame
        self.stale_watchdog.feed()
        self.bridge.on_state(frame)
        if self.core.failsafe in (Failsafe.STALE_STATE, Failsafe.LINK_LOST):
            self.event(f"fresh state again: leaving the {self.core.failsafe.value} failsafe")
            self.core.failsafe = Failsafe.NONE
            self.core.reset()
            self.bridge.vehicle_recovered()
        if self._arm_pending:          # --arm: arm at the first state, into AUTO if a mission is loaded
            self._arm_pending = False
            outcome = self.bridge.arm()
            if outcome.reason:
                self.event(outcome.reason)
            elif self.mission is not None:
                outcome = self.bridge.set_mode(Mode.AUTO)
                if outcome.reason:
                    self.event(outcome.reason)
        if self.opt.lockstep:
            self.scheduler.notify_state(t)
            if self._answered_usec != frame.time_usec:
                # No loop was due at this frame: answer with the held command (zero-order hold).
                held = self._last_answer or self.core.zero(frame).frame
                self._answer(frame, ActuatorFrame(frame.time_usec, held.thrust, held.torque, held.armed), None)
            if self.opt.duration is not None and t >= self.opt.duration - 1e-9:
                self._stop.set()

    # -- loops ----------------------------------------------------------------------------
    def _outer(self, tick: Tick) -> None:
        if self.frame is None or self._stale():
            return
        self._work_start = time.perf_counter()
        self.core.outer_tick(self.frame, tick.dt)
        self._outer_time = tick.now

    def _inner(self, tick: Tick) -> None:
        frame = self.frame
        if frame is None:
            return
        if self._work_start is None:
            self._work_start = time.perf_counter()
        if self._stale():
            self._enter_failsafe(Failsafe.STALE_STATE, f"no fresh state for {self.stale_watchdog.age():.3f} s")
        result = self.core.inner_tick(frame, tick.dt, since_outer=max(0.0, tick.now - self._outer_time))
        if self.core.failsafe is Failsafe.CONTROLLER and self._last_failsafe is not Failsafe.CONTROLLER:
            self.event("FAILSAFE controller produced a non-finite command: zero thrust and torque until re-armed")
            self.bridge.vehicle_failsafe(Failsafe.CONTROLLER)
        self._last_failsafe = self.core.failsafe
        self._answer(frame, result.frame, result, tick)

    def _stale(self) -> bool:
        return (not self.opt.lockstep) and self.stale_watchdog.expired()

    def _enter_failsafe(self, reason: Failsafe, why: str) -> None:
        if self.core.failsafe is not reason:
            self.event(f"FAILSAFE {reason.value}: {why}; zero thrust and torque")
            self.bridge.vehicle_failsafe(reason)
        self.core.set_failsafe(reason)

    # -- frames out -----------------------------------------------------------------------
    def _send(self, frame: ActuatorFrame) -> None:
        try:
            self.transport.send(frame)
        except OSError as exc:
            log.debug("send failed: %s", exc)

    def _answer(self, state: StateFrame, out: ActuatorFrame, result: TickResult | None,
                tick: Tick | None = None) -> None:
        self._send(out)
        self._answered_usec = state.time_usec
        self._last_answer = out
        self._status_ticks += 1
        if self._log is not None and result is not None:
            self._write_row(state, result, tick)
        self._work_start = None

    def _write_row(self, s: StateFrame, r: TickResult, tick: Tick | None) -> None:
        row = self._log.row
        row[0] = s.time_usec * 1e-6
        row[1:4] = s.xi
        row[4:7] = r.reference.xi if r.reference is not None else np.nan
        row[7:11] = s.q
        row[11:14] = s.V
        row[14:17] = s.Omega
        row[17] = r.command.thrust
        row[18:21] = r.command.torque
        row[21:25] = r.command.flags
        row[25] = float(self.core.active)
        row[26] = FAILSAFE_CODES[self.core.failsafe.value]
        stats = self.scheduler.stats()[1]
        # work is wall time on either clock: in lockstep the vehicle clock stands still meanwhile
        row[27] = (time.perf_counter() - self._work_start) * 1e6 if self._work_start is not None else 0.0
        row[28] = (tick.now - tick.deadline) * 1e6 if tick is not None else 0.0
        row[29] = stats.overruns
        row[30] = stats.missed
        c = self.state_input.counters
        row[31:35] = (c.lost, c.duplicate, c.out_of_order, c.invalid)
        row[35:] = r.diag.values if r.diag is not None else np.nan
        self._log.commit()

    # -- wall-clock housekeeping ------------------------------------------------------------
    async def _housekeeping(self) -> None:
        last_status = time.monotonic()
        last_zero = 0.0
        while not self._stop.is_set():
            await asyncio.sleep(0.05)
            if self.transport is not None and self.link_watchdog.age() > 0.2:
                # A silent link never wakes the reader, and the transport sends its keep-alive
                # (MAVLink HEARTBEAT, 1 Hz) from recv: poll it, so a udpin vehicle that starts
                # after us (or restarts) learns our address.
                self._on_readable()
            if self.link_watchdog.expired():
                self._enter_failsafe(Failsafe.LINK_LOST, f"no frame from the vehicle for {self.link_watchdog.age():.2f} s")
                if self.frame is not None and time.monotonic() - last_zero > 0.1:
                    self._send(ActuatorFrame(self.frame.time_usec, 0.0, np.zeros(3), self.core.armed))
                    last_zero = time.monotonic()
            now = time.monotonic()
            if self.opt.status_interval > 0 and now - last_status >= self.opt.status_interval:
                self._print_status(now - last_status)
                last_status = now

    def _print_status(self, elapsed: float) -> None:
        r = self.core.last_result
        f = self.frame
        status = {
            "t": round(f.time_usec * 1e-6, 3) if f else None,
            "err": (round(float(np.linalg.norm(f.xi - r.reference.xi)), 4)
                    if f is not None and r is not None and r.reference is not None else None),
            "thrust": round(r.command.thrust, 1) if r else None,
            "torque": [round(float(v), 1) for v in r.command.torque] if r else None,
            "rate_hz": round(self._status_ticks / elapsed, 1),
            "armed": self.core.armed, "mode": self.bridge.modes.mode.name, "active": self.core.active,
            "failsafe": self.core.failsafe.value,
            "frames": self.state_input.counters.as_dict(),
            "link": dict(self.transport.stats) if self.transport else {},
            "loops": {s.name: {"overruns": s.overruns, "missed": s.missed,
                               "late_p99_us": round(s.lateness_p99 * 1e6, 1)} for s in self.scheduler.stats()},
        }
        self._status_ticks = 0
        print(json.dumps(status), flush=True)

    # -- life cycle -----------------------------------------------------------------------------
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._stop.set)
        self._warm_up()
        self.transport = open_transport(self.opt.transport, self.opt.vehicle_link, "autopilot",
                                        vehicle_id=self.opt.vehicle_id)
        if self.opt.log_path is not None:
            self._log = TickLogWriter(self.opt.log_path, {
                "name": self.mission.name if self.mission else "standby",
                "law": getattr(self.core.controller, "law", None) or self.core.controller.params.law,
                "profile": self.config.profile, "config": self.config.source,
                "thrust_max": self.config.controller.limits.thrust_max,
                "torque_max": list(map(float, self.config.controller.limits.torque_max)),
                "control_hz": self.config.rates.control_hz, "lockstep": self.opt.lockstep,
                "transport": self.opt.transport})
        self._open_gcs()
        self._watch(self.transport.fileno())
        self.event(f"autopilot up: {self.opt.transport} {self.opt.vehicle_link}, "
                   f"{'lockstep' if self.opt.lockstep else 'real time'}, "
                   f"{self.config.rates.control_hz:g}/{self.config.rates.inner_hz:g} Hz outer/inner, "
                   f"profile {self.config.profile}, mission {self.mission.name if self.mission else 'none'}")
        tasks = [asyncio.create_task(self._housekeeping()), asyncio.create_task(self._gcs_loop())]
        if not self.opt.lockstep:
            tasks.append(asyncio.create_task(self.scheduler.run()))
            if self.opt.duration is not None:
                tasks.append(asyncio.create_task(self._stop_after(self.opt.duration)))
        try:
            await self._stop.wait()
        finally:
            self.scheduler.stop()
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            self._shutdown()
        return self.exit_code

    def _warm_up(self) -> None:
        """Run the control law once on a dummy state before the link opens, so loading the
        compiled kernels does not stall the first real frames (the vehicle would re-send)."""
        dummy = StateFrame(0, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]),
                           np.zeros(3))
        controller = self.core.controller
        controller.step(controller.initial_state(), self.core.measurement(dummy),
                        self.core.reference.sample(0.0) if self.core.reference else
                        CircleReference().sample(0.0), self.config.rates.control_dt)

    # -- ground segment: GCS links on the wall clock (docs/gcs.md) ------------------------------
    def _open_gcs(self) -> None:
        sysid = self.opt.sysid if self.opt.sysid is not None else self.opt.vehicle_id
        if self.opt.tlog_path is not None:
            self._tlog = Tlog(self.opt.tlog_path)
        self._gcs_links = [GcsLink(url, sysid, self.opt.compid, self._tlog) for url in self.opt.gcs_urls]
        self.gcs = GcsService(self._gcs_links, self.config, self.params, self.bridge, sysid=sysid,
                              compid=self.opt.compid, params_path=self.opt.params_path,
                              mission=self.bridge.make_mission_protocol(self.opt.mission_store, sysid,
                                                                        self.opt.compid))
        for link in self._gcs_links:
            self._watch_gcs(link)

    def _watch_gcs(self, link: GcsLink) -> None:
        loop = asyncio.get_running_loop()
        for fd, known in list(self._gcs_fds.items()):
            if known is link:
                loop.remove_reader(fd)
                del self._gcs_fds[fd]
        fd = link.fileno()
        if fd is not None:
            self._gcs_fds[fd] = link
            loop.add_reader(fd, self._on_gcs_readable, link)

    def _on_gcs_readable(self, link: GcsLink) -> None:
        now = time.monotonic()
        for msg in link.receive():
            self.gcs.handle(link, msg, now)
        if link.fileno() not in self._gcs_fds:      # tcpin: the listener became the connection
            self._watch_gcs(link)

    async def _gcs_loop(self) -> None:
        """Heartbeat, telemetry, GCS-loss and protocol timeouts: wall clock, 100 Hz polling."""
        while not self._stop.is_set():
            self.gcs.poll(time.monotonic())
            if self._tlog is not None:
                self._tlog.flush()
            await asyncio.sleep(0.01)

    def _close_gcs(self) -> None:
        loop = asyncio.get_running_loop()
        for fd in self._gcs_fds:
            loop.remove_reader(fd)
        self._gcs_fds.clear()
        self.gcs = None
        for link in self._gcs_links:
            link.close()
        if self._tlog is not None:
            self._tlog.close()
    # -- end ground segment ------------------------------------------------------------------------

    async def _stop_after(self, seconds: float) -> None:
        await asyncio.sleep(seconds)
        self._stop.set()

    def _shutdown(self) -> None:
        if self.frame is not None:
            self._send(ActuatorFrame(self.frame.time_usec, 0.0, np.zeros(3), False))
        if self._fd is not None:
            asyncio.get_running_loop().remove_reader(self._fd)
        if self.transport is not None:
            self.transport.close()
        if self._log is not None:
            self._log.close()
        self._close_gcs()
        if self.opt.status_interval > 0:
            self._print_status(max(1e-9, self.opt.status_interval))
        c = self.state_input.counters
        self.event(f"autopilot down: {c.accepted} frames, {c.lost} lost, {c.duplicate} duplicate, "
                   f"{c.out_of_order} out of order, {c.invalid} invalid")

