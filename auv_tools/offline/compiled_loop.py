"""The in-process closed loop compiled as a whole: one numba call flies one case.

`run_closed_loop` (closed_loop.py) runs the vehicle's per-frame code: a dozen Python → numba
crossings and small objects per frame, ~50 µs, of which the arithmetic is a few µs. Here the
same frame sequence runs inside one compiled call, composed of the kernels that code calls:

    simulated vehicle   state frame: body_velocity (simulator.integrator) at the current of
                        the period's start; RK4 `integrate` for one period with the input held
    StateInput          `checked_state`: the finite and quaternion-norm checks, the
                        renormalised quaternion
    lockstep scheduler  `lockstep_deadline` of each loop: outer, then inner, each on its
                        deadlines with dt between them
    ControlCore         the reference sampled at the frame time (`_circle`); where both loops
                        are due `outer_inner_into` (both loops, the saturation and the
                        ActuatorFrame's normalisation in one call, as outer_inner_tick), else
                        the law's packed kernels (`_outer_packed`/`_inner_packed`, or
                        `_baseline_tick` at the outer rate, held by the inner ticks); the
                        controller failsafe on a non-finite command
    actuators           the vehicle's limit of the denormalised command (VehicleModel.limit),
                        or for a finned vehicle the allocation's actuator commands out on the
                        channel map and back through the vehicle's wiring and limits
                        (Actuators.outputs, Remus100Model.command)

No control law is copied, nor the per-frame glue around it: the kernels and the glue
functions are the ones the per-tick path calls. What is restated is the loop's own control
flow (which call runs when, the controller failsafe), and tests/model/test_compiled_loop.py
holds it equal to run_closed_loop bit for bit (record and campaign metrics) on the paper
scenario and on perturbed campaign cases.

What it flies: TrackingController (any law) and BaselineController on the paper's vehicle
(VehicleModel) or on REMUS 100 with the configuration's [actuators], along a CircleReference,
in a constant, step or slowly varying current. Anything else (a trajectory mission, retargets,
REMUS without [actuators], another controller, dynamics or current) falls back to
run_closed_loop: `fly` says why.
"""

from __future__ import annotations

import math
from typing import Sequence

import numpy as np
from numba import njit

from autopilot.config import Rates
from autopilot.control.baseline import BaselineController, _baseline_tick
from autopilot.control.controller import (N_DIAG, TICK, TrackingController, _inner_packed, _outer_packed,
                                          outer_inner_into)
from autopilot.control.allocation import ACTUATOR_NAMES, N_ACTUATORS
from autopilot.control.layout import Layout
from autopilot.control.outputs import Actuators
from autopilot.control.params import Limits
from autopilot.control.reference import CircleReference, Reference, _circle
from autopilot.geometry import quat_to_rot
from autopilot.runtime.scheduler import lockstep_deadline
from autopilot.vec3 import store3
from autopilot.vehicle.state_input import checked_state
from auv_tools.offline.closed_loop import (Controller, RunRecord, as_controller, default_rates, reference_for,
                                           run_closed_loop)
from simulator import integrator
from simulator.dynamics import model_for
from simulator.model import DEFAULT_PHYSICS_HZ, VehicleModel
from simulator.remus100 import Remus100Model
from simulator.scenario import Current, Scenario, StepCurrent
from simulator.simulated_vehicle import SimulatedVehicle

TRACKING, BASELINE = 0, 1
"""The law kernels the compiled loop switches between (numba cannot cache a kernel passed in)."""

CIRCLE = Layout([
    ("radius", 1, "m"),
    ("omega", 1, "rad/s"),
    ("turn", 1, ""),                   # +1 starboard, −1 port
    ("t0", 1, "s"),
    ("origin", 3, "m"),                # NED
    ("rot", 9, ""),                    # heading rotation, row by row
])
"""A CircleReference's arguments of `_circle`."""

CURRENT_KINDS = ("constant", "step", "slow")
CURRENT = Layout([
    ("kind", 1, "", CURRENT_KINDS),
    ("velocity", 3, "m/s"),            # constant; before the step; the slow current's base
    ("step_time", 1, "s"),
    ("step_velocity", 3, "m/s"),
    ("amplitude", 3, "m/s"),           # slow current: v_f0 + a sin(2π t / period + phase)
    ("period", 1, "s"),
    ("phase", 1, "rad"),
])
"""The ocean currents a compiled case can fly (simulator.scenario, campaign.SlowCurrent)."""

