"""Model tier: the simulated vehicle compiles what a period runs before its clock starts.

`auv-sim run` publishes its first state and then steps; a kernel compiled (or loaded) in
that step stalled the link: 6 s on a cold numba cache, which the autopilot saw as stale state
and a lost link right after the first state (benchmarks/bench_restart.py's first flights).
Each check runs in a fresh interpreter, where nothing else has loaded a kernel yet."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

CHECK = """
import json, sys
from numba.core.registry import CPUDispatcher
from autopilot.frames import ActuatorFrame
from autopilot.vehicle_file import read_vehicle_file
from simulator.dynamics import load_model
from simulator.scenario import load_scenario
from simulator.simulated_vehicle import SimulatedVehicle

def overloads():
    return {f"{m.__name__}.{n}": len(d.overloads) for m in list(sys.modules.values())
            if getattr(m, "__name__", "").startswith(("simulator", "autopilot"))
            for n, d in vars(m).items() if isinstance(d, CPUDispatcher)}

spec = read_vehicle_file(sys.argv[1])
vehicle = SimulatedVehicle(load_model(spec.file), load_scenario(spec.scenario), 100.0)
if sys.argv[2] == "warm":
    vehicle.warm_up()
before = overloads()
vehicle.state_frame()
vehicle.step(vehicle.command(ActuatorFrame(0, 0.5, [0.1, 0.0, 0.0], True)))
vehicle.state_frame()
after = overloads()
print(json.dumps(sorted(k for k in after if after[k] != before.get(k, 0))))
"""


def compiled_in_a_period(vehicle: str, warm: bool) -> list[str]:
    run = subprocess.run([sys.executable, "-c", CHECK, vehicle, "warm" if warm else "cold"],
                         capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr
    return json.loads(run.stdout)


@pytest.mark.parametrize("vehicle", ["paper", "remus100"])
def test_after_warm_up_a_period_compiles_nothing(compiled_kernels, vehicle):
    assert compiled_in_a_period(vehicle, warm=True) == [], "a period still compiles (or loads) a kernel"


def test_without_it_the_first_period_compiles_the_plant(compiled_kernels):
    """The check above can fail: without the warm-up the first period loads the integrator."""
    assert compiled_in_a_period("paper", warm=False), "no kernel loaded in the first period: the check proves nothing"
