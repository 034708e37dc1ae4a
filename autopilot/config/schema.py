"""Every configuration key, declared once: TOML key path, type, default, range, unit, doc, MAVLink id.

Modelled on ArduPilot's AP_Param and PX4's module.yaml: one declaration feeds the TOML loader
(type and range checks here, then the cross-field rules of autopilot.config), the MAVLink
parameter protocol (autopilot.links.gcs.params: the declarations with a MAVLink id, with the
same range) and the documentation (docs/config.md and the table of docs/gcs.md, generated).

A configuration read through these declarations is a flat dict of validated values keyed by
key path ("gains.k_p1" → 5.6154, "gains.K_xi" → (900.0, 1870.0, 1870.0), "gcs.loss_action" →
"continue"); autopilot.config builds the typed AutopilotConfig from it.

A MAVLink id comes with its PARAM_VALUE index (AP_GROUPINFO's index): ground stations see the
parameters in index order, and a new parameter takes the next free index instead of
renumbering the others. A vector's id takes three indices, named <id>_X, _Y, _Z.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any, Iterable

from autopilot.config_io import REQUIRED, ConfigError, Table
from autopilot.control.join import CLIMB_MAX_DEG, JoinParams
from autopilot.control.outputs import FUNCTIONS as OUTPUT_FUNCTIONS
from autopilot.control.outputs import N_OUTPUTS
from autopilot.control.params import DERIVATIVE_MODES, AttitudeGuard
from autopilot.guidance.envelope import END_ACTIONS, Envelope

PROFILES = ("paper", "tuned", "simple", "baseline")
"""Controller profiles ([controller] profile; autopilot.config.profiles)."""
CONFIG_PROFILE_DEFAULT = "tuned"
"""[controller] profile when the key is absent: the most accurate profile, proven robust
(docs/controller.md, "Comparison of profiles")."""
GCS_LOSS_ACTIONS = ("continue", "loiter", "surface")
LIMIT_ACTIONS = ("continue", "loiter", "surface", "rtl")
"""What a depth, range or loss-of-control failsafe does (FS_DEPTH_ACT, FS_RANGE_ACT, FS_LOC_ACT):
the numbers of FS_GCS_ACT, and rtl (run home and loiter there, shown as LOITER)."""
STREAMS = ("sys_status", "attitude", "attitude_quaternion", "local_position_ned", "global_position_int",
           "gps_global_origin", "home_position", "position_target_local_ned", "actuator_output_status",
           "named_value_float", "mission_current", "extended_sys_state", "nav_controller_output",
           "servo_output_raw")
"""Telemetry streams of the GCS links ([gcs.rates], docs/gcs.md)."""
LAWS = ("proposed", "simple")
PROFILE_KINDS = ("tracking", "baseline")
ACTUATOR_KINDS = ("torque", "fins")
"""[actuators] kind: thrust and torque actuators (the paper's vehicle), or a propeller and four fins."""

RT_POLICIES = ("fifo", "rr")
"""[realtime] policy: SCHED_FIFO or SCHED_RR (autopilot.runtime.realtime)."""
TIMERS = ("timerfd", "asyncio")
"""[realtime] timer: a Linux timerfd (ns resolution) or asyncio's (about 1 ms late by design);
autopilot.runtime.clock."""

FLOAT, INT, BOOL, CHOICE, TEXT, VECTOR = "float", "int", "bool", "choice", "string", "vector"


# -- ranges -------------------------------------------------------------------------------------
@dataclass(frozen=True)
class Range:
    """An interval of accepted numbers; open ends for "> 0"-style bounds."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, x: float) -> bool:
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return above and below

    @property
    def closed(self) -> bool:
        """Finite and closed: what a MAVLink parameter's [min, max] can say."""
        return math.isfinite(self.lo) and math.isfinite(self.hi) and not (self.lo_open or self.hi_open)

    def text(self) -> str:
        """"[0.01, 100]", "(0, 60)", "> 0", ">= 0", "any" (for errors and docs)."""
        lo, hi = math.isfinite(self.lo), math.isfinite(self.hi)
        if lo and hi:
            return f"{'(' if self.lo_open else '['}{self.lo:g}, {self.hi:g}{')' if self.hi_open else ']'}"
        if lo:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        if hi:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}"
        return "any"

    def problem(self, x: float) -> str | None:
        """None when x is in the range, else a sentence such as "must be > 0, got -1.0"."""
        if x in self:
            return None
        bound = self.text()
        return f"must be {'in ' if bound[0] in '[(' else ''}{bound}, got {x!r}"


ANY = Range()
POSITIVE = Range(0.0, lo_open=True)
NONNEG = Range(0.0)