SERVO = Layout([
    ("function", 1, ""),               # index into ACTUATOR_NAMES, −1: none
    ("reversed", 1, ""),               # 1: the servo turns against its command
    ("trim", 1, ""),
    ("min", 1, ""),
    ("max", 1, ""),
])
"""One output channel of the autopilot's channel map (outputs.Servo): a row of the packed map."""

FINNED = Layout([
    ("full_scale", 5, ""),             # the autopilot's actuators: n_max (rpm), δ_max (rad) ×4
    ("channel", 5, ""),                # the vehicle's wiring: bus channel of each actuator
    ("scale", 5, ""),                  # its full scale, signed by the servo's direction
    ("lo", 5, ""),                     # its limits (rpm, rad)
    ("hi", 5, ""),
])
"""A finned vehicle's actuator chain: the autopilot's normalisation (Actuators) and the
vehicle's channel reading and limits (Remus100Model.command)."""

_T = TICK.indices()
_TICK_SIZE = TICK.size
_C = CIRCLE.indices()
_SV = SERVO.indices()
_F = FINNED.indices()
_V = CURRENT.indices()
_STEP = float(CURRENT_KINDS.index("step"))
_SLOW = float(CURRENT_KINDS.index("slow"))


def pack_circle(ref: CircleReference) -> np.ndarray:
    """The packed arguments of `_circle` for `ref` (CircleReference.sample's)."""
    return CIRCLE.pack({"radius": ref.radius, "omega": ref.omega, "turn": float(ref.turn), "t0": ref.t0,
                        "origin": ref.origin, "rot": np.asarray(ref._rot, dtype=float).ravel()})


def pack_channel_map(actuators: Actuators) -> np.ndarray:
    """(N_OUTPUTS, SERVO.size): the channel map's servos, one row each."""
    rows = [SERVO.pack({"function": float(ACTUATOR_NAMES.index(sv.function)) if sv.function != "none" else -1.0,
                        "reversed": float(sv.reversed), "trim": sv.trim, "min": sv.min, "max": sv.max})
            for sv in actuators.channels.servos]
    return np.array(rows, dtype=float).reshape(len(rows), SERVO.size)


def pack_finned(actuators: Actuators, model: Remus100Model) -> np.ndarray:
    """The packed FINNED chain of the autopilot's `actuators` and the vehicle `model`."""
    return FINNED.pack({"full_scale": actuators._full_scale, "channel": model._channels.astype(float),
                        "scale": model._scale, "lo": model._lo, "hi": model._hi})


def pack_current(current: Current) -> np.ndarray | None:
    """The packed current, or None for a kind the compiled loop does not know."""
    from auv_tools.offline.campaign import SlowCurrent

    zero = np.zeros(3)
    values = {"kind": "constant", "velocity": current.velocity, "step_time": 0.0, "step_velocity": zero,
              "amplitude": zero, "period": 1.0, "phase": 0.0}
    if type(current) is StepCurrent:
        values.update(kind="step", step_time=current.step_time, step_velocity=current.step_velocity)
    elif type(current) is SlowCurrent:
        values.update(kind="slow", amplitude=current.amplitude, period=current.period, phase=current.phase)
    elif type(current) is not Current:
        return None
    return CURRENT.pack(values)


@njit(cache=True, inline="always")
def current_at(C, t):
    """v_f (m/s, NED) at time t of a packed current: Current/StepCurrent/SlowCurrent.velocity_at."""
    kind = C[_V.kind]
    if kind == _STEP:
        if t >= C[_V.step_time]:
            return C[_V.step_velocity].copy()
        return C[_V.velocity].copy()
    if kind == _SLOW:
        return C[_V.velocity] + C[_V.amplitude] * math.sin(2.0 * math.pi * t / C[_V.period] + C[_V.phase])
    return C[_V.velocity].copy()


