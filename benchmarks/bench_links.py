"""Benchmarks for docs/BENCHMARKS.md, "Links and scheduler".

(a) Link round trip, two processes on loopback: this process plays the vehicle and sends a
    StateFrame; a child process plays the autopilot (asyncio, woken by add_reader on the
    transport's fileno, as the autopilot app is) and answers each with an ActuatorFrame
    carrying the same time_usec. Measured: send -> matching answer received, paced at
    absolute deadlines of the given rate, Zenoh vs MAVLink.
(b) Scheduler: RealTimeScheduler with a 100 Hz and a 400 Hz loop on one event loop (as the
    autopilot runs its outer and inner loops) for --duration s: tick-start lateness against
    the absolute deadline, tick-to-tick period error, missed deadlines and overruns, and the
    CPU the spin costs. --compare-sleep repeats it with the spin off (asyncio.sleep only).

    .venv/bin/python benchmarks/bench_links.py                     # 60 s scheduler run, 2000 round trips
    .venv/bin/python benchmarks/bench_links.py --duration 5 --count 300
"""

from __future__ import annotations

import argparse
import asyncio
import os
import subprocess
import sys
import time

import numpy as np

from autopilot.links.factory import open_transport
from autopilot.frames import ActuatorFrame, StateFrame
from autopilot.runtime.scheduler import RealTimeScheduler
from auv_tools.sitl_pair import free_port

Q_IDENTITY = np.array([1.0, 0.0, 0.0, 0.0])


def urls(kind: str, port: int) -> tuple[str, str]:
    """(vehicle url, autopilot url) on loopback."""
    if kind == "zenoh":
        url = f"tcp/127.0.0.1:{port}"
        return url, url
    return f"udpin:127.0.0.1:{port}", f"udpout:127.0.0.1:{port}"


def percentiles_us(samples: list[float]) -> tuple[float, float, float]:
    a = np.asarray(samples) * 1e6
    p50, p99 = np.percentile(a, [50, 99])
    return float(p50), float(p99), float(a.max())


def echo(kind: str, url: str) -> int:
    """Child process: the autopilot end, answering every StateFrame until stdin closes."""
    link = open_transport(kind, url, "autopilot")

    async def main() -> None:
        loop = asyncio.get_running_loop()
        stop = asyncio.Event()

        def on_readable() -> None:
            while (frame := link.recv(0)) is not None:
                link.send(ActuatorFrame(time_usec=frame.time_usec, thrust=0.5, torque=np.zeros(3)))

        loop.add_reader(link.fileno(), on_readable)
        loop.add_reader(sys.stdin.fileno(), stop.set)
        await stop.wait()
        loop.remove_reader(link.fileno())

    try:
        asyncio.run(main())
    finally:
        link.close()
    return 0


def state(seq: int) -> StateFrame:
    return StateFrame(time_usec=seq, epoch=0, xi=np.zeros(3), q=Q_IDENTITY, V=np.array([1.5, 0.0, 0.0]),
                      Omega=np.zeros(3))


def round_trip(link, seq: int, timeout: float) -> float | None:
    """Seconds from sending state `seq` to receiving its answer; None if it never came."""
    t0 = time.perf_counter()
    link.send(state(seq))
    deadline = t0 + timeout
    while (remaining := deadline - time.perf_counter()) > 0:
        frame = link.recv(remaining)
        if frame is not None and frame.time_usec == seq:
            return time.perf_counter() - t0
    return None


def bench_link(kind: str, rate: float, count: int) -> dict:
    port = free_port(kind)
    vehicle_url, autopilot_url = urls(kind, port)
    link = open_transport(kind, vehicle_url, "vehicle")
    child = subprocess.Popen([sys.executable, __file__, "_echo", kind, autopilot_url], stdin=subprocess.PIPE)
    try:
        seq = 1
        t_warm = time.monotonic() + 15.0
        while round_trip(link, seq, 0.05) is None:  # until the child is up and answering
            seq += 1
            if time.monotonic() > t_warm:
                raise RuntimeError(f"{kind}: the echo process did not answer within 15 s")
        for _ in range(100):  # warm-up: first round trips after connecting are slow
            seq += 1
            round_trip(link, seq, 0.5)
        period = 1.0 / rate
        start = time.perf_counter() + period
        samples, lost = [], 0
        for k in range(count):
            pause = start + k * period - time.perf_counter()
            if pause > 0:
                time.sleep(pause)
            seq += 1
            rt = round_trip(link, seq, 0.5)
            if rt is None:
                lost += 1
            else:
                samples.append(rt)
    finally:
        child.stdin.close()
        try:
            child.wait(timeout=10)
        except subprocess.TimeoutExpired:
            child.kill()
            child.wait()
        link.close()
    p50, p99, mx = percentiles_us(samples)
    return {"kind": kind, "rate": rate, "n": len(samples), "lost": lost, "p50": p50, "p99": p99, "max": mx}


