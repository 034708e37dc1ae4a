"""The vehicle-bus transport interface that MAVLink and Zenoh implement (docs/sim-link.md).

A transport carries the frames of autopilot.frames: `StateFrame` from the vehicle,
`ActuatorFrame` back. The autopilot core never knows which transport is in use.
"""

from __future__ import annotations

import abc

from autopilot.frames import ActuatorFrame, StateFrame


class Transport(abc.ABC):
    """One endpoint of the vehicle bus. `send` never blocks for long; `recv` waits at most
    `timeout` seconds (wall clock) and returns None when nothing valid arrived.

    Counters of what was dropped at this layer (malformed frames, foreign systems) are in
    `stats`, a dict of int the link's owner publishes in telemetry and logs.
    """

    stats: dict[str, int]

    @abc.abstractmethod
    def send(self, frame: StateFrame | ActuatorFrame) -> None: ...

    @abc.abstractmethod
    def recv(self, timeout: float) -> StateFrame | ActuatorFrame | None: ...

    def fileno(self) -> int | None:
        """A file descriptor that becomes readable when `recv` has data, for asyncio's
        add_reader; None when the transport delivers through its own threads."""
        return None

    @abc.abstractmethod
    def close(self) -> None: ...

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