@njit(cache=True, inline="always")
def _vehicle_input(T, Gamma, thrust_max, torque_max, lim):
    """The input the simulated vehicle applies: the ActuatorFrame's normalisation by the
    controller's limits (ControlCore._frame), denormalised by the vehicle's full scale and
    clipped to its limits; a non-finite value drives nothing (VehicleModel.command/limit)."""
    u = np.empty(4)
    values = (T / thrust_max * lim[0], Gamma[0] / torque_max[0] * lim[1],
              Gamma[1] / torque_max[1] * lim[2], Gamma[2] / torque_max[2] * lim[3])
    for i in range(4):
        v = values[i]
        if not math.isfinite(v):
            u[:] = 0.0
            return u
        u[i] = lim[i] if v > lim[i] else (-lim[i] if v < -lim[i] else v)
    return u


@njit(cache=True)
def _servo_output(M, i, c):
    """Channel i's value of the normalised command c (outputs.Servo.output, min/max as Python's)."""
    s = -c if M[i, _SV.reversed] != 0.0 else c
    trim = M[i, _SV.trim]
    o = trim + s * ((M[i, _SV.max] - trim) if s >= 0.0 else (trim - M[i, _SV.min]))
    o = M[i, _SV.min] if M[i, _SV.min] > o else o
    return M[i, _SV.max] if M[i, _SV.max] < o else o


@njit(cache=True)
def _finned_input(act, M, F):
    """The input a finned vehicle applies: the actuator commands normalised and sent out on the
    channel map (Actuators.outputs; ActuatorFrame.channels), read back through the vehicle's
    wiring, clipped to ±1, scaled and limited (Remus100Model.command/limit)."""
    c = act / F[_F.full_scale]
    channels = np.zeros(16)
    for i in range(M.shape[0]):
        f = int(M[i, _SV.function])
        channels[i] = _servo_output(M, i, c[f]) if f >= 0 else 0.0
    channel, scale, lo, hi = F[_F.channel], F[_F.scale], F[_F.lo], F[_F.hi]
    u = np.empty(channel.shape[0])
    for j in range(channel.shape[0]):
        v = channels[int(channel[j])]
        v = -1.0 if v < -1.0 else (1.0 if v > 1.0 else v)
        u[j] = v * scale[j]
    if not _finite(u):
        return np.zeros(channel.shape[0])
    for j in range(channel.shape[0]):
        v = u[j] if u[j] >= lo[j] else lo[j]          # np.maximum, then np.minimum
        u[j] = v if v <= hi[j] else hi[j]
    return u


@njit(cache=True, inline="always")
def _finite(a):
    """Every value a number (np.all(np.isfinite(a)) without the temporary)."""
    for v in a:
        if not math.isfinite(v):
            return False
    return True


