"""pymavlink, set up once for every module here: MAVLink 2 framing and the common dialect.

Importing `pymavlink.mavutil` loads the dialect named by MAVLINK_DIALECT, "all" by default:
about 190 ms, against 30 ms for "common", which holds every message this autopilot and its
tools speak. A dialect the user chose (e.g. ardupilotmega, a superset) is kept. `mavutil`
(connections) is imported only by the modules that open links.

`mavutil` also imports `mavexpression`, its log-expression evaluator, and through it
`mavextra` → `quaternion` → numpy: about 0.12 s, half of `mavutil`'s import, for code no link
runs; and the MAVLink 1 "all" dialect, only so that pyinstaller bundles it (~0.02 s). Both are
registered with the standard library's LazyLoader first, so each loads on first use, as it does
without this, and an `auv arm` does not wait for them.
"""

from __future__ import annotations

import importlib.util
import os
import sys

os.environ.setdefault("MAVLINK20", "1")
os.environ.setdefault("MAVLINK_DIALECT", "common")

from pymavlink.dialects.v20 import common as mavlink2  # noqa: E402

__all__ = ["mavlink2"]

_DEFERRED = ("pymavlink.mavexpression", "pymavlink.dialects.v10.all")


def _defer(name: str) -> None:
    """Register module `name` to execute on first attribute access.

    The parent package's attribute is set as well: `from pymavlink import mavexpression` then
    binds the module without the import system reading its `__spec__`, which would load it."""
    if name in sys.modules:
        return
    spec = importlib.util.find_spec(name)
    if spec is None or spec.loader is None:
        return
    spec.loader = importlib.util.LazyLoader(spec.loader)
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    parent, _, child = name.rpartition(".")
    setattr(sys.modules[parent], child, module)


def __getattr__(name: str):
    """`from autopilot.mav import mavutil`, loaded on first use (PEP 562)."""
    if name == "mavutil":
        for module in _DEFERRED:
            _defer(module)
        from pymavlink import mavutil

        return mavutil
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
