"""Unit tier: the tick log's row path (autopilot/runtime/tick_log.py TickLogWriter and
autopilot/runtime/loops.py ControlLoops._write_row) writes the same bytes as a row assigned
field by field and written at once, with stand-ins for the scheduler, link and supervisor."""

from __future__ import annotations

import json
from types import SimpleNamespace

import numpy as np

from autopilot.control.controller import DIAG, ActuatorCommand, Diagnostics
from autopilot.control.reference import ReferenceSample
from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.runtime.loops import ControlLoops
from autopilot.runtime.tick_log import COLUMNS, FAILSAFE_CODES, MAGIC, ROW, TickLogWriter, read_tick_log
from autopilot.vehicle.core import TickResult
from autopilot.vehicle.state_input import StateCounters


def _header(meta: dict) -> bytes:
    return MAGIC + json.dumps({"columns": [c for c, _ in COLUMNS], "units": [u for _, u in COLUMNS],
                               "meta": meta}).encode() + b"\n"


def test_rows_kept_in_a_block_are_the_bytes_of_one_write_per_row_and_flushed_every_block(tmp_path):
    path = tmp_path / "run.auvlog"
    rows = np.random.default_rng(7).normal(size=(250, ROW.size))
    log = TickLogWriter(path, {"name": "block"}, flush_every=100)
    for k, values in enumerate(rows):
        log.row[:] = values
        log.commit()
        if k + 1 in (99, 100, 200, 201):
            on_disk = path.read_bytes()
            assert on_disk == (_header({"name": "block"}) + rows[:100 * ((k + 1) // 100)].astype("<f8").tobytes()
                               if on_disk else b""), f"after {k + 1} rows: whole blocks only, each flushed"
    log.close()
    assert path.read_bytes() == _header({"name": "block"}) + rows.astype("<f8").tobytes()
    log.close()
    assert path.read_bytes() == _header({"name": "block"}) + rows.astype("<f8").tobytes(), "a second close adds nothing"


def _field_by_field(row: np.ndarray, s: StateFrame, r: TickResult, now: float, deadline: float, core, supervisor,
                    scheduler, link) -> None:
    """The row as ControlLoops wrote it one field at a time (work_us 0: no work start)."""
    i = ROW.indices()
    row[i.t] = s.time_usec * 1e-6
    row[i.xi] = s.xi
    row[i.xi_r] = r.reference.xi if r.reference is not None else np.nan
    row[i.q], row[i.V], row[i.Omega] = s.q, s.V, s.Omega
    row[i.thrust] = r.command.thrust
    row[i.torque], row[i.flags] = r.command.torque, r.command.flags
    row[i.active] = float(core.active)
    row[i.failsafe] = FAILSAFE_CODES[supervisor.failsafe_name]
    row[i.work_us] = 0.0
    row[i.late_us] = (now - deadline) * 1e6
    row[i.overruns], row[i.missed] = scheduler.counters(1)
    c = link.state_input.counters
    row[i.frames] = (c.lost, c.duplicate, c.out_of_order, c.invalid, c.future, link.malformed)
    row[i.diag] = r.diag.values if r.diag is not None else np.nan


def test_write_row_gives_the_bytes_of_the_field_by_field_row(tmp_path):
    rng = np.random.default_rng(3)
    counters = StateCounters(accepted=9, lost=1, duplicate=2, out_of_order=3, future=4, invalid=5)
    link = SimpleNamespace(state_input=SimpleNamespace(counters=counters), malformed=6)
    core = SimpleNamespace(active=True)
    supervisor = SimpleNamespace(failsafe_name="range")
    scheduler = SimpleNamespace(counters=lambda index: (7 * index, 8 * index))
    log = TickLogWriter(tmp_path / "run.auvlog", {"name": "rows"}, flush_every=3)
    loops = ControlLoops(core, supervisor, link, scheduler, log)
    expected = []
    for k in range(7):
        s = StateFrame(1_000_000 + 2500 * k, 0, rng.normal(size=3), rng.normal(size=4), rng.normal(size=3),
                       rng.normal(size=3))
        if k % 3 == 2:     # a zero answer: no reference, no diagnostics, a Python float thrust
            command = ActuatorCommand(0.0, np.zeros(3), np.zeros(4, dtype=np.int8))
            r = TickResult(ActuatorFrame(s.time_usec, 0.0, np.zeros(3)), command, None, None, s)
            core.active, supervisor.failsafe_name = False, "none"
        else:
            command = ActuatorCommand(float(rng.normal()), rng.normal(size=3), np.array([1, -1, 0, 1], dtype=np.int8))
            ref = ReferenceSample(rng.normal(size=3), rng.normal(size=3), rng.normal(size=3), rng.normal(size=3))
            r = TickResult(ActuatorFrame(s.time_usec, 0.5, np.zeros(3)), command, ref,
                           Diagnostics(rng.normal(size=DIAG.size)), s)
            core.active, supervisor.failsafe_name = True, "range"
        now, deadline = 1.0 + 0.0025 * k, 1.0 + 0.0025 * k - 1e-4 * k
        counters.lost += k
        want = np.zeros(ROW.size, dtype="<f8")
        _field_by_field(want, s, r, now, deadline, core, supervisor, scheduler, link)
        expected.append(want)
        loops._write_row(s, r, now, deadline)
    log.close()
    assert (tmp_path / "run.auvlog").read_bytes() == _header({"name": "rows"}) + np.array(expected).tobytes()
    _, cols = read_tick_log(tmp_path / "run.auvlog")
    assert np.isnan(cols["x_r"][2]) and cols["failsafe"][0] == FAILSAFE_CODES["range"] and cols["malformed"][0] == 6