# -- declarations -------------------------------------------------------------------------------
@dataclass(frozen=True)
class Param:
    """One configuration key. `key` is the full TOML path (filled in by `section`)."""

    name: str                          # key inside its table
    kind: str                          # FLOAT, INT, BOOL, CHOICE, TEXT or VECTOR
    doc: str
    default: Any = REQUIRED            # REQUIRED: the key must be present
    range: Range = ANY                 # FLOAT, INT, and each entry of a VECTOR
    unit: str = ""
    choices: tuple[str, ...] = ()      # CHOICE
    size: int = 0                      # VECTOR length
    mavlink: str | None = None         # MAVLink parameter id (a VECTOR's prefix for _X, _Y, _Z)
    mav_index: int | None = None       # its PARAM_VALUE index (a VECTOR's first)
    key: str = ""

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def mavlink_names(self) -> tuple[str, ...]:
        if self.mavlink is None:
            return ()
        if self.kind == VECTOR:
            return tuple(f"{self.mavlink}_{axis}" for axis in "XYZ"[:self.size])
        return (self.mavlink,)

    def type_text(self) -> str:
        if self.kind == CHOICE:
            return "one of " + ", ".join(f'"{c}"' for c in self.choices)
        if self.kind == VECTOR:
            return f"{self.size} numbers"
        return {FLOAT: "number", INT: "integer", BOOL: "true/false", TEXT: "string"}[self.kind]

    def check(self, raw: Any) -> Any:
        """The validated value of `raw` (TOML's), or ValueError with a sentence without the key:
        numbers become float, vectors a tuple of floats."""
        if self.kind == FLOAT:
            return self._number(raw, "")
        if self.kind == VECTOR:
            if hasattr(raw, "tolist"):          # a numpy array from code, not from TOML
                raw = raw.tolist()
            if not isinstance(raw, (list, tuple)) or len(raw) != self.size:
                raise ValueError(f"must be a list of {self.size} numbers, got {raw!r}")
            return tuple(self._number(v, f"entry {i + 1} ") for i, v in enumerate(raw))
        if self.kind == INT:
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise ValueError(f"must be an integer, got {raw!r}")
            problem = self.range.problem(raw)
            if problem:
                raise ValueError(problem)
            return raw
        if self.kind == BOOL:
            if not isinstance(raw, bool):
                raise ValueError(f"must be true or false, got {raw!r}")
            return raw
        if not isinstance(raw, str):
            raise ValueError(f"must be a string, got {raw!r}")
        if self.kind == CHOICE and raw not in self.choices:
            raise ValueError(f"must be one of {', '.join(self.choices)}; got {raw!r}")
        return raw

    def _number(self, raw: Any, where: str) -> float:
        if isinstance(raw, bool) or not isinstance(raw, (int, float)):
            raise ValueError(f"{where}must be a number, got {raw!r}")
        value = float(raw)
        if not math.isfinite(value):
            raise ValueError(f"{where}must be finite, got {raw!r}")
        problem = self.range.problem(value)
        if problem:
            raise ValueError(where + problem)
        return value

    def read(self, table: Table) -> Any:
        """The validated value in `table` (the default when absent); errors name file, line, key."""
        raw = table.raw(self.name, self.default)
        if not table.has(self.name):
            return tuple(float(v) for v in raw) if self.kind == VECTOR else raw
        try:
            return self.check(raw)
        except ValueError as exc:
            raise table.error(self.name, str(exc)) from None


def num(name, doc, default=REQUIRED, range=ANY, unit="", mavlink=None, mav_index=None) -> Param:
    return Param(name, FLOAT, doc, default, range, unit, mavlink=mavlink, mav_index=mav_index)


def vec(name, doc, default=REQUIRED, range=ANY, unit="", size=3, mavlink=None, mav_index=None) -> Param:
    return Param(name, VECTOR, doc, default, range, unit, size=size, mavlink=mavlink, mav_index=mav_index)


def flag(name, doc, default=REQUIRED) -> Param:
    return Param(name, BOOL, doc, default)


def choice(name, doc, choices, default=REQUIRED, mavlink=None, mav_index=None) -> Param:
    return Param(name, CHOICE, doc, default, Range(0, len(choices) - 1), choices=tuple(choices),
                 mavlink=mavlink, mav_index=mav_index)


@dataclass(frozen=True)
class Section:
    """One TOML table. `scope` says which files hold it: "controller" (config/autopilot.toml,
    and laid over by a profile file), "autopilot" (config/autopilot.toml only), "profile"
    (every profile file) or "baseline" (baseline profiles)."""

    path: str
    scope: str
    doc: str
    required: bool
    params: tuple[Param, ...]


def section(path: str, scope: str, doc: str, *params: Param, required: bool = True) -> Section:
    return Section(path, scope, doc, required, tuple(replace(p, key=f"{path}.{p.name}") for p in params))


_ENV = Envelope()
_JOIN = JoinParams()
_GUARD = AttitudeGuard()

