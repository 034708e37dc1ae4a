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


def _dummy_frame():
    import numpy as np

    from autopilot.frames import StateFrame

    return StateFrame(0, 0, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.array([1.0, 0.0, 0.0]), np.zeros(3))


def _law_kernels():
    """The outer law with the start and rejoin strategy (`_outer_step`, the largest kernel), then
    the inner loop with the fins' allocation (`_inner_step`)."""
    import numpy as np

    from autopilot.config import load_autopilot_config
    from autopilot.config.profiles import make_controller
    from autopilot.control.controller import OuterOutput, TrackingController
    from autopilot.control.reference import CircleReference
    from autopilot.vehicle.core import ControlCore
    from autopilot.vehicle_file import read_vehicle_file

    config = load_autopilot_config()
    dt = config.rates.control_dt
    controller = TrackingController(config.controller)
    core = ControlCore(controller, CircleReference(), controller.params.limits)
    core.arm()
    core.outer_tick(_dummy_frame(), dt)
    remus = read_vehicle_file("remus100")
    finned = make_controller("tuned", remus.autopilot, remus.profiles)
    finned.inner(finned.initial_state(), ControlCore.measurement(_dummy_frame()),
                 OuterOutput(0.0, np.zeros(3), np.zeros(3)), dt)


def _plant_kernels():
    """Both plants and the baseline law, on both vehicles."""
    from autopilot.config.profiles import make_controller
    from autopilot.vehicle_file import read_vehicle_file
    from auv_tools.offline.closed_loop import run_closed_loop
    from simulator.scenario import load_scenario
    from simulator.vehicle import load_vehicle

    run_closed_loop(make_controller("baseline"), load_vehicle(), load_scenario(), duration=0.05)
    remus = read_vehicle_file("remus100")
    run_closed_loop(make_controller("baseline", remus.autopilot, remus.profiles), load_vehicle("remus100"),
                    load_scenario(remus.scenario), duration=0.05)


def _lockstep_kernels():
    """The fused crossing (`outer_inner_into`), which calls the two kernels above."""
    from autopilot.config import load_autopilot_config
    from autopilot.control.controller import TrackingController
    from autopilot.control.reference import CircleReference
    from autopilot.runtime.app import warm_up

    config = load_autopilot_config()
    controller = TrackingController(config.controller)
    warm_up(controller, CircleReference(), controller.params.limits, config.rates.control_dt, lockstep=True)


def _tick_kernels():
    """One rate in one call (`_tick`, TrackingController.step)."""
    import numpy as np

    from autopilot.config import load_autopilot_config
    from autopilot.control.controller import TrackingController
    from autopilot.control.reference import CircleReference
    from autopilot.vehicle.core import ControlCore

    config = load_autopilot_config()
    controller = TrackingController(config.controller)
    controller.step(controller.initial_state(), ControlCore.measurement(_dummy_frame()),
                    CircleReference().sample(0.0), config.rates.control_dt)


_PARTS = {"law": _law_kernels, "plant": _plant_kernels, "lockstep": _lockstep_kernels}
"""What `_compile_in_parallel`'s children compile (`python -c "import conftest; conftest._PARTS[name]()"`)."""


def _compile_in_parallel():
    """`_compile_kernels` with numba's single-threaded compiles spread over two cores: a cold
    cache (CI's fresh clone) took ~120 s on one core while the other waited, ~78 s so. numba
    looks a kernel up in its on-disk cache when a caller first needs it, so what one phase
    compiled the next loads: first the outer and inner law in one child and the plants and the
    baseline in another; then the fused crossing that calls the laws (in a child, beside `_tick`
    here); last the whole of `_compile_kernels` here, which loads all that and compiles
    whatever is left, so a child that failed costs time, never a kernel."""
    import os
    import subprocess
    import sys

    import autopilot                                     # noqa: F401  (sets NUMBA_CACHE_DIR, here and for children)

    cache = Path(os.environ["NUMBA_CACHE_DIR"])
    if any(cache.glob("*/controller.outer_inner_into-*.nbi")):
        _compile_kernels()                               # a warm cache (a digest's directory is all or nothing)
        return
    here = str(Path(__file__).resolve().parent)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(filter(None, [here, os.environ.get("PYTHONPATH")])))
    children = {}

    def start(part):
        children[part] = subprocess.Popen([sys.executable, "-c", f"import conftest; conftest._PARTS[{part!r}]()"],
                                          env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)

    def wait(part):
        _out, err = children[part].communicate()
        if children[part].returncode != 0:
            print(f"tests/conftest.py: compiling the {part} kernels in a child failed (they compile here instead):"
                  f"\n{err}", file=sys.stderr)

    start("law")
    start("plant")
    wait("law")
    wait("plant")
    start("lockstep")
    _tick_kernels()
    wait("lockstep")
    _compile_kernels()


def pytest_configure(config):
    """Under pytest-xdist (`./dev.sh test|fast`), the controller compiles the kernels before
    its workers start, so they do not compile the same kernels side by side."""
    if getattr(config.option, "numprocesses", None) and not hasattr(config, "workerinput") \
            and not config.option.collectonly:
        _compile_in_parallel()


@pytest.fixture(scope="session")
def compiled_kernels():
    """The kernels compiled (or loaded from the cache) in this process before any SITL process
    starts (a serial run compiles them here; under xdist the controller did)."""
    _compile_kernels()
