"""In-process closed loop: the vehicle's control core against the simulator's vehicle, no
sockets. This is `auv paper`, `auv compare`, the tests' reference run and the campaigns' hot path.

It is the two-process lockstep flight without the transport: the simulated vehicle
(simulator.simulated_vehicle, the object inside `auv-sim`) publishes a state frame per inner
period; the autopilot's per-frame code answers it as `auv-autopilot --lockstep` does
(StateInput, the lockstep scheduler's outer and inner loops, ControlCore: outer()/inner(), or
a single-rate controller's step() at the outer rate); the vehicle applies the ActuatorFrame
through its actuator limits for one period of RK4 at the physics rate. Rates are the
autopilot configuration's [rates] and the simulator's default physics rate unless given.
Over Zenoh (float64 on the wire) the two-process flight reproduces this run bit for bit
(tests/sitl/test_autopilot_process.py).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import Protocol, Sequence

import numpy as np

from autopilot.config import DEFAULT_AUTOPILOT, Rates, load_autopilot_config
from autopilot.control.controller import DIAG_FIELDS, Measurement, TrackingController
from autopilot.control.params import ControllerParams, Limits
from autopilot.control.reference import CircleReference, Reference
from autopilot.geometry import euler_series, quat_to_rot_series
from autopilot.frames import StateFrame
from autopilot.runtime.clock import LockstepClock
from autopilot.runtime.scheduler import LockstepScheduler, Tick
from autopilot.vehicle.core import ControlCore, Failsafe, TickResult
from autopilot.vehicle.state_input import StateInput
from simulator.dynamics import model_for
from simulator.model import DEFAULT_PHYSICS_HZ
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
    thrust: np.ndarray       # (N,) N, commanded after the autopilot's saturation (the log's)
    torque: np.ndarray       # (N, 3) N·m, likewise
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
        return euler_series(quat_to_rot_series(np.ascontiguousarray(self.q, dtype=float)))

    def diag_column(self, name: str) -> np.ndarray:
        return self.diag[:, DIAG_FIELDS.index(name)]


def reference_for(scenario: Scenario) -> Reference:
    spec = scenario.reference
    return CircleReference(radius=spec.radius, speed=spec.speed, origin=spec.start)


class Controller(Protocol):
    """What the control core needs of a controller: its initial state and a pure control tick
    (TrackingController, BaselineController and any profile behind autopilot.config.profiles).
    One that also has outer()/inner() runs multi-rate, as on the vehicle."""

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


class LockstepAutopilot:
    """What `auv-autopilot --lockstep` does with each state frame, without the transport, the
    ground segment and the log (autopilot/runtime: its frame handling and its outer and inner
    loop callbacks): validate the frame (StateInput), let the lockstep scheduler run the loops
    that are due on it (outer, then inner, dt from their deadlines; both in one compiled call
    at a frame where both are due), and answer with the
    control core's ActuatorFrame. Armed from the start, flying `reference` from vehicle time 0."""

    def __init__(self, controller: Controller, reference: Reference, limits: Limits, rates: Rates):
        self.core = ControlCore(controller, reference, limits, time_origin=0.0)
        self.core.arm()
        self.state_input = StateInput(period=rates.control_dt)
        self.scheduler = LockstepScheduler(LockstepClock())
        self.scheduler.add("outer", rates.control_dt, self._outer)
        self.scheduler.add("inner", 1.0 / rates.inner_hz, self._inner)
        self.scheduler.fuse("outer", "inner", self._outer_inner)
        self._frame: StateFrame | None = None
        self._outer_time = 0.0
        self._result: TickResult | None = None

    def _outer(self, tick: Tick) -> None:
        self.core.outer_tick(self._frame, tick.dt)
        self._outer_time = tick.now

    def _inner(self, tick: Tick) -> None:
        self._result = self.core.inner_tick(self._frame, tick.dt, max(0.0, tick.now - self._outer_time))

    def _outer_inner(self, t: float, outer_dt: float, inner_deadline: float, inner_dt: float) -> None:
        self._result = self.core.outer_inner_tick(self._frame, outer_dt, inner_dt)
        self._outer_time = t

    def answer(self, frame: StateFrame) -> tuple[StateFrame | None, TickResult | None]:
        """(the frame as the controller saw it, the inner tick's result); (None, None) for a
        frame StateInput dropped. When no loop was due at this frame (state rate above the
        inner rate) the last result is the answer, held, as the autopilot holds it."""
        _, frame = self.state_input.classify(frame)
        if frame is None:
            return None, None
        self._frame = frame
        self.scheduler.notify_state(frame.time_usec * 1e-6)
        return frame, self._result


