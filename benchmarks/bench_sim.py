"""Benchmark of the simulator: simulated seconds per wall second.

    .venv/bin/python benchmarks/bench_sim.py [--repeats 5] [--duration 200]

1. replay: the 200 s paper scenario at 100 Hz inputs (20 000 rows) through
   `simulator.replay.replay` in-process, CSV parsing and writing excluded and included.
2. lockstep SITL: `auv-sim run --lockstep --speed max` as a subprocess on loopback UDP, with a
   trivial client (autopilot.links.mavlink, constant setpoint answered at once), timed by the
   client from the first state to the last.
Both at the default physics rate. Prints medians over the repeats (and min/max).
"""

from __future__ import annotations

import argparse
import os
import select
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from autopilot.links.mavlink import MavlinkTransport
from autopilot.frames import ActuatorFrame
from auv_tools.sitl_pair import free_port
from simulator.model import DEFAULT_PHYSICS_HZ, VehicleModel
from simulator.replay import read_inputs, replay, write_states
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle


def bench_replay(duration: float, repeats: int) -> tuple[list[float], list[float]]:
    model, scenario = VehicleModel(load_vehicle()), load_scenario()
    n = int(round(duration * 100))
    t = np.arange(n) * 0.01
    inputs = np.column_stack([np.full(n, 150.0), np.zeros(n), 20.0 * np.sin(t), 10.0 * np.cos(0.5 * t)])
    replay(model, scenario, t[:10], inputs[:10])  # load the compiled code once
    core, full = [], []
    with tempfile.TemporaryDirectory() as tmp:
        src = Path(tmp) / "in.csv"
        with src.open("w") as f:
            f.write("t,thrust,tau_x,tau_y,tau_z\n")
            np.savetxt(f, np.column_stack([t, inputs]), fmt="%.6g", delimiter=",")
        for _ in range(repeats):
            t0 = time.perf_counter()
            table = replay(model, scenario, t, inputs)
            core.append(time.perf_counter() - t0)
            t0 = time.perf_counter()
            tt, uu, _ = read_inputs(src)
            write_states(replay(model, scenario, tt, uu), Path(tmp) / "out.csv")
            full.append(time.perf_counter() - t0)
    sim_time = table[-1, 0] - table[0, 0]
    return [sim_time / w for w in core], [sim_time / w for w in full]


def bench_lockstep(duration: float, repeats: int) -> list[float]:
    script = Path(sys.executable).with_name("auv-sim")
    command = [str(script)] if script.exists() else [sys.executable, "-m", "simulator.cli"]
    ratios = []
    for _ in range(repeats):
        port = free_port("mavlink")
        proc = subprocess.Popen([*command, "run", "--lockstep", "--speed", "max", "--duration", str(duration),
                                 "--link", f"udpin:127.0.0.1:{port}"],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        select.select([proc.stdout], [], [], 30.0)
        proc.stdout.readline()
        link = MavlinkTransport(f"udpout:127.0.0.1:{port}", "autopilot")
        torque = np.zeros(3)
        first = None
        try:
            while True:
                frame = link.recv(5.0)
                if frame is None:
                    raise RuntimeError("the simulator stopped answering")
                if first is None:
                    first = (time.perf_counter(), frame.time_usec)
                if frame.time_usec >= duration * 1e6:
                    break
                link.send(ActuatorFrame(frame.time_usec, 0.5, torque))
            wall = time.perf_counter() - first[0]
            ratios.append((frame.time_usec - first[1]) * 1e-6 / wall)
        finally:
            link.close()
            proc.communicate(timeout=10)
    return ratios


def describe(name: str, values: list[float]) -> str:
    return (f"{name:<44} median x{statistics.median(values):>9.1f}   "
            f"(min {min(values):.1f}, max {max(values):.1f}, n={len(values)})")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--duration", type=float, default=200.0, help="simulated seconds per run")
    args = parser.parse_args()
    print(f"physics {DEFAULT_PHYSICS_HZ:g} Hz RK4, control/state 100 Hz, {args.duration:g} s simulated, "
          f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}")
    core, full = bench_replay(args.duration, args.repeats)
    print(describe("replay, in-process (simulated s / wall s)", core))
    print(describe("replay, CSV in + CSV out", full))
    print(describe("lockstep SITL over UDP, trivial client", bench_lockstep(args.duration, args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
