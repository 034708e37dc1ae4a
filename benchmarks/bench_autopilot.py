"""Benchmarks for docs/BENCHMARKS.md, "Autopilot process": `auv-sim run` + `auv-autopilot` as
two processes on loopback (auv_tools/sitl_pair.py), the paper scenario.

(a) Lockstep speed: simulated seconds per wall second of the 200 s paper scenario at
    --speed max, MAVLink and Zenoh, each waiting three ways (both processes alike): lockstep's
    default 500 µs poll window ("mavlink", "zenoh"), sleeping at once ("-sleep":
    --poll-window-us 0) and busy-polled ("-busy": --busy-poll), interleaved, --repeats each;
    the ratio is the simulator's own (simulated time / wall time of its loop, start-up excluded) and the whole flight's wall time including both processes'
    start-up is shown beside it. Each repeat also measures the floor (benchmarks/bench_floor.py:
    a bare state ↔ actuator ping-pong between two processes on the same link, MAVLink or Zenoh,
    waiting the same three ways): "of floor" is a flight's speed over the ceiling (period / mean
    round trip: what a lockstep doing nothing else would reach) of the floor of its link that
    waits as it does, medians of the same run.
(b) Real time: --rt-duration s of real-time flight over MAVLink with the inner loop at 400 Hz,
    --rt-short s for every other row (100 Hz, and the "before" rows); a temporary copy of the
    autopilot config with [rates] inner_hz and [realtime] changed. Once with --rt-args (default
    pinned to CPU 1 at SCHED_FIFO 50) and the [realtime] defaults (timerfd, 0.5 ms busy spin,
    gc.freeze), once with the old scheduling ("before": time-sharing, asyncio's timer, 1.5 ms
    yield-spin, gc as is). Tick lateness (start − absolute deadline) p50/p99/p99.9/max from the
    log's late_us column; missed deadlines and overruns from the autopilot's last status line
    (in parentheses the missed of the first second: arming, mission start); the 1-minute load
    average before and after each. Next to them the floor of the same run: an empty 400 Hz +
    100 Hz RealTimeScheduler in a child process with the same settings and no control work,
    --floor-duration s.

    .venv/bin/python benchmarks/bench_autopilot.py                          # 200 s x 3 each, real time
    .venv/bin/python benchmarks/bench_autopilot.py --skip-realtime --links mavlink,zenoh   # the defaults only
    .venv/bin/python benchmarks/bench_autopilot.py --skip-lockstep --rt-duration 600   # the 10-minute run
    .venv/bin/python benchmarks/bench_autopilot.py --duration 20 --repeats 1 --rt-duration 10 --rt-short 10 \
        --floor-duration 10                                                  # quick

Link latency (state published → setpoint back) is benchmarks/bench_links.py's round trip.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from bench_floor import floor

from autopilot.config import DEFAULT_AUTOPILOT
from autopilot.runtime.tick_log import read_tick_log
from auv_tools.sitl_pair import ChildFailed, Flight, FlightSpec

RATIO = re.compile(r"auv-sim: stopped .* at t=([\d.]+) s after \d+ steps, ([\d.]+) s wall \(x([\d.]+)\)")


LINKS = ("mavlink", "zenoh", "mavlink-sleep", "zenoh-sleep", "mavlink-busy", "zenoh-busy")
WAITS = {"": ([], "window"), "-sleep": (["--poll-window-us", "0"], "blocking"), "-busy": (["--busy-poll"], "busy")}
"""A link's suffix → both processes' flags, and the floor (bench_floor mode) that waits alike."""
FLOOR_COUNT = 2000      # round trips per floor measurement


def wait_of(link: str) -> tuple[str, str]:
    """(transport, suffix) of a --links name."""
    transport, _, suffix = link.partition("-")
    return transport, f"-{suffix}" if suffix else ""


def floor_of(link: str) -> tuple[str, str]:
    """The floor a --links name is measured against: (transport, bench_floor mode)."""
    transport, suffix = wait_of(link)
    return transport, WAITS[suffix][1]


def lockstep_once(link: str, duration: float, out: Path) -> dict:
    transport, suffix = wait_of(link)
    extra = WAITS[suffix][0]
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


BEFORE = {"timer": "asyncio", "spin_margin": 1.5e-3, "busy_spin": False, "gc_freeze": False}
"""[realtime] as the scheduler behaved before it had the section (with no --rt-args)."""
RT_ARGS = "--cpu 1 --rt-priority 50"


def lateness_row(late_us: np.ndarray) -> dict:
    p50, p99, p999 = np.percentile(late_us, [50, 99, 99.9])
    return {"ticks": len(late_us), "p50": p50, "p99": p99, "p999": p999, "max": late_us.max()}


def realtime_toml(settings: dict) -> str:
    def value(v):
        return ("true" if v else "false") if isinstance(v, bool) else f'"{v}"' if isinstance(v, str) else repr(v)
    return "\n[realtime]\n" + "".join(f"{k} = {value(v)}\n" for k, v in settings.items())


def real_time_once(inner_hz: float, duration: float, out: Path, settings: dict, rt_args: list[str]) -> dict:
    config = out / f"autopilot_inner{inner_hz:g}.toml"
    text = DEFAULT_AUTOPILOT.read_text()
    text, n = re.subn(r"(?m)^inner_hz\s*=\s*[\d.]+", f"inner_hz = {inner_hz:.1f}", text)
    if n != 1:
        raise RuntimeError(f"{DEFAULT_AUTOPILOT}: no single 'inner_hz =' line to change")
    if re.search(r"(?m)^\[realtime\]", text):
        raise RuntimeError(f"{DEFAULT_AUTOPILOT} has a [realtime] table: this benchmark writes its own")
    config.write_text(text + realtime_toml(settings))
    spec = FlightSpec(transport="mavlink", lockstep=False, speed=1.0, duration=duration, config=config,
                      log=out / f"rt_{inner_hz:g}.auvlog", status_interval=1.0, autopilot_args=rt_args)
    flight = Flight(spec)
    with flight:
        try:
            flight.finish(timeout=duration + 60)
        except ChildFailed:
            # under load auv-sim can take longer than Flight's 5 s to exit after its stop line, and is
            # then killed: that flight still counts; any other failure does not
            sim_out = flight.sim.text("stdout") + flight.sim.text("stderr")
            if flight.autopilot.proc.poll() != 0 or "auv-sim: stopped" not in sim_out:
                raise
    _, cols = read_tick_log(spec.log)
    statuses = [s for _, s in flight.autopilot.status_lines()]
    inner = statuses[-1]["loops"]["inner"]
    rates = [s["rate_hz"] for s in statuses[1:-1]]
    warnings = [line for line in flight.autopilot.text("stderr").splitlines() if "WARNING" in line]
    t, missed = np.asarray(cols["t"]), np.asarray(cols["missed"])
    first = missed[np.searchsorted(t, t[0] + 1.0)] if len(t) and t[-1] >= t[0] + 1.0 else missed[-1]
    return {**lateness_row(np.asarray(cols["late_us"])), "missed": inner["missed"], "missed_first_s": int(first),
            "overruns": inner["overruns"],
            "rate_median": statistics.median(rates) if rates else float("nan"),
            "failsafes": sorted({s["failsafe"] for s in statuses}), "warnings": warnings}


def floor_child(settings: dict, duration: float) -> dict:
    """The empty loops (this runs in a child process, which [realtime] then pins and raises)."""
    import asyncio

    from autopilot.config import RealTime
    from autopilot.runtime import realtime
    from autopilot.runtime.clock import Timer, WallClock

    rt = RealTime(**settings)
    lines = realtime.apply(rt)
    sched, warning = realtime.scheduler(rt, WallClock())
    timer, overshoot = sched.timer, []

    class Measured(Timer):
        """The scheduler's timer, noting how long after its time each wake-up comes."""

        name = timer.name

        async def sleep_until(self, t: float) -> None:
            await timer.sleep_until(t)
            overshoot.append(time.monotonic() - t)

        def close(self) -> None:
            timer.close()
    sched.timer = Measured()
    late = np.zeros(int(duration * 400) + 8)
    n = [0]

    def inner(tick) -> None:
        if n[0] < len(late):
            late[n[0]] = (tick.now - tick.deadline) * 1e6
            n[0] += 1
    sched.add("outer", 1 / 100, lambda tick: None)
    sched.add("inner", 1 / 400, inner)

    async def run() -> None:
        task = asyncio.create_task(sched.run())
        await asyncio.sleep(duration)
        sched.stop()
        await task
    cpu0 = time.process_time()
    asyncio.run(run())
    stats = sched.stats()[1]
    return {**lateness_row(late[:n[0]]), "missed": stats.missed, "overruns": stats.overruns,
            "cpu": (time.process_time() - cpu0) / duration, "notes": lines + ([warning] if warning else []),
            "timer_us": np.percentile(np.asarray(overshoot) * 1e6, [50, 99, 99.9]).tolist() if overshoot else []}


