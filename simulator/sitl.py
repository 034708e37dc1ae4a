"""The SITL vehicle: a vehicle's dynamics behind a vehicle-bus transport, in lockstep or on the wall clock.

The contract it implements is docs/sim-link.md. The vehicle itself (state frames, actuator
limits, RK4 over one period) is simulator.simulated_vehicle.SimulatedVehicle, the same object
the in-process closed loop flies; this module adds the transport and the pacing. Simulation
time is k · period exactly (integer microseconds), so time stamps never drift.

Lockstep: state k is published; the simulator advances to k + 1 only when the ActuatorFrame
with time_usec == state k's time_usec arrives. While it waits it re-sends state k every
`resend_interval` s of wall time, so a late autopilot or a lost datagram cannot deadlock it.
A transport that can tell when the autopilot is there (Zenoh) is waited for before state 0.

Real time: the loop steps on the wall clock (scaled by `speed`), applies the latest setpoint
whatever time it answers, and zeroes the actuators when none has arrived for
`actuator_timeout` s of wall time, as an ESC would.
"""

from __future__ import annotations

import math
import random
import sys
import time
from dataclasses import dataclass, field
from typing import Callable, TextIO

from autopilot.frames import ActuatorFrame
from autopilot.links.vehicle_bus import Transport
from simulator.dynamics import Dynamics
from simulator.model import DEFAULT_PHYSICS_HZ
from simulator.scenario import Scenario
from simulator.simulated_vehicle import SimulatedVehicle, check_rates

PEER_POLL = 1e-3    # s between two looks for the autopilot before a lockstep's first state


@dataclass(frozen=True)
class SitlConfig:
    rate_hz: float = 100.0              # Hz, state publication = control period
    lockstep: bool = False
    speed: float | None = None          # simulated s per wall s; None = as fast as possible (lockstep only)
    physics_hz: float = DEFAULT_PHYSICS_HZ
    actuator_timeout: float = 0.5       # s wall, real time only: zero the actuators after this silence
    duration: float | None = None       # s simulated; None = until stopped
    resend_interval: float = 0.1        # s wall, lockstep: re-send the unanswered state this often
    status_interval: float | None = None  # s wall between status lines; None = none

    def __post_init__(self):
        check_rates(self.rate_hz, self.physics_hz)
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive factor or 'max', got {self.speed}")
        if self.speed is None and not self.lockstep:
            raise ValueError("speed 'max' needs --lockstep: in real time the wall clock sets the pace")
        if not self.actuator_timeout > 0:
            raise ValueError(f"actuator timeout must be > 0 s, got {self.actuator_timeout}")
        if self.duration is not None and not self.duration > 0:
            raise ValueError(f"duration must be > 0 s, got {self.duration}")


@dataclass
class SitlStats:
    steps: int = 0
    sim_time: float = 0.0
    wall_time: float = 0.0
    resends: int = 0            # lockstep: unanswered state re-sent
    stale: int = 0              # setpoints answering an earlier state (duplicates, late)
    future: int = 0             # setpoints with a time_usec never published in this epoch
    timeouts: int = 0           # real time: actuators zeroed after a silence
    overruns: int = 0           # real time: steps started more than one period late
    extra: dict[str, int] = field(default_factory=dict)


def new_epoch() -> int:
    """A random reset_counter per process start, so the autopilot sees a restart even when
    the new simulation time repeats the old one."""
    return random.SystemRandom().randrange(256)


