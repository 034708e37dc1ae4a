"""The autopilot process: it wires the pieces together and runs them on one event loop.

    vehicle bus ──▶ VehicleLink ──▶ Supervisor.on_state ──▶ scheduler ──▶ ControlLoops ──▶ ControlCore
                       ▲  (frames validated, lockstep answers)      (outer, inner)        │
                       └──────────────────────── actuator frame ◀──────────────────────────┘
    GCS links ◀──▶ GroundSegment (GcsService) ──requests──▶ Supervisor ──events──▶ log, STATUSTEXT

Clocks: in lockstep the loops tick on the vehicle's time stamps (the arrivals of state frames);
in real time on wall-clock deadlines. The stale-state timeout runs on the clock in use, the
link timeout always on the wall clock (in lockstep the vehicle's time stops with the link, so
only the wall clock can tell). Nothing here decides anything: the rules are the supervisor's,
the arithmetic the core's.
"""

from __future__ import annotations

import asyncio
import logging
import math
import signal
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np

from autopilot.config import AutopilotConfig
from autopilot.control.conditions import check_gain_conditions
from autopilot.control.controller import TrackingController
from autopilot.control.reference import CircleReference
from autopilot.frames import StateFrame
from autopilot.links.factory import open_transport
from autopilot.links.faults import FaultSpec
from autopilot.links.gcs.link import DEFAULT_GCS_URL
from autopilot.links.gcs.params import ParamTable
from autopilot.links.gcs.signing import SigningSetup
from autopilot.mission.items import GeodeticOrigin
from autopilot.mission.planning import InlinePlanner
from autopilot.mission.progress import ProgressEvent
from autopilot.mission.runner import MissionRunner
from autopilot.mission.store import MissionStore
from autopilot.mission.trajectory_file import TrajectoryMission
from autopilot.requests import Event, Severity
from autopilot.runtime import realtime
from autopilot.runtime.boot import BootReport
from autopilot.runtime.clock import LockstepClock, WallClock
from autopilot.runtime.ground import GroundSegment
from autopilot.runtime.loops import ControlLoops
from autopilot.runtime.planner_pool import ProcessPlanner
from autopilot.runtime.scheduler import LockstepScheduler, lockstep_deadline
from autopilot.runtime.status import StatusPrinter
from autopilot.runtime.tick_log import TickLogWriter
from autopilot.runtime.vehicle_link import VehicleLink
from autopilot.vehicle.core import ControlCore
from autopilot.vehicle.state_input import StateInput
from autopilot.vehicle.supervisor import Supervisor

log = logging.getLogger("auv.autopilot")
PLANNER_WARM_WAIT = 10.0      # s the loops wait at start for the planning worker's warm-up plan
HOUSEKEEPING_PERIOD = 0.05    # s wall: link polling while silent, link-lost zeros, status lines
SILENT_POLL_AFTER = 0.2       # s wall without a frame after which housekeeping polls the link
ZERO_PERIOD = 0.1             # s wall between zero frames while the link is lost


WARMING_UP = "loading the control kernels"
"""The autopilot's line before `warm_up`: what a launcher waits on while a cold cache compiles."""