SECTIONS: tuple[Section, ...] = (
    section("model", "controller", "Control model of Section IV: axisymmetric, diagonal estimates. "
                                   "The controller never sees the truth tables of config/vehicles/ (the simulator's).",
            num("mass", "m, the vehicle's mass", range=POSITIVE, unit="kg"),
            vec("added_mass", "diagonal of the added mass M_a: axisymmetric (second = third), and "
                              "m_a1 < m_a2 (a slender body); m1 = m + m_a1, m2 = m + m_a2",
                range=NONNEG, unit="kg"),
            vec("inertia", "diagonal of J = J0 + Ja", range=POSITIVE, unit="kg.m^2"),
            vec("K_dl", "(k_dl1, k_dl2) of the linear damping K_dl = diag(k_dl1, k_dl2, k_dl2)",
                range=NONNEG, unit="kg/s", size=2),
            vec("K_dq", "(k_dq1, k_dq2) of the quadratic damping K_dq = diag(k_dq1, k_dq2, k_dq2)",
                range=NONNEG, unit="kg/m", size=2),
            num("beta_gb", "m g - F_b (0: neutrally buoyant)", 0.0, unit="N"),
            vec("r_G", "r_G for the gravity torque Gamma_g; the paper gives none, so Gamma_g = 0",
                (0.0, 0.0, 0.0), unit="m"),
            num("g", "acceleration of gravity", 9.81, POSITIVE, "m/s^2")),
    section("controller", "controller", "The controller flown and the law of the tables below (profile "
                                        "`paper`); profiles lay their own keys over them (config/profiles/).",
            choice("profile", "controller profile flown (config/profiles/, docs/controller.md)",
                   PROFILES, CONFIG_PROFILE_DEFAULT, mavlink="CTL_PROFILE", mav_index=32),
            choice("law", "proposed (Proposition 2) or simple ((21) + lambda e1)", LAWS, "proposed"),
            flag("integral", "bounded integral term (29)-(31)", True)),
    section("gains", "controller", "Outer-loop gains, eq. (39) of the paper.",
            num("k_p1", "k_p1 of K_P (36): momentum-error gain; (19)/(38) bound it below",
                range=Range(0.01, 100.0), unit="1/s", mavlink="CTL_KP1", mav_index=0),
            num("k_p2", "k_p2 of K_P (36): extra along-axis momentum gain; (19)/(38) bound it below",
                range=Range(0.01, 100.0), unit="1/s", mavlink="CTL_KP2", mav_index=1),
            vec("K_xi", "K_xi of (31): position-error gain", range=Range(1.0, 1e5), unit="kg/s",
                mavlink="CTL_KXI", mav_index=2),
            vec("K_I", "K_I of (30): weight of the bounded integral", range=Range(0.0, 10.0), unit="1/s",
                mavlink="CTL_KI", mav_index=5),
            num("eta", "eta of h(s) = 1/sqrt(1 + s/eta^2) (36)", range=Range(1.0, 1e5), unit="kg",
                mavlink="CTL_ETA", mav_index=8),
            num("k_u", "k_u of (24)/(27): rate at which R^T gamma is steered onto u", range=Range(0.01, 100.0),
                unit="1/s", mavlink="CTL_KU", mav_index=9),
            num("epsilon", "epsilon of sigma (28): regularisation of alpha_r", range=Range(1e-4, 1000.0),
                unit="kg.m/s", mavlink="CTL_EPS", mav_index=10),
            num("k_lambda", "gain on the roll term lambda (1 = as printed)", 1.0, Range(0.0, 100.0), "1/s",
                mavlink="CTL_KLAMBDA", mav_index=11),
            flag("sigma_forward", "one-sided sigma = min(alpha_r, -epsilon): forward flight only "
                                  "(docs/controller.md)", False),
            num("omega_max", "bound on |Omega_d|; 0 = none (as printed)", 0.0, NONNEG, "rad/s")),
    section("integrator", "controller", "Bounded integrator (29).",
            num("I_ddot_max", "I_ddot_max of (29): bound on the integrator's acceleration",
                range=Range(1e-4, 10.0), unit="m/s^2", mavlink="INT_IDD_MAX", mav_index=12),
            num("delta_I", "delta_I of (29): saturation width of the integrator", range=Range(0.01, 100.0),
                unit="m", mavlink="INT_DELTA", mav_index=13),
            num("k_pI", "k_pI of (29)", range=Range(1e-3, 100.0), unit="1/s^2", mavlink="INT_KPI", mav_index=14),
            num("k_vI", "k_vI of (29); enters (38)", range=Range(1e-3, 100.0), unit="1/s",
                mavlink="INT_KVI", mav_index=15)),
    section("inner", "controller", "Torque loop (14).",
            vec("K1", "K1 of the torque loop (14)", range=Range(0.1, 1e5), unit="N.m.s",
                mavlink="INR_K1", mav_index=16),
            vec("K2", "K2 of the torque loop (14), integral gain", range=Range(0.0, 1e6), unit="N.m",
                mavlink="INR_K2", mav_index=19),
            flag("anti_windup", "freeze the integral of Omega's error per axis while its torque "
                                "saturates outward", True)),
    section("derivatives", "controller", "How the derivative of f_p for Omega_gamma (23) is obtained.",
            choice("f_p_dot", "model (analytic, (4a)), filtered (dirty derivative) or hybrid (model rate "
                              "plus a learnt correction)", DERIVATIVE_MODES, "model"),
            num("filter_tau", "filter time constant of the f_p derivative (filtered, hybrid)", 0.1,
                Range(1e-3, 10.0), "s", mavlink="DRV_TAU", mav_index=22)),
    section("join", "controller", "Start and rejoin strategy (autopilot/control/rejoin.py): fly a virtual "
                                  "reference from the vehicle's state to xi_r, a turn leg (turn.py) then the "
                                  "join (join.py), instead of handing the law the whole initial error.",
            flag("enabled", "join each new reference from the vehicle's state", _JOIN.enabled),
            num("speed", "closing speed of the offset, over the reference's", _JOIN.speed, POSITIVE, "m/s"),
            num("ramp", "smooth ramp of the closing speed (each end)", _JOIN.ramp, POSITIVE, "s"),
            num("tau", "blend from the velocity the join starts with to the closing velocity", _JOIN.tau,
                POSITIVE, "s"),
            num("lead", "initial speed of the virtual reference ahead along the axis (the turn leg's "
                        "least initial speed)", _JOIN.lead, NONNEG, "m/s"),
            num("turn_rate", "bound on the turn leg's rate of turn; 0: no turn leg, the join starts from "
                             "the vehicle's velocity", _JOIN.turn_rate, Range(0.0, 2.0), "rad/s"),
            num("turn_speed", "largest speed of the virtual reference while it turns", _JOIN.turn_speed,
                Range(0.1, 5.0), "m/s"),
            num("turn_share", "share of the smaller of the yaw and pitch torque limits the turn's Munk "
                              "moment may take (bounds the turn rate at speed, docs/controller.md)",
                _JOIN.turn_share, Range(0.0, 1.0, lo_open=True, hi_open=True)),
            num("turn_ramp", "shortest ramp of the turn rate and of the turn's speed change", _JOIN.turn_ramp,
                POSITIVE, "s"),
            num("climb_max_deg", "largest climb or dive angle of the virtual path (as [mission] "
                                 "max_climb_angle_deg for missions)", CLIMB_MAX_DEG,
                Range(0.0, 60.0, lo_open=True), "deg"),
            num("speed_min", "slowest virtual reference: a vehicle ahead of its reference waits at this "
                             "speed", _JOIN.speed_min, POSITIVE, "m/s"),
            num("speed_max", "fastest virtual reference while it closes after a turn leg (below the "
                             "vehicle's top speed)", _JOIN.speed_max, POSITIVE, "m/s"),
            num("rejoin_distance", "a vehicle this far from the virtual reference (a turn it could not "
                                   "follow) is joined again from where it is; 0: never", _JOIN.rejoin_distance,
                NONNEG, "m"),
            num("final_turn_rate", "bound on the rate of turn of the closing leg's last ramp, the turn "
                                   "onto the reference (a finned vehicle: what its fins give at cruise); 0: "
                                   "half the turn leg's bound", _JOIN.final_turn_rate, Range(0.0, 2.0), "rad/s"),
            required=False),
    section("attitude", "controller", "Attitude protection (autopilot/control/attitude.py): the commanded "
                                      "rates never drive roll or pitch beyond these limits, and bring a "
                                      "vehicle beyond them back.",
            num("roll_max_deg", "roll limit; 0: off", 0.0, Range(0.0, 90.0, hi_open=True), "deg"),
            num("pitch_max_deg", "pitch limit; 0: off", 0.0, Range(0.0, 80.0), "deg"),
            num("k_roll", "barrier rate: the roll rate towards the limit is at most k_roll times the "
                          "roll still left", _GUARD.k_roll, Range(0.01, 100.0), "1/s"),
            num("k_pitch", "barrier rate of the pitch limit", _GUARD.k_pitch, Range(0.01, 100.0), "1/s"),
            required=False),
    section("limits", "controller", "Actuator full scale, used by the saturation stage and the bus "
                                    "normalisation; the vehicle's, so they apply to every profile.",
            num("thrust_max", "|T| limit, the thrust actuator's full scale", range=Range(1.0, 2000.0), unit="N",
                mavlink="LIM_THRUST", mav_index=23),
            vec("torque_max", "|Gamma| limit, the torque actuator's full scale", range=Range(1.0, 2000.0),
                unit="N.m", mavlink="LIM_TORQUE", mav_index=24)),
    section("rates", "autopilot", "Loop rates.",
            num("control_hz", "outer loop (zero-order hold between ticks)", 100.0, Range(1.0, 2000.0), "Hz"),
            num("inner_hz", "inner loop, an integer multiple of control_hz", 100.0, Range(1.0, 2000.0), "Hz")),
    section("realtime", "autopilot", "How a real-time run is scheduled and waits for its deadlines "
                                     "(autopilot.runtime.realtime; docs/BENCHMARKS.md \"Real time: loop timing\"). "
                                     "Lockstep runs, ticked by the vehicle's frames, ignore it.",
            Param("cpu", INT, "pin the process to this CPU (os.sched_setaffinity; auv-autopilot --cpu); -1 = "
                              "not pinned. A CPU the process may not use is an error", -1, Range(-1, 1023)),
            Param("priority", INT, "real-time priority under `policy` (auv-autopilot --rt-priority); 0 = the "
                                   "time-sharing policy. Refused by the kernel (no CAP_SYS_NICE): one warning at "
                                   "start-up and the time-sharing policy", 0, Range(0, 99)),
            choice("policy", "real-time scheduling policy for priority > 0: SCHED_FIFO or SCHED_RR",
                   RT_POLICIES, "fifo"),
            flag("lock_memory", "mlockall: keep every page of the process in memory (refused: a warning)", False),
            choice("timer", "what the loops sleep on: a Linux timerfd wakes within tens of us of its time, "
                            "asyncio's timer up to 1 ms late (timerfd falls back to it, with a warning, where "
                            "there is none)", TIMERS, "timerfd"),
            num("spin_margin", "time before a deadline at which sleeping gives way to spinning on the clock; it "
                               "must cover the timer's lateness (with asyncio's timer above 1e-3)",
                5e-4, Range(0.0, 0.01), "s"),
            flag("busy_spin", "spin without yielding to the event loop (other tasks wait up to spin_margin; "
                              "false: they run during the spin and may delay the tick)", True),
            flag("gc_freeze", "gc.freeze() when the loops start: the garbage collector no longer walks the "
                              "start-up heap (imports, configuration)", True),
            required=False),
    section("failsafe", "autopilot", "Failsafe timeouts (docs/autopilot.md, \"Clocks and timeouts\") and the "
                                     "vehicle's limits: depth, range, loss of control (docs/autopilot.md, "
                                     "\"Failsafes and recovery\").",
            num("stale_state_timeout", "no fresh vehicle state for this long (clock in use) -> zero output, "
                                       "the mode kept; SURFACE after link_timeout without state; at least "
                                       "two control periods", 0.25, Range(0.01, 10.0),
                "s", mavlink="FS_STALE_TMO", mav_index=27),
            num("link_timeout", "no frame at all from the vehicle for this long (wall clock) -> link lost, "
                                "SURFACE; also how long a stale state may last before it aborts to SURFACE",
                1.0, Range(0.05, 60.0), "s", mavlink="FS_LINK_TMO", mav_index=28),
            num("depth_max", "deeper than this -> the depth failsafe (depth_action); mission items deeper are "
                             "refused, arming below it too; 0 = off", 60.0, Range(0.0, 11000.0), "m",
                mavlink="FS_DEPTH_MAX", mav_index=33),
            num("depth_min", "shallower than this while a dive is commanded (the reference deeper than "
                             "depth_min + dive_margin) -> the depth failsafe; 0 = off", 0.5, Range(0.0, 1000.0), "m",
                mavlink="FS_DEPTH_MIN", mav_index=34),
            num("dive_margin", "how much deeper than depth_min the reference must be for a dive to count as "
                               "commanded", 1.0, Range(0.0, 100.0), "m", mavlink="FS_DEPTH_MRG", mav_index=35),
            choice("depth_action", "on the depth failsafe", LIMIT_ACTIONS, "surface", mavlink="FS_DEPTH_ACT",
                   mav_index=36),
            num("range_max", "horizontal distance from home beyond which -> the range failsafe (range_action); "
                             "mission items and GUIDED positions beyond are refused; 0 = off", 1000.0,
                Range(0.0, 100000.0), "m", mavlink="FS_RANGE_MAX", mav_index=37),
            choice("range_action", "on the range failsafe", LIMIT_ACTIONS, "surface", mavlink="FS_RANGE_ACT",
                   mav_index=38),
            num("roll_max_deg", "|roll| beyond this (judged within 60 deg of level pitch, where roll is "
                                "defined) -> loss of control; 0 = off", 45.0, Range(0.0, 180.0), "deg",
                mavlink="FS_ROLL_MAX", mav_index=39),
            num("xi_growth", "|xi~| more than this above its least value since the track was reached -> loss "
                             "of control; 0 = off", 5.0, Range(0.0, 1000.0), "m", mavlink="FS_XI_GROW",
                mav_index=40),
            num("xi_tracked", "the track is reached once |xi~| stays below this for xi_dwell (again after "
                              "every new reference)", 1.0, Range(0.01, 100.0), "m", mavlink="FS_XI_TRACK",
                mav_index=41),
            num("xi_dwell", "how long |xi~| must stay below xi_tracked (vehicle time)", 10.0, Range(0.0, 600.0),
                "s", mavlink="FS_XI_DWELL", mav_index=42),
            choice("loc_action", "on loss of control", LIMIT_ACTIONS, "surface", mavlink="FS_LOC_ACT",
                   mav_index=43)),
    section("geodetic", "autopilot", "WGS-84 origin of the local NED frame, for GLOBAL_POSITION_INT, "
                                     "GPS_GLOBAL_ORIGIN and HOME_POSITION (altitude = origin_alt_m - depth).",
            num("origin_lat_deg", "latitude of the NED origin", 0.0, Range(-90.0, 90.0), "deg"),
            num("origin_lon_deg", "longitude of the NED origin", 0.0, Range(-180.0, 180.0), "deg"),
            num("origin_alt_m", "altitude of the NED origin above the WGS-84 ellipsoid (the sea surface)",
                0.0, Range(-500.0, 9000.0), "m"),
            required=False),
    section("gcs", "autopilot", "Ground-station links (docs/gcs.md). Telemetry runs on the vehicle's clock; "
                                "the heartbeat, GCS loss and the protocols' timeouts on the wall clock.",
            num("heartbeat_timeout", "no GCS HEARTBEAT for this long (wall clock) -> gcs_lost", 5.0,
                Range(0.5, 600.0), "s", mavlink="FS_GCS_TMO", mav_index=29),
            choice("loss_action", "on gcs_lost", GCS_LOSS_ACTIONS, "continue", mavlink="FS_GCS_ACT", mav_index=30),
            num("max_cycle_hz", "telemetry cycles per wall-clock second and link at most: above it (a fast "
                                "lockstep run) whole cycles are skipped, never split", 50.0, Range(1.0, 200.0), "Hz"),
            required=False),
    section("gcs.rates", "autopilot", "Hz per telemetry stream and per link, per second of vehicle time "
                                      "(MAV_CMD_SET_MESSAGE_INTERVAL overrides them per link); 0: off until requested.",
            *(num(name, f"rate of the {name.upper()} stream", 1.0, Range(0.0, 50.0), "Hz") for name in STREAMS),
            required=False),
    section("mission", "autopilot", "The envelope missions and the references built from them must respect "
                                    "(autopilot.guidance.envelope, autopilot.mission.validation).",
            num("min_depth_m", "shallowest depth", _ENV.min_depth_m, NONNEG, "m"),
            num("max_depth_m", "deepest depth (above min_depth_m)", _ENV.max_depth_m, POSITIVE, "m"),
            num("max_range_m", "horizontal distance from the NED origin", _ENV.max_range_m, POSITIVE, "m"),
            num("min_turn_radius_m", "tightest turn, also the default loiter radius", _ENV.min_turn_radius_m,
                POSITIVE, "m"),
            num("min_speed", "c_v: |v_r| never drops below it", _ENV.min_speed, POSITIVE, "m/s"),
            num("max_speed", "sup |v_r| (capped by the gain conditions (38))", _ENV.max_speed, POSITIVE, "m/s"),
            num("cruise_speed", "horizontal speed until DO_CHANGE_SPEED (climbs are flown slower); "
                                "min_speed <= cruise_speed <= max_speed", _ENV.cruise_speed, POSITIVE, "m/s"),
            num("max_climb_angle_deg", "path angle of depth changes", _ENV.max_climb_angle_deg,
                Range(0.0, 60.0, lo_open=True, hi_open=True), "deg"),
            num("acceptance_radius_m", "for NAV_WAYPOINT param2 = 0", _ENV.acceptance_radius_m, POSITIVE, "m"),
            num("transition_length_m", "path over which curvature is blended in and out",
                _ENV.transition_length_m, POSITIVE, "m"),
            num("depth_blend_m", "path over which a depth slope is blended in and out", _ENV.depth_blend_m,
                POSITIVE, "m"),
            num("speed_change_accel", "mean |du/dt| of a speed change", _ENV.speed_change_accel, POSITIVE,
                "m/s^2"),
            choice("end_action", "after the last mission item", END_ACTIONS, _ENV.end_action,
                   mavlink="MIS_END_ACT", mav_index=31),
            Param("max_items", INT, "most items a mission may hold", _ENV.max_items, Range(1, 65535)),
            required=False),
    section("actuators", "autopilot", "What the vehicle's actuators are (autopilot/control/allocation.py): "
                                      "torque (T and Gamma on the bus, the paper's vehicle) or fins (a "
                                      "propeller and four fins: the saturation stage allocates (T, Gamma) to "
                                      "rpm and fin angles and the bus carries the [servo.N] channels).",
            choice("kind", "torque or fins", ACTUATOR_KINDS, "torque"),
            required=False),
    section("actuators.fins", "autopilot", "The autopilot's model of four fins (kind = fins; defaults: "
                                           "REMUS 100, Fossen 2021): 0 top, 1 bottom rudder, 2 port, 3 "
                                           "starboard stern plane, lift 1/2 rho U^2 area lift_slope delta.",
            num("area", "area of each fin", 0.00665, POSITIVE, "m^2"),
            vec("lift_slope", "C_L_delta of the top, bottom, port, starboard fin", (0.5, 0.5, 0.7, 0.7),
                POSITIVE, "1/rad", size=4),
            num("x", "position of the fins' centre of pressure along the body (negative: aft of B)",
                -0.8, Range(-100.0, 0.0, hi_open=True), "m"),
            num("radius", "radial offset of each fin from the axis (their roll lever)", 0.1, NONNEG, "m"),
            num("deflection_max_deg", "|delta| of every fin", 15.0, Range(0.0, 45.0, lo_open=True), "deg"),
            num("speed_min", "surge speed below which nothing is allocated (fins centred)", 0.3, NONNEG, "m/s"),
            num("speed_full", "surge speed from which the fins may use their full deflection (linear ramp "
                              "from speed_min)", 0.6, POSITIVE, "m/s"),
            vec("weights", "weights of the roll, pitch and yaw torque errors when the fins saturate",
                (0.3, 1.0, 1.0), POSITIVE, "1", size=3),
            num("water_density", "rho", 1026.0, POSITIVE, "kg/m^3"),
            required=False),
    section("actuators.propeller", "autopilot", "The autopilot's model of the propeller (kind = fins; "
                                                "defaults: REMUS 100): (1 - t) rho D^4 (K_T0 n^2 + "
                                                "(K_Tmax - K_T0)/J_max (V_a/D) n), V_a = advance_ratio U.",
            num("diameter", "D", 0.14, POSITIVE, "m"),
            num("thrust_deduction", "t", 0.1, Range(0.0, 0.9), "1"),
            num("advance_ratio", "V_a / U", 0.944, Range(0.0, 1.0, lo_open=True), "1"),
            num("KT_0", "K_T at J = 0", 0.4566, POSITIVE, "1"),
            num("KT_max", "K_T at J_max", 0.1798, NONNEG, "1"),
            num("J_max", "advance ratio of KT_max", 0.6632, POSITIVE, "1"),
            num("rpm_min", "slowest commanded rpm (0: forward only)", 0.0, NONNEG, "rpm"),
            num("rpm_max", "fastest rpm, the ESC's full scale", 1525.0, POSITIVE, "rpm"),
            required=False),
    section("servo", "autopilot", "Output channels of a finned vehicle ([actuators] kind = fins), one table "
                                  "per channel, [servo.1] ... [servo.8]; not used by a torque vehicle. The "
                                  "defaults: channel 1 propeller, 2-5 top, bottom, port, starboard fin.",
            required=False),
    *(section(f"servo.{n}", "autopilot", f"Output channel {n} (kind = fins; ArduPilot's SERVO{n}_*): the "
                                         "actuator it drives and how (autopilot/control/outputs.py); outputs "
                                         "are normalised, -1..1 the ESC's or servo's full scale.",
              choice("function", "actuator on this channel", OUTPUT_FUNCTIONS,
                     OUTPUT_FUNCTIONS[n] if n < len(OUTPUT_FUNCTIONS) else "none",
                     mavlink=f"SERVO{n}_FUNCTION", mav_index=44 + 5 * (n - 1)),
              choice("direction", "reversed: the servo turns against the channel's sign", ("normal", "reversed"),
                     "normal", mavlink=f"SERVO{n}_REVERSED", mav_index=45 + 5 * (n - 1)),
              num("trim", "output at a zero command", 0.0, Range(-1.0, 1.0), "1", mavlink=f"SERVO{n}_TRIM",
                  mav_index=46 + 5 * (n - 1)),
              num("min", "lowest output", -1.0, Range(-1.0, 1.0), "1", mavlink=f"SERVO{n}_MIN",
                  mav_index=47 + 5 * (n - 1)),
              num("max", "highest output", 1.0, Range(-1.0, 1.0), "1", mavlink=f"SERVO{n}_MAX",
                  mav_index=48 + 5 * (n - 1)),
              required=False)
      for n in range(1, N_OUTPUTS + 1)),
    section("profile", "profile", "What a profile file is (config/profiles/<name>.toml).",
            choice("kind", "tracking (the law of Proposition 2) or baseline (autopilot.control.baseline)",
                   PROFILE_KINDS),
            Param("description", TEXT, "one line for listings", "")),
    section("baseline", "baseline", "The conventional autopilot (autopilot.control.baseline): "
                                    "constant-bearing guidance, PID yaw/pitch, PD roll, PI speed. It uses "
                                    "[model] and [limits] of the configuration."),
    section("baseline.guidance", "baseline", "Constant-bearing guidance.",
            num("U_a", "largest approach speed toward the reference point", range=POSITIVE, unit="m/s"),
            num("Delta", "approach speed U_a/sqrt(2) at this distance", range=POSITIVE, unit="m"),
            num("speed_max", "cap on the commanded speed over ground", range=POSITIVE, unit="m/s"),
            num("tau_drift", "low-pass of the measured crab angle and angle of attack", range=POSITIVE, unit="s"),
            num("drift_max_deg", "largest drift angle compensated", range=Range(0.0, 89.0, lo_open=True),
                unit="deg")),
    section("baseline.speed", "baseline", "PI on the speed over ground (scaled by m1).",
            num("k_p", "proportional gain", range=NONNEG, unit="1/s"),
            num("k_i", "integral gain", range=NONNEG, unit="1/s^2"),
            num("I_max", "clamp of the speed error's integral", range=NONNEG, unit="m")),
    section("baseline.yaw", "baseline", "PID on heading (scaled by J3).",
            num("omega", "natural frequency", range=POSITIVE, unit="rad/s"),
            num("zeta", "damping ratio", range=POSITIVE),
            num("k_i", "integral gain relative to omega^2", range=NONNEG, unit="1/s"),
            num("I_max", "clamp of the heading error's integral", range=NONNEG, unit="rad.s"),
            num("zone_deg", "integrate only while the heading error is below this",
                range=Range(0.0, 180.0, lo_open=True), unit="deg"),
            flag("munk_feedforward", "add -(M V) x V to the yaw and pitch torques", False)),
    section("baseline.pitch", "baseline", "PID on pitch (scaled by J2).",
            num("omega", "natural frequency", range=POSITIVE, unit="rad/s"),
            num("zeta", "damping ratio", range=POSITIVE),
            num("k_i", "integral gain relative to omega^2", range=NONNEG, unit="1/s"),
            num("I_max", "clamp of the pitch error's integral", range=NONNEG, unit="rad.s"),
            num("zone_deg", "integrate only while the pitch error is below this",
                range=Range(0.0, 180.0, lo_open=True), unit="deg"),
            num("theta_max_deg", "|theta_d| limit", range=Range(0.0, 89.0, lo_open=True), unit="deg")),
    section("baseline.roll", "baseline", "PD on roll (scaled by J1).",
            num("omega", "natural frequency", range=POSITIVE, unit="rad/s"),
            num("zeta", "damping ratio", range=POSITIVE)),
)

