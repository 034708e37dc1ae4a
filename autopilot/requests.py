"""What a ground station may ask of the vehicle, what the vehicle answers, and what it tells.

The vocabulary between the ground segment and the vehicle: autopilot.links.gcs decodes MAVLink
messages into these requests, autopilot.vehicle.supervisor decides them and answers with an
`Outcome`; events (`Event`, with a severity) go back out as STATUSTEXT and log lines. Neither
side imports the other: the GCS service knows no modes, the supervisor no MAVLink.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass, field

import numpy as np


@dataclass(frozen=True)
class Arm:
    """MAV_CMD_COMPONENT_ARM_DISARM param1 = 1: arm into STANDBY after the pre-arm checks."""


@dataclass(frozen=True)
class Disarm:
    """MAV_CMD_COMPONENT_ARM_DISARM param1 = 0."""


@dataclass(frozen=True)
class SetMode:
    """MAV_CMD_DO_SET_MODE / SET_MODE with MAV_MODE_FLAG_CUSTOM_MODE_ENABLED: the custom mode number."""

    custom_mode: int


@dataclass(frozen=True)
class StartMission:
    """MAV_CMD_MISSION_START: AUTO from item `first`."""

    first: int


@dataclass(frozen=True)
class ChangeSpeed:
    """MAV_CMD_DO_CHANGE_SPEED: the horizontal speed over ground to fly (m/s)."""

    speed: float


@dataclass(frozen=True)
class ReturnToLaunch:
    """MAV_CMD_NAV_RETURN_TO_LAUNCH."""


@dataclass(frozen=True, eq=False)
class GuidedPosition:
    """SET_POSITION_TARGET_LOCAL_NED with a position: NED (m), or an offset from the vehicle."""

    target: np.ndarray
    relative: bool = False


@dataclass(frozen=True, eq=False)
class GuidedVelocity:
    """SET_POSITION_TARGET_LOCAL_NED with a velocity only: NED (m/s)."""

    velocity: np.ndarray


Request = Arm | Disarm | SetMode | StartMission | ChangeSpeed | ReturnToLaunch | GuidedPosition | GuidedVelocity


class Pending:
    """The answer to a request whose work goes on off the event loop (a mission plan): `then`
    registers who is told, `finish` tells them once (MAVLink: COMMAND_ACK IN_PROGRESS now, the
    final result later)."""

    def __init__(self) -> None:
        self.outcome: Outcome | None = None
        self.progress: float | None = None     # fraction done, when the work can tell
        self._callbacks: list = []

    def then(self, callback) -> None:
        """`callback(outcome)` when finished (at once if it already is)."""
        if self.outcome is not None:
            callback(self.outcome)
        else:
            self._callbacks.append(callback)

    def finish(self, outcome: "Outcome") -> None:
        if self.outcome is not None:
            return
        self.outcome = outcome
        callbacks, self._callbacks = self._callbacks, []
        for callback in callbacks:
            callback(outcome)


@dataclass(frozen=True)
class Outcome:
    """The vehicle's answer: accepted or not and, when refused, the sentence why (→ STATUSTEXT);
    `pending` when it is not decided yet (accepted is then False until the Pending finishes)."""

    accepted: bool
    reason: str = ""
    pending: Pending | None = field(default=None, compare=False)

    @classmethod
    def ok(cls) -> "Outcome":
        return cls(True)

    @classmethod
    def refused(cls, reason: str) -> "Outcome":
        return cls(False, reason)

    @classmethod
    def in_progress(cls, pending: Pending) -> "Outcome":
        return cls(False, "", pending)


class Severity(enum.IntEnum):
    """RFC 5424 levels, the numbering of MAV_SEVERITY."""

    EMERGENCY = 0
    ALERT = 1
    CRITICAL = 2
    ERROR = 3
    WARNING = 4
    NOTICE = 5
    INFO = 6
    DEBUG = 7


@dataclass(frozen=True)
class Event:
    """An operator-visible event: a log line, and a STATUSTEXT on every GCS link."""

    text: str
    severity: Severity = Severity.INFO

    @classmethod
    def warning(cls, text: str) -> "Event":
        return cls(text, Severity.WARNING)

    @classmethod
    def critical(cls, text: str) -> "Event":
        return cls(text, Severity.CRITICAL)