def run_closed_loop(params: ControllerParams | Controller, vehicle: VehicleParams, scenario: Scenario,
                    duration: float | None = None, rates: Rates | None = None,
                    physics_hz: float = DEFAULT_PHYSICS_HZ, reference: Reference | None = None,
                    name: str | None = None,
                    retargets: Sequence[tuple[float, Reference]] = ()) -> RunRecord:
    """Fly `params` (ControllerParams, or any controller object) on `vehicle` along `scenario`
    for `duration` s (default: the scenario's): the simulated vehicle publishes a state frame
    per inner period, the LockstepAutopilot answers it, the vehicle applies the answer for one
    period. One record row per frame; the run stops early, `diverged`, on the core's
    controller failsafe (a non-finite command) or a non-finite vehicle state. `retargets`:
    (t, reference) pairs, a mode change or a new mission mid-flight: from vehicle time t the
    core flies `reference` from its own t = 0 (ControlCore.retarget, as the supervisor does);
    the record's error is then measured against it."""
    duration = scenario.duration if duration is None else duration
    rates = rates or default_rates()
    reference = reference or reference_for(scenario)
    controller = as_controller(params)
    limits = getattr(getattr(controller, "params", None), "limits", None) or \
        Limits(vehicle.thrust_max, np.asarray(vehicle.torque_max, dtype=float))
    label = name or getattr(controller, "law", None) or getattr(params, "law", type(controller).__name__)
    sim = SimulatedVehicle(model_for(vehicle), scenario, rates.inner_hz, physics_hz, lockstep=True)
    autopilot = LockstepAutopilot(controller, reference, limits, rates)
    core = autopilot.core
    n_ticks = int(round(duration * rates.inner_hz))
    xi_col, xi_r_col, q_col = np.zeros((n_ticks, 3)), np.zeros((n_ticks, 3)), np.zeros((n_ticks, 4))
    V_col, Om_col = np.zeros((n_ticks, 3)), np.zeros((n_ticks, 3))
    thrust_col, torque_col = np.zeros(n_ticks), np.zeros((n_ticks, 3))
    diag_col = np.zeros((n_ticks, len(DIAG_FIELDS)))
    flags = np.zeros((n_ticks, 4), dtype=np.int8)
    answer, command, step = autopilot.answer, sim.command, sim.step
    diverged = False
    n = n_ticks
    pending = sorted(retargets, key=lambda r: r[0])
    for k in range(n_ticks):
        while pending and k * sim.period_us * 1e-6 >= pending[0][0] - 1e-9:
            t_new, ref_new = pending.pop(0)
            core.retarget(ref_new, k * sim.period_us * 1e-6)
        frame, result = answer(sim.state_frame())
        if result is None or core.failsafe is not Failsafe.NONE:
            diverged, n = True, k
            break
        cmd = result.command
        xi_col[k] = frame.xi
        xi_r_col[k] = result.reference.xi
        q_col[k] = frame.q
        V_col[k] = frame.V
        Om_col[k] = frame.Omega
        thrust_col[k] = cmd.thrust
        torque_col[k] = cmd.torque
        flags[k] = cmd.flags
        diag_col[k] = result.diag.values
        step(command(result.frame))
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
