"""Unit tier: the control core — the per-tick code the vehicle and the offline loop share —
on hand-made frames, with small fake controllers where the real one would hide the rule."""

from __future__ import annotations

import numpy as np

from autopilot.config import load_autopilot_config
from autopilot.control.controller import ActuatorCommand, TrackingController
from autopilot.control.reference import CircleReference
from autopilot.frames import StateFrame
from autopilot.vehicle.core import ControlCore, Failsafe

PARAMS = load_autopilot_config().controller


def frame(t: float, xi=(0.0, 0.0, 0.0)) -> StateFrame:
    return StateFrame(int(round(t * 1e6)), 1, np.array(xi, dtype=float), np.array([1.0, 0.0, 0.0, 0.0]),
                      np.array([1.0, 0.0, 0.0]), np.zeros(3))


class StepOnly:
    """A single-rate controller: step() only; counts its calls; can be told to blow up."""

    def __init__(self, command=ActuatorCommand(100.0, np.array([80.0, 0.0, -320.0]), np.zeros(4, np.int8))):
        self.params = PARAMS
        self.command = command
        self.calls = 0
        self.fail = False

    def initial_state(self):
        return 0

    def step(self, state, meas, ref, dt):
        self.calls += 1
        if self.fail:
            raise FloatingPointError("boom")
        return self.command, state + 1, None


def test_inactive_core_answers_zero():
    core = ControlCore(TrackingController(PARAMS), CircleReference(), PARAMS.limits)
    r = core.tick(frame(0.0), 0.01)
    assert r.frame.thrust == 0.0 and not np.any(r.frame.torque) and not r.frame.armed, "disarmed: zero"
    core.arm()
    core.retarget(None, None)
    assert not core.active and core.tick(frame(0.01), 0.01).reference is None, "no reference: zero"


def test_armed_core_flies_the_reference_from_its_time_origin():
    core = ControlCore(TrackingController(PARAMS), None, PARAMS.limits)
    core.arm()
    core.retarget(CircleReference(), None)           # time origin: the first active tick
    r = core.tick(frame(7.5, xi=(1.0, 2.0, 0.0)), 0.01)
    assert core.time_origin == 7.5 and np.allclose(r.reference.xi, 0.0), "the reference starts at the origin tick"
    assert r.frame.time_usec == 7_500_000 and r.frame.armed
    assert abs(r.frame.thrust) <= 1.0 and np.all(np.abs(r.frame.torque) <= 1.0), "normalised to full scale"
    assert np.isclose(r.frame.thrust, r.command.thrust / PARAMS.limits.thrust_max)
    assert core.last_result is r and r.diag is not None


def test_single_rate_controller_steps_at_the_outer_rate_and_inner_ticks_hold_it():
    ctl = StepOnly()
    core = ControlCore(ctl, CircleReference(), PARAMS.limits)
    core.arm()
    assert core.inner_tick(frame(0.0), 0.01).frame.thrust == 0.0, "no outer tick yet: zero"
    core.outer_tick(frame(0.0), 0.04)
    a = core.inner_tick(frame(0.0), 0.01)
    b = core.inner_tick(frame(0.01), 0.01)
    assert ctl.calls == 1 and a.command is b.command, "inner ticks hold the step's command"
    assert np.isclose(a.frame.thrust, 0.5) and np.allclose(a.frame.torque, [0.5, 0.0, -2.0])


def test_a_non_finite_command_latches_the_controller_failsafe_until_reset():
    ctl = StepOnly()
    core = ControlCore(ctl, CircleReference(), PARAMS.limits)
    core.arm()
    ctl.fail = True
    r = core.tick(frame(0.0), 0.01)
    assert core.failsafe is Failsafe.CONTROLLER and r.frame.thrust == 0.0 and not np.any(r.frame.torque)
    core.set_failsafe(Failsafe.STALE_STATE)
    core.clear_failsafe()
    assert core.failsafe is Failsafe.CONTROLLER, "only a reset clears a controller fault"
    core.reset()
    assert core.failsafe is Failsafe.NONE and core.state == 0


def test_stale_and_link_failsafes_stop_the_output_and_clear():
    core = ControlCore(TrackingController(PARAMS), CircleReference(), PARAMS.limits)
    core.arm()
    core.set_failsafe(Failsafe.LINK_LOST)
    assert not core.active and core.tick(frame(0.0), 0.01).frame.thrust == 0.0
    core.clear_failsafe()
    assert core.active


def test_retarget_restarts_the_join_and_keeps_the_integrators():
    params = PARAMS._replace(join=PARAMS.join._replace(enabled=True))
    core = ControlCore(TrackingController(params), CircleReference(), params.limits)
    core.arm()
    core.tick(frame(0.0, xi=(-5.0, 3.0, 1.0)), 0.01)
    joined = core.state
    assert joined.join_phase == 1
    core.state.x[0:3] = [0.1, 0.2, 0.3]
    core.retarget(CircleReference(radius=30.0), 0.0)
    assert core.state.join_phase == 0, "a new reference is joined anew"
    assert np.allclose(core.state.I, [0.1, 0.2, 0.3]), "the integrators carry on"


def test_outer_and_inner_in_one_call_are_the_two_ticks_bit_for_bit():
    """ControlCore.outer_inner_tick (one compiled call) against outer_tick then inner_tick on
    the same frames: state, command, flags, diagnostics and the frame sent are equal, and a
    non-finite command latches the controller failsafe with the outer loop's state kept."""
    params = PARAMS._replace(join=PARAMS.join._replace(enabled=True))
    apart = ControlCore(TrackingController(params), CircleReference(), params.limits)
    fused = ControlCore(TrackingController(params), CircleReference(), params.limits)
    for core in (apart, fused):
        core.arm()
    rng = np.random.default_rng(15)
    for k in range(30):
        q = rng.normal(size=4)
        f = StateFrame(k * 10_000, 1, rng.normal(size=3) * 5.0, q / np.linalg.norm(q), rng.normal(size=3),
                       rng.normal(size=3) * 0.3)
        apart.outer_tick(f, 0.01)
        a = apart.inner_tick(f, 0.01)
        b = fused.outer_inner_tick(f, 0.01, 0.01)
        assert np.array_equal(apart.state.x, fused.state.x), k
        assert a.command.thrust == b.command.thrust and np.array_equal(a.command.torque, b.command.torque)
        assert np.array_equal(a.command.flags, b.command.flags) and b.command.flags.dtype == np.int8
        assert np.array_equal(a.diag.values, b.diag.values)
        assert a.frame.thrust == b.frame.thrust and np.array_equal(a.frame.torque, b.frame.torque)
        assert a.frame.time_usec == b.frame.time_usec and b.frame.armed and fused.last_result is b
    bad = StateFrame(400_000, 1, np.zeros(3), np.array([1.0, 0.0, 0.0, 0.0]), np.ones(3),
                     np.array([np.nan, 0.0, 0.0]))          # StateInput would drop it; the core must not fly it
    apart.outer_tick(bad, 0.01)
    a = apart.inner_tick(bad, 0.01)
    b = fused.outer_inner_tick(bad, 0.01, 0.01)
    assert apart.failsafe is fused.failsafe is Failsafe.CONTROLLER
    assert b.frame.thrust == 0.0 and not np.any(b.frame.torque) and a.frame.thrust == 0.0
    assert np.array_equal(apart.state.x, fused.state.x, equal_nan=True)
