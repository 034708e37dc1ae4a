"""Test tiers, by folder: each test is marked with its tier, so `pytest -m unit` (or
`./dev.sh fast`: unit and model) selects without listing files.

- unit (tests/unit): one piece at a time; no process, no socket, no closed loop;
- model (tests/model): the simulator and the controller in this process (closed loops, replays);
- sitl (tests/sitl): real processes on loopback, as an operator runs them.
"""

from pathlib import Path

import pytest

TIERS = ("unit", "model", "sitl")


def pytest_collection_modifyitems(config, items):
    for item in items:
        tier = Path(str(item.fspath)).parent.name
        if tier not in TIERS:
            raise pytest.UsageError(f"{item.nodeid}: a test belongs in tests/unit, tests/model or tests/sitl")
        item.add_marker(tier)


def _compile_kernels():
    """Compile every numba kernel the tests and their processes run, once: numba caches them
    on disk (autopilot/__init__.py), so the simulator and autopilot subprocesses and the other
    test workers load them instead of each compiling for tens of seconds (more than a child's
    60 s start-up allowance on a loaded machine). A few short closed loops reach them all (the
    simulated vehicle's RK4, both laws' outer/inner loops, step() and derivatives, the baseline,
    REMUS 100's dynamics and the allocation in every controller's saturation stage), and the
    autopilot's own warm-up (outer and inner apart, as in real time, and fused, as in lockstep)."""
    import numpy as np

    from autopilot.config import load_autopilot_config
    from autopilot.config.profiles import make_controller
    from autopilot.control.controller import TrackingController
    from autopilot.control.reference import CircleReference
    from autopilot.frames import StateFrame
    from autopilot.vehicle.core import ControlCore
    from autopilot.runtime.app import warm_up
    from autopilot.vehicle_file import read_vehicle_file
    from auv_tools.offline.closed_loop import run_closed_loop
    from simulator.scenario import load_scenario
    from simulator.vehicle import load_vehicle

    params = load_autopilot_config().controller
    for law in ("proposed", "simple"):
        run_closed_loop(params._replace(law=law), load_vehicle(), load_scenario(), duration=0.05)
        controller = TrackingController(params._replace(law=law))
        frame = StateFrame(0, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))
        controller.step(controller.initial_state(), ControlCore.measurement(frame), CircleReference().sample(0.0),
                        0.01)
    for mode in (1, 2):
        run_closed_loop(params._replace(derivatives=params.derivatives._replace(f_p_dot=mode)),
                        load_vehicle(), load_scenario(), duration=0.05)
    run_closed_loop(make_controller("baseline"), load_vehicle(), load_scenario(), duration=0.05)
    remus = read_vehicle_file("remus100")
    for profile in ("tuned", "paper", "baseline"):
        run_closed_loop(make_controller(profile, remus.autopilot, remus.profiles), load_vehicle("remus100"),
                        load_scenario(remus.scenario), duration=0.05)
    dt = load_autopilot_config().rates.control_dt
    controllers = [TrackingController(params._replace(law=law)) for law in ("proposed", "simple")]
    controllers += [make_controller("baseline")]
    controllers += [make_controller(p, remus.autopilot, remus.profiles) for p in ("tuned", "paper", "baseline")]
    for controller in controllers:
        warm_up(controller, CircleReference(), controller.params.limits, dt, lockstep=True)


def pytest_configure(config):
    """Under pytest-xdist (`./dev.sh test|fast`), the controller compiles the kernels before
    its workers start, so they do not compile the same kernels side by side."""
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput") \
            and not config.option.collectonly:
        _compile_kernels()


@pytest.fixture(scope="session")
def compiled_kernels():
    """The kernels compiled (or loaded from the cache) in this process before any SITL process
    starts (a serial run compiles them here; under xdist the controller did)."""
    _compile_kernels()
