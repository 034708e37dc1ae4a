"""Actuator-output telemetry: SERVO_OUTPUT_RAW, for ground stations older than ACTUATOR_OUTPUT_STATUS.

Both show the commanded outputs of the last control tick, `Snapshot.actuators`: for a finned
vehicle its output channels (docs/sim-link.md, "Actuator channels": channel 1 the propeller,
2–5 the fins), for the torque vehicle (T/T_max, Γ/Γ_max). ACTUATOR_OUTPUT_STATUS carries them
as they are (normalised, −1…1); SERVO_OUTPUT_RAW as pulse widths, 1500 ± 500 µs for −1…1, the
convention of servos and ESCs (and what the `auv` client reads back).
"""

from __future__ import annotations

import numpy as np

from autopilot.mav import mavlink2

M = mavlink2
PWM_CENTRE_US = 1500
PWM_HALF_RANGE_US = 500
N_SERVOS = 16


def pulse_us(value: float) -> int:
    """A normalised output (clipped to −1…1) as a pulse width in µs."""
    v = min(1.0, max(-1.0, float(value))) if np.isfinite(value) else 0.0
    return int(round(PWM_CENTRE_US + PWM_HALF_RANGE_US * v))


def servo_output_raw(actuators, time_usec: int) -> M.MAVLink_servo_output_raw_message:
    """SERVO_OUTPUT_RAW of the outputs `actuators` (the first 16; unused servos 0, "no output")."""
    values = list(np.asarray(actuators, dtype=float)[:N_SERVOS])
    raw = [pulse_us(v) for v in values] + [0] * (N_SERVOS - len(values))
    return M.MAVLink_servo_output_raw_message(int(time_usec) & 0xFFFFFFFF, 0, *raw)
