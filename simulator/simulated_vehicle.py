"""The simulated vehicle without a transport: a vehicle's dynamics stepped one state period at a time.

This is the vehicle side of the bus contract (docs/sim-link.md) as plain calls. `auv-sim`
(simulator.sitl) puts a transport around it; the in-process closed loop
(auv_tools.offline.closed_loop) calls it directly. Both therefore fly the same vehicle code:
the same time stamps, the same velocity over ground, the same actuator limits, the same RK4.

    frame = vehicle.state_frame()      state k, time k · period (integer µs)
    u = vehicle.command(answer)        ActuatorFrame (normalised) → the dynamics' physical input, limited
    vehicle.step(u)                    one period with u held (zero-order hold) → state k + 1
"""

from __future__ import annotations

import math

import numpy as np

from autopilot.frames import ActuatorFrame, StateFrame
from simulator.dynamics import Dynamics
from simulator.model import DEFAULT_PHYSICS_HZ
from simulator.scenario import Scenario


def check_rates(rate_hz: float, physics_hz: float) -> None:
    """Raise ValueError, in a sentence, unless the state and physics rates can be simulated."""
    if not (math.isfinite(rate_hz) and rate_hz > 0):
        raise ValueError(f"rate must be a positive number of Hz, got {rate_hz}")
    if round(1e6 / rate_hz) < 1:
        raise ValueError(f"rate {rate_hz} Hz is above 1 MHz, the time stamps' resolution")
    if not (math.isfinite(physics_hz) and physics_hz > 0):
        raise ValueError(f"physics rate must be > 0 Hz, got {physics_hz}")


class SimulatedVehicle:
    """One vehicle of `model` (any dynamics plug-in, simulator.dynamics) on `scenario`, publishing state at `rate_hz` and integrating at
    `physics_hz` (at least one RK4 step per period). Simulation time is k · period_us exactly,
    so time stamps never drift; the current is sampled at the start of each period and held."""

    def __init__(self, model: Dynamics, scenario: Scenario, rate_hz: float,
                 physics_hz: float = DEFAULT_PHYSICS_HZ, epoch: int = 0, lockstep: bool = False):
        check_rates(rate_hz, physics_hz)
        self.model = model
        self.scenario = scenario
        self.epoch = epoch & 0xFF
        self.lockstep = lockstep
        self.period_us = int(round(1e6 / rate_hz))
        self.dt = self.period_us * 1e-6
        self.n_sub = max(1, int(math.ceil(self.dt * physics_hz - 1e-9)))
        self.x = scenario.initial_state(model)
        self.k = 0

    @property
    def time_usec(self) -> int:
        return self.k * self.period_us

    @property
    def finite(self) -> bool:
        """Whether the state is still a number (a diverged run is not)."""
        return math.isfinite(self.x.sum())

    def warm_up(self) -> None:
        """Compile (or load from numba's cache) what a period runs, on a throwaway copy of the
        state, before the clock starts. Otherwise the first step after the first published
        state does it: 6 s on a cold cache (a first run after an install or an edit), long
        enough for the autopilot's stale-state and link-loss failsafes; 12 ms on a warm one."""
        self.model.advance(self.x.copy(), self.zero_input(), self.current(), self.dt, self.n_sub)
        self.model.body_velocity(self.x, self.current())

    def current(self) -> np.ndarray:
        """v_f (m/s, NED) at the start of the present period."""
        return np.asarray(self.scenario.current.velocity_at(self.time_usec * 1e-6), dtype=float)

    def state_frame(self) -> StateFrame:
        """State k as the navigation reports it: ξ, q, V (body, over ground), Ω."""
        x = self.x
        nu = self.model.body_velocity(x, self.current())
        return StateFrame(time_usec=self.time_usec, epoch=self.epoch, xi=x[0:3], q=x[3:7],
                          V=nu[0:3], Omega=nu[3:6], lockstep=self.lockstep)

    def command(self, frame: ActuatorFrame) -> np.ndarray:
        """Normalised setpoint → physical input, through the actuators' limit; disarmed = 0."""
        return self.model.command(frame)

    def zero_input(self) -> np.ndarray:
        """The input of actuators without a setpoint (signal loss, not yet commanded)."""
        return self.model.zero_input()

    def step(self, u: np.ndarray) -> None:
        """Advance one period with u held; the state array is replaced, never written in place,
        so frames already handed out keep their values."""
        self.x = self.model.advance(self.x, u, self.current(), self.dt, self.n_sub)
        self.k += 1
