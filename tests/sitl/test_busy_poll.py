"""SITL tier: `--busy-poll` on both processes (docs/BENCHMARKS.md, "Lockstep speed").

Busy-polling changes only how each end waits for the other, never what it computes: a lockstep
flight with both processes spinning on their vehicle link is the blocking flight bit for bit, on
MAVLink and Zenoh, and re-sent frames (injected loss) are answered as they are when blocking.
"""

from __future__ import annotations

import re

import numpy as np
import pytest

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r", "thrust", "tau_x", "tau_y",
           "tau_z", "active", "failsafe")
LOSS = "loss=0.05,seed=3"


def fly(tmp_path, name: str, transport: str, busy: bool, faults: str | None = None) -> tuple[dict[str, np.ndarray], str]:
    log = tmp_path / f"{name}.auvlog"
    extra = ["--busy-poll"] if busy else []
    sim_args = [*extra, "--resend", "0.02"] + (["--faults", faults] if faults else [])
    flight = Flight(FlightSpec(transport=transport, duration=4.0, log=log, sim_args=sim_args,
                               autopilot_args=extra), ready_timeout=60.0).start()
    try:
        codes = flight.finish(timeout=240.0)
        banner = flight.sim.text("stdout")
    finally:
        flight.close()
    assert codes == (0, 0), f"{name}: exit codes {codes}"
    assert ("busy-polled" in banner) == busy, banner
    return read_tick_log(log)[1], banner


@pytest.mark.parametrize("transport", ["mavlink", "zenoh"])
def test_a_busy_polled_lockstep_flight_is_the_blocking_one_bit_for_bit(tmp_path, transport):
    blocking, _ = fly(tmp_path, "blocking", transport, busy=False)
    busy, sim_out = fly(tmp_path, "busy", transport, busy=True, faults=LOSS)
    lost = re.search(r"'fault_lost': (\d+)", sim_out)
    assert lost and int(lost.group(1)) > 0, f"the simulator should have lost (and re-sent) states: {sim_out}"
    _, idx = np.unique(busy["t"], return_index=True)       # a re-sent state is answered once more
    n = min(len(blocking["t"]), len(idx))
    assert n >= 399, f"only {n} ticks"
    for col in COLUMNS:
        a, b = blocking[col][:n], busy[col][np.sort(idx)][:n]
        assert np.array_equal(a, b), f"{col} differs from the blocking flight at t = {blocking['t'][np.argmax(a != b)]:.2f} s"
