"""Benchmark of the control step and of the in-process closed loop.

    .venv/bin/python benchmarks/bench_control.py [--repeats 5]

Prints the median µs per controller step (outer + inner: both laws on the paper's gains, and
the tuned profile with its join manoeuvre, on states recorded along
the paper scenario) and the in-process real-time factor of the 200 s Section IV run.
"""

from __future__ import annotations

import argparse
import statistics
import time

from autopilot.config import load_autopilot_config
from autopilot.control.controller import Measurement, TrackingController
from autopilot.control.params import ControllerParams
from autopilot.config.profiles import load_profile
from autopilot.geometry import quat_to_rot
from auv_tools.offline.closed_loop import reference_for, run_closed_loop
from simulator.scenario import load_scenario
from simulator.vehicle import load_vehicle


def step_times_us(params: ControllerParams, repeats: int) -> list[float]:
    scenario, vehicle = load_scenario(), load_vehicle()
    run = run_closed_loop(params, vehicle, scenario, duration=60.0)
    ref = reference_for(scenario)
    samples = [(Measurement(run.xi[k], quat_to_rot(run.q[k]), run.V[k], run.Omega[k]), ref.sample(run.t[k]))
               for k in range(0, len(run.t), 3)]
    controller = TrackingController(params)
    state = controller.initial_state()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        for meas, r in samples:
            _, state, _ = controller.step(state, meas, r, 0.01)
        out.append((time.perf_counter() - t0) / len(samples) * 1e6)
    return out


def closed_loop_rtf(repeats: int) -> list[float]:
    params = load_autopilot_config().controller
    scenario, vehicle = load_scenario(), load_vehicle()
    out = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        run_closed_loop(params, vehicle, scenario)
        out.append(scenario.duration / (time.perf_counter() - t0))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args(argv)
    run_closed_loop(load_autopilot_config().controller, load_vehicle(), load_scenario(), duration=0.1)
    paper = load_autopilot_config().controller
    cases = {"proposed": paper, "simple": paper._replace(law="simple"),
             "tuned profile, join on": load_profile("tuned").params}
    for name, params in cases.items():
        times = step_times_us(params, args.repeats)
        print(f"controller step ({name}): median {statistics.median(times):.1f} µs "
              f"(min {min(times):.1f}, max {max(times):.1f}, {args.repeats} passes)")
    rtf = closed_loop_rtf(args.repeats)
    print(f"in-process closed loop, 200 s paper scenario: median {statistics.median(rtf):.0f}× real time "
          f"({200.0 / statistics.median(rtf):.2f} s per run; min {min(rtf):.0f}×, max {max(rtf):.0f}×)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
