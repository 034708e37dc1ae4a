"""The offline closed loop is the vehicle's loop, in one process (auv_tools/offline/closed_loop.py).

- auv-sim's own lockstep loop (simulator.sitl.Sitl), answered through an in-memory transport
  by the offline loop's LockstepAutopilot, flies the run_closed_loop record bit for bit: the
  offline loop and `auv-sim` share the vehicle code. (Between two real processes over Zenoh,
  tests/sitl/test_autopilot_process.py shows the same.)
- Rates come from the autopilot configuration's [rates]; the physics rate defaults to the
  simulator's; with inner_hz = 2 control_hz the inner loop answers every 5 ms frame and the
  outer loop runs on every other one.
- A run stops, diverged, on the core's controller failsafe or on a non-finite vehicle state.
- A lockstep vehicle sends its first state only once its transport says the autopilot is there.
"""

from __future__ import annotations

import io
import time

import numpy as np

from autopilot.config import Rates, load_autopilot_config
from autopilot.control.controller import TrackingController
from autopilot.links.vehicle_bus import Transport
from auv_tools.offline.closed_loop import LockstepAutopilot, reference_for, run_closed_loop
from simulator.model import DEFAULT_PHYSICS_HZ, VehicleModel
from simulator.scenario import load_scenario
from simulator.sitl import PEER_POLL, Sitl, SitlConfig
from simulator.vehicle import load_vehicle

CONFIG = load_autopilot_config()
PAPER = CONFIG.controller
VEHICLE = load_vehicle()
SCENARIO = load_scenario()


class _AutopilotInProcess(Transport):
    """The vehicle's end of the bus, answered by a function call: each StateFrame sent is
    answered at once by the LockstepAutopilot, and the answer is what recv() returns."""

    def __init__(self, autopilot: LockstepAutopilot):
        self.autopilot = autopilot
        self.stats = {}
        self.rows: list[tuple] = []
        self._answer = None

    def send(self, frame) -> None:
        seen, result = self.autopilot.answer(frame)
        self.rows.append((seen.xi.copy(), seen.q.copy(), result.command.thrust, result.command.torque.copy()))
        self._answer = result.frame

    def recv(self, timeout: float):
        answer, self._answer = self._answer, None
        return answer

    def close(self) -> None:
        pass


def test_auv_sim_lockstep_loop_flies_the_offline_record_bit_for_bit():
    duration = 10.0
    controller = TrackingController(PAPER)
    link = _AutopilotInProcess(LockstepAutopilot(controller, reference_for(SCENARIO), PAPER.limits, CONFIG.rates))
    sitl = Sitl(VehicleModel(VEHICLE), SCENARIO, link,
                SitlConfig(rate_hz=CONFIG.rates.inner_hz, lockstep=True, duration=duration), epoch=0,
                status_out=io.StringIO())
    stats = sitl.run(lambda: False)
    record = run_closed_loop(TrackingController(PAPER), VEHICLE, SCENARIO, duration=duration + 0.01)
    assert stats.steps == round(duration * CONFIG.rates.inner_hz) and len(link.rows) == len(record.t), (
        f"wanted {len(record.t)} frames answered over {duration:g} s, got {len(link.rows)} ({stats.steps} steps)")
    for i, (name, column) in enumerate((("xi", record.xi), ("q", record.q), ("thrust", record.thrust),
                                        ("torque", record.torque))):
        sitl_column = np.array([row[i] for row in link.rows])
        same = np.all(sitl_column == column, axis=tuple(range(1, column.ndim)))
        assert same.all(), (
            f"wanted auv-sim's lockstep loop to reproduce the offline record's {name} exactly; first "
            f"difference at t = {record.t[np.argmin(same)]:.2f} s: {sitl_column[np.argmin(same)]} vs "
            f"{column[np.argmin(same)]}")


def test_rates_come_from_the_config_and_physics_from_the_simulator():
    record = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=1.0)
    assert len(record.t) == round(CONFIG.rates.inner_hz) and np.allclose(np.diff(record.t), 1.0 / CONFIG.rates.inner_hz), (
        f"wanted one row per 1/{CONFIG.rates.inner_hz:g} s from the configured rates, got {len(record.t)} rows")
    slow = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=1.0, rates=Rates(control_hz=50.0, inner_hz=50.0))
    assert len(slow.t) == 50 and np.allclose(np.diff(slow.t), 0.02), f"50 Hz rates: {len(slow.t)} rows"
    explicit = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=5.0, physics_hz=DEFAULT_PHYSICS_HZ)
    default = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=5.0)
    coarse = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=5.0, physics_hz=DEFAULT_PHYSICS_HZ / 2)
    assert np.array_equal(default.xi, explicit.xi), "the default physics rate should be the simulator's"
    assert not np.array_equal(default.xi, coarse.xi), "the physics rate should reach the plant"