SECTION: dict[str, Section] = {s.path: s for s in SECTIONS}
PARAM: dict[str, Param] = {p.key: p for s in SECTIONS for p in s.params}
"""Every declaration by key path."""

CONTROLLER_SECTIONS = tuple(s for s in SECTIONS if s.scope == "controller")
AUTOPILOT_SECTIONS = tuple(s for s in SECTIONS if s.scope in ("controller", "autopilot"))
PROFILE_SECTIONS = tuple(s for s in SECTIONS if s.scope == "profile")
BASELINE_SECTIONS = tuple(s for s in SECTIONS if s.scope == "baseline")

MAVLINK_PARAMS: tuple[Param, ...] = tuple(sorted((p for p in PARAM.values() if p.mavlink),
                                                 key=lambda p: p.mav_index))
"""The declarations a ground station sees, in PARAM_VALUE index order."""


def _check_declarations() -> None:
    """The invariants a typo in the table above would break (run at import)."""
    assert len(PARAM) == sum(len(s.params) for s in SECTIONS), "a key is declared twice"
    indices = [i for p in MAVLINK_PARAMS for i in range(p.mav_index, p.mav_index + len(p.mavlink_names()))]
    assert indices == list(range(len(indices))), f"MAVLink indices must be 0..n-1 without gaps, got {indices}"
    names = [n for p in MAVLINK_PARAMS for n in p.mavlink_names()]
    assert len(set(names)) == len(names), "a MAVLink id is declared twice"
    assert all(len(n) <= 16 for n in names), "a MAVLink id is longer than PARAM_VALUE.param_id"
    for p in PARAM.values():
        if p.mavlink:
            assert p.kind in (FLOAT, VECTOR, CHOICE) and p.range.closed, f"{p.key}: MAVLink needs [min, max]"
        if not p.required and p.kind != TEXT:
            p.check(p.default)          # defaults obey their own range
        parent = p.key.rpartition(".")[0]
        assert parent in SECTION, f"{p.key}: no section {parent}"
    for s in SECTIONS:
        parent = s.path.rpartition(".")[0]
        assert not parent or parent in SECTION, f"[{s.path}]: no section [{parent}]"