@njit(cache=True)
def fly_case(law, P, A, S0, kind, VP, x0, lim, finned, M, F, C, RC, n_frames, period_us, n_sub, outer_period,
             inner_period, thrust_max, torque_max, record,
             xi_col, xi_r_col, q_col, V_col, Om_col, thrust_col, torque_col, flags_col, diag_col):
    """Fly one case of n_frames state frames; returns (n, diverged), rows 0..n−1 of the columns
    filled when `record` (run_closed_loop's columns, in its order).

    law, P, A, S0: TRACKING or BASELINE, the controller's packed parameters, actuator model and
    initial state; kind, VP, x0: the vehicle's dynamics kind, packed parameters and initial
    state; lim: a torque vehicle's actuator limits (T, Γ1..3); finned, M, F: a finned vehicle
    instead, the packed channel map (SERVO rows) and actuator chain (FINNED); C, RC: the packed current and circle; period_us,
    n_sub: the state period and its RK4 steps; outer_period, inner_period: the loops' periods;
    thrust_max, torque_max: the controller's full scale the ActuatorFrame is normalised by."""
    x = x0.copy()
    S = S0.copy()
    dt_frame = period_us * 1e-6
    rc = RC[_C.rot].copy().reshape((3, 3))
    origin = RC[_C.origin].copy()
    o_start, o_k, o_prev = 0.0, 0, math.nan
    i_start, i_k, i_prev = 0.0, 0, math.nan
    outer_time = 0.0
    T_cmd, Od, Odd = 0.0, np.zeros(3), np.zeros(3)
    T, Gamma, flags = 0.0, np.zeros(3), np.zeros(4, dtype=np.int8)
    act = np.zeros(N_ACTUATORS)
    diag = np.zeros(N_DIAG)
    out = np.zeros(_TICK_SIZE)
    xi_r, v_r, a_r, j_r = np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(3)   # the sample, in place
    answered = False
    for k in range(n_frames):
        # the simulated vehicle's state frame k
        t = (k * period_us) * 1e-6
        v_f = current_at(C, t)
        nu = integrator.body_velocity(kind, x, v_f, VP)
        # contiguous copies: the law's kernels are then the specialisations the per-tick path
        # compiled (and cached) for the frame's arrays
        xi, q, V, Om = x[0:3].copy(), x[3:7].copy(), nu[0:3].copy(), nu[3:6].copy()
        # StateInput.classify: an invalid frame is dropped (run_closed_loop: diverged)
        valid, _, q = checked_state(xi, q, V, Om)
        if not valid:
            return k, True
        R = quat_to_rot(q)
        # the lockstep scheduler: outer loop, then inner loop, in one call where both are due;
        # the first frame starts both
        if k == 0:
            o_start, i_start = t, t
        o_due, o_k, o_deadline, o_dt = lockstep_deadline(t, o_start, o_k, outer_period, o_prev)
        i_due, i_k, i_deadline, i_dt = lockstep_deadline(t, i_start, i_k, inner_period, i_prev)
        fused = False
        if o_due:
            xr, vr, ar, jr = _circle(RC[_C.radius], RC[_C.omega], RC[_C.turn], RC[_C.t0], origin, rc, t - 0.0)
            store3(xi_r, 0, xr)
            store3(v_r, 0, vr)
            store3(a_r, 0, ar)
            store3(j_r, 0, jr)
            if law == TRACKING and i_due:
                if not outer_inner_into(P, A, S, xi, q, V, Om, xi_r, v_r, a_r, j_r, o_dt, i_dt, 0.0, thrust_max,
                                        torque_max, out, diag, flags, act):
                    return k, True           # the controller failsafe
                T_cmd, Od, Odd = out[_T.T_cmd], out[_T.Omega_d].copy(), out[_T.Omega_d_dot].copy()
                T, Gamma = out[_T.thrust], out[_T.torque].copy()
                fused = answered = True
            elif law == TRACKING:
                T_cmd, Od, Odd, S, diag = _outer_packed(P, S, xi, R, V, Om, xi_r, v_r, a_r, j_r, o_dt)
            else:
                T, Gamma, flags, S, diag, act = _baseline_tick(P, A, S, xi, R, V, Om, xi_r, v_r, a_r, o_dt)
                if not (math.isfinite(T) and _finite(Gamma)):
                    return k, True           # the controller failsafe
                answered = True
            outer_time = t
            o_prev = o_deadline
            o_k += 1
        if i_due:
            if law == TRACKING and not fused:
                since_outer = max(0.0, t - outer_time)
                T, Gamma, flags, S, finite, act = _inner_packed(P, A, S, R, V, Om, T_cmd,
                                                                Od + Odd * since_outer, Odd, i_dt, diag)
                if not finite:
                    return k, True           # the controller failsafe
                answered = True
            i_prev = i_deadline
            i_k += 1
        if not answered:
            return k, True
        if record:
            xi_col[k] = xi
            xi_r_col[k] = xi_r
            q_col[k] = q
            V_col[k] = V
            Om_col[k] = Om
            thrust_col[k] = T
            torque_col[k] = Gamma
            flags_col[k] = flags
            diag_col[k] = diag
        if finned:
            u = _finned_input(act, M, F)
        else:
            u = _vehicle_input(T, Gamma, thrust_max, torque_max, lim)
        x = integrator.integrate(kind, x, u, v_f, VP, dt_frame, n_sub)
        if not math.isfinite(x.sum()):
            return k + 1, True
    return n_frames, False


def unsupported(controller, vehicle, reference: Reference, retargets=()) -> str | None:
    """Why this run cannot be compiled (None: it can)."""
    if retargets:
        return "a retarget mid-flight"
    if not isinstance(reference, CircleReference):
        return f"the reference is a {type(reference).__name__}, not a circle"
    if type(controller) not in (TrackingController, BaselineController):
        return f"the controller is a {type(controller).__name__}"
    model = model_for(vehicle)
    if isinstance(model, Remus100Model):
        if controller.actuators is None:
            return "a finned vehicle flown with torque actuators (no [actuators] in the configuration)"
    elif not isinstance(model, VehicleModel):
        return f"the vehicle's dynamics are {model.name!r}"
    return None


