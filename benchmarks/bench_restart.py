"""Benchmarks for docs/RELIABILITY.md, section 3 "Crashes and restarts", and docs/BENCHMARKS.md,
"Restarts": kill -9 of the autopilot and of the simulator mid-mission, on one SITL pair
(auv_tools/restart_drill.py's Rig: the calm scenario, the autopilot's GCS link toward a
ground station in this process, one state directory for every autopilot process).

(a) Restart times, --runs rounds, each: arm and start the stored 200-item mission, fly
    --fly s of AUTO, kill -9 the autopilot, start it again; times from the kill to its
    "autopilot up", to the first HEARTBEAT and to the boot STATUSTEXT at the ground station,
    and to the 200 items downloaded and found identical. Then arm and start again, fly, kill
    -9 the simulator, start it again: kill → the first failsafe and → link_lost; the new
    simulator's start → its first state → the autopilot's controller running again and its
    first status line flying (active, failsafe none). Medians, min and max.
(b) Kill points (--kill-points N each, seeded): in a burst of PARAM_SETs sent without
    waiting (1 to 48 values, kill right after the last, so most likely inside a save), and in
    a 200-item upload (right after the last item went out, its ACK not back, then after a
    random item 1 to 199) or right after its MISSION_ACK. After each restart: the parameter is the
    last value echoed or one sent after it, the mission is the previous or the new one whole,
    no state file damaged; counts of each outcome.

Real time by default (the simulator at x1 flies on while the autopilot is dead);
--lockstep for both processes in lockstep at --speed max (the figures of the SITL test).

    .venv/bin/python benchmarks/bench_restart.py                       # 5 runs, 10 kill points each
    .venv/bin/python benchmarks/bench_restart.py --runs 2 --kill-points 3   # quick
    .venv/bin/python benchmarks/bench_restart.py --lockstep
"""

from __future__ import annotations

import argparse
import random
import statistics
import sys
import tempfile
import time
from pathlib import Path

from autopilot.mission.items import Mission
from auv_tools.restart_drill import Rig, kill_in_param_burst, kill_in_upload, loop_mission, survey_mission

STORM = "FS_GCS_TMO"


def check_boot(rig: Rig, r, pid: int) -> None:
    if not r.boot_text.startswith(f"Rebooted after an unclean stop (pid {pid}") or "disarmed, STANDBY" not in r.boot_text:
        raise RuntimeError(f"unexpected boot report after killing pid {pid}: {r.boot_text!r}")
    text = rig.autopilot.text("stderr")
    if "damaged" in text or "CRITICAL" in text:
        raise RuntimeError(f"a damaged state file after a kill:\n{text}")


ABORTED = []      # MISSION_STARTs that a failsafe aborted before `seconds` of AUTO (real time, busy machine)


def fly(rig: Rig, seconds: float) -> None:
    """Arm, MISSION_START, `seconds` of AUTO. In real time the mission is planned in the
    autopilot's worker process (docs/autopilot.md, "Commands that plan"), so the start no
    longer stalls the loop; a failsafe on a busy machine can still abort to SURFACE: then
    start again (counted in ABORTED)."""
    rig.gcs.arm(timeout=10.0)
    for _ in range(5):
        t0 = time.monotonic()
        rig.gcs.mission_start(0, 0, timeout=10.0)
        rig.gcs.listen(seconds)
        flown = rig.status(t0 + 0.5)
        if flown and all(s["mode"] == "AUTO" and s["failsafe"] == "none" for s in flown):
            return
        ABORTED.append(time.monotonic())
    raise RuntimeError(f"could not fly {seconds:g} s of AUTO without a failsafe; {rig.tails()}")


def restart_times(rig: Rig, runs: int, seconds: float, mission) -> dict[str, list[float]]:
    out: dict[str, list[float]] = {}

    def add(key, value):
        out.setdefault(key, []).append(value)

    for i in range(runs):
        fly(rig, seconds)
        pid = rig.autopilot.proc.pid
        rig.kill_autopilot()
        r = rig.restart_autopilot(pid)
        check_boot(rig, r, pid)
        intact, got, done = rig.mission_intact(mission)
        if not intact:
            raise RuntimeError(f"run {i}: the stored mission after the kill has {len(got)} items, not the {len(mission)}")
        for key in ("to_up", "to_heartbeat", "to_boot_text"):
            add(key, getattr(r, key))
        add("to_mission", done - r.spawn)
        fly(rig, seconds)
        s = rig.sim_drill()
        for key, value in vars(s).items():
            if isinstance(value, float):
                add(key, value)
        out.setdefault("first_failsafe", []).append(s.first_failsafe)
        out.setdefault("mode_after", []).append(s.mode_after)
        print(f"# run {i}: autopilot up {r.to_up:.2f} s, HEARTBEAT {r.to_heartbeat:.2f} s, boot text "
              f"{r.to_boot_text:.2f} s, mission intact {done - r.spawn:.2f} s; simulator: {s.first_failsafe} "
              f"{s.to_failsafe:.2f} s, link_lost {s.to_link_lost:.2f} s; new one: its first state taken "
              f"{s.spawn_to_epoch:.2f} s, controller running {s.spawn_to_back:.2f} s, flying {s.spawn_to_tracking:.2f} s "
              f"({s.mode_after})",
              file=sys.stderr, flush=True)
    return out