def floor_once(settings: dict, rt_args: list[str], duration: float) -> dict:
    flags = {"--cpu": "cpu", "--rt-priority": "priority"}
    merged = dict(settings)
    for flag, value in zip(rt_args[::2], rt_args[1::2]):
        merged[flags[flag]] = int(value)
    done = subprocess.run([sys.executable, __file__, "--floor-child", json.dumps([merged, duration])],
                          capture_output=True, text=True, timeout=duration + 60)
    if done.returncode != 0:
        raise RuntimeError(f"floor child failed:\n{done.stderr[-2000:]}")
    return json.loads(done.stdout)


def load() -> str:
    return "{:.1f}".format(os.getloadavg()[0])


def steal_ms(cpu: int | None) -> float:
    """Time the hypervisor kept this virtual machine's CPU `cpu` (None: all) from running, in
    ms since boot (/proc/stat's steal column; 0 where there is no such column)."""
    name = "cpu" if cpu is None else f"cpu{cpu}"
    try:
        with open("/proc/stat") as f:
            for line in f:
                fields = line.split()
                if fields[0] == name and len(fields) > 8:
                    return int(fields[8]) * 1000.0 / os.sysconf("SC_CLK_TCK")
    except OSError:
        pass
    return 0.0


def real_time_table(args, out: Path) -> None:
    rt_args = args.rt_args.split()
    print(f"\n# now: [realtime] defaults + {args.rt_args!r}; before: {BEFORE}, no flags", flush=True)
    print("\n| scheduling | inner loop | s | ticks | lateness p50 / p99 / p99.9 / max µs | missed (first s) | overruns | "
          "status rate, median | failsafes | load 1 min before → after | steal ms (pinned CPU, else all) |\n"
          "|---|---|---|---|---|---|---|---|---|---|---|",
          flush=True)
    notes, timer_lines = set(), []
    rows = [("floor, now", None, args.floor_duration, {}, rt_args),
            ("now", 400.0, args.rt_duration, {}, rt_args),
            ("now", 100.0, args.rt_short, {}, rt_args),
            ("floor, before", None, args.floor_duration, BEFORE, []),
            ("before", 400.0, args.rt_short, BEFORE, []),
            ("before", 100.0, args.rt_short, BEFORE, [])]
    pinned = int(flags_cpu) if (flags_cpu := dict(zip(rt_args[::2], rt_args[1::2])).get("--cpu")) else None
    for name, hz, duration, settings, flags in rows:
        cpu = pinned if flags else None
        before, steal0 = load(), steal_ms(cpu)
        if hz is None:
            r = floor_once(settings, flags, duration)
            notes.update(r["notes"])
            extra = f"CPU {r['cpu']:.0%} | —"
            timer_lines.append(f"# {name}: {settings.get('timer', 'timerfd')} timer wakes p50 / p99 / p99.9 "
                               + " / ".join(f"{x:.0f}" for x in r["timer_us"]) + " µs after its time")
        else:
            r = real_time_once(hz, duration, out, settings, flags)
            notes.update(r["warnings"])
            extra = f"{r['rate_median']:.1f} | {', '.join(r['failsafes'])}"
        missed = f"{r['missed']}" + (f" ({r['missed_first_s']})" if "missed_first_s" in r else "")
        print(f"| {name} | {'empty, 400' if hz is None else f'{hz:g}'} Hz | {duration:g} | {r['ticks']} | "
              f"{r['p50']:.0f} / {r['p99']:.0f} / {r['p999']:.0f} / {r['max']:.0f} | {missed} | "
              f"{r['overruns']} | {extra} | {before} → {load()} | {steal_ms(cpu) - steal0:.0f} |", flush=True)
    for line in timer_lines:
        print(line)
    for note in sorted(notes):
        print(f"# {note}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--duration", type=float, default=200.0, help="simulated s per lockstep flight (default 200)")
    ap.add_argument("--repeats", type=int, default=3, help="lockstep flights per transport (default 3)")
    ap.add_argument("--rt-duration", type=float, default=600.0,
                    help="s of the 400 Hz real-time flight with --rt-args (default 600)")
    ap.add_argument("--rt-short", type=float, default=60.0, help="s of every other real-time flight (default 60)")
    ap.add_argument("--floor-duration", type=float, default=60.0, help="s of each empty-loop floor (default 60)")
    ap.add_argument("--rt-args", default=RT_ARGS, help=f"auv-autopilot real-time flags (default {RT_ARGS!r})")
    ap.add_argument("--floor-child", metavar="JSON", help=argparse.SUPPRESS)
    ap.add_argument("--links", default=",".join(LINKS),
                    help=f"lockstep flights to fly, comma-separated (default {','.join(LINKS)})")
    ap.add_argument("--skip-lockstep", action="store_true")
    ap.add_argument("--skip-realtime", action="store_true")
    args = ap.parse_args(argv)
    if args.floor_child:
        settings, duration = json.loads(args.floor_child)
        print(json.dumps(floor_child(settings, duration)))
        return 0
    with tempfile.TemporaryDirectory(prefix="bench_autopilot_") as tmp:
        out = Path(tmp)
        # a short flight first, not timed: on a cold numba cache its two processes compile every
        # kernel, which a SCHED_FIFO autopilot pinned to one CPU cannot do within its 60 s start-up
        lockstep_once("mavlink", 2.0, out)
        if not args.skip_lockstep:
            links = [name for name in args.links.split(",") if name]
            if unknown := set(links) - set(LINKS):
                ap.error(f"--links: unknown {', '.join(sorted(unknown))} (choose from {', '.join(LINKS)})")
            floors: dict[tuple[str, str], list[dict]] = {floor_of(link): [] for link in links}
            results: dict[str, list[dict]] = {link: [] for link in links}
            for i in range(args.repeats):
                for transport, mode in floors:
                    f = floor(mode, FLOOR_COUNT, link=transport)
                    floors[transport, mode].append(f)
                    print(f"# floor {transport} {mode} #{i}: p50 {f['p50_us']:.0f} µs, p99 {f['p99_us']:.0f} µs, "
                          f"mean {f['mean_us']:.0f} µs (x{f['ratio']:.0f} at 100 Hz)", file=sys.stderr, flush=True)
                for link in links:
                    r = lockstep_once(link, args.duration, out)
                    results[link].append(r)
                    print(f"# {link} #{i}: x{r['ratio']:.1f} (loop {r['loop_wall']:.1f} s wall), "
                          f"whole flight {r['flight_wall']:.1f} s", file=sys.stderr, flush=True)
            print("\n| floor (same run) | measurements | round trip p50 µs, median (min–max) | p99 µs, median | "
                  "mean µs, median | ceiling at 100 Hz (period / mean), median |\n|---|---|---|---|---|---|")
            ceiling = {}
            for (transport, mode), fs in floors.items():
                p50 = [f["p50_us"] for f in fs]
                ceiling[transport, mode] = statistics.median(f["ratio"] for f in fs)
                print(f"| {transport} {mode} | {len(fs)} × {FLOOR_COUNT} | {statistics.median(p50):.0f} "
                      f"({min(p50):.0f}–{max(p50):.0f}) | "
                      f"{statistics.median(f['p99_us'] for f in fs):.0f} | {statistics.median(f['mean_us'] for f in fs):.0f} | "
                      f"×{ceiling[transport, mode]:.0f} |")
            print("\n| link | flights | simulated s / wall s, median (min–max) | of floor | loop wall s, median | "
                  "whole flight wall s, median (start-up included) |\n|---|---|---|---|---|---|")
            for link, rs in results.items():
                ratios = [r["ratio"] for r in rs]
                print(f"| {link} | {len(rs)} × {args.duration:g} s | {statistics.median(ratios):.1f} "
                      f"({min(ratios):.1f}–{max(ratios):.1f}) | "
                      f"{statistics.median(ratios) / ceiling[floor_of(link)]:.2f} | "
                      f"{statistics.median(r['loop_wall'] for r in rs):.1f} | "
                      f"{statistics.median(r['flight_wall'] for r in rs):.1f} |")
        if not args.skip_realtime:
            real_time_table(args, out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
