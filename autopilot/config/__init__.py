"""The autopilot's typed, validated configuration (config/autopilot.toml, docs/config.md).

Every key is declared once in autopilot.config.schema. Loading reads the file through those
declarations into a flat dict of validated values, then `build_config` turns the values into
the typed AutopilotConfig and applies the rules that tie several keys together. A ground
station's PARAM_SET goes the same way (`AutopilotConfig.with_values`), so a value the loader
would refuse is refused over MAVLink too. An invalid value fails with the file, line and key
named (autopilot.config_io).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Mapping

import numpy as np

from autopilot.config.schema import (AUTOPILOT_SECTIONS, CONFIG_PROFILE_DEFAULT, CONTROLLER_SECTIONS,
                                     GCS_LOSS_ACTIONS, LIMIT_ACTIONS, PARAM, PROFILES, SECTION, STREAMS, VECTOR, Tables,
                                     check_value, read_values)
from autopilot.config_io import ConfigError, Table
from autopilot.control.allocation import FinActuators
from autopilot.control.join import JoinParams
from autopilot.control.outputs import N_OUTPUTS, Actuators, ChannelMap, Servo
from autopilot.control.params import (DERIVATIVE_MODES, AttitudeGuard, ControlModel, ControllerParams,
                                      DerivativeOptions, InnerGains, IntegratorParams, Limits, OuterGains,
                                      control_model)
from autopilot.guidance.envelope import Envelope

__all__ = ["AutopilotConfig", "ConfigError", "CONFIG_DIR", "CONFIG_PROFILE_DEFAULT", "CONTROLLER_KEYS",
           "DEFAULT_AUTOPILOT", "DEFAULT_GCS", "DEFAULT_GEODETIC", "Failsafes", "GCS_LOSS_ACTIONS", "GcsConfig",
           "Geodetic", "LIMIT_ACTIONS", "PROFILES", "Rates", "RealTime", "RuleError", "STREAMS", "build_config", "controller_params",
           "load_autopilot_config", "read_config_values"]

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
DEFAULT_AUTOPILOT = CONFIG_DIR / "autopilot.toml"


@dataclass(frozen=True)
class Rates:
    control_hz: float
    inner_hz: float

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz


def _default(key: str) -> Any:
    return PARAM[key].default


@dataclass(frozen=True)
class RealTime:
    """[realtime]: how a real-time run is scheduled and waits for its deadlines
    (autopilot.runtime.realtime); SI."""

    cpu: int = _default("realtime.cpu")                  # pinned to this CPU; -1: not pinned
    priority: int = _default("realtime.priority")        # SCHED_FIFO/RR priority; 0: time-sharing
    policy: str = _default("realtime.policy")            # one of RT_POLICIES
    lock_memory: bool = _default("realtime.lock_memory")  # mlockall
    timer: str = _default("realtime.timer")              # one of TIMERS
    spin_margin: float = _default("realtime.spin_margin")  # s before a deadline: sleeping gives way to spinning
    busy_spin: bool = _default("realtime.busy_spin")     # spin without yielding to the event loop
    gc_freeze: bool = _default("realtime.gc_freeze")     # gc.freeze() when the loops start


@dataclass(frozen=True)
class Failsafes:
    """[failsafe]: the timeouts and the vehicle's limits (docs/autopilot.md, "Failsafes and
    recovery"), SI (the roll limit in rad; the file and MAVLink say degrees). A limit of 0 is off."""

    stale_state_timeout: float   # s on the clock in use: no fresh state → zero thrust and torque
    link_timeout: float          # s wall clock: no frame at all → link lost
    depth_max: float = _default("failsafe.depth_max")        # m: deeper → depth failsafe
    depth_min: float = _default("failsafe.depth_min")        # m: shallower while a dive is commanded → depth
    dive_margin: float = _default("failsafe.dive_margin")    # m: a dive = the reference below depth_min + this
    depth_action: str = _default("failsafe.depth_action")    # one of LIMIT_ACTIONS
    range_max: float = _default("failsafe.range_max")        # m, horizontal from home: beyond → range failsafe
    range_action: str = _default("failsafe.range_action")
    roll_max: float = math.radians(_default("failsafe.roll_max_deg"))   # rad: |φ| beyond → loss of control
    xi_growth: float = _default("failsafe.xi_growth")        # m: |ξ̃| above its least since tracked by this → loss
    xi_tracked: float = _default("failsafe.xi_tracked")      # m: the track is reached below this ...
    xi_dwell: float = _default("failsafe.xi_dwell")          # s: ... for this long
    loc_action: str = _default("failsafe.loc_action")


