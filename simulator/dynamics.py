"""The one interface behind which every vehicle's dynamics and actuators plug in.

`SimulatedVehicle` (and through it `auv-sim run` and the in-process closed loop) and the
replay step any vehicle through these methods; the arithmetic of each is its plug-in's, the
integrator (simulator.integrator, RK4) and the vehicle bus (simulator.sitl) are shared:

    paper      simulator.model.VehicleModel       eq. (3), a thruster and three torque actuators
    remus100   simulator.remus100.Remus100Model   Fossen's REMUS 100, a propeller and four fins

A vehicle file (autopilot.vehicle_file) names its plug-in in `[vehicle] dynamics`; the rest
of the file is that plug-in's truth (`load_vehicle`, simulator.vehicle).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Protocol

import numpy as np

from autopilot.frames import ActuatorFrame


class Dynamics(Protocol):
    """A vehicle's dynamics and actuator models.

    State x: ξ (3, m, NED) and q (4, body→NED, scalar first) first, then whatever the plug-in
    integrates (momenta, velocities, actuator states); the integrator renormalises q.
    Input u: the actuators' physical commands after their limits (N and N·m for the paper's
    vehicle; rpm and fin angles for REMUS), held over one period.
    """

    name: str
    params: Any
    n_state: int
    input_layouts: tuple[tuple[str, ...], ...]
    """`auv-sim replay` input columns after t, one tuple per accepted layout; the first is the
    canonical one that `simulate` takes."""

    def state_from(self, xi, q, V, Omega, v_f) -> np.ndarray:
        """The state at rest actuators of a pose and a velocity (V over ground, body frame)."""

    def body_velocity(self, x: np.ndarray, v_f: np.ndarray) -> np.ndarray:
        """[V; Ω] (6,): body velocity over ground and body rates of state x."""

    def command(self, frame: ActuatorFrame) -> np.ndarray:
        """The physical input of a bus setpoint, through the actuators' limits; disarmed: idle."""

    def zero_input(self) -> np.ndarray:
        """The input without a setpoint (signal loss, before the first setpoint)."""

    def advance(self, x: np.ndarray, u: np.ndarray, v_f: np.ndarray, duration: float,
                n_steps: int) -> np.ndarray:
        """x after `duration` s of RK4 in `n_steps` steps with u and the current v_f held."""

    def canonical_inputs(self, layout: int, rows: np.ndarray) -> np.ndarray:
        """Replay rows of input layout `layout` as rows of the canonical layout."""

    def simulate(self, x0, t, inputs, v_f_series, physics_hz: float) -> np.ndarray:
        """(N, n_state) states at the times t under zero-order-held canonical inputs."""

    def observe_series(self, states: np.ndarray, v_f_series) -> np.ndarray:
        """(N, 6) body [V; Ω] (V over ground) of (N, n_state) states."""


def model_for(params) -> Dynamics:
    """The dynamics plug-in of a loaded truth (simulator.vehicle.load_vehicle)."""
    from simulator.model import VehicleModel
    from simulator.vehicle import VehicleParams

    if isinstance(params, VehicleParams):
        return VehicleModel(params)
    from simulator.remus100 import Remus100Model, Remus100Params

    if isinstance(params, Remus100Params):
        return Remus100Model(params)
    raise TypeError(f"no dynamics plug-in for {type(params).__name__}")


def load_model(file: str | Path) -> Dynamics:
    """The dynamics of `--vehicle NAME|FILE`."""
    from simulator.vehicle import load_vehicle

    return model_for(load_vehicle(file))