_check_declarations()


# -- reading a file -----------------------------------------------------------------------------
class Tables:
    """The tables of one file by path, opened once so each tracks the keys read from it."""

    def __init__(self, root: Table):
        self.root = root
        self._open: dict[str, Table] = {"": root}

    def get(self, path: str) -> Table:
        if path not in self._open:
            parent, _, name = path.rpartition(".")
            sec = SECTION.get(path)
            self._open[path] = self.get(parent).table(name, required=sec.required if sec else False)
        return self._open[path]

    def finish(self) -> None:
        """Refuse unknown keys in every table opened, deepest first."""
        for path in sorted(self._open, key=lambda p: -p.count(".") if p else 1):
            self._open[path].finish()

    def error_at(self, key: str, message: str):
        """A ConfigError at `key` (a key path, or a section path for the table itself)."""
        if key in SECTION:
            return self.get(key).error("", message)
        path, _, name = key.rpartition(".")
        return self.get(path).error(name, message)


def read_values(tables: Tables, sections: Iterable[Section], *, partial: bool = False) -> dict[str, Any]:
    """The validated values of `sections` in a file. `partial` (a profile laid over the
    configuration): only the keys present are read, no table or key is required."""
    values: dict[str, Any] = {}
    for sec in sections:
        if partial and not _present(tables.root, sec.path):
            continue
        t = tables.get(sec.path)
        for p in sec.params:
            if partial and not t.has(p.name):
                continue
            values[p.key] = p.read(t)
    return values


def _present(root: Table, path: str) -> bool:
    t = root
    for name in path.split("."):
        if not t.has(name):
            return False
        t = t.table(name)
    return True


def check_value(key: str, value: Any) -> Any:
    """`value` validated by the declaration of `key` (ConfigError naming the key otherwise)."""
    p = PARAM.get(key)
    if p is None:
        raise ConfigError(f"{key} is not a known key")
    try:
        return p.check(value)
    except ValueError as exc:
        raise ConfigError(f"{key} {exc}") from None