@dataclass(frozen=True)
class Geodetic:
    """WGS-84 origin of the local NED frame: GLOBAL_POSITION_INT = origin + ξ, altitude = −depth."""

    lat_deg: float
    lon_deg: float
    alt_m: float          # m above the WGS-84 ellipsoid of the NED origin (the sea surface)


@dataclass(frozen=True)
class GcsConfig:
    heartbeat_timeout: float          # s wall: no GCS HEARTBEAT for this long → gcs_lost
    loss_action: str                  # one of GCS_LOSS_ACTIONS
    rates: dict[str, float]           # Hz of vehicle time per stream of STREAMS (0: off until requested)
    max_cycle_hz: float = 50.0        # telemetry cycles per wall second and link, at most


DEFAULT_GEODETIC = Geodetic(_default("geodetic.origin_lat_deg"), _default("geodetic.origin_lon_deg"),
                            _default("geodetic.origin_alt_m"))
DEFAULT_GCS = GcsConfig(_default("gcs.heartbeat_timeout"), _default("gcs.loss_action"),
                        {name: _default(f"gcs.rates.{name}") for name in STREAMS}, _default("gcs.max_cycle_hz"))


@dataclass(frozen=True)
class AutopilotConfig:
    controller: ControllerParams
    rates: Rates
    failsafes: Failsafes
    source: str
    geodetic: Geodetic = DEFAULT_GEODETIC
    gcs: GcsConfig = DEFAULT_GCS
    mission: Envelope = Envelope()    # [mission]: depth/speed/turn envelope, end action (autopilot.mission)
    profile: str = "paper"            # [controller] profile: the controller flown (autopilot.config.profiles)
    actuators: Actuators | None = None  # [actuators] kind = fins: the model allocated to, the channel map
    realtime: RealTime = RealTime()   # [realtime]: scheduling of a real-time run (autopilot.runtime.realtime)
    values: Mapping[str, Any] = field(default_factory=dict, repr=False, compare=False)
    """The validated values this config was built from, by key path (autopilot.config.schema);
    empty for a config built by hand. Read-only: change values with `with_values`."""

    def with_values(self, changes: Mapping[str, Any]) -> "AutopilotConfig":
        """A new config with `changes` (key path → value) over this one's values, checked like a
        file's: each value by its declaration, then the cross-field rules (RuleError)."""
        if not self.values:
            raise ConfigError(f"{self.source}: this configuration was not built from declared values")
        checked = {key: check_value(key, value) for key, value in changes.items()}
        return build_config({**self.values, **checked}, self.source, check_outputs=False)


class RuleError(ConfigError):
    """A rule that ties several keys together is broken; `key` is the one to change."""

    def __init__(self, key: str, message: str):
        super().__init__(f"{key} {message}")
        self.key, self.message = key, message


# -- values → typed objects (with the cross-field rules) ----------------------------------------
def _fields(v: Mapping[str, Any], path: str) -> dict[str, Any]:
    """The values of section `path` by name, vectors as arrays (the typed objects' field names)."""
    return {p.name: np.array(v[p.key]) if p.kind == VECTOR else v[p.key] for p in SECTION[path].params}