def kill_points(rig: Rig, n: int, seed: int) -> dict:
    rng = random.Random(seed)
    results = {"param": {}, "upload": {}, "acked": {}, "download_200": []}
    g = rig.gcs
    value = g.param_get(STORM)
    next_value = 10.0
    for _ in range(n):
        count = rng.randint(1, 48)
        values = [next_value + 0.5 * k for k in range(count)]
        next_value += 0.5 * count
        kill = kill_in_param_burst(rig, STORM, value, values)
        r = rig.restart_autopilot(kill.pid)
        check_boot(rig, r, kill.pid)
        value = g.param_get(STORM)
        verdict = kill.verdict(value)
        results["param"][verdict] = results["param"].get(verdict, 0) + 1
        print(f"# PARAM_SET burst: {len(kill.sent)} sent, {len(kill.echoed)} echoed, after the restart {value:g} "
              f"({verdict})", file=sys.stderr, flush=True)
    missions = [survey_mission(200), survey_mission(200, spacing=26.0)]
    current = rig.mission_intact(missions[0])[1]
    points = [200] + [rng.randint(1, 199) for _ in range(n - 1)]    # 200: the last item sent, no ACK yet
    for k in range(2 * n):
        new = missions[1] if current == missions[0] else missions[0]
        acked = k % 2 == 1
        kill = kill_in_upload(rig, new, None if acked else points[k // 2])
        r = rig.restart_autopilot(kill.pid)
        check_boot(rig, r, kill.pid)
        t0 = time.monotonic()
        _, got, done = rig.mission_intact(new)
        if len(got) == 200:
            results["download_200"].append(done - t0)
        verdict = "new" if got == new else "previous" if got == current else f"WRONG ({len(got)} items)"
        bucket = results["acked" if acked else "upload"]
        bucket[verdict] = bucket.get(verdict, 0) + 1
        print(f"# upload killed {'after its ACK' if acked else f'after item {kill.items_sent}'}: {verdict}",
              file=sys.stderr, flush=True)
        current = got
    return results


def row(what: str, values: list[float], unit: str = "s") -> str:
    med = statistics.median(values)
    if unit == "ms":
        return f"| {what} | {len(values)} | {med * 1e3:.0f} ms | {min(values) * 1e3:.0f} – {max(values) * 1e3:.0f} ms |"
    return f"| {what} | {len(values)} | {med:.2f} s | {min(values):.2f} – {max(values):.2f} s |"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--runs", type=int, default=5, help="restart rounds (default 5)")
    ap.add_argument("--fly", type=float, default=3.0, help="s of AUTO before each kill (default 3)")
    ap.add_argument("--kill-points", type=int, default=10, help="kills per kill point (default 10; 0: none)")
    ap.add_argument("--seed", type=int, default=13)
    ap.add_argument("--lockstep", action="store_true", help="both processes in lockstep, the simulator at max speed")
    args = ap.parse_args(argv)
    # Flown: two legs (planning a 200-item mission stalls the loop for seconds, RELIABILITY.md).
    mission = Mission.of(loop_mission().items[:2])
    wall0 = time.monotonic()
    with tempfile.TemporaryDirectory(prefix="bench_restart_") as tmp:
        with Rig(Path(tmp), lockstep=args.lockstep, speed=None if args.lockstep else 1.0) as rig:
            rig.gcs.mission_upload(list(mission), timeout=10.0)
            rig.gcs.wait_for("LOCAL_POSITION_NED", 30.0, "a vehicle state")
            times = restart_times(rig, args.runs, args.fly, mission) if args.runs else {}
            points = kill_points(rig, args.kill_points, args.seed) if args.kill_points else {}
    mode = "lockstep, --speed max" if args.lockstep else "real time"
    print(f"\n{args.runs} runs, {mode}, {args.fly:g} s of AUTO before each kill ({len(ABORTED)} MISSION_START "
          f"aborted by stale_state and started again); {time.monotonic() - wall0:.0f} s wall; times of the "
          f"autopilot from its new process's start, of the simulator from the kill or its new process's start\n")
    print("| what | runs | median | min – max |\n|---|---|---|---|")
    if times:
        print(row("autopilot killed (-9), new process started → its `autopilot up` event", times["to_up"]))
        print(row("  → first HEARTBEAT at the ground station", times["to_heartbeat"]))
        print(row("  → boot STATUSTEXT (`Rebooted after an unclean stop ...`) at the ground station", times["to_boot_text"]))
        print(row(f"  → stored mission ({len(mission)} items) downloaded and identical", times["to_mission"]))
    if points:
        print(row("  a stored 200-item mission: boot STATUSTEXT → downloaded and identical", points["download_200"]))
    if times:
        print(row("simulator kill -9 → first failsafe "
                  f"({', '.join(sorted(set(times['first_failsafe'])))})", times["to_failsafe"]))
        print(row("  → link_lost failsafe", times["to_link_lost"]))
        print(row("new simulator started → its first state taken (`vehicle clock restarted`)", times["spawn_to_epoch"]))
        print(row("  → controller running again (`fresh state again`)", times["spawn_to_back"]))
        print(row("new simulator started → first status line flying (active, failsafe none; "
                  f"{', '.join(sorted(set(times['mode_after'])))})", times["spawn_to_tracking"]))
    if points:
        print("\n| kill point | kills | outcome after the restart |\n|---|---|---|")
        for key, what in (("param", "PARAM_SET burst (1–48 sent without waiting), kill after the last"),
                          ("upload", "200-item upload, kill after item k went out (k = 200 once: the last, before its ACK; then 1–199)"),
                          ("acked", "200-item upload, kill right after its MISSION_ACK")):
            counts = points[key]
            print(f"| {what} | {sum(counts.values())} | "
                  f"{', '.join(f'{v} {k}' for k, v in sorted(counts.items()))} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