class Sitl:
    """One simulated vehicle on one transport. `run(stop)` returns when `stop()` is true,
    the duration is reached, or the transport fails."""

    def __init__(self, model: Dynamics, scenario: Scenario, transport: Transport,
                 config: SitlConfig, epoch: int | None = None,
                 status_out: TextIO | None = None):
        self.transport = transport
        self.config = config
        self.vehicle = SimulatedVehicle(model, scenario, config.rate_hz, config.physics_hz,
                                        epoch=new_epoch() if epoch is None else epoch,
                                        lockstep=config.lockstep)
        self.epoch = self.vehicle.epoch
        self.status_out = status_out or sys.stderr
        self.stats = SitlStats()

    def _done(self) -> bool:
        d = self.config.duration
        return d is not None and self.vehicle.time_usec * 1e-6 >= d - 0.5e-6

    # -- loops --------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool]) -> SitlStats:
        self.vehicle.warm_up()
        if self.config.lockstep:
            self._wait_for_peer(stop)
        wall0 = time.monotonic()
        try:
            if self.config.lockstep:
                self._run_lockstep(stop, wall0)
            else:
                self._run_realtime(stop, wall0)
        finally:
            self.stats.steps = self.vehicle.k
            self.stats.sim_time = self.vehicle.time_usec * 1e-6
            self.stats.wall_time = time.monotonic() - wall0
            self.stats.extra = dict(getattr(self.transport, "stats", {}))
        return self.stats

    def _wait_for_peer(self, stop: Callable[[], bool]) -> None:
        """Lockstep: send the first state once the autopilot is there to get it (over Zenoh, once
        its subscriber has matched) rather than into the void and again every resend interval
        until it connects; the loop's wall time, and so its speed, starts with the exchange."""
        while not self.transport.matched() and not stop():
            time.sleep(PEER_POLL)

    def _status(self, now: float, wall0: float) -> None:
        sim = self.vehicle.time_usec * 1e-6
        wall = now - wall0
        xi = self.vehicle.x[0:3]
        print(f"auv-sim: t={sim:.2f} s  wall={wall:.1f} s  x{sim / wall if wall > 0 else 0.0:.1f}  "
              f"xi=[{xi[0]:.2f} {xi[1]:.2f} {xi[2]:.2f}] m  resends={self.stats.resends}",
              file=self.status_out, flush=True)

    def _run_lockstep(self, stop: Callable[[], bool], wall0: float) -> None:
        cfg = self.config
        vehicle = self.vehicle
        transport = self.transport
        send = transport.send
        recv = transport.recv
        status_next = wall0 + cfg.status_interval if cfg.status_interval else math.inf
        speed = cfg.speed
        if stop():                  # while it waited for the autopilot
            return
        frame = vehicle.state_frame()
        send(frame)
        sent_at = time.monotonic()
        while not stop():
            if self._done():
                return
            answer = recv(cfg.resend_interval)
            now = time.monotonic()
            if answer is None or not isinstance(answer, ActuatorFrame):
                if now - sent_at >= cfg.resend_interval:
                    send(frame)
                    sent_at = now
                    self.stats.resends += 1
                continue
            if answer.time_usec != frame.time_usec:
                if answer.time_usec < frame.time_usec:
                    self.stats.stale += 1
                else:
                    self.stats.future += 1
                if now - sent_at >= cfg.resend_interval:
                    send(frame)
                    sent_at = now
                    self.stats.resends += 1
                continue
            vehicle.step(vehicle.command(answer))
            if speed is not None:
                lag = wall0 + vehicle.time_usec * 1e-6 / speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            if now >= status_next:
                self._status(now, wall0)
                status_next = now + cfg.status_interval
            frame = vehicle.state_frame()
            send(frame)
            sent_at = time.monotonic()

    def _run_realtime(self, stop: Callable[[], bool], wall0: float) -> None:
        cfg = self.config
        vehicle = self.vehicle
        transport = self.transport
        wall_period = vehicle.dt / cfg.speed
        status_next = wall0 + cfg.status_interval if cfg.status_interval else math.inf
        last_setpoint = -math.inf
        zero = vehicle.zero_input()
        u = zero
        timed_out = True
        transport.send(vehicle.state_frame())
        deadline = wall0 + wall_period
        while not stop():
            if self._done():
                return
            now = time.monotonic()
            answer = transport.recv(max(0.0, deadline - now)) if now < deadline else transport.recv(0.0)
            if isinstance(answer, ActuatorFrame):
                u = vehicle.command(answer)
                last_setpoint = time.monotonic()
                timed_out = False
                continue
            now = time.monotonic()
            if now < deadline:
                continue
            if now - last_setpoint > cfg.actuator_timeout and not timed_out:
                timed_out = True
                self.stats.timeouts += 1
            vehicle.step(zero if timed_out else u)
            transport.send(vehicle.state_frame())
            deadline += wall_period
            if now - deadline > wall_period:
                # more than a period behind: count it and re-anchor rather than burst-catch-up
                self.stats.overruns += 1
                deadline = now + wall_period
            if now >= status_next:
                self._status(now, wall0)
                status_next = now + cfg.status_interval
