"""SITL tier: how both processes wait on the vehicle link (docs/BENCHMARKS.md, "Lockstep speed").

Lockstep's default poll window (each end polls the link for up to 500 µs before it sleeps) and
`--busy-poll` change only how each end waits for the other, never what it computes: a lockstep
flight either way is the flight of two processes that sleep at once (`--poll-window-us 0`) bit for
bit, on MAVLink and Zenoh, and re-sent frames (injected loss) are answered as they are then.
"""

from __future__ import annotations

import ast
import re

import numpy as np
import pytest

from autopilot.links.vehicle_bus import POLL_WINDOW_US
from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec

COLUMNS = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r", "thrust", "tau_x", "tau_y",
           "tau_z", "active", "failsafe")
LOSS = "loss=0.05,seed=3"


WAITS = {"sleep": ["--poll-window-us", "0"], "window": [], "busy": ["--busy-poll"]}


def fly(tmp_path, transport: str, wait: str, faults: str | None = None) -> tuple[dict[str, np.ndarray], str]:
    log = tmp_path / f"{wait}.auvlog"
    sim_args = [*WAITS[wait], "--resend", "0.02"] + (["--faults", faults] if faults else [])
    flight = Flight(FlightSpec(transport=transport, duration=4.0, log=log, sim_args=sim_args,
                               autopilot_args=WAITS[wait]), ready_timeout=60.0).start()
    try:
        codes = flight.finish(timeout=240.0)
        banner = flight.sim.text("stdout")
        autopilot_out = flight.autopilot.text("stdout") + flight.autopilot.text("stderr")
        autopilot_link = flight.autopilot.status_lines()[-1][1]["link"]
    finally:
        flight.close()
    assert codes == (0, 0), f"{wait}: exit codes {codes}"
    assert ("busy-polled" in banner) == (wait == "busy"), banner
    for out in (banner, autopilot_out):
        assert (f"poll window {POLL_WINDOW_US:g} us" in out) == (wait == "window"), out
    if transport == "zenoh":                # frames taken in the window wake no sleeping end
        sim_link = ast.literal_eval(re.search(r"link=(\{.*?\})", banner).group(1))
        for end, link in (("auv-sim", sim_link), ("auv-autopilot", autopilot_link)):
            woken, rx = link["woken"], link["rx"]
            assert rx >= 399, f"{wait}: {end} received only {rx} frames"
            if wait == "window":            # with loss a lost frame makes both back off: some still sleep
                assert woken < rx, f"window: {end} slept for all its {rx} frames: it has no window"
            else:
                assert woken == (rx if wait == "sleep" else 0), f"{wait}: {end} woken {woken} of {rx}"
    return read_tick_log(log)[1], banner


@pytest.mark.parametrize("transport", ["mavlink", "zenoh"])
def test_the_poll_window_and_busy_polling_fly_the_sleeping_flight_bit_for_bit(tmp_path, transport):
    sleeping, _ = fly(tmp_path, transport, "sleep")
    for wait in ("window", "busy"):
        flown, sim_out = fly(tmp_path, transport, wait, faults=LOSS)
        lost = re.search(r"'fault_lost': (\d+)", sim_out)
        assert lost and int(lost.group(1)) > 0, f"the simulator should have lost (and re-sent) states: {sim_out}"
        _, idx = np.unique(flown["t"], return_index=True)       # a re-sent state is answered once more
        n = min(len(sleeping["t"]), len(idx))
        assert n >= 399, f"{wait}: only {n} ticks"
        for col in COLUMNS:
            a, b = sleeping[col][:n], flown[col][np.sort(idx)][:n]
            assert np.array_equal(a, b), \
                f"{wait}: {col} differs from the sleeping flight at t = {sleeping['t'][np.argmax(a != b)]:.2f} s"
