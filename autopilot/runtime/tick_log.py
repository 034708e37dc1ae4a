"""The autopilot's per-tick log: compact, append-only, readable after a crash.

Format (docs/logs.md): the line ``AUVLOG 1``, one line of JSON (columns, units, metadata),
then little-endian float64 rows of len(columns) values, one per control tick. A reader
ignores a trailing partial row, so a killed process leaves a readable log.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from autopilot.control.controller import DIAG
from autopilot.control.layout import Field, Layout

MAGIC = b"AUVLOG 1\n"

ROW = Layout([
    Field("t", 1, "s"),                                          # vehicle time of the state frame
    Field("xi", 3, "m", columns=("x", "y", "z")),                # ξ, NED
    Field("xi_r", 3, "m", columns=("x_r", "y_r", "z_r")),        # ξ_r of this tick
    Field("q", 4, "", columns=("qw", "qx", "qy", "qz")),         # body→NED
    Field("V", 3, "m/s", columns=("u", "v", "w")),               # body, over ground
    Field("Omega", 3, "rad/s", columns=("p", "q", "r")),
    Field("thrust", 1, "N"),                                     # applied
    Field("torque", 3, "N·m", columns=("tau_x", "tau_y", "tau_z")),  # applied
    Field("flags", 4, "", columns=("sat_thrust", "sat_x", "sat_y", "sat_z")),
    Field("active", 1), Field("failsafe", 1),                    # FAILSAFE_CODES
    Field("work_us", 1, "µs"), Field("late_us", 1, "µs"),
    Field("overruns", 1), Field("missed", 1),
    Field("frames", 6, "", columns=("lost", "duplicate", "out_of_order", "invalid", "future", "malformed")),
    Field("diag", DIAG.size, DIAG.units, columns=DIAG.columns),  # Diagnostics.values
])
"""One row of the log: writers fill `row[ROW.slice("xi")] = ...`; docs/logs.md lists the columns."""

COLUMNS: tuple[tuple[str, str], ...] = tuple(zip(ROW.columns, ROW.units))
"""(name, unit) of each column, in file order."""

FAILSAFE_CODES = {"none": 0, "stale_state": 1, "link_lost": 2, "controller": 3,
                  "depth": 4, "range": 5, "loss_of_control": 6}
"""The log's failsafe column: the output failsafe (1-3) if any, else the latest limit failsafe
latched (4-6, autopilot.vehicle.limits), else 0 (docs/logs.md)."""


class TickLogWriter:
    """Appends rows; writes and flushes every `flush_every` rows so a crash loses at most that
    many. The rows in between are kept in one preallocated block, so a row costs no write call."""

    def __init__(self, path: str | Path, meta: dict, flush_every: int = 100):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._f = open(self.path, "wb")
        header = {"columns": [c for c, _ in COLUMNS], "units": [u for _, u in COLUMNS], "meta": meta}
        self._f.write(MAGIC + json.dumps(header).encode() + b"\n")
        self._block = np.zeros((flush_every, ROW.size), dtype="<f8")   # the file's layout: written as it is
        self._rows = list(self._block)                                  # a view of each row, made once
        self._row = self._rows[0]
        self._n = 0
        self._flush_every = flush_every

    @property
    def row(self) -> np.ndarray:
        """The buffer of the next row (laid out by ROW), filled in place by the caller: every
        column, since it holds the row written `flush_every` rows before."""
        return self._row

    def commit(self) -> None:
        self._n += 1
        i = self._n % self._flush_every
        if i == 0:
            self._f.write(self._block)
            self._f.flush()
        self._row = self._rows[i]

    def close(self) -> None:
        if not self._f.closed:
            self._f.write(self._block[:self._n % self._flush_every])
            self._f.close()


def read_tick_log(path: str | Path) -> tuple[dict, dict[str, np.ndarray]]:
    """(header, columns by name) of a log; raises ValueError naming the file if it is not one."""
    data = Path(path).read_bytes()
    if not data.startswith(MAGIC):
        raise ValueError(f"{path}: not an AUVLOG 1 file")
    end = data.index(b"\n", len(MAGIC))
    header = json.loads(data[len(MAGIC):end])
    names = header["columns"]
    body = data[end + 1:]
    n = len(body) // (8 * len(names))
    rows = np.frombuffer(body[: n * 8 * len(names)], dtype="<f8").reshape(n, len(names))
    return header, {name: rows[:, i] for i, name in enumerate(names)}
