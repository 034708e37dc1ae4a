"""SITL tier: the vehicle bus under injected faults (docs/sim-link.md, "Faults").

In lockstep, loss, duplication, reordering, delay and corruption on both ends change nothing
the vehicle does: every lost frame comes back by its re-send, duplicates are answered again,
corrupted frames fail their CRC. The flight is the clean flight bit for bit, on MAVLink and
Zenoh, and the counters show what was thrown away. In real time, 30 % loss and 50 ± 20 ms of
delay on both ends leave the vehicle flying its mission without a failsafe (how well it
tracks is measured in docs/RELIABILITY.md).
"""

from __future__ import annotations

import numpy as np
import pytest

from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec

STATE = ("t", "x", "y", "z", "qw", "qx", "qy", "qz", "u", "v", "w", "p", "q", "r", "thrust", "tau_x", "tau_y", "tau_z")
LOCKSTEP_FAULTS = "loss=0.05,duplicate=0.05,reorder=0.05,corrupt=0.02,seed={seed}"   # re-sends every 20 ms


def fly(tmp_path, name: str, transport: str, *, sim_faults: str | None = None, autopilot_faults: str | None = None,
        lockstep: bool = True, duration: float = 6.0):
    log = tmp_path / f"{name}.auvlog"
    spec = FlightSpec(transport=transport, lockstep=lockstep, speed=None if lockstep else 1.0, duration=duration,
                      log=log, sim_args=(["--faults", sim_faults] if sim_faults else []) + ["--resend", "0.02"],
                      autopilot_args=["--faults", autopilot_faults] if autopilot_faults else [])
    flight = Flight(spec, ready_timeout=60.0).start()
    try:
        codes = flight.finish(timeout=240.0)
        sim_summary = flight.sim.tail(3)
    finally:
        flight.close()
    assert codes == (0, 0), f"{name}: exit codes {codes}\n{sim_summary}"
    return read_tick_log(log)[1], sim_summary


@pytest.mark.parametrize("transport", ["mavlink", "zenoh"])
def test_lockstep_with_faults_flies_the_clean_flight_bit_for_bit(tmp_path, transport):
    clean, _ = fly(tmp_path, "clean", transport)
    faulty, sim_summary = fly(tmp_path, "faulty", transport, sim_faults=LOCKSTEP_FAULTS.format(seed=7),
                              autopilot_faults=LOCKSTEP_FAULTS.format(seed=8))
    last = {k: v[-1] for k, v in faulty.items()}
    assert last["duplicate"] > 0 and last["malformed"] > 0, \
        f"the faults should have been seen: duplicate {last['duplicate']}, malformed {last['malformed']}"
    assert "fault_lost" in sim_summary, f"the simulator should report its faults: {sim_summary}"
    n = min(len(clean["t"]), len(faulty["t"]))
    assert n >= 599, f"only {n} ticks"
    _, idx = np.unique(faulty["t"][:n], return_index=True)      # a re-sent state is answered once more
    for col in STATE:
        a, b = clean[col][:len(idx)], faulty[col][np.sort(idx)][:len(idx)]
        assert np.array_equal(a, b), f"{col} differs from the clean flight at t = {clean['t'][np.argmax(a != b)]:.2f} s"


def test_real_time_with_loss_and_delay_flies_on_without_a_failsafe(tmp_path):
    faults = "loss=0.3,delay_ms=50,jitter_ms=20,seed={seed}"
    # 20 s: tuned turns onto the reference's course before it closes (issue 11), in process
    # |ξ̃| is 27.0 m after 10 s, 24.8 m after 12 s and 15.9 m after 20 s
    cols, _ = fly(tmp_path, "rt", "mavlink", lockstep=False, duration=20.0,
                  sim_faults=faults.format(seed=1), autopilot_faults=faults.format(seed=2))
    assert np.all(cols["failsafe"] == 0), f"failsafes: {sorted(set(cols['failsafe']))}"
    active = cols["active"] == 1.0
    err = np.linalg.norm(np.column_stack([cols[c][active] - cols[f"{c}_r"][active] for c in "xyz"]), axis=1)
    t = cols["t"][active]
    assert err[0] > 25.0 and err[t >= t[-1] - 1.0].max() < 21.0, \
        f"|ξ̃| should shrink from the 26.9 m start as on a clean link: {err[0]:.1f} → {err[-1]:.1f} m"
    published = cols["t"][-1] / 0.01
    lost, late = cols["lost"][-1], cols["out_of_order"][-1]
    assert 0.2 * published < lost < 0.4 * published, \
        f"30 % of the states were dropped on the way: the autopilot counted {lost:.0f} of {published:.0f} lost"
    assert late == 0, f"jitter keeps the order of a link's queue: {late:.0f} states came out of order"