def warm_up(controller, reference, limits, dt: float, lockstep: bool) -> None:
    """Run one frame of the path the loops will run, on a throwaway core and a dummy state: the
    state check, then outer and inner apart (the real-time loops; step() inside for a
    single-rate law), and in lockstep also both in one call, as at a frame where both are due.
    The tests' one-time compilation (tests/conftest.py) runs it too."""
    dummy = StateFrame(0, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
    StateInput(period=dt).classify(dummy)
    core = ControlCore(controller, reference, limits)
    core.arm()
    core.outer_tick(dummy, dt)
    core.inner_tick(dummy, dt)
    if lockstep:
        lockstep_deadline(0.0, 0.0, 0, dt, math.nan)
        core.outer_inner_tick(dummy, dt, dt)

@dataclass
class AppOptions:
    vehicle_link: str
    transport: str = "mavlink"
    faults: FaultSpec | None = None    # injected into what we send on the vehicle bus (tests, RELIABILITY.md)
    zenoh_config: Path | None = None   # Zenoh's own configuration (authentication) under the session
    lockstep: bool = False
    busy_poll: bool = False            # spin on the vehicle link instead of sleeping (one core; fastest lockstep)
    poll_window: float = 0.0           # s, lockstep: poll the vehicle link this long after a state before sleeping
    vehicle_id: int = 1
    arm: bool = False
    log_path: Path | None = None
    status_interval: float = 1.0       # s wall between status lines on stdout (0: none)
    duration: float | None = None      # s of vehicle time after which the process exits
    # ground segment (docs/gcs.md)
    gcs_urls: list[str] = field(default_factory=lambda: [DEFAULT_GCS_URL])
    sysid: int | None = None           # MAVLink system id toward the GCS (default: vehicle_id)
    compid: int = 1                    # MAV_COMP_ID_AUTOPILOT1: MAVSDK only takes component 1 as an autopilot
    tlog_path: Path | None = None
    signing: SigningSetup | None = None  # MAVLink 2 signing on the GCS links (None: off)
    params_path: Path | None = None    # where PARAM_SET values persist (None: not saved)
    mission_store: Path | None = None  # where a mission accepted over MAVLink persists (None: not saved)
    boot: BootReport | None = None     # what the start found (runtime/boot.py): the GCS greeting


class AutopilotApp:
    def __init__(self, config: AutopilotConfig, mission: TrajectoryMission | None, options: AppOptions,
                 param_table: ParamTable | None = None, *,
                 controller_for: Callable[[AutopilotConfig], object]):
        """`controller_for(config)`: the controller of a parameter set, from profiles loaded
        once at start (autopilot.config.profiles.load_profiles): never a file read on the loop."""
        self.config, self.mission, self.opt = config, mission, options
        self.sysid = options.sysid if options.sysid is not None else options.vehicle_id
        self.params = param_table if param_table is not None else ParamTable(config)
        self.ground: GroundSegment | None = None
        self._stop = asyncio.Event()
        self.exit_code = 0
        controller = controller_for(config)          # [controller] profile / --profile / CTL_PROFILE
        self.core = ControlCore(controller, None, controller.params.limits)
        self.wall = WallClock()
        if options.lockstep:
            clock = LockstepClock()
            self.scheduler = LockstepScheduler(clock)
        else:
            clock = self.wall
            self.scheduler, timer_warning = realtime.scheduler(config.realtime, self.wall)
            if timer_warning is not None:
                log.warning(timer_warning)
        fs = config.failsafes
        self.link = VehicleLink(StateInput(period=config.rates.control_dt), self.wall, clock,
                                lockstep=options.lockstep, link_timeout=fs.link_timeout,
                                stale_timeout=fs.stale_state_timeout,
                                poll_window=0.0 if options.busy_poll else options.poll_window)
        g = config.geodetic
        store = MissionStore(options.mission_store) if options.mission_store is not None else None
        self.runner = MissionRunner(store, lambda: self.supervisor.envelope(),
                                    GeodeticOrigin(g.lat_deg, g.lon_deg, g.alt_m),
                                    system_id=self.sysid, component_id=options.compid)
        # Lockstep plans inline (the flight stays deterministic); real time in a worker process,
        # started and warmed now, so a MISSION_START does not stall the loops (docs/RELIABILITY.md).
        self.planner = InlinePlanner() if options.lockstep else ProcessPlanner(config.mission, config.realtime.cpu)
        self.supervisor = Supervisor(self.core, self.link, config, self.runner, controller_for, self.emit,
                                     trajectory=mission, arm_at_start=options.arm, planner=self.planner)
        self.loops = ControlLoops(self.core, self.supervisor, self.link, self.scheduler)
        self.scheduler.add("outer", config.rates.control_dt, self.loops.outer)
        self.scheduler.add("inner", 1.0 / config.rates.inner_hz, self.loops.inner)
        if options.lockstep:        # a frame where both loops are due: one compiled call for both
            self.scheduler.fuse("outer", "inner", self.loops.outer_inner)
        self.link.on_state = self._on_state
        self.link.hold = lambda frame: self.core.zero(frame).frame
        if options.lockstep:
            self.link.on_lockstep = self.scheduler.notify_state
        self.status = StatusPrinter(self.supervisor, self.link, self.scheduler, options.status_interval,
                                    gcs=lambda: self.ground.link_stats() if self.ground is not None else {})
        boot = options.boot or BootReport()
        loaded = self.runner.load()
        for event in [*boot.problems, *loaded]:
            self.emit(event)
        summary = boot.summary(len(self.runner.items), arm=options.arm)
        self.emit(summary)
        #: what each GCS link is told at its first GCS HEARTBEAT and on PARAM_REQUEST_LIST
        self.greeting = (summary, *boot.problems, *(e for e in loaded if e.severity <= Severity.WARNING))
        if mission is not None and isinstance(controller, TrackingController):
            for v in check_gain_conditions(controller.params, mission.reference.max_speed):
                self.emit(Event.warning(f"WARNING {v.message} ({mission.reference.max_speed:g} m/s)"))

    # -- events and parameters --------------------------------------------------------------------
    def emit(self, event: Event | ProgressEvent) -> None:
        """An event from the vehicle: a log line now, and to the GCS links once they are open."""
        if isinstance(event, Event):
            (log.warning if event.severity <= Severity.WARNING else log.info)(event.text)
        if self.ground is not None:
            self.ground.publish(event)

    def _on_params(self, config: AutopilotConfig) -> None:
        """An accepted PARAM_SET: the controller and the failsafe timeouts follow."""
        self.config = config
        self.supervisor.apply_config(config)
        self.link.set_timeouts(config.failsafes.link_timeout, config.failsafes.stale_state_timeout)

    def _on_state(self, frame: StateFrame, new_epoch: bool, gap: float | None) -> None:
        t = frame.time_usec * 1e-6
        if new_epoch and self.opt.lockstep:
            self.scheduler.new_epoch(t)
        self.supervisor.on_state(frame, new_epoch=new_epoch, gap=gap)
        if self.opt.lockstep and self.opt.duration is not None and t >= self.opt.duration - 1e-9:
            self._stop.set()

    # -- wall-clock housekeeping ------------------------------------------------------------------
    async def _housekeeping(self) -> None:
        last_zero = 0.0
        while not self._stop.is_set():
            await asyncio.sleep(HOUSEKEEPING_PERIOD)
            await self.scheduler.after_tick(HOUSEKEEPING_PERIOD)  # the status line: in the slack after a tick
            if self.link.link_age() > SILENT_POLL_AFTER:
                self.link.poll()
            now = time.monotonic()
            if self.supervisor.check_link() and now - last_zero > ZERO_PERIOD:
                self.link.send_zero(self.core.armed)
                last_zero = now
            if self.status.due(now):
                self.status.print(now)

    # -- life cycle -----------------------------------------------------------------------------------
    async def run(self) -> int:
        loop = asyncio.get_running_loop()
        for sig in (signal.SIGINT, signal.SIGTERM):
            loop.add_signal_handler(sig, self._stop.set)
        self._warm_up()
        if isinstance(self.planner, ProcessPlanner):
            self.planner.wait_warm(PLANNER_WARM_WAIT)
        self.link.attach(open_transport(self.opt.transport, self.opt.vehicle_link, "autopilot",
                                        vehicle_id=self.opt.vehicle_id, faults=self.opt.faults,
                                        zenoh_config=self.opt.zenoh_config, busy_poll=self.opt.busy_poll,
                                        poll_window=self.link.poll_window))
        if self.opt.log_path is not None:
            self.loops.log = TickLogWriter(self.opt.log_path, self._log_meta())
        self.ground = GroundSegment(self.opt.gcs_urls, self.config, self.params, self.supervisor, self.link,
                                    self.scheduler, self._on_params, sysid=self.sysid, compid=self.opt.compid,
                                    params_path=self.opt.params_path, tlog_path=self.opt.tlog_path,
                                    signing=self.opt.signing)
        self.ground.service.greeting = self.greeting
        self.ground.watch()
        if not self.opt.busy_poll:
            self.link.watch()
        poll = f", poll window {self.link.poll_window * 1e6:g} us" if self.link.poll_window else ""
        self.emit(Event(f"autopilot up: {self.opt.transport} {self.opt.vehicle_link}, "
                        f"{'lockstep' if self.opt.lockstep else 'real time'}"
                        f"{', busy-polled' if self.opt.busy_poll else ''}{poll}, "
                        f"{self.config.rates.control_hz:g}/{self.config.rates.inner_hz:g} Hz outer/inner, "
                        f"profile {self.config.profile}, mission {self.mission.name if self.mission else 'none'}"
                        + (f", faults {self.opt.faults}" if self.opt.faults else "")))
        tasks = [asyncio.create_task(self._housekeeping()), asyncio.create_task(self.ground.run(self._stop))]
        if self.opt.busy_poll:
            tasks.append(asyncio.create_task(self.link.spin(self._stop)))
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

    def _log_meta(self) -> dict:
        controller = self.core.controller
        return {"name": self.mission.name if self.mission else "standby",
                "law": getattr(controller, "law", None) or controller.params.law,
                "profile": self.config.profile, "config": self.config.source,
                "thrust_max": self.config.controller.limits.thrust_max,
                "torque_max": list(map(float, self.config.controller.limits.torque_max)),
                "control_hz": self.config.rates.control_hz, "lockstep": self.opt.lockstep,
                "transport": self.opt.transport}

    def _warm_up(self) -> None:
        """Compile or load the kernels before the link opens (`warm_up`): that must not stall
        the first real frames (the vehicle would re-send). Said first, since on a cold cache it
        takes minutes with nothing else to show (sitl_pair's start-up wait allows for it)."""
        self.emit(Event(f"{WARMING_UP} (numba caches them; the first start after an install or an edit "
                        f"compiles them, which takes minutes)"))
        reference = self.mission.reference if self.mission is not None else CircleReference()
        warm_up(self.core.controller, reference, self.core.limits, self.config.rates.control_dt, self.opt.lockstep)

    async def _stop_after(self, seconds: float) -> None:
        await asyncio.sleep(seconds)
        self._stop.set()

    def _shutdown(self) -> None:
        self.link.send_zero(False)
        self.planner.close()
        self.link.close()
        if self.loops.log is not None:
            self.loops.log.close()
        if self.ground is not None:
            self.ground.close()
            self.ground = None
        if self.opt.status_interval > 0:
            self.status.print(time.monotonic())
        c = self.link.state_input.counters
        self.emit(Event(f"autopilot down: {c.accepted} frames, {c.lost} lost, {c.duplicate} duplicate, "
                        f"{c.out_of_order} out of order, {c.invalid} invalid"))

