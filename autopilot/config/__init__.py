"""The autopilot's typed, validated configuration (config/autopilot.toml).

An invalid value fails at start with the file, line and key named (autopilot.config_io).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from autopilot.config_io import ConfigError, Table
from autopilot.guidance.envelope import END_ACTIONS, Envelope
from autopilot.control.join import JoinParams
from autopilot.control.params import (DERIVATIVE_MODES, ControlModel, ControllerParams, DerivativeOptions,
                                      InnerGains, IntegratorParams, Limits, OuterGains, control_model)

CONFIG_DIR = Path(__file__).resolve().parents[2] / "config"
DEFAULT_AUTOPILOT = CONFIG_DIR / "autopilot.toml"


@dataclass(frozen=True)
class Rates:
    control_hz: float
    inner_hz: float

    @property
    def control_dt(self) -> float:
        return 1.0 / self.control_hz


@dataclass(frozen=True)
class Failsafes:
    stale_state_timeout: float   # s on the clock in use: no fresh state → zero thrust and torque
    link_timeout: float          # s wall clock: no frame at all → link lost


# -- ground segment (docs/gcs.md) ---------------------------------------------------------
STREAMS = ("sys_status", "attitude", "attitude_quaternion", "local_position_ned", "global_position_int",
           "gps_global_origin", "home_position", "position_target_local_ned", "actuator_output_status",
           "named_value_float", "mission_current", "extended_sys_state")
GCS_LOSS_ACTIONS = ("continue", "loiter", "surface")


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
    rates: dict[str, float]           # Hz per stream of STREAMS (0: off until requested)


DEFAULT_GEODETIC = Geodetic(0.0, 0.0, 0.0)
DEFAULT_GCS = GcsConfig(5.0, "continue", {name: 1.0 for name in STREAMS})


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


def _geodetic(t: Table) -> Geodetic:
    g = Geodetic(lat_deg=t.number("origin_lat_deg", 0.0, min=-90.0, max=90.0),
                 lon_deg=t.number("origin_lon_deg", 0.0, min=-180.0, max=180.0),
                 alt_m=t.number("origin_alt_m", 0.0, min=-500.0, max=9000.0))
    t.finish()
    return g


def _gcs(t: Table) -> GcsConfig:
    rt = t.table("rates", required=False)
    rates = {name: rt.number(name, DEFAULT_GCS.rates[name], min=0.0, max=50.0) for name in STREAMS}
    rt.finish()
    g = GcsConfig(heartbeat_timeout=t.number("heartbeat_timeout", 5.0, min=0.5, max=600.0),
                  loss_action=t.string("loss_action", "continue", choices=GCS_LOSS_ACTIONS),
                  rates=rates)
    t.finish()
    return g
# -- end ground segment -------------------------------------------------------------------


def envelope_from_table(t) -> Envelope:
    """An Envelope from a config Table (e.g. `[mission]` of autopilot.toml); unknown keys fail."""
    d = Envelope()
    kw = {}
    for name in ("min_depth_m", "max_depth_m", "max_range_m", "min_turn_radius_m", "min_speed",
                 "max_speed", "cruise_speed", "max_climb_angle_deg", "acceptance_radius_m",
                 "transition_length_m", "depth_blend_m", "speed_change_accel"):
        kw[name] = t.number(name, getattr(d, name))
    kw["end_action"] = t.string("end_action", d.end_action, choices=END_ACTIONS)
    kw["max_items"] = int(t.number("max_items", d.max_items))
    t.finish()
    try:
        return Envelope(**kw)
    except ValueError as exc:
        raise t.error("", str(exc)) from None


def _model(t: Table) -> ControlModel:
    m = t.number("mass", positive=True)
    ma = t.vector("added_mass", nonneg=True)
    if abs(ma[1] - ma[2]) > 1e-9:
        raise t.error("added_mass", "must be axisymmetric (second and third entries equal)")
    k_dl = t.vector("K_dl", 2, nonneg=True)
    k_dq = t.vector("K_dq", 2, nonneg=True)
    model = control_model(m=m, m1=m + ma[0], m2=m + ma[1], k_dl1=k_dl[0], k_dl2=k_dl[1],
                          k_dq1=k_dq[0], k_dq2=k_dq[1], beta_gb=t.number("beta_gb", 0.0),
                          J=t.vector("inertia", positive=True), r_G=t.vector("r_G", default=[0.0] * 3),
                          g=t.number("g", 9.81, positive=True))
    if not model.m1 < model.m2:
        raise t.error("added_mass", "must describe a slender body (m̂_a1 < m̂_a2, so m12 < 0)")
    return model


def _gains(t: Table) -> OuterGains:
    return OuterGains(k_p1=t.number("k_p1", positive=True), k_p2=t.number("k_p2", positive=True),
                      K_xi=t.vector("K_xi", positive=True), K_I=t.vector("K_I", nonneg=True),
                      eta=t.number("eta", positive=True), k_u=t.number("k_u", positive=True),
                      epsilon=t.number("epsilon", positive=True),
                      k_lambda=t.number("k_lambda", 1.0, nonneg=True),
                      sigma_forward=t.boolean("sigma_forward", False),
                      omega_max=t.number("omega_max", 0.0, nonneg=True))


def _integrator(t: Table) -> IntegratorParams:
    return IntegratorParams(I_ddot_max=t.number("I_ddot_max", positive=True),
                            delta_I=t.number("delta_I", positive=True),
                            k_pI=t.number("k_pI", positive=True), k_vI=t.number("k_vI", positive=True))


def _inner(t: Table) -> InnerGains:
    return InnerGains(K1=t.vector("K1", positive=True), K2=t.vector("K2", nonneg=True),
                      anti_windup=t.boolean("anti_windup", True))


def _limits(t: Table) -> Limits:
    return Limits(thrust_max=t.number("thrust_max", positive=True),
                  torque_max=t.vector("torque_max", positive=True))


def _join(t: Table) -> JoinParams:
    return JoinParams(enabled=t.boolean("enabled", False), speed=t.number("speed", 1.0, positive=True),
                      ramp=t.number("ramp", 5.0, positive=True), tau=t.number("tau", 3.0, positive=True),
                      lead=t.number("lead", 0.5, nonneg=True))


def _derivatives(t: Table) -> DerivativeOptions:
    mode = t.string("f_p_dot", "model", choices=DERIVATIVE_MODES)
    return DerivativeOptions(f_p_dot=DERIVATIVE_MODES.index(mode),
                             tau=t.number("filter_tau", 0.1, positive=True))


PROFILES = ("paper", "tuned", "simple", "baseline")
"""Controller profiles ([controller] profile; autopilot.config.profiles.PROFILE_NAMES)."""
CONFIG_PROFILE_DEFAULT = "tuned"
"""[controller] profile when the key is absent: the most accurate profile, proven robust
(docs/controller.md, "Comparison of profiles")."""


def controller_from_table(root: Table) -> ControllerParams:
    """ControllerParams from the tables of an autopilot.toml (or a profile with the same keys)."""
    sections = {name: root.table(name) for name in
                ("model", "controller", "gains", "integrator", "inner", "derivatives", "limits")}
    sections["join"] = root.table("join", required=False)
    ctl = sections["controller"]
    params = ControllerParams(
        model=_model(sections["model"]), gains=_gains(sections["gains"]),
        integrator=_integrator(sections["integrator"]), inner=_inner(sections["inner"]),
        limits=_limits(sections["limits"]), derivatives=_derivatives(sections["derivatives"]),
        join=_join(sections["join"]),
        law=ctl.string("law", "proposed", choices=("proposed", "simple")),
        use_integral=ctl.boolean("integral", True))
    ctl.string("profile", CONFIG_PROFILE_DEFAULT, choices=PROFILES)   # read by load_autopilot_config
    for t in sections.values():
        t.finish()
    return params


def load_autopilot_config(file: str | Path = DEFAULT_AUTOPILOT) -> AutopilotConfig:
    root = Table.load(file)
    profile = root.table("controller").string("profile", CONFIG_PROFILE_DEFAULT, choices=PROFILES)
    controller = controller_from_table(root)
    rt = root.table("rates")
    rates = Rates(control_hz=rt.number("control_hz", 100.0, min=1.0, max=2000.0),
                  inner_hz=rt.number("inner_hz", 100.0, min=1.0, max=2000.0))
    ratio = rates.inner_hz / rates.control_hz
    if abs(ratio - round(ratio)) > 1e-9 or ratio < 1:
        raise rt.error("inner_hz", f"must be an integer multiple of control_hz ({rates.control_hz:g})")
    rt.finish()
    fs = root.table("failsafe")
    failsafes = Failsafes(stale_state_timeout=fs.number("stale_state_timeout", 0.25, min=0.01, max=10.0),
                          link_timeout=fs.number("link_timeout", 1.0, min=0.05, max=60.0))
    if failsafes.stale_state_timeout < 2.0 / rates.control_hz:
        raise fs.error("stale_state_timeout", f"must cover at least two control periods ({2.0 / rates.control_hz:g} s)")
    fs.finish()
    geodetic = _geodetic(root.table("geodetic", required=False))
    gcs = _gcs(root.table("gcs", required=False))
    mission = envelope_from_table(root.table("mission", required=False))
    root.finish()
    return AutopilotConfig(controller=controller, rates=rates, failsafes=failsafes, source=str(file),
                           geodetic=geodetic, gcs=gcs, mission=mission, profile=profile)
