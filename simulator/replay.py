"""Open-loop replay: integrate a vehicle's dynamics under a CSV of zero-order-held actuator inputs.

Input  (header required, columns in any order, extra columns ignored), by vehicle:
    paper     t,thrust,tau_x,tau_y,tau_z        s, N, N·m (body FRD)
    remus100  t,n_rpm,rudder,elevator,aileron   s, rpm, rad (the four-fin mixer's virtual surfaces)
              t,n_rpm,delta_top,delta_bottom,delta_port,delta_starboard   (rad, one column per fin)
    t strictly increasing; the vehicle's input layouts are `Dynamics.input_layouts`.
Output:
    t,x,y,z,qw,qx,qy,qz,u,v,w,p,q,r   NED position of B (m), quaternion body→NED scalar
                                      first, body velocity over ground V (m/s), body rates Ω (rad/s).

Timing: the state at the first input time is the scenario's initial state. Row i is held on
[t_i, t_{i+1}); the last row is held for one more interval of the same length as the one
before it (or up to `until` when given), and that end time is the output's extra final row.
So N input rows give N + 1 output rows: one per input time plus the final time.
The actuators' physical limits (and, for REMUS, their lags) apply, as they would on the vehicle.
"""

from __future__ import annotations

import csv
import math
import os
import tempfile
from pathlib import Path

import numpy as np

from simulator.dynamics import Dynamics
from simulator.model import DEFAULT_PHYSICS_HZ, INPUT_LAYOUTS
from simulator.scenario import Scenario

INPUT_COLUMNS = ("t", *INPUT_LAYOUTS[0])
"""The paper vehicle's input columns."""
OUTPUT_COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r")


class ReplayInputError(ValueError):
    """The input CSV is malformed; the message names the file, line and column."""


def _layout_text(layouts) -> str:
    return " or ".join(",".join(("t", *layout)) for layout in layouts)


def read_inputs(file: str | Path, layouts: tuple[tuple[str, ...], ...] = INPUT_LAYOUTS,
                ) -> tuple[np.ndarray, np.ndarray, int]:
    """(t (N,), inputs (N, k), layout) from the CSV, validated: the columns of the first of
    `layouts` (a vehicle's `input_layouts`) whose names the header all holds."""
    file = Path(file)
    try:
        handle = file.open(newline="", encoding="utf-8")
    except OSError as exc:
        raise ReplayInputError(f"{file}: cannot read input file ({exc.strerror})") from None
    with handle:
        reader = csv.reader(handle)
        header = None
        for header in reader:
            if any(cell.strip() for cell in header):
                break
        else:
            header = None
        if header is None:
            raise ReplayInputError(f"{file}: empty file, expected the header {_layout_text(layouts)}")
        names = [cell.strip() for cell in header]
        header_line = reader.line_num
        candidates = [("t", *layout) for layout in layouts]
        missing_of = [[c for c in cols if c not in names] for cols in candidates]
        layout = next((k for k, missing in enumerate(missing_of) if not missing), None)
        if layout is None:
            closest = min(range(len(candidates)), key=lambda k: len(missing_of[k]))
            raise ReplayInputError(
                f"{file}:{header_line}: missing column {', '.join(missing_of[closest])} "
                f"(the header must name {_layout_text(layouts)})")
        columns = candidates[layout]
        index = [names.index(c) for c in columns]
        times: list[float] = []
        rows: list[tuple[float, ...]] = []
        for cells in reader:
            line = reader.line_num
            if not any(cell.strip() for cell in cells):
                continue
            if len(cells) != len(names):
                raise ReplayInputError(
                    f"{file}:{line}: expected {len(names)} fields as in the header, got {len(cells)}")
            values = []
            for column, i in zip(columns, index):
                text = cells[i].strip()
                try:
                    value = float(text)
                except ValueError:
                    raise ReplayInputError(
                        f"{file}:{line}: column {column}: not a number: {text!r}") from None
                if not math.isfinite(value):
                    raise ReplayInputError(f"{file}:{line}: column {column}: must be finite, got {text!r}")
                values.append(value)
            if times and not values[0] > times[-1]:
                raise ReplayInputError(
                    f"{file}:{line}: column t: time must increase strictly, "
                    f"got {values[0]!r} after {times[-1]!r}")
            times.append(values[0])
            rows.append(tuple(values[1:]))
    if not times:
        raise ReplayInputError(f"{file}: no data rows after the header")
    return np.array(times), np.array(rows, dtype=float).reshape(-1, len(columns) - 1), layout


def end_time(t: np.ndarray, until: float | None) -> float:
    """The final output time: `until`, or the last input held for one more input interval."""
    if until is not None:
        if not until > t[-1]:
            raise ReplayInputError(f"--until {until!r} must be later than the last input time {t[-1]!r}")
        return float(until)
    if t.shape[0] < 2:
        raise ReplayInputError("a single input row needs --until to say how long to hold it")
    return float(t[-1] + (t[-1] - t[-2]))


def replay(model: Dynamics, scenario: Scenario, t: np.ndarray, inputs: np.ndarray,
           physics_hz: float = DEFAULT_PHYSICS_HZ, until: float | None = None) -> np.ndarray:
    """(N + 1, 14) output table (OUTPUT_COLUMNS) of the open-loop run; `inputs` in the model's
    canonical input layout (`model.canonical_inputs` converts the others)."""
    times = np.append(t, end_time(t, until))
    held = np.vstack([inputs, inputs[-1:]])
    currents = np.array([scenario.current.velocity_at(float(ti)) for ti in times], dtype=float)
    x0 = model.state_from(scenario.xi0, scenario.q0, scenario.V0, scenario.Omega0, currents[0])
    states = model.simulate(x0, times, held, currents, physics_hz)
    table = np.empty((times.shape[0], len(OUTPUT_COLUMNS)))
    table[:, 0] = times
    table[:, 1:8] = states[:, 0:7]
    table[:, 8:14] = model.observe_series(states, currents)
    return table


def write_states(table: np.ndarray, file: str | Path) -> None:
    """Write atomically: a temporary file in the same directory, renamed on success, so a
    failed run never leaves a partial output behind."""
    file = Path(file)
    fd, tmp = tempfile.mkstemp(prefix=f".{file.name}.", suffix=".tmp", dir=file.parent or ".")
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="") as out:
            out.write(",".join(OUTPUT_COLUMNS) + "\n")
            np.savetxt(out, table, fmt="%.12g", delimiter=",")
        os.replace(tmp, file)
    except BaseException:
        os.unlink(tmp)
        raise
