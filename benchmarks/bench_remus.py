"""Benchmark of the finned vehicle: the allocation step and a REMUS 100 physics step.

    .venv/bin/python benchmarks/bench_remus.py [--repeats 7] [--calls 20000]

1. allocation: `allocation.allocate` (propeller rpm and four fins for one (T, Γ)), called
   from compiled code over a fixed set of commands at cruise: within the fins' reach (the exact
   least-norm solution), and beyond it (the box-constrained least squares); and the same
   through Python, as one call costs outside a compiled loop. The bare floor: the same loop
   building B(U) and applying a precomputed pseudo-inverse, B⁺ Γ (no limits, no propeller):
   what any allocation of this vehicle must at least do.
2. the controller's inner step (law (14) + saturation stage), the paper's law with and without
   the allocation stage (REMUS configuration, tuned profile), from Python.
3. physics: one 10 ms period (2 RK4 steps at 200 Hz) of `Remus100Model.advance` and, for
   comparison, of the paper vehicle's `VehicleModel.advance`.
Each figure is the median over `--repeats` runs of the mean time per call (min and max too).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time

import numpy as np
from numba import njit

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import load_profiles
from autopilot.control.allocation import allocate, effectiveness, torque_bound
from autopilot.control.controller import Measurement, OuterOutput
from autopilot.vehicle_file import read_vehicle_file
from simulator.model import VehicleModel
from simulator.remus100 import Remus100Model
from simulator.vehicle import load_vehicle


@njit(cache=True)
def _allocate_all(A, T, G, V):
    acc = 0.0
    for i in range(G.shape[0]):
        t, gamma, flags, act = allocate(A, T[i], G[i], V)
        acc += act[1]
    return acc


@njit(cache=True)
def _floor_all(A, G, V, B_pinv):
    acc = 0.0
    for i in range(G.shape[0]):
        B = effectiveness(A, V)
        delta = B_pinv @ G[i]
        acc += delta[0] + B[2, 0]
    return acc


def _time(fn, calls: int, repeats: int) -> list[float]:
    fn()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t0) / calls * 1e6)
    return out


def describe(name: str, us: list[float]) -> str:
    return f"{name:<62} median {statistics.median(us):7.2f} µs   (min {min(us):.2f}, max {max(us):.2f}, n={len(us)})"


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7)
    ap.add_argument("--calls", type=int, default=20000)
    args = ap.parse_args()
    remus = read_vehicle_file("remus100")
    config = load_autopilot_config(remus.autopilot)
    A = config.actuators.packed
    V = np.array([1.5, 0.02, -0.01])
    bound = torque_bound(A, V)
    rng = np.random.default_rng(1)
    n = args.calls
    T = rng.uniform(5.0, 30.0, n)
    inside = rng.uniform(-0.3, 0.3, (n, 3)) * bound
    beyond = rng.uniform(-2.0, 2.0, (n, 3)) * bound
    print(f"{os.cpu_count()} CPUs, load average {os.getloadavg()[0]:.2f}; {n} calls per run")
    print(describe("allocation, compiled loop, within reach (exact)", _time(lambda: _allocate_all(A, T, inside, V), n,
                                                                             args.repeats)))
    print(describe("allocation, compiled loop, beyond reach (box QP)", _time(lambda: _allocate_all(A, T, beyond, V), n,
                                                                              args.repeats)))
    B_pinv = np.linalg.pinv(effectiveness(A, V))
    print(describe("bare floor: B(U) and B⁺Γ, compiled loop", _time(lambda: _floor_all(A, inside, V, B_pinv), n,
                                                                     args.repeats)))
    m = min(n, 5000)
    print(describe("allocation, one call from Python, within reach",
                   _time(lambda: [allocate(A, T[i], inside[i], V) for i in range(m)], m, args.repeats)))
    profiles = load_profiles(remus.autopilot, remus.profiles)
    finned = profiles.controller_for(config)
    torque = type(finned)(finned.params)                 # the same law, torque actuators (no allocation)
    meas = Measurement(np.zeros(3), np.eye(3), V, np.array([0.0, 0.01, 0.03]))
    setpoint = OuterOutput(15.0, np.array([0.0, 0.02, 0.05]), np.zeros(3))
    for name, ctrl in (("inner step with the allocation stage (REMUS)", finned), ("inner step, box limits only", torque)):
        s = ctrl.initial_state()
        print(describe(name, _time(lambda: [ctrl.inner(s, meas, setpoint, 0.01) for _ in range(m)], m, args.repeats)))
    model = Remus100Model(load_vehicle("remus100"))
    x = model.state_from(np.zeros(3), [1.0, 0, 0, 0], [1.5, 0, 0], np.zeros(3), np.zeros(3))
    u = np.array([900.0, 0.05, 0.05, -0.03, -0.03])
    v_f = np.array([-0.1, 0.1, 0.0])
    print(describe("REMUS 100 physics, one 10 ms period (2 RK4 steps)",
                   _time(lambda: [model.advance(x, u, v_f, 0.01, 2) for _ in range(m)], m, args.repeats)))
    paper = VehicleModel(load_vehicle("paper"))
    xp = paper.state_from(np.zeros(3), [1.0, 0, 0, 0], [1.0, 0, 0], np.zeros(3), np.zeros(3))
    up = np.array([100.0, 0.0, 5.0, -5.0])
    print(describe("paper vehicle physics, one 10 ms period (2 RK4 steps)",
                   _time(lambda: [paper.advance(xp, up, v_f, 0.01, 2) for _ in range(m)], m, args.repeats)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
