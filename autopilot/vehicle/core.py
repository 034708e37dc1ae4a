"""The control core: state frame in, actuator frame out, with no I/O and no clock of its own.

It ties the controller to a reference and to the bus contract: the reference is sampled at
the frame's time stamp (minus the mission's time origin), the command is the controller's
saturated output, normalised to the actuators' full scale; for a vehicle with real actuators
(the controller's `actuators`, autopilot.control.outputs) the frame also carries the channel
outputs of the allocated actuator commands, through the configured channel map. A non-finite controller output
never leaves the core: it latches the `controller` failsafe and sends zeros.

A controller with `outer()`/`inner()` (TrackingController) runs multi-rate; one with only
`step()` (the baseline, or any single-rate law) runs `step()` at the outer rate and the inner
ticks hold its command (zero-order hold).
"""

from __future__ import annotations

import enum
from typing import NamedTuple

import numpy as np

from autopilot.control.allocation import N_ACTUATORS
from autopilot.control.controller import (N_DIAG, TICK, ActuatorCommand, Diagnostics, Measurement, OuterOutput,
                                          TrackingController, outer_inner_into)
from autopilot.control.params import Limits
from autopilot.control.reference import Reference, ReferenceSample
from autopilot.geometry import quat_to_rot
from autopilot.frames import ActuatorFrame, StateFrame


class Failsafe(enum.Enum):
    NONE = "none"
    STALE_STATE = "stale_state"      # no fresh state within the configured time
    LINK_LOST = "link_lost"          # no frame at all within the wall-clock link timeout
    CONTROLLER = "controller"        # the controller produced a non-finite command


class TickResult(NamedTuple):
    """One control tick: the state it answered, what was sent and why, for the log and
    telemetry (one telemetry cycle reads one tick: state, reference and command agree). A
    NamedTuple: one is made per tick, and a frozen dataclass costs several times as much."""

    frame: ActuatorFrame
    command: ActuatorCommand          # N, N·m (applied, saturated)
    reference: ReferenceSample | None
    diag: Diagnostics | None
    state: StateFrame | None = None   # the state frame this tick answered


_T = TICK.indices()


