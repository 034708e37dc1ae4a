"""pymavlink, set up once for every module here: MAVLink 2 framing and the common dialect.

Importing `pymavlink.mavutil` loads the dialect named by MAVLINK_DIALECT, "all" by default:
about 190 ms, against 30 ms for "common", which holds every message this autopilot and its
tools speak. A dialect the user chose (e.g. ardupilotmega, a superset) is kept. `mavutil`
(connections, and numpy behind it) is imported only by the modules that open links.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "common")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["mavlink2"]


def __getattr__(name: str):
    """`from autopilot.mav import mavutil`, loaded on first use (PEP 562)."""
    if name == "mavutil":
        from pymavlink import mavutil

        return mavutil
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
