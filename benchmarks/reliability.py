"""Benchmarks for docs/RELIABILITY.md, "Faults on the vehicle link": the paper scenario flown in
real time (x1, two processes, MAVLink) with the same fault injector on both ends of the
vehicle link, over a small sweep of loss and delay (jitter 40 % of the delay), against the
clean link in the same run.

Per case, from the autopilot's tick log: the settle time (first time after which |ξ − ξ_r|
stays below 0.1 m to the end), the residual (RMS and max of |ξ − ξ_r| over the last
`--window` s) and the ticks spent in a failsafe. A case that never settles, or spends ticks in a failsafe,
is where the link stopped being good enough. A failsafe (a stale state: no state for 0.25 s)
puts the vehicle in SURFACE, latched, as any failsafe does: such a case is marked, its
figures are not the mission's.

    .venv/bin/python benchmarks/reliability.py                          # the sweep of docs/RELIABILITY.md
    .venv/bin/python benchmarks/reliability.py --loss 0 0.3 --delay 0 50 --duration 40
    .venv/bin/python benchmarks/reliability.py --waypoints --loss 0 0.3 --delay 0 50
    .venv/bin/python benchmarks/reliability.py --vehicle remus100 --loss 0 0.3 --delay 0 50 --duration 300 --window 40

--waypoints flies config/missions/box.toml instead (calm scenario), uploaded and started over
a GCS link with the `auv` command as an operator does (`auv mission upload`, `auv start
--arm --auto --wait`): the wall time to the mission's end and |ξ − ξ_r| while the vehicle
flies it (after its first 0.1 m).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.runtime.tick_log import FAILSAFE_CODES, read_tick_log
from auv_tools.sitl_pair import Flight, FlightSpec, free_port
from autopilot.vehicle_file import DEFAULT_VEHICLE_NAME, VehicleFile, read_vehicle_file
from simulator.scenario import SCENARIO_DIR

SETTLE_M = 0.1
FAILSAFE_NAMES = {code: name for name, code in FAILSAFE_CODES.items()}


def failsafes(column: np.ndarray) -> str:
    """The failsafes a log shows, with their ticks: 'stale_state 3, loss_of_control 6700'."""
    codes, counts = np.unique(column[column != 0], return_counts=True)
    return ", ".join(f"{FAILSAFE_NAMES.get(int(c), int(c))} {n}" for c, n in zip(codes, counts)) or "none"
REPO = Path(__file__).resolve().parents[1]
BOX = REPO / "config" / "missions" / "box.toml"
AUV = [sys.executable, "-m", "auv_tools.cli"]


def fault_spec(loss: float, delay_ms: float, seed: int) -> str | None:
    if loss == 0 and delay_ms == 0:
        return None
    parts = [f"loss={loss:g}"] if loss else []
    if delay_ms:
        parts += [f"delay_ms={delay_ms:g}", f"jitter_ms={0.4 * delay_ms:g}"]
    return ",".join(parts + [f"seed={seed}"])


def settle_time(t: np.ndarray, err: np.ndarray, bound: float = SETTLE_M) -> float:
    """First time after which err stays below bound to the end (NaN if it never does)."""
    above = np.flatnonzero(~(err < bound))
    if above.size == 0:
        return float(t[0])
    if above[-1] == len(t) - 1:
        return float("nan")
    return float(t[above[-1] + 1])


def fly(tmp: Path, loss: float, delay_ms: float, duration: float, seed: int, vehicle: VehicleFile) -> dict:
    log = tmp / f"loss{loss:g}-delay{delay_ms:g}.auvlog"
    sim_faults, ap_faults = fault_spec(loss, delay_ms, seed), fault_spec(loss, delay_ms, seed + 1)
    spec = FlightSpec(lockstep=False, speed=1.0, duration=duration, log=log, vehicle=vehicle.file,
                      mission=vehicle.mission,
                      sim_args=["--faults", sim_faults] if sim_faults else [],
                      autopilot_args=["--faults", ap_faults] if ap_faults else [])
    flight = Flight(spec, ready_timeout=60.0).start()
    try:
        flight.finish(timeout=duration * 3 + 60)
        sim_tail = flight.sim.tail(3)
    finally:
        flight.close()
    cols = read_tick_log(log)[1]
    t = cols["t"]
    err = np.sqrt((cols["x"] - cols["x_r"]) ** 2 + (cols["y"] - cols["y_r"]) ** 2 + (cols["z"] - cols["z_r"]) ** 2)
    return {"loss": loss, "delay_ms": delay_ms, "ticks": int(t.size), "t_end": float(t[-1]), "t": t, "err": err,
            "failsafe_ticks": int(np.count_nonzero(cols["failsafe"])), "sim": sim_tail}


def fly_waypoints(tmp: Path, loss: float, delay_ms: float, seed: int) -> dict:
    """box.toml over a GCS link, with the faults on the vehicle link; the mission's wall time and
    |ξ − ξ_r| while it flies (from its first 0.1 m on)."""
    log = tmp / f"box-loss{loss:g}-delay{delay_ms:g}.auvlog"
    sim_faults, ap_faults = fault_spec(loss, delay_ms, seed), fault_spec(loss, delay_ms, seed + 1)
    gport = free_port("mavlink")
    spec = FlightSpec(lockstep=False, speed=1.0, duration=None, mission=None, arm=False, log=log,
                      scenario=SCENARIO_DIR / "calm.toml",
                      sim_args=["--faults", sim_faults] if sim_faults else [],
                      autopilot_args=["--gcs", f"udpout:127.0.0.1:{gport}",
                                      *(["--faults", ap_faults] if ap_faults else [])])
    url = ["--connect", f"udpin:127.0.0.1:{gport}"]
    flight = Flight(spec, ready_timeout=60.0).start()
    try:
        up = subprocess.run([*AUV, "mission", "upload", str(BOX), *url], capture_output=True, text=True, timeout=120)
        if up.returncode != 0:
            raise RuntimeError(f"mission upload failed: {up.stderr}")
        t0 = time.monotonic()
        run = subprocess.run([*AUV, "start", "--arm", "--auto", "--wait", "--wait-timeout", "900", *url],
                             capture_output=True, text=True, timeout=960)
        wall = time.monotonic() - t0
        complete = run.returncode == 0 and "mission complete" in run.stderr
    finally:
        flight.close()
    cols = read_tick_log(log)[1]
    err = np.sqrt((cols["x"] - cols["x_r"]) ** 2 + (cols["y"] - cols["y_r"]) ** 2 + (cols["z"] - cols["z_r"]) ** 2)
    active = cols["active"] != 0
    flying = np.flatnonzero(active & (err < SETTLE_M))
    tracked = err[flying[0]:][active[flying[0]:]] if flying.size else err[:0]
    return {"loss": loss, "delay_ms": delay_ms, "complete": complete, "mission_wall_s": wall,
            "reached": run.stdout.count("reached item"),
            "rms_mm": 1e3 * float(np.sqrt(np.mean(tracked ** 2))) if tracked.size else float("nan"),
            "max_mm": 1e3 * float(np.max(tracked)) if tracked.size else float("nan"),
            "failsafe_ticks": int(np.count_nonzero(cols["failsafe"])), "failsafes": failsafes(cols["failsafe"])}


def summarise(run: dict, window: float) -> dict:
    t, err = run["t"], run["err"]
    ts = settle_time(t, err)
    last = t >= t[-1] - window
    return {"loss": run["loss"], "delay_ms": run["delay_ms"], "settle_s": ts,
            "rms_mm": 1e3 * float(np.sqrt(np.mean(err[last] ** 2))), "max_mm": 1e3 * float(np.max(err[last])),
            "failsafe_ticks": run["failsafe_ticks"], "ticks": run["ticks"], "t_end": run["t_end"]}


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.3, 0.6, 0.9])
    ap.add_argument("--delay", type=float, nargs="+", default=[0.0, 50.0, 150.0, 400.0], metavar="MS")
    ap.add_argument("--duration", type=float, default=60.0, help="vehicle seconds per flight (default 60)")
    ap.add_argument("--window", type=float, default=15.0, help="s at the end for the residual (default 15)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--json", type=Path, help="also write the table as JSON")
    ap.add_argument("--waypoints", action="store_true", help="fly config/missions/box.toml over a GCS link instead")
    ap.add_argument("--vehicle", default=DEFAULT_VEHICLE_NAME, metavar="NAME|FILE",
                    help="the vehicle, its scenario and its mission (default paper; remus100: the finned vehicle)")
    args = ap.parse_args(argv)
    vehicle = read_vehicle_file(args.vehicle)
    if args.waypoints and vehicle.name != DEFAULT_VEHICLE_NAME:
        ap.error("--waypoints flies the paper vehicle's calm scenario only")
    load0 = os.getloadavg()[0]
    rows = []
    with tempfile.TemporaryDirectory(prefix="auv-reliability-") as tmp:
        for loss in args.loss:
            for delay in args.delay:
                if args.waypoints:
                    row = fly_waypoints(Path(tmp), loss, delay, args.seed)
                    rows.append(row)
                    print(f"loss {loss:4.2f}  delay {delay:5.0f} ms  complete {row['complete']}  "
                          f"items reached {row['reached']}  mission {row['mission_wall_s']:6.1f} s  "
                          f"|xi - xi_r| flying rms {row['rms_mm']:8.2f} mm  max {row['max_mm']:8.2f} mm  "
                          f"failsafes {row['failsafes']}", flush=True)
                    continue
                t0 = time.monotonic()
                row = summarise(fly(Path(tmp), loss, delay, args.duration, args.seed, vehicle), args.window)
                row["wall_s"] = time.monotonic() - t0
                rows.append(row)
                verdict = "failsafe" if row["failsafe_ticks"] else ("settled" if np.isfinite(row["settle_s"]) else "not settled")
                print(f"loss {loss:4.2f}  delay {delay:5.0f} ms  {verdict:11s}  settle {row['settle_s']:6.2f} s  "
                      f"residual rms {row['rms_mm']:8.2f} mm  max {row['max_mm']:8.2f} mm  "
                      f"failsafe ticks {row['failsafe_ticks']}", flush=True)
    print(f"load average 1 min: {load0:.2f} at start, {os.getloadavg()[0]:.2f} at end; {os.cpu_count()} CPUs")
    if args.json:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