def _model(v: Mapping[str, Any]) -> ControlModel:
    f = _fields(v, "model")
    m, ma = f["mass"], f["added_mass"]
    if abs(ma[1] - ma[2]) > 1e-9:
        raise RuleError("model.added_mass", "must be axisymmetric (second and third entries equal)")
    if not all(math.isfinite(m + float(a)) for a in ma):
        raise RuleError("model.added_mass", f"plus model.mass ({m:g} kg) overflows: m + m_a must be finite")
    model = control_model(m=m, m1=m + ma[0], m2=m + ma[1], k_dl1=f["K_dl"][0], k_dl2=f["K_dl"][1],
                          k_dq1=f["K_dq"][0], k_dq2=f["K_dq"][1], beta_gb=f["beta_gb"],
                          J=f["inertia"], r_G=f["r_G"], g=f["g"])
    if not model.m1 < model.m2:
        raise RuleError("model.added_mass", "must describe a slender body (m̂_a1 < m̂_a2, so m12 < 0)")
    return model


def _join(v: Mapping[str, Any]) -> JoinParams:
    f = _fields(v, "join")
    f["climb_max"] = math.radians(f.pop("climb_max_deg"))
    return JoinParams(**f)


def _attitude(v: Mapping[str, Any]) -> AttitudeGuard:
    f = _fields(v, "attitude")
    return AttitudeGuard(roll_max=math.radians(f["roll_max_deg"]), pitch_max=math.radians(f["pitch_max_deg"]),
                         k_roll=f["k_roll"], k_pitch=f["k_pitch"])


def controller_params(v: Mapping[str, Any]) -> ControllerParams:
    """ControllerParams from the values of the controller sections ([model] … [attitude])."""
    deriv = v["derivatives.f_p_dot"]
    return ControllerParams(
        model=_model(v), gains=OuterGains(**_fields(v, "gains")),
        integrator=IntegratorParams(**_fields(v, "integrator")), inner=InnerGains(**_fields(v, "inner")),
        limits=Limits(**_fields(v, "limits")),
        derivatives=DerivativeOptions(f_p_dot=DERIVATIVE_MODES.index(deriv), tau=v["derivatives.filter_tau"]),
        join=_join(v), attitude=_attitude(v), law=v["controller.law"], use_integral=v["controller.integral"])


def actuators_of(v: Mapping[str, Any], envelope: Envelope | None = None, check_outputs: bool = True
                 ) -> Actuators | None:
    """The actuator model and channel map of [actuators], [actuators.*] and [servo.N] (None for
    torque actuators), with their rules: the fins' speed ramp, a channel map that gives every
    actuator exactly one channel (`check_outputs`; a PARAM_SET may pass through an incomplete
    map while channels are reassigned one at a time, and the pre-arm check refuses to arm with
    it: `Actuators.problems`), and missions no slower than the speed at which the fins steer."""
    if v["actuators.kind"] != "fins":
        return None
    f = _fields(v, "actuators.fins")
    p = _fields(v, "actuators.propeller")
    if not f["speed_full"] > f["speed_min"]:
        raise RuleError("actuators.fins.speed_full", f"must exceed speed_min ({f['speed_min']:g} m/s)")
    if not p["rpm_max"] > p["rpm_min"]:
        raise RuleError("actuators.propeller.rpm_max", f"must exceed rpm_min ({p['rpm_min']:g})")
    fins = FinActuators(fin_area=np.full(4, f["area"]), lift_slope=f["lift_slope"], fin_x=f["x"],
                        fin_radius=f["radius"], delta_max=np.radians(f["deflection_max_deg"]),
                        speed_min=f["speed_min"], speed_full=f["speed_full"], weights=f["weights"],
                        prop_diameter=p["diameter"], thrust_deduction=p["thrust_deduction"],
                        advance_ratio=p["advance_ratio"], KT_0=p["KT_0"], KT_max=p["KT_max"], J_max=p["J_max"],
                        rpm_min=p["rpm_min"], rpm_max=p["rpm_max"], rho=f["water_density"])
    servos = []
    for n in range(1, N_OUTPUTS + 1):
        s = _fields(v, f"servo.{n}")
        servos.append(Servo(function=s["function"], reversed=s["direction"] == "reversed", trim=s["trim"],
                            min=s["min"], max=s["max"]))
    channels = ChannelMap(tuple(servos))
    for index, problem in channels.problems() if check_outputs else ():
        raise RuleError(f"servo.{index + 1}.function" if index >= 0 else "servo", problem)
    if envelope is not None and envelope.min_speed < fins.speed_full:
        raise RuleError("mission.min_speed", f"must be at least the speed at which the fins steer fully "
                                             f"(actuators.fins.speed_full = {fins.speed_full:g} m/s), "
                                             f"got {envelope.min_speed:g}")
    return Actuators(fins, channels)


