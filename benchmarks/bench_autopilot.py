"""Benchmarks for docs/BENCHMARKS.md, "Autopilot process": `auv-sim run` + `auv-autopilot` as
two processes on loopback (auv_tools/sitl_pair.py), the paper scenario.

(a) Lockstep speed: simulated seconds per wall second of the 200 s paper scenario at
    --speed max, MAVLink and Zenoh, blocking and busy-polled (--busy-poll on both processes),
    interleaved, --repeats each; the ratio is the simulator's own (simulated time / wall time
    of its loop, start-up excluded) and the whole flight's wall time including both processes'
    start-up is shown beside it. Each repeat also measures the floor (benchmarks/bench_floor.py:
    a bare ODOMETRY ↔ HIL_ACTUATOR_CONTROLS ping-pong between two processes, blocking and
    busy-polled): "of floor" is a flight's speed over the floor's ceiling (period / mean round
    trip: what a lockstep doing nothing else would reach) of the same mode, medians of the same run.
(b) Real time: --rt-duration s of real-time flight over MAVLink with the inner loop at 100 Hz
    and at 400 Hz (a temporary copy of the autopilot config with [rates] inner_hz changed):
    tick lateness (start − absolute deadline) p50/p99/max from the log's late_us column,
    missed deadlines and overruns from the autopilot's last status line.

    .venv/bin/python benchmarks/bench_autopilot.py                          # 200 s x 3 each, 60 s real time
    .venv/bin/python benchmarks/bench_autopilot.py --skip-realtime --links mavlink,zenoh   # blocking only
    .venv/bin/python benchmarks/bench_autopilot.py --duration 20 --repeats 1 --rt-duration 10   # quick

Link latency (state published → setpoint back) is benchmarks/bench_links.py's round trip.
"""

from __future__ import annotations

import argparse
import re
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_floor import floor

from autopilot.config import DEFAULT_AUTOPILOT
from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec

RATIO = re.compile(r"auv-sim: stopped .* at t=([\d.]+) s after \d+ steps, ([\d.]+) s wall \(x([\d.]+)\)")


LINKS = ("mavlink", "zenoh", "mavlink-busy", "zenoh-busy")
FLOOR_COUNT = 2000      # round trips per floor measurement


def lockstep_once(link: str, duration: float, out: Path) -> dict:
    transport, busy = link.removesuffix("-busy"), link.endswith("-busy")
    extra = ["--busy-poll"] if busy else []
    spec = FlightSpec(transport=transport, duration=duration, log=out / f"ls_{link}.auvlog", status_interval=1.0,
                      sim_args=extra, autopilot_args=extra)
    wall0 = time.monotonic()
    flight = Flight(spec)
    with flight:
        flight.finish(timeout=duration * 5 + 120)
    wall = time.monotonic() - wall0
    m = RATIO.search(flight.sim.text("stdout") + "\n" + flight.sim.text("stderr"))
    if m is None:
        raise RuntimeError(f"no stop line from auv-sim:\n{flight.sim.tail()}")
    sim_t, loop_wall, _ = float(m.group(1)), float(m.group(2)), float(m.group(3))
    return {"ratio": sim_t / loop_wall, "loop_wall": loop_wall, "flight_wall": wall,
            "flight_ratio": sim_t / wall}