def run_compiled(params: Controller, vehicle, scenario: Scenario, duration: float | None = None,
                 rates: Rates | None = None, physics_hz: float = DEFAULT_PHYSICS_HZ,
                 reference: Reference | None = None, name: str | None = None, record: bool = True) -> RunRecord:
    """run_closed_loop's record, from one compiled call (ValueError for a run it cannot fly:
    `unsupported`, or a current it does not know). `record=False` flies without filling the
    columns (a benchmark's floor): the record then has only t and `diverged`."""
    duration = scenario.duration if duration is None else duration
    rates = rates or default_rates()
    reference = reference or reference_for(scenario)
    controller = as_controller(params)
    why = unsupported(controller, vehicle, reference)
    current = pack_current(scenario.current)
    if why is None and current is None:
        why = f"the current is a {type(scenario.current).__name__}"
    if why is not None:
        raise ValueError(f"the compiled loop cannot fly this run: {why}")
    limits: Limits = controller.params.limits
    label = name or getattr(controller, "law", None) or getattr(params, "law", type(controller).__name__)
    model = model_for(vehicle)
    sim = SimulatedVehicle(model, scenario, rates.inner_hz, physics_hz, lockstep=True)
    law = BASELINE if isinstance(controller, BaselineController) else TRACKING
    n = int(round(duration * rates.inner_hz))
    rows = n if record else 0
    cols = (np.zeros((rows, 3)), np.zeros((rows, 3)), np.zeros((rows, 4)), np.zeros((rows, 3)),
            np.zeros((rows, 3)), np.zeros(rows), np.zeros((rows, 3)), np.zeros((rows, 4), dtype=np.int8),
            np.zeros((rows, N_DIAG)))
    torque_max = np.asarray(limits.torque_max, dtype=float)
    finned = isinstance(model, Remus100Model)
    if finned:
        lim = np.zeros(4)
        M, F = pack_channel_map(controller.actuators), pack_finned(controller.actuators, model)
    else:
        lim = np.array(model._limits)
        M, F = np.zeros((0, SERVO.size)), np.zeros(FINNED.size)
    n, diverged = fly_case(law, controller._P, controller._A, controller.initial_state().x,
                           integrator.KINDS[model.name], model._P, sim.x, lim, finned, M, F, current,
                           pack_circle(reference), n, sim.period_us, sim.n_sub, rates.control_dt,
                           1.0 / rates.inner_hz, float(limits.thrust_max), torque_max, record, *cols)
    xi, xi_r, q, V, Om, thrust, torque, flags, diag = (c[:n] for c in cols)
    t = np.arange(n) * sim.period_us * 1e-6
    return RunRecord(name=label, t=t, xi=xi, xi_r=xi_r, q=q, V=V, Omega=Om, thrust=thrust, torque=torque,
                     flags=flags, diag=diag, thrust_max=float(limits.thrust_max), torque_max=torque_max,
                     diverged=bool(diverged))


def fly(params: Controller, vehicle, scenario: Scenario, duration: float | None = None,
        rates: Rates | None = None, physics_hz: float = DEFAULT_PHYSICS_HZ, reference: Reference | None = None,
        name: str | None = None, retargets: Sequence = (), per_tick: bool = False) -> tuple[RunRecord, str | None]:
    """(the run, None) from the compiled loop when it can fly it, else (run_closed_loop's run,
    why it fell back); `per_tick` forces the per-tick path (reason "--per-tick")."""
    controller = as_controller(params)
    ref = reference or reference_for(scenario)
    why = "--per-tick" if per_tick else unsupported(controller, vehicle, ref, retargets)
    if why is None and pack_current(scenario.current) is None:
        why = f"the current is a {type(scenario.current).__name__}"
    if why is None:
        return run_compiled(controller, vehicle, scenario, duration, rates, physics_hz, ref, name), None
    return run_closed_loop(controller, vehicle, scenario, duration, rates, physics_hz, ref, name, retargets), why
