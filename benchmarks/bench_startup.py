"""Benchmark for docs/BENCHMARKS.md, "Command start-up": wall time from exec to exit of the
commands that do not fly, next to the bare floor of the same interpreter, interleaved so the
load moves every row alike. Rows: `python -c pass` (floor), `python -c "import numpy"`,
pymavlink's `mavutil` imported plainly (common dialect: it imports numpy for its log tools and,
for pyinstaller, the MAVLink 1 "all" dialect) and as `autopilot.mav` sets it up (the log tools
deferred: the floor of any command that opens a MAVLink link), `auv --help`, `auv arm --help` and `auv param list --help`
(the vehicle commands: their parser and every module they fly with), `auv campaign --help`
(a command that flies, for contrast), and `auv arm` run for real against a port where no
vehicle answers, `--timeout 0.05` (start-up, the link opened, 50 ms of waiting, the refusal).
Medians, min and p90 over --runs rounds. `--before DIR` runs the `auv` rows from another
checkout too, interleaved in the same rounds.

    .venv/bin/python benchmarks/bench_startup.py              # 15 rounds
    .venv/bin/python benchmarks/bench_startup.py --runs 5 --json
    .venv/bin/python benchmarks/bench_startup.py --before ../old-checkout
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
    "pymavlink's mavutil, plain (common dialect)": ["-c", "import os; os.environ['MAVLINK20'] = '1'; "
                                                    "os.environ['MAVLINK_DIALECT'] = 'common'; "
                                                    "from pymavlink import mavutil"],
    "pymavlink's mavutil (as autopilot.mav sets it up)": ["-c", "from autopilot.mav import mavutil"],
    "auv --help": ["-m", "auv_tools.cli", "--help"],
    "auv arm --help": ["-m", "auv_tools.cli", "arm", "--help"],
    "auv param list --help": ["-m", "auv_tools.cli", "param", "list", "--help"],
    "auv campaign --help (flies)": ["-m", "auv_tools.cli", "campaign", "--help"],
    "auv arm, no vehicle (--timeout 0.05)": ["-m", "auv_tools.cli", "arm", "--connect", "udpout:127.0.0.1:9",
                                             "--timeout", "0.05"],
}
REFUSED = {"auv arm, no vehicle (--timeout 0.05)": 1}
"""Rows whose command is expected to exit with this code (no vehicle answers)."""


CHILD_ENV = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
"""The commands run as an installed tool does, from cached bytecode: with PYTHONDONTWRITEBYTECODE
(set in some shells and containers) every run would compile the project's sources again, about
0.03 s of an `auv arm`."""


def once(args: list[str], cwd: str | None = None, code: int = 0) -> float:
    t0 = time.perf_counter()
    done = subprocess.run([sys.executable, *args], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, cwd=cwd,
                          env=CHILD_ENV)
    elapsed = time.perf_counter() - t0
    if done.returncode != code:
        raise SystemExit(f"{' '.join(args)} (in {cwd or '.'}) exited {done.returncode}, expected {code}")
    return elapsed


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--runs", type=int, default=15)
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--before", metavar="DIR", help="another checkout whose `auv` rows run beside these")
    args = ap.parse_args(argv)
    runs = [(name, cmd, None) for name, cmd in ROWS.items()]
    if args.before:
        before = os.path.abspath(args.before)
        if not os.path.isfile(os.path.join(before, "auv_tools", "cli.py")):
            ap.error(f"--before {args.before}: not a checkout of this project (no auv_tools/cli.py)")
        runs += [(f"before: {name}", cmd, before) for name, cmd in ROWS.items() if name.startswith("auv")]
    for name, cmd, cwd in runs:              # warm the page cache and the bytecode
        once(cmd, cwd, REFUSED.get(name.removeprefix("before: "), 0))
    times = {name: [] for name, _, _ in runs}
    for _ in range(args.runs):
        for name, cmd, cwd in runs:
            times[name].append(once(cmd, cwd, REFUSED.get(name.removeprefix("before: "), 0)))
    floor = statistics.median(times["python -c pass (floor)"])
    rows = {name: {"median_s": statistics.median(t), "min_s": min(t),
                   "p90_s": sorted(t)[int(0.9 * (len(t) - 1))], "over_floor": statistics.median(t) / floor}
            for name, t in times.items()}
    if args.json:
        print(json.dumps({"runs": args.runs, "load": os.getloadavg()[0], "rows": rows}, indent=1))
        return 0
    print(f"{args.runs} rounds, load {os.getloadavg()[0]:.1f}")
    print(f"{'command':58s} {'median':>8s} {'min':>8s} {'p90':>8s} {'x floor':>8s}")
    for name, r in rows.items():
        print(f"{name:58s} {r['median_s']:8.3f} {r['min_s']:8.3f} {r['p90_s']:8.3f} {r['over_floor']:8.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
