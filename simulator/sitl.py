"""The SITL vehicle: eq. (3) behind a vehicle-bus transport, in lockstep or on the wall clock.

The contract it implements is docs/sim-link.md. The loop owns the simulation clock:
simulation time is k · period exactly (integer microseconds), so time stamps never drift.

Lockstep: state k is published; the simulator advances to k + 1 only when the ActuatorFrame
with time_usec == state k's time_usec arrives. While it waits it re-sends state k every
`resend_interval` s of wall time, so a late autopilot or a lost datagram cannot deadlock it.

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

import numpy as np

from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.links.vehicle_bus import Transport
from simulator.model import DEFAULT_PHYSICS_HZ, VehicleModel
from simulator.scenario import Scenario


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
        if not (math.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise ValueError(f"rate must be a positive number of Hz, got {self.rate_hz}")
        if round(1e6 / self.rate_hz) < 1:
            raise ValueError(f"rate {self.rate_hz} Hz is above 1 MHz, the time stamps' resolution")
        if self.speed is not None and not (math.isfinite(self.speed) and self.speed > 0):
            raise ValueError(f"speed must be a positive factor or 'max', got {self.speed}")
        if self.speed is None and not self.lockstep:
            raise ValueError("speed 'max' needs --lockstep: in real time the wall clock sets the pace")
        if not self.physics_hz > 0:
            raise ValueError(f"physics rate must be > 0 Hz, got {self.physics_hz}")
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

    def __init__(self, model: VehicleModel, scenario: Scenario, transport: Transport,
                 config: SitlConfig, epoch: int | None = None,
                 status_out: TextIO | None = None):
        self.model = model
        self.scenario = scenario
        self.transport = transport
        self.config = config
        self.epoch = new_epoch() if epoch is None else epoch & 0xFF
        self.status_out = status_out or sys.stderr
        self.period_us = int(round(1e6 / config.rate_hz))
        self.dt = self.period_us * 1e-6
        self.n_sub = max(1, int(math.ceil(self.dt * config.physics_hz - 1e-9)))
        self.x = scenario.initial_state(model)
        self.k = 0
        self.stats = SitlStats()
        p = model.params
        self._scale = np.array([p.thrust_max, *p.torque_max], dtype=float)
        self._zero = np.zeros(4)
        self._u = self._zero

    # -- pieces -------------------------------------------------------------------------
    @property
    def time_usec(self) -> int:
        return self.k * self.period_us

    def state_frame(self) -> StateFrame:
        t = self.time_usec * 1e-6
        x = self.x
        nu = self.model.body_velocity(x, np.asarray(self.scenario.current.velocity_at(t), dtype=float))
        return StateFrame(time_usec=self.time_usec, epoch=self.epoch, xi=x[0:3], q=x[3:7],
                          V=nu[0:3], Omega=nu[3:6], lockstep=self.config.lockstep)

    def command(self, frame: ActuatorFrame) -> np.ndarray:
        """Normalised setpoint → physical input, through the actuators' limit; disarmed = 0."""
        if not frame.armed:
            return self._zero
        tq = frame.torque
        s = self._scale
        return self.model.limit(frame.thrust * s[0], (tq[0] * s[1], tq[1] * s[2], tq[2] * s[3]))

    def step(self, u: np.ndarray) -> None:
        """Advance one control period with u held (zero-order hold)."""
        v_f = self.scenario.current.velocity_at(self.time_usec * 1e-6)
        self.x = self.model.advance(self.x, u, np.asarray(v_f, dtype=float), self.dt, self.n_sub)
        self.k += 1

    def _done(self) -> bool:
        d = self.config.duration
        return d is not None and self.time_usec * 1e-6 >= d - 0.5e-6

    # -- loops --------------------------------------------------------------------------
    def run(self, stop: Callable[[], bool]) -> SitlStats:
        wall0 = time.monotonic()
        try:
            if self.config.lockstep:
                self._run_lockstep(stop, wall0)
            else:
                self._run_realtime(stop, wall0)
        finally:
            self.stats.steps = self.k
            self.stats.sim_time = self.time_usec * 1e-6
            self.stats.wall_time = time.monotonic() - wall0
            self.stats.extra = dict(getattr(self.transport, "stats", {}))
        return self.stats

    def _status(self, now: float, wall0: float) -> None:
        sim = self.time_usec * 1e-6
        wall = now - wall0
        xi = self.x[0:3]
        print(f"auv-sim: t={sim:.2f} s  wall={wall:.1f} s  x{sim / wall if wall > 0 else 0.0:.1f}  "
              f"xi=[{xi[0]:.2f} {xi[1]:.2f} {xi[2]:.2f}] m  resends={self.stats.resends}",
              file=self.status_out, flush=True)

    def _run_lockstep(self, stop: Callable[[], bool], wall0: float) -> None:
        cfg = self.config
        transport = self.transport
        send = transport.send
        recv = transport.recv
        status_next = wall0 + cfg.status_interval if cfg.status_interval else math.inf
        speed = cfg.speed
        frame = self.state_frame()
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
            self.step(self.command(answer))
            if speed is not None:
                lag = wall0 + self.time_usec * 1e-6 / speed - time.monotonic()
                if lag > 0:
                    time.sleep(lag)
            if now >= status_next:
                self._status(now, wall0)
                status_next = now + cfg.status_interval
            frame = self.state_frame()
            send(frame)
            sent_at = time.monotonic()

    def _run_realtime(self, stop: Callable[[], bool], wall0: float) -> None:
        cfg = self.config
        transport = self.transport
        wall_period = self.dt / cfg.speed
        status_next = wall0 + cfg.status_interval if cfg.status_interval else math.inf
        last_setpoint = -math.inf
        u = self._zero
        timed_out = True
        transport.send(self.state_frame())
        deadline = wall0 + wall_period
        while not stop():
            if self._done():
                return
            now = time.monotonic()
            answer = transport.recv(max(0.0, deadline - now)) if now < deadline else transport.recv(0.0)
            if isinstance(answer, ActuatorFrame):
                u = self.command(answer)
                last_setpoint = time.monotonic()
                timed_out = False
                continue
            now = time.monotonic()
            if now < deadline:
                continue
            if now - last_setpoint > cfg.actuator_timeout and not timed_out:
                timed_out = True
                self.stats.timeouts += 1
            self.step(self._zero if timed_out else u)
            transport.send(self.state_frame())
            deadline += wall_period
            if now - deadline > wall_period:
                # more than a period behind: count it and re-anchor rather than burst-catch-up
                self.stats.overruns += 1
                deadline = now + wall_period
            if now >= status_next:
                self._status(now, wall0)
                status_next = now + cfg.status_interval
