"""Benchmark for docs/BENCHMARKS.md, "Command start-up": wall time from exec to exit of the
commands that do not fly, next to the bare floor of the same interpreter, interleaved so the
load moves every row alike. Rows: `python -c pass` (floor), `python -c "import numpy"` and
pymavlink's `mavutil` (the floor of any command that opens a MAVLink link: mavutil imports
numpy and, for pyinstaller, the MAVLink 1 "all" dialect), `auv --help`, `auv arm --help` and `auv param list --help`
(the vehicle commands: their parser and every module they fly with), `auv campaign --help`
(a command that flies, for contrast). Medians, min and p90 over --runs rounds.

    .venv/bin/python benchmarks/bench_startup.py              # 15 rounds
    .venv/bin/python benchmarks/bench_startup.py --runs 5 --json
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

ROWS = {
    "python -c pass (floor)": ["-c", "pass"],
    "python -c 'import numpy'": ["-c", "import numpy"],
    "pymavlink's mavutil (as autopilot.mav sets it up)": ["-c", "from autopilot.mav import mavutil"],
    "auv --help": ["-m", "auv_tools.cli", "--help"],
    "auv arm --help": ["-m", "auv_tools.cli", "arm", "--help"],
    "auv param list --help": ["-m", "auv_tools.cli", "param", "list", "--help"],
    "auv campaign --help (flies)": ["-m", "auv_tools.cli", "campaign", "--help"],
}


def once(args: list[str]) -> float:
    t0 = time.perf_counter()
    subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, check=True)
    return time.perf_counter() - t0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args(argv)
    for cmd in ROWS.values():                 # warm the page cache and the bytecode
        once(cmd)
    times = {name: [] for name in ROWS}
    for _ in range(args.runs):
        for name, cmd in ROWS.items():
            times[name].append(once(cmd))
    floor = statistics.median(times["python -c pass (floor)"])
    rows = {name: {"median_s": statistics.median(t), "min_s": min(t),
                   "p90_s": sorted(t)[int(0.9 * (len(t) - 1))], "over_floor": statistics.median(t) / floor}
            for name, t in times.items()}
    if args.json:
        print(json.dumps({"runs": args.runs, "load": os.getloadavg()[0], "rows": rows}, indent=1))
        return 0
    print(f"{args.runs} rounds, load {os.getloadavg()[0]:.1f}")
    print(f"{'command':50s} {'median':>8s} {'min':>8s} {'p90':>8s} {'x floor':>8s}")
    for name, r in rows.items():
        print(f"{name:50s} {r['median_s']:8.3f} {r['min_s']:8.3f} {r['p90_s']:8.3f} {r['over_floor']:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
