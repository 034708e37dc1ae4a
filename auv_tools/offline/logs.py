"""Autopilot tick logs (docs/logs.md) as `RunRecord`s, so `auv plot`, `auv demo` and the SITL
tests draw and score a two-process flight exactly as `auv paper` scores an in-process one.

Which rows become the record:

- **one epoch**: a log spans every vehicle epoch the autopilot saw (a restarted simulator
  starts its clock again); rows are split where the time stamp goes back, and the record is
  one segment, the last by default (`epoch=-1`), or the one asked for;
- **one row per state time stamp**: with an inner loop faster than the state rate (real time,
  inner_hz > state rate) several ticks answer the same frame; the last one is kept, so the
  record is sampled at the state's time stamps like the in-process run;
- **active rows only** (default): rows where the controller flew the mission (armed, a
  reference, no failsafe). Failsafe and standby rows carry no reference (x_r is NaN) and zero
  commands; the metrics (|ξ̃|, settle times, IAE) would be undefined on them. Pass
  `active_only=False` to keep them (x_r and the diagnostics stay NaN there).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.control.controller import DIAG_FIELDS
from autopilot.runtime.tick_log import read_tick_log
from auv_tools.offline.closed_loop import RunRecord

STATE_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r")


@dataclass(frozen=True)
class LogSummary:
    """What a log holds before any row is dropped, for messages and the `auv plot` header."""

    rows: int
    epochs: int              # segments of increasing time
    active_rows: int         # rows of the chosen epoch with active == 1
    meta: dict


def epoch_slices(t: np.ndarray) -> list[slice]:
    """Row ranges of increasing time: a time stamp lower than its predecessor starts a new epoch."""
    if len(t) == 0:
        return []
    starts = [0, *(np.nonzero(np.diff(t) < 0)[0] + 1).tolist()]
    ends = [*starts[1:], len(t)]
    return [slice(a, b) for a, b in zip(starts, ends)]


def _last_per_time(t: np.ndarray) -> np.ndarray:
    """Indices of the last row of each run of equal time stamps (t non-decreasing)."""
    if len(t) == 0:
        return np.zeros(0, dtype=int)
    return np.nonzero(np.append(np.diff(t) != 0, True))[0]


def read_log_record(path: str | Path, *, active_only: bool = True,
                    epoch: int = -1) -> tuple[RunRecord, LogSummary]:
    """(RunRecord, LogSummary) of one epoch of an autopilot tick log; ValueError names the file
    when it is not a tick log, lacks a column, or has no such epoch."""
    header, cols = read_tick_log(path)
    missing = [c for c in (*STATE_COLUMNS, "x_r", "y_r", "z_r", "thrust", "tau_x", "tau_y", "tau_z",
                           "sat_thrust", "sat_x", "sat_y", "sat_z", "active") if c not in cols]
    if missing:
        raise ValueError(f"{path}: tick log lacks the column(s) {', '.join(missing)}")
    meta = header.get("meta", {})
    t_all = cols["t"]
    slices = epoch_slices(t_all)
    if not slices:
        raise ValueError(f"{path}: the tick log has no rows")
    try:
        seg = slices[epoch]
    except IndexError:
        raise ValueError(f"{path}: epoch {epoch} asked for, the log has {len(slices)} "
                         f"(0..{len(slices) - 1}, or -1 for the last)") from None
    rows = np.arange(seg.start, seg.stop)
    rows = rows[_last_per_time(t_all[rows])]
    active = cols["active"][rows] == 1.0
    summary = LogSummary(rows=len(t_all), epochs=len(slices), active_rows=int(active.sum()), meta=meta)
    if active_only:
        rows = rows[active]

    def stack(names) -> np.ndarray:
        return np.column_stack([cols[n][rows] for n in names]) if len(rows) else np.zeros((0, len(names)))

    diag = np.column_stack([cols[n][rows] if n in cols else np.full(len(rows), np.nan)
                            for n in DIAG_FIELDS]) if len(rows) else np.zeros((0, len(DIAG_FIELDS)))
    record = RunRecord(
        name=str(meta.get("law", "proposed")),
        t=cols["t"][rows].copy(),
        xi=stack(("x", "y", "z")),
        xi_r=stack(("x_r", "y_r", "z_r")),
        q=stack(("qw", "qx", "qy", "qz")),
        V=stack(("u", "v", "w")),
        Omega=stack(("p", "q", "r")),
        thrust=cols["thrust"][rows].copy(),
        torque=stack(("tau_x", "tau_y", "tau_z")),
        flags=stack(("sat_thrust", "sat_x", "sat_y", "sat_z")).astype(np.int8),
        diag=diag,
        thrust_max=float(meta.get("thrust_max", 200.0)),
        torque_max=np.asarray(meta.get("torque_max", [160.0, 160.0, 160.0]), dtype=float),
    )
    return record, summary


def run_record_from_log(path: str | Path, *, active_only: bool = True, epoch: int = -1) -> RunRecord:
    """The RunRecord of one epoch of an autopilot tick log (see the module docstring)."""
    return read_log_record(path, active_only=active_only, epoch=epoch)[0]
