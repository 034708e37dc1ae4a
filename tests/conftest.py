"""Compile the numba kernels once, in this process, before any test starts a subprocess:
numba caches them beside the sources, so simulator and autopilot subprocesses load them
instead of each compiling for tens of seconds. The offline closed loop runs the same kernels
as those processes (the simulated vehicle's RK4 and velocities, the controllers' outer/inner
loops and the baseline's step), so a few short closed loops warm all of them."""

import pytest


@pytest.fixture(scope="session", autouse=True)
def _warm_numba_cache():
    from autopilot.config import load_autopilot_config
    from autopilot.config.profiles import make_controller
    from auv_tools.offline.closed_loop import run_closed_loop
    from simulator.scenario import load_scenario
    from simulator.vehicle import load_vehicle

    params = load_autopilot_config().controller
    for law in ("proposed", "simple"):
        run_closed_loop(params._replace(law=law), load_vehicle(), load_scenario(), duration=0.05)
    for mode in (1, 2):
        run_closed_loop(params._replace(derivatives=params.derivatives._replace(f_p_dot=mode)),
                        load_vehicle(), load_scenario(), duration=0.05)
    run_closed_loop(make_controller("baseline"), load_vehicle(), load_scenario(), duration=0.05)