class ControlCore:
    def __init__(self, controller: TrackingController, reference: Reference | None,
                 limits: Limits, time_origin: float | None = 0.0):
        self.controller = controller
        self.reference = reference
        self.limits = limits
        self._torque_max = np.asarray(limits.torque_max, dtype=float)
        self._thrust_max = float(limits.thrust_max)
        self.time_origin = time_origin   # s on the vehicle clock; None = at the first armed tick
        self._fixed_origin = time_origin
        self.armed = False
        self.failsafe = Failsafe.NONE
        self.state = controller.initial_state()
        self._setpoint: OuterOutput | None = None
        self._diag: Diagnostics | None = None
        self._ref: ReferenceSample | None = None
        self._held: ActuatorCommand | None = None     # single-rate controllers: step()'s command
        self.last_result: TickResult | None = None
        self._measured: tuple[StateFrame, Measurement] | None = None   # the outer and inner tick of a frame share one
        self.reference_epoch = 0     # counts the references flown: +1 at each retarget and reset
        # outer_inner_tick's preallocated outputs, rewritten by every such tick: what a tick
        # returns (its command, diagnostics, frame) is read before the next one, never kept
        self._out = np.zeros(TICK.size)
        self._diag_out = Diagnostics(np.zeros(N_DIAG))
        self._flags_out = np.zeros(4, dtype=np.int8)
        self._act_out = np.zeros(N_ACTUATORS)
        self._torque_out = self._out[TICK.slice("torque")]
        self._torque_n_out = self._out[TICK.slice("torque_n")]
        self._Omega_d_out = self._out[TICK.slice("Omega_d")]
        self._Omega_d_dot_out = self._out[TICK.slice("Omega_d_dot")]

    @property
    def multirate(self) -> bool:
        """Whether the controller has separate outer/inner loops (else step() at the outer rate)."""
        return hasattr(self.controller, "outer") and hasattr(self.controller, "inner")

    # -- mode -----------------------------------------------------------------------------
    def arm(self) -> None:
        self.armed = True

    def disarm(self) -> None:
        self.armed = False
        self.reset()

    def reset(self) -> None:
        """Fresh integrators and mission clock (a new vehicle epoch, or a re-arm)."""
        self.state = self.controller.initial_state()
        self.time_origin = self._fixed_origin
        self._setpoint = None
        self._held = None
        self._diag = None
        self.reference_epoch += 1    # the mission clock restarts: the reference jumps
        if self.failsafe is Failsafe.CONTROLLER:
            self.failsafe = Failsafe.NONE

    def set_failsafe(self, reason: Failsafe) -> None:
        if self.failsafe is not Failsafe.CONTROLLER:   # a controller fault stays until reset
            self.failsafe = reason

    def clear_failsafe(self) -> None:
        """Fresh state again after a stale state or a lost link (a controller fault needs a reset)."""
        if self.failsafe in (Failsafe.STALE_STATE, Failsafe.LINK_LOST):
            self.failsafe = Failsafe.NONE

    # -- ground segment: mode changes and parameter updates (docs/gcs.md) ------------------
    def retarget(self, reference: Reference | None, time_origin: float | None) -> None:
        """Fly `reference` from vehicle time `time_origin` on (None: no reference, zero output).
        The controller state is kept: a mode's reference starts where the vehicle is, so the
        integrators and u ∈ S² carry on instead of restarting from their initial values; a
        controller with a start and rejoin strategy (`rejoin`) turns and joins the new
        reference from the vehicle's state, however it points (docs/controller.md, "From any
        start")."""
        self.reference = reference
        self.time_origin = self._fixed_origin = time_origin
        self.reference_epoch += 1
        rejoin = getattr(self.controller, "rejoin", None)
        if rejoin is not None:
            self.state = rejoin(self.state)

    def set_params(self, controller: TrackingController) -> None:
        """A controller with new gains/limits; its state layout is the same, so it is kept."""
        self.controller = controller
        self.limits = controller.params.limits
        self._torque_max = np.asarray(self.limits.torque_max, dtype=float)
        self._thrust_max = float(self.limits.thrust_max)

    def set_controller(self, controller) -> None:
        """Another controller (a profile switch, disarmed): its own state, started fresh."""
        self.set_params(controller)
        self.reset()
    # -- end ground segment -------------------------------------------------------------------

    @property
    def active(self) -> bool:
        return self.armed and self.reference is not None and self.failsafe is Failsafe.NONE

    # -- ticks ----------------------------------------------------------------------------
    @staticmethod
    def measurement(frame: StateFrame) -> Measurement:
        return Measurement(np.asarray(frame.xi, dtype=float), quat_to_rot(np.asarray(frame.q, dtype=float)),
                           np.asarray(frame.V, dtype=float), np.asarray(frame.Omega, dtype=float))

    def _measurement(self, frame: StateFrame) -> Measurement:
        """The frame's Measurement, made once however many loops tick on the frame."""
        m = self._measured
        if m is None or m[0] is not frame:
            m = self._measured = (frame, self.measurement(frame))
        return m[1]

    def _reference_at(self, t: float) -> ReferenceSample:
        if self.time_origin is None:
            self.time_origin = t
        return self.reference.sample(t - self.time_origin)

    def outer_tick(self, frame: StateFrame, dt: float) -> ReferenceSample | None:
        """Outer loop on this frame; None (and nothing computed) unless active."""
        if not self.active:
            return None
        ref = self._reference_at(frame.time_usec * 1e-6)
        if self.multirate:
            self._setpoint, self.state, self._diag = self.controller.outer(self.state, self._measurement(frame),
                                                                           ref, dt)
        else:
            try:
                self._held, self.state, self._diag = self.controller.step(self.state, self._measurement(frame),
                                                                          ref, dt)
            except FloatingPointError:
                self.failsafe = Failsafe.CONTROLLER
                self._held = None
        self._ref = ref
        return ref

    def inner_tick(self, frame: StateFrame, dt: float, since_outer: float = 0.0) -> TickResult:
        """Inner loop (and saturation) on this frame, answering it with an ActuatorFrame."""
        if not self.multirate:
            if not self.active or self._held is None:
                return self.zero(frame)
            result = TickResult(self._frame(frame, self._held), self._held, self._ref, self._diag, frame)
            self.last_result = result
            return result
        if not self.active or self._setpoint is None:
            return self.zero(frame)
        try:
            command, self.state = self.controller.inner(self.state, self._measurement(frame), self._setpoint,
                                                        dt, self._diag, since_outer)
        except FloatingPointError:
            self.failsafe = Failsafe.CONTROLLER
            return self.zero(frame)
        result = TickResult(self._frame(frame, command), command, self._ref, self._diag, frame)
        self.last_result = result
        return result

    def outer_inner_tick(self, frame: StateFrame, dt_outer: float, dt_inner: float,
                         since_outer: float = 0.0) -> TickResult:
        """outer_tick, then inner_tick, on a frame where both loops are due: for a multi-rate
        law one compiled call (controller.outer_inner_into) with the same arithmetic, so the
        flight is the same bit for bit, without the Python objects between the two loops."""
        controller = self.controller
        if type(controller) is not TrackingController:
            self.outer_tick(frame, dt_outer)
            return self.inner_tick(frame, dt_inner, since_outer)
        if not self.active:
            return self.zero(frame)
        ref = self._reference_at(frame.time_usec * 1e-6)
        out = self._out
        finite = outer_inner_into(controller._P, controller._A, self.state.x, frame.xi, frame.q, frame.V,
                                  frame.Omega, ref.xi, ref.v, ref.a, ref.j, dt_outer, dt_inner, since_outer,
                                  self._thrust_max, self._torque_max, out, self._diag_out.values,
                                  self._flags_out, self._act_out)
        self._ref = ref
        self._diag = diag = self._diag_out
        self._setpoint = OuterOutput(float(out[_T.T_cmd]), self._Omega_d_out, self._Omega_d_dot_out)
        if not finite:
            self.failsafe = Failsafe.CONTROLLER
            return self.zero(frame)
        actuators = controller.actuators
        act = None if actuators is None else self._act_out
        command = ActuatorCommand(float(out[_T.thrust]), self._torque_out, self._flags_out, act)
        sent = ActuatorFrame(frame.time_usec, float(out[_T.thrust_n]), self._torque_n_out, self.armed,
                             None if actuators is None else actuators.outputs(act))
        result = self.last_result = TickResult(sent, command, ref, diag, frame)
        return result

    def tick(self, frame: StateFrame, dt: float) -> TickResult:
        """Outer and inner loop at one rate."""
        return self.outer_inner_tick(frame, dt, dt)

    def _frame(self, frame: StateFrame, command: ActuatorCommand) -> ActuatorFrame:
        actuators = getattr(self.controller, "actuators", None)
        outputs = None if actuators is None else actuators.outputs(command.actuators)
        return ActuatorFrame(time_usec=frame.time_usec, thrust=command.thrust / self.limits.thrust_max,
                             torque=np.asarray(command.torque) / self._torque_max, armed=self.armed,
                             outputs=outputs)

    def zero(self, frame: StateFrame) -> TickResult:
        """Zero thrust and torque: the vehicle is neutrally buoyant and bottom-heavy, it rights itself."""
        command = ActuatorCommand(0.0, np.zeros(3), np.zeros(4, dtype=np.int8))
        result = TickResult(self._frame(frame, command), command, None, None, frame)
        self.last_result = result
        return result
