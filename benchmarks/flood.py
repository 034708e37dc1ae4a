"""Benchmark for docs/RELIABILITY.md, "Flooding a ground-station link": what a flood of garbage
on one GCS link costs the control loop and the ground-station service.

Per run: auv-sim at x1 and auv-autopilot flying the paper mission with two GCS links (udpin).
After 2 s of quiet, 20,000 seeded garbage datagrams (auv_tools.stress, half of them starting
with the MAVLink 2 magic byte, from 500 source ports) go to one link over `--spread` s while a
ground station on the other link pings every 0.1 s; then the flooded link is pinged until it
answers (the time after the flood's end); then 20,000 more as fast as the socket goes, and
the same. The tick rate is the autopilot's status line `rate_hz` (answers per wall second),
before and during the flood.

    .venv/bin/python benchmarks/flood.py                 # 4 runs, the figures of docs/RELIABILITY.md
    .venv/bin/python benchmarks/flood.py --runs 1
"""

from __future__ import annotations

import argparse
import os
import statistics
import threading
import time

from auv_tools.gcs.client import GcsClient
from auv_tools.sitl_pair import Flight, FlightSpec, free_port
from auv_tools.stress import flood_udp

FLOOD = 20_000
SOURCES = 500


def ping(g: GcsClient, seq: int, timeout: float) -> float | None:
    """Seconds to the PING answer (None: none within timeout)."""
    t0 = time.monotonic()
    g.mav.ping_send(int(t0 * 1e6), seq, 0, 0)
    deadline = t0 + timeout
    while (left := deadline - time.monotonic()) > 0:
        msg = g.poll(left)
        if msg is not None and msg.get_type() == "PING" and msg.seq == seq:
            return time.monotonic() - t0
    return None


def first_answer(g: GcsClient, seq0: int, since: float) -> float:
    """Seconds from `since` to the first PING answer, retrying every 0.25 s as a GCS does."""
    for k in range(40):
        if ping(g, seq0 + k, 0.25) is not None:
            return time.monotonic() - since
    return float("inf")


def one_run(spread: float, seed: int) -> dict:
    flooded, other = free_port("mavlink"), free_port("mavlink")
    spec = FlightSpec(lockstep=False, speed=1.0, duration=None, status_interval=0.5,
                      autopilot_args=["--gcs", f"udpin:127.0.0.1:{flooded}", "--gcs", f"udpin:127.0.0.1:{other}"])
    flight = Flight(spec).start()
    a, b = GcsClient(f"udpout:127.0.0.1:{flooded}"), GcsClient(f"udpout:127.0.0.1:{other}")
    try:
        if ping(a, 1, 10.0) is None or ping(b, 1, 10.0) is None:
            raise RuntimeError("no PING answer before the flood")
        time.sleep(2.0)
        t_flood = time.monotonic()
        done = threading.Event()
        sender = threading.Thread(target=lambda: (flood_udp("127.0.0.1", flooded, FLOOD, seed=seed,
                                                            duration=spread, sources=SOURCES), done.set()))
        sender.start()
        during, seq = [], 10
        while not done.is_set():
            during.append(ping(b, seq, 2.0))
            seq += 1
            time.sleep(0.1)
        sender.join()
        t_end = time.monotonic()
        after = first_answer(a, 1000, t_end)
        time.sleep(1.0)
        status = flight.autopilot.status_lines()
        burst_s = flood_udp("127.0.0.1", flooded, FLOOD, seed=seed + 1, sources=SOURCES)
        after_burst = first_answer(a, 2000, time.monotonic())
    finally:
        a.close()
        b.close()
        flight.close()
    before = [s["rate_hz"] for w, s in status if t_flood - 2.0 <= w < t_flood]
    flood = [s["rate_hz"] for w, s in status if t_flood + 0.5 <= w <= t_end]
    answered = [x for x in during if x is not None]
    return {"rate_before": statistics.median(before), "rate_during": statistics.median(flood),
            "rate_during_min": min(flood), "other_p50_ms": 1e3 * statistics.median(answered),
            "other_max_ms": 1e3 * max(answered), "other_missed": len(during) - len(answered),
            "after_s": after, "burst_s": burst_s, "after_burst_s": after_burst}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--runs", type=int, default=4)
    ap.add_argument("--spread", type=float, default=3.0, help="s over which the first flood is spread (default 3)")
    args = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = []
    for k in range(args.runs):
        r = one_run(args.spread, seed=13 + 2 * k)
        rows.append(r)
        print(f"run {k + 1}: tick rate {r['rate_before']:.0f} Hz before, {r['rate_during']:.0f} Hz during "
              f"(lowest window {r['rate_during_min']:.0f}); other link PING p50 {r['other_p50_ms']:.1f} ms, "
              f"max {r['other_max_ms']:.1f} ms, missed {r['other_missed']}; flooded link answers "
              f"{r['after_s']:.2f} s after the flood, {r['after_burst_s']:.2f} s after a burst sent in "
              f"{r['burst_s']:.2f} s", flush=True)
    med = {key: statistics.median(r[key] for r in rows) for key in rows[0]}
    print(f"median of {len(rows)}: tick rate {med['rate_before']:.0f} -> {med['rate_during']:.0f} Hz "
          f"(ratio {med['rate_during'] / med['rate_before']:.3f}); other link PING p50 {med['other_p50_ms']:.1f} ms; "
          f"answer after the flood {med['after_s']:.2f} s, after the burst {med['after_burst_s']:.2f} s")
    print(f"load average 1 min: {load0:.2f} at start, {os.getloadavg()[0]:.2f} at end; {os.cpu_count()} CPUs")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