def real_time_once(inner_hz: float, duration: float, out: Path) -> dict:
    config = out / f"autopilot_inner{inner_hz:g}.toml"
    text = DEFAULT_AUTOPILOT.read_text()
    text, n = re.subn(r"(?m)^inner_hz\s*=\s*[\d.]+", f"inner_hz = {inner_hz:.1f}", text)
    if n != 1:
        raise RuntimeError(f"{DEFAULT_AUTOPILOT}: no single 'inner_hz =' line to change")
    config.write_text(text)
    spec = FlightSpec(transport="mavlink", lockstep=False, speed=1.0, duration=duration, config=config,
                      log=out / f"rt_{inner_hz:g}.auvlog", status_interval=1.0)
    flight = Flight(spec)
    with flight:
        flight.finish(timeout=duration + 60)
    _, cols = read_tick_log(spec.log)
    late = cols["late_us"]
    statuses = [s for _, s in flight.autopilot.status_lines()]
    inner = statuses[-1]["loops"]["inner"]
    rates = [s["rate_hz"] for s in statuses[1:-1]]
    p50, p99 = np.percentile(late, [50, 99])
    return {"ticks": len(late), "p50": p50, "p99": p99, "max": late.max(), "missed": inner["missed"],
            "overruns": inner["overruns"], "rate_median": statistics.median(rates) if rates else float("nan"),
            "failsafes": sorted({s["failsafe"] for s in statuses})}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=200.0, help="simulated s per lockstep flight (default 200)")
    ap.add_argument("--repeats", type=int, default=3, help="lockstep flights per transport (default 3)")
    ap.add_argument("--rt-duration", type=float, default=60.0, help="s per real-time flight (default 60)")
    ap.add_argument("--links", default=",".join(LINKS),
                    help=f"lockstep flights to fly, comma-separated (default {','.join(LINKS)})")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_autopilot_") as tmp:
        out = Path(tmp)
        if not args.skip_lockstep:
            links = [name for name in args.links.split(",") if name]
            if unknown := set(links) - set(LINKS):
                ap.error(f"--links: unknown {', '.join(sorted(unknown))} (choose from {', '.join(LINKS)})")
            modes = sorted({"busy" if link.endswith("-busy") else "blocking" for link in links})
            floors: dict[str, list[dict]] = {mode: [] for mode in modes}
            results: dict[str, list[dict]] = {link: [] for link in links}
            for i in range(args.repeats):
                for mode in modes:
                    f = floor(mode, FLOOR_COUNT)
                    floors[mode].append(f)
                    print(f"# floor {mode} #{i}: p50 {f['p50_us']:.0f} µs, p99 {f['p99_us']:.0f} µs, "
                          f"mean {f['mean_us']:.0f} µs (x{f['ratio']:.0f} at 100 Hz)", file=sys.stderr, flush=True)
                for link in links:
                    r = lockstep_once(link, args.duration, out)
                    results[link].append(r)
                    print(f"# {link} #{i}: x{r['ratio']:.1f} (loop {r['loop_wall']:.1f} s wall), "
                          f"whole flight {r['flight_wall']:.1f} s", file=sys.stderr, flush=True)
            print("\n| floor (same run) | measurements | round trip p50 µs, median (min–max) | p99 µs, median | "
                  "mean µs, median | ceiling at 100 Hz (period / mean), median |\n|---|---|---|---|---|---|")
            ceiling = {}
            for mode, fs in floors.items():
                p50 = [f["p50_us"] for f in fs]
                ceiling[mode] = statistics.median(f["ratio"] for f in fs)
                print(f"| {mode} | {len(fs)} × {FLOOR_COUNT} | {statistics.median(p50):.0f} ({min(p50):.0f}–{max(p50):.0f}) | "
                      f"{statistics.median(f['p99_us'] for f in fs):.0f} | {statistics.median(f['mean_us'] for f in fs):.0f} | "
                      f"×{ceiling[mode]:.0f} |")
            print("\n| link | flights | simulated s / wall s, median (min–max) | of floor | loop wall s, median | "
                  "whole flight wall s, median (start-up included) |\n|---|---|---|---|---|---|")
            for link, rs in results.items():
                ratios = [r["ratio"] for r in rs]
                mode = "busy" if link.endswith("-busy") else "blocking"
                print(f"| {link} | {len(rs)} × {args.duration:g} s | {statistics.median(ratios):.1f} "
                      f"({min(ratios):.1f}–{max(ratios):.1f}) | {statistics.median(ratios) / ceiling[mode]:.2f} | "
                      f"{statistics.median(r['loop_wall'] for r in rs):.1f} | "
                      f"{statistics.median(r['flight_wall'] for r in rs):.1f} |")
        if not args.skip_realtime:
            print("\n| inner loop | ticks | lateness p50 / p99 / max µs | missed | overruns | "
                  "status rate, median | failsafes seen |\n|---|---|---|---|---|---|---|")
            for hz in (100.0, 400.0):
                r = real_time_once(hz, args.rt_duration, out)
                print(f"| {hz:g} Hz | {r['ticks']} | {r['p50']:.0f} / {r['p99']:.0f} / {r['max']:.0f} | "
                      f"{r['missed']} | {r['overruns']} | {r['rate_median']:.1f} | {', '.join(r['failsafes'])} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
