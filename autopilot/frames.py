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


N_CHANNELS = 16
"""Actuator channels a frame carries (HIL_ACTUATOR_CONTROLS.controls)."""


@dataclass(frozen=True)
class ActuatorFrame:
    """Actuator setpoints sent to the vehicle, normalised to the actuators' full scale.

    A torque vehicle (the paper's) takes (T, Γ); a vehicle with real actuators (REMUS: a
    propeller and four fins) takes `outputs`, normalised channels in the autopilot's channel
    map (docs/sim-link.md, "Actuator channels"). On the wire both are the same 16 channels:
    channels 0–3 are (T, Γ) for a torque vehicle."""

    time_usec: int           # µs, the StateFrame.time_usec this answers (lockstep key)
    thrust: float            # T / T_max, in [-1, 1]
    torque: np.ndarray       # Γ_i / Γ_max,i, in [-1, 1], body FRD
    armed: bool = True
    outputs: np.ndarray | None = None   # channel outputs in [-1, 1] (at most 16), or None: (T, Γ)

    @property
    def channels(self) -> np.ndarray:
        """The 16 channels as on the wire: `outputs` padded with zeros, or (T, Γ, 0, …)."""
        out = np.zeros(N_CHANNELS)
        if self.outputs is not None:
            values = np.asarray(self.outputs, dtype=float)
            out[:values.shape[0]] = values
        else:
            out[0] = self.thrust
            out[1:4] = self.torque
        return out
