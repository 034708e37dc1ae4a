"""The vehicle-bus frames: what the vehicle publishes and what the autopilot answers.

They are the data of the simulator–autopilot contract (docs/sim-link.md): transport-neutral,
SI, NED/FRD. Each transport (autopilot.links) encodes them its own way (MAVLink: ODOMETRY /
HIL_ACTUATOR_CONTROLS; Zenoh: packed little-endian structs); the control core
(autopilot.vehicle) and the simulator only ever see these dataclasses, so neither depends on
a transport.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class StateFrame:
    """Navigation state published by the vehicle (simulator or real navigation system)."""

    time_usec: int           # µs, vehicle clock (simulation time in SITL)
    epoch: int               # 0–255, changes when the vehicle clock restarts (ODOMETRY.reset_counter)
    xi: np.ndarray           # m, NED position of B
    q: np.ndarray            # body→NED quaternion (w, x, y, z)
    V: np.ndarray            # m/s, body FRD velocity over ground
    Omega: np.ndarray        # rad/s, body FRD angular rate
    lockstep: bool = False   # the vehicle waits for the answer to this frame before advancing


@dataclass(frozen=True)
class ActuatorFrame:
    """Actuator setpoints sent to the vehicle, normalised to the actuators' full scale."""

    time_usec: int           # µs, the StateFrame.time_usec this answers (lockstep key)
    thrust: float            # T / T_max, in [-1, 1]
    torque: np.ndarray       # Γ_i / Γ_max,i, in [-1, 1], body FRD
    armed: bool = True
