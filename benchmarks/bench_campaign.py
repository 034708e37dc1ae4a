"""Marginal CPU per 200 s campaign case: the compiled loop and the per-tick loop side by side,
with the floors under them, in one run (docs/BENCHMARKS.md, "Campaigns").

    .venv/bin/python benchmarks/bench_campaign.py [--cases 6] [--seed 7] [--profile tuned ...]
        [--vehicle paper|remus100] [--cold]

Per profile, after one warm-up case of each kind, the same cases of `--seed` (campaign
defaults) run interleaved, each timed with time.process_time:

    per-tick             campaign.case_run with --per-tick, + case_metrics (a campaign's row)
    compiled             campaign.case_run, + case_metrics
    compiled, no record  the compiled loop alone, nothing recorded, no metrics (plant + law)
    plant alone          the case's RK4 steps (paper: 40 000, 200 s at 200 Hz) in one compiled
                         call, actuators at rest

Medians with min–max. `--cold` also times the first compiled case of a fresh process on an
empty numba cache (what a fresh clone's first campaign case costs, compile included).
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from autopilot.config import load_autopilot_config
from autopilot.config.profiles import make_controller
from autopilot.vehicle_file import read_vehicle_file
from auv_tools.offline.campaign import CampaignOptions, _base, case_metrics, case_run, make_case
from auv_tools.offline.compiled_loop import run_compiled
from simulator import integrator
from simulator.dynamics import model_for


def _cpu(fn) -> float:
    t0 = time.process_time()
    fn()
    return time.process_time() - t0


def _plant_alone(case, physics_hz: float) -> None:
    model = model_for(case.vehicle)
    x = case.scenario.initial_state(model)
    steps = int(round(case.scenario.duration * physics_hz))
    integrator.integrate(integrator.KINDS[model.name], x, model.zero_input(),
                         np.asarray(case.scenario.current.velocity_at(0.0), dtype=float), model._P,
                         case.scenario.duration, steps)


def measure(profile: str, seed: int, n_cases: int, vehicle_name: str) -> dict[str, list[float]]:
    spec = read_vehicle_file(vehicle_name)
    options = CampaignOptions(vehicle=str(spec.file), scenario=str(spec.scenario), config=str(spec.autopilot),
                              profile_dir=str(spec.profiles))
    per_tick = dataclasses.replace(options, per_tick=True)
    vehicle, scenario = _base(options.vehicle, options.scenario)
    controller = make_controller(profile, options.config, options.profile_dir)
    rates = load_autopilot_config(options.config).rates
    kinds = {
        "per-tick": lambda i: case_metrics(case_run(profile, seed, i, per_tick)[1]),
        "compiled": lambda i: case_metrics(case_run(profile, seed, i, options)[1]),
        "compiled, no record": lambda i: run_compiled(controller, *_vs(seed, i, vehicle, scenario, options),
                                                      rates=rates, record=False),
        "plant alone": lambda i: _plant_alone(make_case(seed, i, vehicle, scenario, options), options.physics_hz),
    }
    for run in kinds.values():
        run(0)                              # warm-up: compile or load every kernel
    times: dict[str, list[float]] = {k: [] for k in kinds}
    for i in range(1, n_cases + 1):
        for kind, run in kinds.items():
            times[kind].append(_cpu(lambda: run(i)))
    return times


def _vs(seed, i, vehicle, scenario, options):
    case = make_case(seed, i, vehicle, scenario, options)
    return case.vehicle, case.scenario


def cold_first_case(profile: str, seed: int) -> float:
    """CPU s of the first compiled case (compile included) in a fresh process on an empty cache."""
    code = ("import time; t0 = time.process_time(); "
            "from auv_tools.offline.campaign import CampaignOptions, case_metrics, case_run; "
            f"case_metrics(case_run({profile!r}, {seed}, 0, CampaignOptions())[1]); "
            "print(time.process_time() - t0)")
    with tempfile.TemporaryDirectory() as cache:
        env = dict(os.environ, NUMBA_CACHE_DIR=cache)
        out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True)
    return float(out.stdout.split()[-1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--cases", type=int, default=6, help="timed cases per profile (after one warm-up)")
    ap.add_argument("--seed", type=int, default=7)
    ap.add_argument("--profile", action="append", help="profile, repeatable (default: tuned, paper, baseline)")
    ap.add_argument("--vehicle", default="paper", help="vehicle name or file (default paper; remus100)")
    ap.add_argument("--cold", action="store_true", help="also time a cold-cache first case")
    args = ap.parse_args()
    print(f"load {os.getloadavg()[0]:.1f}; {args.vehicle}: CPU s per case, median (min–max) of {args.cases} cases, "
          f"seed {args.seed}")
    print(f"| profile | per-tick | compiled | ratio | compiled, no record | plant alone |")
    print("|---|---|---|---|---|---|")
    for profile in args.profile or ["tuned", "paper", "baseline"]:
        t = measure(profile, args.seed, args.cases, args.vehicle)
        med = {k: statistics.median(v) for k, v in t.items()}
        cell = {k: f"{med[k]:.3f} s ({min(v):.3f}–{max(v):.3f})" for k, v in t.items()}
        print(f"| {profile} | {cell['per-tick']} | {cell['compiled']} | ×{med['per-tick'] / med['compiled']:.1f} "
              f"| {cell['compiled, no record']} | {cell['plant alone']} |", flush=True)
    if args.cold:
        print(f"cold numba cache, first tuned case with compilation: {cold_first_case('tuned', args.seed):.1f} CPU s")


if __name__ == "__main__":
    main()
