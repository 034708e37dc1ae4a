"""The autopilot: everything a real vehicle runs (docs/architecture.md).

Importing it points numba's on-disk cache at a directory named after a hash of every source
file that holds compiled kernels (here, in simulator/ and in auv_tools/). numba invalidates a
cached kernel only when the kernel's own file changes, but a kernel inlines the kernels it
calls from other files: after an edit of outer.py, say, controller.py's cached tick would go
on running the old law. A new hash means a fresh directory, so every kernel is compiled from
the sources as they are.
"""

from __future__ import annotations

import hashlib
import os
import sys
from pathlib import Path

_ROOT = Path(__file__).resolve().parent.parent
_KERNEL_PACKAGES = ("autopilot", "simulator", "auv_tools")


def _kernel_sources_hash() -> str:
    h = hashlib.sha256()
    for package in _KERNEL_PACKAGES:
        for path in sorted((_ROOT / package).rglob("*.py")):
            text = path.read_bytes()
            if b"numba" in text:
                h.update(path.relative_to(_ROOT).as_posix().encode() + b"\0" + text)
    return h.hexdigest()[:16]


def _numba_cache_dir() -> str:
    digest = _kernel_sources_hash()
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "auv-autopilot", "numba")
    return base if os.path.basename(base.rstrip(os.sep)) == digest else os.path.join(base, digest)


_cache = _numba_cache_dir()
os.environ["NUMBA_CACHE_DIR"] = _cache          # for numba imported later, and for child processes
if "numba" in sys.modules:                      # numba read its configuration already
    sys.modules["numba"].config.CACHE_DIR = _cache
