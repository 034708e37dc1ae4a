"""The fuzz campaign of docs/RELIABILITY.md, "Fuzzing": every fuzz target of tests/unit/test_fuzz_*.py
under the `fuzz` profile (tests/unit/fuzzing.py: random, a 2 s deadline per case, the hang
watchdog), one pytest process per target, and a table of cases, crashes, hangs and time.

    ./dev.sh fuzz                                   # 10^5 cases per target, two at a time
    ./dev.sh fuzz --examples 1000 -k vehicle_bus    # a quick look at some targets
    ./dev.sh fuzz --max-minutes 20                  # 10^5, or what 20 min per target gives

Cases are the examples hypothesis ran to completion (its statistics: passing + failing, not
the invalid ones a strategy filtered out). A crash is a target that failed; a hang is a failure
by the watchdog (`Hang`) or the deadline (`DeadlineExceeded`). With --max-minutes, a short
calibration run of each target gives its rate, and a target whose 10^5 cases would take longer
runs as many as fit. A failing target prints hypothesis's minimal case and a
@reproduce_failure blob in its log (--logs DIR): docs/RELIABILITY.md says how to replay it.
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
FILES = sorted(str(p.relative_to(ROOT)) for p in (ROOT / "tests" / "unit").glob("test_fuzz_*.py"))
STATS = re.compile(r"(\d+) passing, (\d+) failing, and (\d+) invalid")
GENERATE = re.compile(r"during generate phase \(([\d.]+) seconds\)")
CALIBRATION = 300


def targets(pattern: str | None) -> list[str]:
    """The node ids of the fuzz targets (hypothesis tests named *fuzz*), collected by pytest."""
    args = [sys.executable, "-m", "pytest", "--collect-only", "-q", "-p", "no:cacheprovider", *FILES]
    if pattern:
        args += ["-k", pattern]
    out = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, env=_env(10)).stdout
    ids = [line.strip() for line in out.splitlines() if "::" in line]
    return [i for i in ids if "fuzz" in i.split("::", 1)[1].lower()]


def _env(examples: int) -> dict[str, str]:
    return {**os.environ, "AUV_FUZZ_PROFILE": "fuzz", "AUV_FUZZ_EXAMPLES": str(examples)}


def run(node: str, examples: int, log: Path | None) -> dict:
    """One target in its own pytest process: cases, outcome, wall and CPU time."""
    args = [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", "--hypothesis-show-statistics", node]
    start = time.monotonic()
    proc = subprocess.Popen(args, cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                            env=_env(examples))
    output = proc.stdout.read()
    _, status, usage = os.wait4(proc.pid, 0)          # reaped here, for its CPU time
    proc.returncode = os.waitstatus_to_exitcode(status)
    proc.stdout.close()
    wall = time.monotonic() - start
    if log is not None:
        log.mkdir(parents=True, exist_ok=True)
        (log / (re.sub(r"[^A-Za-z0-9_.-]+", "_", node) + ".log")).write_text(output)
    stats = output.split("Hypothesis Statistics")[-1]
    cases = sum(int(p) + int(f) for p, f, _ in STATS.findall(stats)[:1])
    generating = float(GENERATE.findall(stats)[0]) if GENERATE.search(stats) else wall
    failed = proc.returncode != 0
    hang = failed and bool(re.search(r"\b(Hang|DeadlineExceeded)\b", output))
    return {"target": node, "examples": examples, "cases": cases, "crashes": int(failed and not hang),
            "hangs": int(hang), "wall_s": round(wall, 1), "generate_s": round(generating, 1),
            "returncode": proc.returncode,
            "cpu_s": round(usage.ru_utime + usage.ru_stime, 1)}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--examples", type=lambda s: int(float(s)), default=100_000, help="cases per target (10^5)")
    ap.add_argument("--max-minutes", type=float, default=None,
                    help="per target: run fewer cases where the full count would take longer than this")
    ap.add_argument("--jobs", type=int, default=2, help="targets run at once (default 2)")
    ap.add_argument("-k", dest="pattern", default=None, help="only the targets pytest -k selects")
    ap.add_argument("--logs", type=Path, default=None, help="keep each target's pytest output here")
    ap.add_argument("--json", type=Path, default=None, help="write the results here too")
    args = ap.parse_args(argv)

    nodes = targets(args.pattern)
    if not nodes:
        print("no fuzz target selected", file=sys.stderr)
        return 2
    plan = {node: args.examples for node in nodes}
    if args.max_minutes is not None:
        with ThreadPoolExecutor(args.jobs) as pool:
            calibrated = list(pool.map(lambda n: run(n, min(CALIBRATION, args.examples), None), nodes))
        for c in calibrated:
            rate = c["cases"] / max(c["generate_s"], 0.1)       # cases per second, start-up aside
            plan[c["target"]] = max(1, min(args.examples, int(rate * args.max_minutes * 60)))
    print(f"{len(nodes)} targets, {args.jobs} at a time", file=sys.stderr, flush=True)

    def one(node: str) -> dict:
        result = run(node, plan[node], args.logs)
        print(f"  {node}: {result['cases']} cases, {result['crashes']} crashes, {result['hangs']} hangs, "
              f"{result['wall_s']} s", file=sys.stderr, flush=True)
        return result

    started = time.monotonic()
    with ThreadPoolExecutor(args.jobs) as pool:
        results = list(pool.map(one, nodes))
    total = time.monotonic() - started
    print("| target | cases | crashes | hangs | time (s) | CPU (s) |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in results:
        print(f"| `{r['target'].removeprefix('tests/unit/')}` | {r['cases']:,} | {r['crashes']} | {r['hangs']} "
              f"| {r['wall_s']:.0f} | {r['cpu_s']:.0f} |")
    print(f"\n{sum(r['cases'] for r in results):,} cases in {total / 60:.1f} min; "
          f"{sum(r['crashes'] for r in results)} crashes, {sum(r['hangs'] for r in results)} hangs")
    if args.json is not None:
        args.json.write_text(json.dumps({"results": results, "wall_s": round(total, 1), "jobs": args.jobs,
                                         "max_minutes": args.max_minutes}, indent=1) + "\n")
    return 1 if any(r["returncode"] for r in results) else 0


if __name__ == "__main__":
    sys.exit(main())