def bench_scheduler(duration: float, spin: float, work_us: float) -> list[dict]:
    sched = RealTimeScheduler(spin=spin)
    starts: dict[str, list[float]] = {"outer 100 Hz": [], "inner 400 Hz": []}

    def make(name: str):
        log = starts[name]

        def tick(_tick) -> None:
            t = time.perf_counter()
            log.append(t)
            while time.perf_counter() - t < work_us * 1e-6:
                pass
        return tick

    sched.add("outer 100 Hz", 1 / 100, make("outer 100 Hz"))
    sched.add("inner 400 Hz", 1 / 400, make("inner 400 Hz"))

    async def main() -> None:
        task = asyncio.create_task(sched.run())
        await asyncio.sleep(duration)
        sched.stop()
        await task

    cpu0, wall0 = os.times(), time.perf_counter()
    asyncio.run(main())
    cpu1, wall1 = os.times(), time.perf_counter()
    cpu = (cpu1.user + cpu1.system - cpu0.user - cpu0.system) / (wall1 - wall0)
    rows = []
    for s in sched.stats():
        period_err = np.abs(np.diff(starts[s.name]) - s.period)
        e50, e99 = np.percentile(period_err, [50, 99]) * 1e6
        rows.append({"name": s.name, "spin": spin, "ticks": s.ticks, "missed": s.missed, "overruns": s.overruns,
                     "late_p50": s.lateness_p50 * 1e6, "late_p99": s.lateness_p99 * 1e6,
                     "late_max": s.lateness_max * 1e6, "err_p50": e50, "err_p99": e99,
                     "err_max": float(period_err.max()) * 1e6, "cpu": cpu})
    return rows


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["_echo"]:
        return echo(argv[1], argv[2])
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=60.0, help="s of scheduler run per configuration (60)")
    ap.add_argument("--count", type=int, default=2000, help="round trips per link and rate (2000)")
    ap.add_argument("--rates", default="100,400", help="Hz at which round trips are paced (100,400)")
    ap.add_argument("--kinds", default="zenoh,mavlink", help="transports to measure (zenoh,mavlink)")
    ap.add_argument("--work-us", type=float, default=0.0, help="µs of busy work per tick (0)")
    ap.add_argument("--compare-sleep", action="store_true", help="also run the scheduler without the spin")
    ap.add_argument("--skip-links", action="store_true")
    ap.add_argument("--skip-scheduler", action="store_true")
    args = ap.parse_args(argv)

    if not args.skip_links:
        print("| link | paced at | round trips | lost | p50 µs | p99 µs | max µs |")
        print("|---|---|---|---|---|---|---|")
        for kind in args.kinds.split(","):
            for rate in (float(r) for r in args.rates.split(",")):
                r = bench_link(kind, rate, args.count)
                print(f"| {kind} | {rate:g} Hz | {r['n']} | {r['lost']} | {r['p50']:.0f} | {r['p99']:.0f} "
                      f"| {r['max']:.0f} |", flush=True)
        print()
    if not args.skip_scheduler:
        print(f"Scheduler, {args.duration:g} s, {args.work_us:g} µs work per tick:")
        print("| loop | spin | ticks | missed | overruns | lateness p50 / p99 / max µs "
              "| period error p50 / p99 / max µs | CPU |")
        print("|---|---|---|---|---|---|---|---|")
        for spin in ([1.5e-3, 0.0] if args.compare_sleep else [1.5e-3]):
            for r in bench_scheduler(args.duration, spin, args.work_us):
                print(f"| {r['name']} | {'1.5 ms' if spin else 'off'} | {r['ticks']} | {r['missed']} "
                      f"| {r['overruns']} | {r['late_p50']:.0f} / {r['late_p99']:.0f} / {r['late_max']:.0f} "
                      f"| {r['err_p50']:.0f} / {r['err_p99']:.0f} / {r['err_max']:.0f} | {r['cpu']:.0%} |",
                      flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