def test_inner_loop_at_twice_the_outer_rate():
    record = run_closed_loop(PAPER, VEHICLE, SCENARIO, duration=60.0, rates=Rates(control_hz=100.0, inner_hz=200.0))
    assert len(record.t) == 12000 and np.allclose(np.diff(record.t), 0.005), f"{len(record.t)} rows"
    alpha = record.diag_column("alpha_r")             # outer loop: held over the two inner ticks
    omega_tilde = record.diag_column("Omega_tilde_x")  # inner loop: new on every tick
    assert np.array_equal(alpha[0::2], alpha[1::2]), "the outer loop should run on every other frame only"
    assert np.all(alpha[1:-1:2] != alpha[2::2]), "the outer loop should run on every even frame"
    assert np.all(omega_tilde[0::2] != omega_tilde[1::2]), "the inner loop should run on every frame"
    assert not record.diverged and record.err[-1] < 0.1, (
        f"wanted the 200 Hz inner loop to track like the 100 Hz one (< 0.1 m at 60 s), got {record.err[-1]:.3f} m")


class _FailsAfter:
    """A single-rate controller whose step() raises after `ticks` ticks, as a non-finite command does."""

    law = "fails"

    def __init__(self, ticks: int):
        self.inner = TrackingController(PAPER)
        self.params = PAPER
        self.ticks = ticks

    def initial_state(self):
        return self.inner.initial_state()

    def step(self, state, meas, ref, dt):
        self.ticks -= 1
        if self.ticks < 0:
            raise FloatingPointError("controller produced a non-finite command")
        return self.inner.step(state, meas, ref, dt)


def test_controller_failsafe_or_non_finite_state_stops_the_run_diverged():
    failed = run_closed_loop(_FailsAfter(50), VEHICLE, SCENARIO, duration=2.0)
    assert failed.diverged and len(failed.t) == 50, (
        f"wanted the run to stop diverged at the failing tick 50, got diverged={failed.diverged}, {len(failed.t)} rows")
    broken = VEHICLE.with_(K_dl=np.full(3, np.nan))
    lost = run_closed_loop(PAPER, broken, SCENARIO, duration=2.0)
    assert lost.diverged and len(lost.t) == 1, (
        f"wanted the run to stop diverged after the first non-finite step, got diverged={lost.diverged}, "
        f"{len(lost.t)} rows")


class _LateAutopilot(_AutopilotInProcess):
    """An autopilot that connects only after the simulator has looked for it `looks` times."""

    def __init__(self, autopilot: LockstepAutopilot, looks: int):
        super().__init__(autopilot)
        self.looks = looks
        self.sent_before_matched = 0

    def matched(self) -> bool:
        self.looks -= 1
        return self.looks < 0

    def send(self, frame) -> None:
        if self.looks >= 0:
            self.sent_before_matched += 1
        super().send(frame)


def test_a_lockstep_vehicle_sends_its_first_state_only_once_the_autopilot_is_there():
    controller = TrackingController(PAPER)
    link = _LateAutopilot(LockstepAutopilot(controller, reference_for(SCENARIO), PAPER.limits, CONFIG.rates), 30)
    config = SitlConfig(rate_hz=CONFIG.rates.inner_hz, lockstep=True, duration=0.5)
    sitl = Sitl(VehicleModel(VEHICLE), SCENARIO, link, config, epoch=0, status_out=io.StringIO())
    t0 = time.monotonic()
    stats = sitl.run(lambda: False)
    elapsed = time.monotonic() - t0
    assert link.sent_before_matched == 0 and stats.resends == 0, "states were sent before the autopilot was there"
    assert stats.steps == 50 and len(link.rows) == 51          # the last state is sent and answered too
    assert elapsed - stats.wall_time >= 30 * PEER_POLL, "the wait for the autopilot was counted in the loop's wall time"
    never = _LateAutopilot(LockstepAutopilot(controller, reference_for(SCENARIO), PAPER.limits, CONFIG.rates), 10**9)
    calls = iter(range(10**9))
    stats = Sitl(VehicleModel(VEHICLE), SCENARIO, never, config, epoch=0,
                 status_out=io.StringIO()).run(lambda: next(calls) >= 5)
    assert stats.steps == 0 and never.rows == [], "a vehicle stopped while it waited still flew"
