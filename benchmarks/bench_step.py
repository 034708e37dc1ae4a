"""Where one lockstep step's CPU time goes, both ends in one process (docs/BENCHMARKS.md,
"Lockstep speed").

The autopilot (AutopilotApp: vehicle link, state input, supervisor, lockstep scheduler, control
loops, tick log) and the simulator (SimulatedVehicle behind its transport) exchange frames over a
real loopback link in this one process, so there is no wake-up of another process in the
figures: the per-step time is the CPU both ends spend on a step. Each part is timed inclusive
(a part that calls another includes it) by wrapping the method on its object, after a
warm-up; "whole step" is timed without the
wrappers (they add ~0.3 µs per call). Figures are the least over blocks of 100 steps: on a
shared machine the other blocks include other processes' time.

    .venv/bin/python benchmarks/bench_step.py                      # both links, 4000 steps each
    .venv/bin/python benchmarks/bench_step.py --transport mavlink --steps 2000
"""

from __future__ import annotations

import argparse
import select
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

from autopilot.config import DEFAULT_AUTOPILOT, load_autopilot_config
from autopilot.config.profiles import profiles_for
from autopilot.links.factory import open_transport
from autopilot.mission.trajectory_file import load_trajectory_mission
from autopilot.runtime.app import AppOptions, AutopilotApp
from autopilot.runtime.tick_log import TickLogWriter
from autopilot.vehicle_file import read_vehicle_file
from auv_tools.sitl_pair import DEFAULT_MISSION, free_port, link_urls
from simulator.dynamics import load_model
from simulator.scenario import load_scenario
from simulator.simulated_vehicle import SimulatedVehicle

BLOCK = 100


class Timers:
    """Inclusive time per wrapped callable, accumulated per block of steps."""

    def __init__(self):
        self.total: dict[str, float] = defaultdict(float)
        self.blocks: dict[str, list[float]] = defaultdict(list)
        self.order: list[str] = []

    def wrap(self, name: str, obj, attr: str):
        """Replace obj.attr by a timed wrapper (an instance attribute); the wrapper is returned."""
        inner = getattr(obj, attr)
        total = self.total
        clock = time.perf_counter
        self.order.append(name)

        def timed(*args, **kwargs):
            t0 = clock()
            try:
                return inner(*args, **kwargs)
            finally:
                total[name] += clock() - t0

        setattr(obj, attr, timed)
        return timed

    def end_block(self, steps: int) -> None:
        for name in self.order:
            self.blocks[name].append(self.total[name] / steps * 1e6)
            self.total[name] = 0.0

    def span(self, name: str, start_obj, start_attr: str, end_obj, end_attr: str) -> None:
        """Time from the start of each call of start_obj.start_attr to the end of the first call of
        end_obj.end_attr inside it (both wrapped on top of any timer already there)."""
        start_inner, end_inner = getattr(start_obj, start_attr), getattr(end_obj, end_attr)
        total = self.total
        clock = time.perf_counter
        began: list[float | None] = [None]
        self.order.append(name)

        def start(*args, **kwargs):
            began[0] = clock()
            try:
                return start_inner(*args, **kwargs)
            finally:
                began[0] = None

        def end(*args, **kwargs):
            try:
                return end_inner(*args, **kwargs)
            finally:
                if began[0] is not None:
                    total[name] += clock() - began[0]
                    began[0] = None

        setattr(start_obj, start_attr, start)
        setattr(end_obj, end_attr, end)

    def medians(self) -> dict[str, float]:
        return {name: min(self.blocks[name]) for name in self.order}


class Pair:
    """An autopilot app and a simulated vehicle on one loopback link, stepped by hand."""

    def __init__(self, transport: str, out: Path):
        vehicle = read_vehicle_file("paper")
        config = load_autopilot_config(DEFAULT_AUTOPILOT)
        profiles = profiles_for(DEFAULT_AUTOPILOT, vehicle.profiles)
        mission = load_trajectory_mission(DEFAULT_MISSION)
        port = free_port(transport)
        sim_url, ap_url = link_urls(transport, port)
        self.app = AutopilotApp(config, mission, AppOptions(vehicle_link=ap_url, transport=transport, lockstep=True,
                                                            arm=True, gcs_urls=[], status_interval=0),
                                controller_for=profiles.controller_for)
        self.app._warm_up()
        self.vehicle_link = open_transport(transport, sim_url, "vehicle")
        self.app.link.attach(open_transport(transport, ap_url, "autopilot"))
        self.app.loops.log = TickLogWriter(out / f"step_{transport}.auvlog", self.app._log_meta())
        self.sim = SimulatedVehicle(load_model(vehicle.file), load_scenario(vehicle.scenario), 100.0, lockstep=True)
        self.frame = self.sim.state_frame()
        if transport == "zenoh":
            deadline = time.monotonic() + 20.0
            while not (self.vehicle_link.matched() and self.app.link.transport.matched()):
                if time.monotonic() > deadline:
                    raise RuntimeError("zenoh: the two ends did not match within 20 s")
                time.sleep(0.01)

    def step(self) -> None:
        """One lockstep exchange: state k out, the autopilot answers, the vehicle steps."""
        self.vehicle_link.send(self.frame)
        answer = None
        fd = self.app.link.transport.fileno()
        while answer is None or answer.time_usec != self.frame.time_usec:
            select.select([fd], [], [], 0.5)     # Zenoh delivers from its own thread
            self.app.link.poll()
            answer = self.vehicle_link.recv(0.5)
        self.sim.step(self.sim.command(answer))
        self.frame = self.sim.state_frame()

    def close(self) -> None:
        self.app.loops.log.close()
        self.app.link.transport.close()
        self.vehicle_link.close()


