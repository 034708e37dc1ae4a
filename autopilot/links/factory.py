"""Open a vehicle-bus transport by kind and URL, so callers never import a transport module."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from autopilot.links.faults import FaultSpec
from autopilot.links.vehicle_bus import Transport

Role = Literal["vehicle", "autopilot"]
KINDS = ("mavlink", "zenoh")


def open_transport(kind: str, url: str, role: Role, *, vehicle_id: int = 1,
                   faults: FaultSpec | None = None, zenoh_config: Path | None = None,
                   busy_poll: bool = False, poll_window: float = 0.0) -> Transport:
    """`role="vehicle"` publishes StateFrame and receives ActuatorFrame (the simulator or a
    real vehicle's bus adapter); `role="autopilot"` the reverse.

    kind "mavlink": `url` is a pymavlink connection string (udpin:, udpout:, tcp:, tcpin:, serial).
    kind "zenoh": `url` is a Zenoh endpoint such as tcp/127.0.0.1:7447; the vehicle listens
    on it and the autopilot connects to it (peer mode, multicast scouting off).
    `faults`: what this end sends goes through a seeded fault injector (autopilot.links.faults).
    `zenoh_config`: a Zenoh configuration file (authentication, TLS) under the zenoh session.
    `busy_poll`: recv spins on a non-blocking read instead of sleeping (one core; fastest lockstep).
    `poll_window` (s): recv polls so for at most this long before it sleeps (lockstep's poll window).
    """
    if zenoh_config is not None and kind != "zenoh":
        raise ValueError("a Zenoh configuration file goes with the zenoh transport only")
    if kind == "mavlink":
        from autopilot.links.mavlink import MavlinkTransport
        return MavlinkTransport(url, role, vehicle_id=vehicle_id, faults=faults, busy_poll=busy_poll,
                                poll_window=poll_window)
    if kind == "zenoh":
        from autopilot.links.zenoh_link import ZenohTransport
        return ZenohTransport(url, role, vehicle_id=vehicle_id, faults=faults, zenoh_config=zenoh_config,
                              busy_poll=busy_poll, poll_window=poll_window)
    raise ValueError(f"unknown transport {kind!r}: choose one of {', '.join(KINDS)}")
