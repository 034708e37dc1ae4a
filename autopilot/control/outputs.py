"""Actuator outputs: the allocation's actuator commands → normalised bus channels, by a channel
map of the vehicle's wiring, as a flight controller's servo outputs (ArduPilot's SERVOn_*).

Each output channel N (1…8) has a function (the actuator it drives, or none), a direction
(reversed: the servo is mounted the other way), a trim and limits, all in the bus's normalised
units (−1…1, the full scale of the vehicle's ESC or servo; docs/sim-link.md "Actuator
channels"). An actuator's normalised command c (propeller n / n_max in 0…1, fin δ / δ_max in
−1…1) becomes, with s = −1 when reversed and +1 otherwise,

    o = trim + s c (max − trim)   when s c ≥ 0,     o = trim + s c (trim − min)   when s c < 0

clipped to [min, max]: c = 0 is the trim, c = ±1 reaches max or min (ArduPilot's angle
outputs). The defaults (trim 0, min −1, max 1, normal) pass c through unchanged. A map that
leaves an actuator without a channel or gives it two is refused (`ChannelMap.check`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from autopilot.control.allocation import ACTUATOR_NAMES, FinActuators

N_OUTPUTS = 8
FUNCTIONS = ("none", *ACTUATOR_NAMES)
"""What an output channel may drive (servo.N.function; SERVOn_FUNCTION is the index)."""


@dataclass(frozen=True)
class Servo:
    """One output channel (SERVOn_FUNCTION, _REVERSED, _TRIM, _MIN, _MAX)."""

    function: str = "none"
    reversed: bool = False
    trim: float = 0.0
    min: float = -1.0
    max: float = 1.0

    def output(self, c: float) -> float:
        s = -c if self.reversed else c
        o = self.trim + s * ((self.max - self.trim) if s >= 0.0 else (self.trim - self.min))
        return min(max(o, self.min), self.max)


@dataclass(frozen=True)
class ChannelMap:
    """The output channels 1…N_OUTPUTS, in order."""

    servos: tuple[Servo, ...]

    def problems(self) -> list[tuple[int, str]]:
        """(channel index from 0, sentence) for every actuator without a channel or with two,
        and for a channel whose trim and limits do not fit (min ≤ trim ≤ max, min < max)."""
        out = []
        for i, s in enumerate(self.servos):
            if not s.min < s.max or not s.min <= s.trim <= s.max:
                out.append((i, f"needs min < max and min <= trim <= max, got min {s.min:g}, trim {s.trim:g}, "
                               f"max {s.max:g}"))
        for name in ACTUATOR_NAMES:
            channels = [i for i, s in enumerate(self.servos) if s.function == name]
            if not channels:
                out.append((-1, f"leaves {name} without an output channel: set function = \"{name}\" "
                                f"on one [servo.N]"))
            elif len(channels) > 1:
                out.append((channels[1], f"assigns {name} a second time (channels "
                                         f"{', '.join(str(c + 1) for c in channels)})"))
        return out

    def outputs(self, normalised: np.ndarray) -> np.ndarray:
        """(N_OUTPUTS,) channel values of the actuators' normalised commands (ACTUATOR_NAMES order)."""
        out = np.zeros(len(self.servos))
        for i, s in enumerate(self.servos):
            if s.function != "none":
                out[i] = s.output(float(normalised[ACTUATOR_NAMES.index(s.function)]))
            else:
                out[i] = 0.0
        return out


DEFAULT_MAP = ChannelMap(tuple(Servo(function) for function in ACTUATOR_NAMES)
                         + (Servo(),) * (N_OUTPUTS - len(ACTUATOR_NAMES)))
"""Channels 1–5: propeller, top, bottom, port, starboard fin (the REMUS vehicle file's wiring)."""


@dataclass(frozen=True)
class Actuators:
    """A vehicle's actuators as the autopilot knows them: the model the saturation stage
    allocates to (FinActuators, packed once) and the channel map its commands go out on."""

    fins: FinActuators
    channels: ChannelMap = DEFAULT_MAP

    def __post_init__(self):
        object.__setattr__(self, "packed", self.fins.pack())
        object.__setattr__(self, "_full_scale", np.array([self.fins.rpm_max] + [self.fins.delta_max] * 4))

    def normalised(self, act: np.ndarray) -> np.ndarray:
        """Actuator commands (n rpm, δ rad) as fractions of full scale (n / n_max, δ / δ_max)."""
        return np.asarray(act, dtype=float) / self._full_scale

    @property
    def problems(self) -> list[str]:
        """Sentences for what is wrong with the channel map (none: every actuator has one channel)."""
        return [(f"servo.{i + 1}: " if i >= 0 else "") + p for i, p in self.channels.problems()]

    def outputs(self, act: np.ndarray | None) -> np.ndarray:
        """The channel values of actuator commands (None: every actuator at rest)."""
        c = np.zeros(len(ACTUATOR_NAMES)) if act is None else self.normalised(act)
        return self.channels.outputs(c)