def autopilot_parts(timers: Timers, pair: Pair) -> None:
    """The parts of the autopilot's step that exist in this version of the code."""
    app, link = pair.app, pair.app.link
    core_module = sys.modules[type(app.core).__module__]
    state_input_module = sys.modules[type(link.state_input).__module__]
    conn, codec = getattr(link.transport, "_conn", None), getattr(link.transport, "_mav", None)   # MAVLink's
    candidates = [
        ("autopilot: whole poll (read → answer → log row)", link, "poll"),
        ("autopilot: transport recv (read + decode)", link.transport, "recv"),
        ("autopilot:   read + parse", link.transport, "_read_available"),
        ("autopilot:     socket read (pymavlink recv; the last one finds nothing)", conn, "recv"),
        ("autopilot:     parse (pymavlink parse_char, the frame's CRC)", codec, "parse_char"),
        ("autopilot:   decode", link.transport, "_decode"),
        ("autopilot: validate (StateInput.classify)", link.state_input, "classify"),
        ("autopilot: supervisor.on_state", app.supervisor, "on_state"),
        ("autopilot: scheduler (notify_state, loops inside)", app.scheduler, "notify_state"),
        ("autopilot:   state check (checked_state, compiled)", state_input_module, "checked_state"),
        ("autopilot: core.outer_inner_tick (reference, both loops in one compiled call)", app.core,
         "outer_inner_tick"),
        ("autopilot:   outer_inner_into (the compiled call)", core_module, "outer_inner_into"),
        ("autopilot: core.outer_tick (measurement, reference, outer law)", app.core, "outer_tick"),
        ("autopilot: core.inner_tick (inner law, frame)", app.core, "inner_tick"),
        ("autopilot:   measurement", app.core, "_measurement"),
        ("autopilot:   reference sample", app.core, "_reference_at"),
        ("autopilot:   controller.outer (compiled call)", app.core.controller, "outer"),
        ("autopilot:   controller.inner (compiled call)", app.core.controller, "inner"),
        ("autopilot:   actuator frame", app.core, "_frame"),
        ("autopilot: supervisor.after_tick (limits)", app.supervisor, "after_tick"),
        ("autopilot: transport send (encode + send)", link.transport, "send"),
        ("autopilot:   encode", link.transport, "encode_actuators"),
        ("autopilot:   socket write (pymavlink write)", conn, "write"),
        ("autopilot: log row", app.loops, "_write_row"),
    ]
    for name, obj, attr in candidates:
        if hasattr(obj, attr):
            timed = timers.wrap(name, obj, attr)
            if attr == "notify_state" and link.on_lockstep is not None:
                link.on_lockstep = timed
    timers.span("autopilot: receive → answer sent (critical path: poll start → transport send returns)",
                link, "poll", link.transport, "send")


def simulator_parts(timers: Timers, pair: Pair) -> None:
    for name, obj, attr in [
        ("simulator: transport recv (read + decode)", pair.vehicle_link, "recv"),
        ("simulator: command (limits)", pair.sim, "command"),
        ("simulator: step (physics, 2 RK4)", pair.sim, "step"),
        ("simulator: state_frame", pair.sim, "state_frame"),
        ("simulator: transport send (encode + send)", pair.vehicle_link, "send"),
    ]:
        timers.wrap(name, obj, attr)


def run(transport: str, steps: int, out: Path) -> tuple[float, dict[str, float]]:
    """(whole step µs without wrappers, inclusive µs per part with them)."""
    pair = Pair(transport, out)
    try:
        for _ in range(300):
            pair.step()
        whole = []
        for _ in range(steps // BLOCK):
            t0 = time.perf_counter()
            for _ in range(BLOCK):
                pair.step()
            whole.append((time.perf_counter() - t0) / BLOCK * 1e6)
        timers = Timers()
        autopilot_parts(timers, pair)
        simulator_parts(timers, pair)
        for _ in range(steps // BLOCK):
            for _ in range(BLOCK):
                pair.step()
            timers.end_block(BLOCK)
        return min(whole), timers.medians()
    finally:
        pair.close()


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--transport", choices=("mavlink", "zenoh"), action="append")
    ap.add_argument("--steps", type=int, default=4000, help="timed steps per transport (default 4000)")
    args = ap.parse_args(argv)
    with tempfile.TemporaryDirectory(prefix="bench_step_") as tmp:
        for transport in args.transport or ("mavlink", "zenoh"):
            whole, parts = run(transport, args.steps, Path(tmp))
            print(f"\n{transport}: whole step, both ends, one process: {whole:.1f} µs\n\n"
                  "| part (inclusive) | µs per step |\n|---|---|")
            for name, us in parts.items():
                print(f"| {name} | {us:.1f} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