def build_config(v: Mapping[str, Any], source: str, check_outputs: bool = True) -> AutopilotConfig:
    """The typed configuration of validated values `v` (every key of the autopilot sections);
    RuleError when a cross-field rule is broken (the output channel map's only with
    `check_outputs`: see actuators_of)."""
    rates = Rates(**_fields(v, "rates"))
    ratio = rates.inner_hz / rates.control_hz
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise RuleError("rates.inner_hz", f"must be an integer multiple of control_hz ({rates.control_hz:g})")
    fs = _fields(v, "failsafe")
    fs["roll_max"] = math.radians(fs.pop("roll_max_deg"))
    failsafes = Failsafes(**fs)
    if failsafes.stale_state_timeout < 2.0 / rates.control_hz:
        raise RuleError("failsafe.stale_state_timeout",
                        f"must cover at least two control periods ({2.0 / rates.control_hz:g} s)")
    if failsafes.depth_max > 0 and failsafes.depth_min >= failsafes.depth_max:
        raise RuleError("failsafe.depth_min", f"must be below depth_max ({failsafes.depth_max:g} m)")
    try:
        mission = Envelope(**_fields(v, "mission"))
    except ValueError as exc:
        raise RuleError("mission", str(exc)) from None
    geodetic = Geodetic(lat_deg=v["geodetic.origin_lat_deg"], lon_deg=v["geodetic.origin_lon_deg"],
                        alt_m=v["geodetic.origin_alt_m"])
    gcs = GcsConfig(heartbeat_timeout=v["gcs.heartbeat_timeout"], loss_action=v["gcs.loss_action"],
                    rates=_fields(v, "gcs.rates"), max_cycle_hz=v["gcs.max_cycle_hz"])
    actuators = actuators_of(v, mission, check_outputs)
    return AutopilotConfig(controller=controller_params(v), rates=rates, failsafes=failsafes, source=source,
                           geodetic=geodetic, gcs=gcs, mission=mission, profile=v["controller.profile"],
                           values=dict(v), actuators=actuators, realtime=RealTime(**_fields(v, "realtime")))


# -- files -----------------------------------------------------------------------------------------
def read_config_values(file: str | Path) -> tuple[dict[str, Any], Tables]:
    """The validated values of an autopilot TOML (unknown keys refused) and its tables (for
    locating a later error)."""
    tables = Tables(Table.load(file))
    values = read_values(tables, AUTOPILOT_SECTIONS)
    tables.finish()
    return values, tables


def load_autopilot_config(file: str | Path = DEFAULT_AUTOPILOT) -> AutopilotConfig:
    values, tables = read_config_values(file)
    try:
        return build_config(values, str(file))
    except RuleError as exc:
        raise tables.error_at(exc.key, exc.message) from None


CONTROLLER_KEYS = tuple(p.key for s in CONTROLLER_SECTIONS for p in s.params)
"""The keys a profile file may lay over the configuration (with [profile] and, for a
baseline, [baseline.*])."""
