"""In-process closed loop: the vehicle's control core against the simulator's vehicle, no
sockets. This is `auv paper`, `auv compare`, the tests' reference run and the campaigns' hot path.

It is the two-process lockstep flight without the transport: the simulated vehicle
(simulator.simulated_vehicle, the object inside `auv-sim`) publishes state frames at the
inner rate, the autopilot's ControlCore (autopilot.vehicle.core) answers each with an
ActuatorFrame (outer loop every inner_hz / control_hz frames, inner loop on every frame, or a
single-rate controller's step() at the outer rate), and the vehicle applies it through its
actuator limits for one period of RK4 at the physics rate. Rates come from the autopilot
configuration's [rates] and the simulator's default physics rate unless given.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from autopilot.config import DEFAULT_AUTOPILOT, Rates, load_autopilot_config
from autopilot.control.controller import DIAG_FIELDS, Measurement, TrackingController
from autopilot.control.params import ControllerParams, Limits
from autopilot.control.reference import CircleReference, Reference
from autopilot.geometry import euler_series, quat_to_rot
from autopilot.vehicle.core import ControlCore, Failsafe
from simulator.model import DEFAULT_PHYSICS_HZ, VehicleModel
from simulator.scenario import Scenario
from simulator.simulated_vehicle import SimulatedVehicle
from simulator.vehicle import VehicleParams


@dataclass
class RunRecord:
    """One run, one row per state frame answered (the columns of the autopilot's log too)."""

    name: str
    t: np.ndarray            # s
    xi: np.ndarray           # (N, 3) m, NED
    xi_r: np.ndarray         # (N, 3) m
    q: np.ndarray            # (N, 4)
    V: np.ndarray            # (N, 3) m/s body
    Omega: np.ndarray        # (N, 3) rad/s body
    thrust: np.ndarray       # (N,) N, applied (saturated)
    torque: np.ndarray       # (N, 3) N·m, applied
    flags: np.ndarray        # (N, 4) int8 saturation flags
    diag: np.ndarray         # (N, len(DIAG_FIELDS))
    thrust_max: float = 200.0
    torque_max: np.ndarray = field(default_factory=lambda: np.full(3, 160.0))
    diverged: bool = False   # the run stopped early on a non-finite state or command

    @property
    def err(self) -> np.ndarray:
        return np.linalg.norm(self.xi - self.xi_r, axis=1)

    @property
    def euler(self) -> np.ndarray:
        """(N, 3) roll, pitch, yaw (rad), yaw unwrapped."""
        R = np.stack([quat_to_rot(q) for q in self.q]) if len(self.q) else np.zeros((0, 3, 3))
        return euler_series(R)

    def diag_column(self, name: str) -> np.ndarray:
        return self.diag[:, DIAG_FIELDS.index(name)]


def reference_for(scenario: Scenario) -> Reference:
    spec = scenario.reference
    return CircleReference(radius=spec.radius, speed=spec.speed)


class Controller(Protocol):
    """What the loop needs of a controller: its initial state and a pure control tick
    (TrackingController, BaselineController and any profile behind autopilot.config.profiles)."""

    def initial_state(self): ...

    def step(self, state, meas: Measurement, ref, dt: float): ...


def as_controller(params: ControllerParams | Controller) -> Controller:
    """A controller object from ControllerParams (the paper's law) or an existing controller."""
    if isinstance(params, ControllerParams):
        return TrackingController(params)
    if callable(getattr(params, "step", None)) and callable(getattr(params, "initial_state", None)):
        return params
    raise TypeError(f"run_closed_loop needs ControllerParams or a controller with initial_state() "
                    f"and step(), got {type(params).__name__}")


@functools.lru_cache(maxsize=1)
def default_rates() -> Rates:
    """The shipped autopilot configuration's [rates] (what auv-autopilot flies by default)."""
    return load_autopilot_config(DEFAULT_AUTOPILOT).rates


def run_closed_loop(params: ControllerParams | Controller, vehicle: VehicleParams, scenario: Scenario,
                    duration: float | None = None, rates: Rates | None = None,
                    physics_hz: float = DEFAULT_PHYSICS_HZ, reference: Reference | None = None,
                    name: str | None = None) -> RunRecord:
    """Fly `params` (ControllerParams, or any controller object) on `vehicle` along `scenario`
    for `duration` s (default: the scenario's). One record row per state frame, i.e. per inner
    tick; the run stops early, `diverged`, on the core's controller failsafe (a non-finite
    command) or a non-finite vehicle state."""
    duration = scenario.duration if duration is None else duration
    rates = rates or default_rates()
    reference = reference or reference_for(scenario)
    controller = as_controller(params)
    limits = getattr(getattr(controller, "params", None), "limits", None) or \
        Limits(vehicle.thrust_max, np.asarray(vehicle.torque_max, dtype=float))
    label = name or getattr(controller, "law", None) or getattr(params, "law", type(controller).__name__)
    ratio = int(round(rates.inner_hz / rates.control_hz))
    if ratio < 1 or not math.isclose(ratio * rates.control_hz, rates.inner_hz):
        raise ValueError(f"inner_hz ({rates.inner_hz:g}) must be an integer multiple of control_hz "
                         f"({rates.control_hz:g})")
    sim = SimulatedVehicle(VehicleModel(vehicle), scenario, rates.inner_hz, physics_hz, lockstep=True)
    core = ControlCore(controller, reference, limits, time_origin=0.0)
    core.arm()
    dt_outer, dt_inner = 1.0 / rates.control_hz, 1.0 / rates.inner_hz
    n_ticks = int(round(duration * rates.inner_hz))
    xi_col, xi_r_col, q_col = np.zeros((n_ticks, 3)), np.zeros((n_ticks, 3)), np.zeros((n_ticks, 4))
    V_col, Om_col = np.zeros((n_ticks, 3)), np.zeros((n_ticks, 3))
    thrust_col, torque_col = np.zeros(n_ticks), np.zeros((n_ticks, 3))
    diag_col = np.zeros((n_ticks, len(DIAG_FIELDS)))
    flags = np.zeros((n_ticks, 4), dtype=np.int8)
    outer_tick, inner_tick, command, step = core.outer_tick, core.inner_tick, sim.command, sim.step
    diverged = False
    n = n_ticks
    outer_usec = 0
    for k in range(n_ticks):
        frame = sim.state_frame()
        if k % ratio == 0:
            outer_tick(frame, dt_outer)
            outer_usec = frame.time_usec
        result = inner_tick(frame, dt_inner, (frame.time_usec - outer_usec) * 1e-6)
        if core.failsafe is not Failsafe.NONE:
            diverged, n = True, k
            break
        u = command(result.frame)
        xi_col[k] = frame.xi
        xi_r_col[k] = result.reference.xi
        q_col[k] = frame.q
        V_col[k] = frame.V
        Om_col[k] = frame.Omega
        thrust_col[k] = u[0]
        torque_col[k] = u[1:4]
        diag_col[k] = result.diag.values
        flags[k] = result.command.flags
        step(u)
        if not sim.finite:
            diverged, n = True, k + 1
            break
    t = np.arange(n) * sim.period_us * 1e-6
    return RunRecord(name=label, t=t, xi=xi_col[:n], xi_r=xi_r_col[:n], q=q_col[:n], V=V_col[:n],
                     Omega=Om_col[:n], thrust=thrust_col[:n], torque=torque_col[:n], flags=flags[:n],
                     diag=diag_col[:n], thrust_max=float(limits.thrust_max),
                     torque_max=np.asarray(limits.torque_max, dtype=float), diverged=diverged)


def nominal_vehicle(params: ControllerParams, like: VehicleParams) -> VehicleParams:
    """A simulated vehicle that *is* the control model: diagonal, axisymmetric, r_G = 0,
    neutrally buoyant, with `like`'s rotational damping and actuator limits. On it the
    controller's only errors are sampling and integration (the paper's nominal case)."""
    m = params.model
    return like.with_(
        m=m.m, F_b=m.m * like.g - m.beta_gb, r_G=np.zeros(3),
        J0=np.diag(m.J), J_a=np.zeros((3, 3)),
        M_a=np.diag([m.m1 - m.m, m.m2 - m.m, m.m2 - m.m]),
        K_dl=np.array([m.k_dl1, m.k_dl2, m.k_dl2]), K_dq=np.array([m.k_dq1, m.k_dq2, m.k_dq2]))
