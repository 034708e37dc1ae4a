"""SITL tier: a flood of garbage on one GCS link (docs/RELIABILITY.md, "GCS flood").

Real time (the control loop's rate is the thing measured): auv-sim at x1 and auv-autopilot
flying the paper mission with two GCS links. 20,000 seeded garbage datagrams from 500 source
ports go to one link
over ~3 s, then 20,000 more as fast as the socket goes. The control loop keeps its rate, the
other link answers PING throughout, and the flooded link answers a request within 1 s of each
flood's end.
"""

from __future__ import annotations

import threading
import time

import numpy as np

from auv_tools.sitl_pair import Flight, FlightSpec, free_port
from auv_tools.stress import flood_udp
from test_gcs import Gcs

FLOOD = 20_000
FLOOD_SECONDS = 3.0
SOURCES = 500            # source ports, as from many hosts


def ping_latency(g: Gcs, seq: int, timeout: float = 2.0) -> float | None:
    t0 = time.monotonic()
    g.mav.ping_send(int(t0 * 1e6), seq, 0, 0)
    pong = g.recv("PING", timeout, lambda m: m.seq == seq and m.target_system == 255)
    return time.monotonic() - t0 if pong is not None else None


def test_a_garbage_flood_slows_neither_the_loop_nor_the_other_link(tmp_path):
    flooded, other = free_port("mavlink"), free_port("mavlink")
    spec = FlightSpec(lockstep=False, speed=1.0, duration=None, state_dir=tmp_path, status_interval=0.5,
                      autopilot_args=["--gcs", f"udpin:127.0.0.1:{flooded}", "--gcs", f"udpin:127.0.0.1:{other}"])
    flight = Flight(spec).start()
    a, b = Gcs(flooded), Gcs(other)
    try:
        assert ping_latency(a, 1, 10.0) is not None and ping_latency(b, 1, 10.0) is not None, "no PING answer"
        time.sleep(2.0)
        t_flood = time.monotonic()
        done = threading.Event()
        took = []
        sender = threading.Thread(target=lambda: (took.append(flood_udp("127.0.0.1", flooded, FLOOD, seed=13,
                                                                        duration=FLOOD_SECONDS, sources=SOURCES)), done.set()))
        sender.start()
        during, seq = [], 10
        while not done.is_set():
            during.append(ping_latency(b, seq))
            seq += 1
            time.sleep(0.1)
        sender.join()
        t_end = time.monotonic()
        after = None
        for k in range(10):                     # the first request after the flood, retried as a GCS does
            after = ping_latency(a, 1000 + k, 0.25)
            if after is not None:
                break
        answered_after = time.monotonic() - t_end
        time.sleep(1.0)
        status = flight.autopilot.status_lines()
        burst = flood_udp("127.0.0.1", flooded, FLOOD, seed=14, sources=SOURCES)      # the same, as fast as the socket goes
        t_burst = time.monotonic()
        for k in range(10):
            if ping_latency(a, 2000 + k, 0.25) is not None:
                break
        answered_after_burst = time.monotonic() - t_burst
    finally:
        a.close()
        b.close()
        flight.close()

    assert took and took[0] < FLOOD_SECONDS + 2.0, f"the flood took {took} s to send"
    assert answered_after < 1.0, f"the flooded link answered {answered_after:.2f} s after the flood ended (want < 1 s)"
    assert all(x is not None for x in during), f"the other link missed PINGs during the flood: {during}"
    assert max(during) < 0.5, f"the other link answered within {max(during):.3f} s during the flood (want < 0.5 s)"
    before_rates = [s["rate_hz"] for w, s in status if t_flood - 2.0 <= w < t_flood]
    flood_rates = [s["rate_hz"] for w, s in status if t_flood + 0.5 <= w <= t_end]
    assert before_rates and len(flood_rates) >= 3, f"status lines: {len(before_rates)} before, {len(flood_rates)} during"
    # a shared 2-core machine (the flood's sender takes one) may cost one window a few ticks:
    # judge the median and the total, not the worst window
    assert np.median(flood_rates) >= 0.95 * np.median(before_rates) and \
        np.mean(flood_rates) >= 0.9 * np.median(before_rates), \
        f"tick rate during the flood {flood_rates} vs {before_rates} before"
    assert answered_after_burst < 1.0, \
        f"after a burst of {FLOOD} in {burst:.2f} s the flooded link answered after {answered_after_burst:.2f} s"
    gcs = status[-1][1]["gcs"][f"udpin:127.0.0.1:{flooded}"]
    assert gcs["garbage"] + gcs["bad"] > FLOOD / 4, f"the flood was not seen (or not counted): {gcs}"
    last = status[-1][1]
    assert last["failsafe"] == "none" and last["armed"], f"after the flood: {last['failsafe']}, armed {last['armed']}"
