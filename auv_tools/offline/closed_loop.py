"""In-process closed loop: the autopilot's controller objects against the simulator's vehicle
objects, no sockets. This is `auv paper`, the tests' reference run and the campaigns' hot path.

The controller samples the state at each tick, commands are held for the control period
(zero-order hold) and the plant integrates eq. (3) with RK4 at the physics rate.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from numba import njit

from autopilot.control.controller import DIAG_FIELDS, Measurement, TrackingController
from autopilot.control.params import ControllerParams
from autopilot.control.reference import CircleReference, Reference
from autopilot.geometry import euler_series, quat_to_rot
from simulator.model import VehicleModel, _velocities
from simulator.scenario import Current, Scenario
from simulator.vehicle import VehicleParams


@dataclass
class RunRecord:
    """One run, sampled at the control ticks (the columns of the autopilot's log too)."""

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


@njit(cache=True)
def _observe(x, v_f, Minv6):
    """What the navigation reports, in one compiled call (the loop's per-tick Python calls are
    its cost, not the arithmetic): ξ, q, R, V (body, over ground), Ω."""
    _, Omega, V, R = _velocities(x, v_f, Minv6)
    return x[0:3].copy(), x[3:7].copy(), R, V, Omega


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


def run_closed_loop(params: ControllerParams | Controller, vehicle: VehicleParams, scenario: Scenario,
                    duration: float | None = None, control_hz: float = 100.0,
                    physics_hz: float = 100.0, reference: Reference | None = None,
                    name: str | None = None) -> RunRecord:
    """Run `params` (ControllerParams, or any controller object) against `vehicle` on `scenario`."""
    duration = scenario.duration if duration is None else duration
    reference = reference or reference_for(scenario)
    plant = VehicleModel(vehicle)
    controller = as_controller(params)
    limits = getattr(getattr(controller, "params", None), "limits", None)
    label = name or getattr(controller, "law", None) or getattr(params, "law", type(controller).__name__)
    dt = 1.0 / control_hz
    n_ticks = int(round(duration * control_hz))
    n_sub = max(1, int(math.ceil(dt * physics_hz - 1e-9)))
    v_f0 = np.asarray(scenario.current.velocity_at(0.0), dtype=float)
    x = plant.state_from(scenario.xi0, scenario.q0, quat_to_rot(scenario.q0).T @ scenario.v0,
                         scenario.Omega0, v_f0)
    state = controller.initial_state()
    cols = {k: np.zeros((n_ticks,) + s) for k, s in
            (("t", ()), ("xi", (3,)), ("xi_r", (3,)), ("q", (4,)), ("V", (3,)), ("Omega", (3,)),
             ("thrust", ()), ("torque", (3,)), ("diag", (len(DIAG_FIELDS),)))}
    flags = np.zeros((n_ticks, 4), dtype=np.int8)
    diverged = False
    n = n_ticks
    constant_current = type(scenario.current) is Current    # hoisted: one array for the whole run
    v_f = v_f0
    Minv6 = np.linalg.inv(vehicle.generalized_mass)
    xi_col, xi_r_col, q_col, V_col, Om_col = cols["xi"], cols["xi_r"], cols["q"], cols["V"], cols["Omega"]
    for k in range(n_ticks):
        t = k * dt
        if not constant_current:
            v_f = np.asarray(scenario.current.velocity_at(t), dtype=float)
        xi, q, R, V, Omega = _observe(x, v_f, Minv6)
        ref = reference.sample(t)
        try:
            command, state, diag = controller.step(state, Measurement(xi, R, V, Omega), ref, dt)
        except FloatingPointError:
            diverged, n = True, k
            break
        u = plant.limit(command.thrust, command.torque)
        xi_col[k] = xi
        xi_r_col[k] = ref.xi
        q_col[k] = q
        V_col[k] = V
        Om_col[k] = Omega
        cols["thrust"][k] = u[0]
        cols["torque"][k] = u[1:4]
        cols["diag"][k] = diag.values
        flags[k] = command.flags
        x = plant.advance(x, u, v_f, dt, n_sub)
        if not math.isfinite(x.sum()):
            diverged, n = True, k + 1
            break
    cols["t"][:n] = np.arange(n) * dt
    thrust_max = limits.thrust_max if limits is not None else vehicle.thrust_max
    torque_max = limits.torque_max if limits is not None else vehicle.torque_max
    return RunRecord(name=label, flags=flags[:n], thrust_max=float(thrust_max),
                     torque_max=np.asarray(torque_max, dtype=float), diverged=diverged,
                     **{k: v[:n] for k, v in cols.items()})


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
