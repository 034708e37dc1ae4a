"""Controller profiles: a name → a controller object behind one interface.

    paper     the paper's gains (39), config/autopilot.toml exactly
    tuned     the same equations, gains and open choices tuned for accuracy and robustness
    simple    the paper's comparison law (21) on the paper's gains
    baseline  the conventional constant-bearing + PID autopilot (autopilot.control.baseline)

A profile file (config/profiles/<name>.toml) holds a [profile] table (kind, description)
and only the keys it changes: the tables of config/autopilot.toml ([gains], [integrator],
[inner], [derivatives], ...) are read first and the profile's tables are laid over them, so
the control model and limits are defined once. The profile in use is the parameter
`controller.profile` (PROFILE_PARAM); its MAVLink name is CTL_PROFILE (PROFILE_PARAM_ID),
an index into PROFILE_NAMES, so a ground station can switch it like any other parameter.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path

from autopilot.config import (CONFIG_DIR, CONFIG_PROFILE_DEFAULT, DEFAULT_AUTOPILOT, PROFILES, AutopilotConfig,
                              controller_from_table)
from autopilot.config_io import ConfigError, Table
from autopilot.control.baseline import BaselineController, BaselineGains, BaselineParams
from autopilot.control.controller import TrackingController
from autopilot.control.params import ControllerParams

PROFILE_DIR = CONFIG_DIR / "profiles"
PROFILE_NAMES = PROFILES
DEFAULT_PROFILE = "tuned"
"""The default for missions (config/autopilot.toml and CONFIG_PROFILE_DEFAULT say the same)."""
PROFILE_PARAM = "controller.profile"
PROFILE_PARAM_ID = "CTL_PROFILE"
"""MAVLink parameter id (≤ 16 characters): an integer index into PROFILE_NAMES."""

_DERIVED = {"simple": ("paper", {"controller": {"law": "simple"}})}
"""Profiles that are another profile's file with a few keys changed."""

_CONTROLLER_TABLES = ("model", "controller", "gains", "integrator", "inner", "derivatives", "limits", "join")


@dataclass(frozen=True)
class Profile:
    """A loaded profile: its name, kind ("tracking" or "baseline") and validated parameters."""

    name: str
    kind: str
    description: str
    params: ControllerParams | BaselineParams
    source: str

    def controller(self) -> TrackingController | BaselineController:
        if self.kind == "baseline":
            return BaselineController(self.params)
        return TrackingController(self.params)


def profile_index(name: str) -> int:
    """The CTL_PROFILE value of a profile name."""
    if name not in PROFILE_NAMES:
        raise ConfigError(f"{PROFILE_PARAM}: unknown profile {name!r}; choose one of {', '.join(PROFILE_NAMES)}")
    return PROFILE_NAMES.index(name)


def profile_name(index: int | float) -> str:
    """The profile name of a CTL_PROFILE value (MAVLink sends parameters as floats)."""
    i = int(index)
    if i != index or not 0 <= i < len(PROFILE_NAMES):
        raise ConfigError(f"{PROFILE_PARAM_ID} must be an integer in 0..{len(PROFILE_NAMES) - 1} "
                          f"({', '.join(f'{k}={n}' for k, n in enumerate(PROFILE_NAMES))}), got {index!r}")
    return PROFILE_NAMES[i]


def _overlay(base: dict, top: dict) -> dict:
    """`base` with `top`'s tables laid over it key by key (a new dict)."""
    out = copy.deepcopy(base)
    for key, value in top.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _overlay(out[key], value)
        else:
            out[key] = copy.deepcopy(value)
    return out


def _baseline_gains(root: Table) -> BaselineGains:
    b = root.table("baseline")
    gd, sp, yw, pt, rl = (b.table(k) for k in ("guidance", "speed", "yaw", "pitch", "roll"))
    gains = BaselineGains(
        U_a=gd.number("U_a", positive=True), Delta=gd.number("Delta", positive=True),
        speed_max=gd.number("speed_max", positive=True),
        k_pu=sp.number("k_p", nonneg=True), k_iu=sp.number("k_i", nonneg=True),
        I_u_max=sp.number("I_max", nonneg=True),
        omega_psi=yw.number("omega", positive=True), zeta_psi=yw.number("zeta", positive=True),
        k_ipsi=yw.number("k_i", nonneg=True), I_psi_max=yw.number("I_max", nonneg=True),
        zone_psi=math.radians(yw.number("zone_deg", positive=True, max=180.0)),
        omega_theta=pt.number("omega", positive=True), zeta_theta=pt.number("zeta", positive=True),
        k_itheta=pt.number("k_i", nonneg=True), I_theta_max=pt.number("I_max", nonneg=True),
        zone_theta=math.radians(pt.number("zone_deg", positive=True, max=180.0)),
        theta_max=math.radians(pt.number("theta_max_deg", positive=True, max=89.0)),
        omega_phi=rl.number("omega", positive=True), zeta_phi=rl.number("zeta", positive=True),
        tau_drift=gd.number("tau_drift", positive=True),
        drift_max=math.radians(gd.number("drift_max_deg", positive=True, max=89.0)),
        munk_feedforward=yw.boolean("munk_feedforward", False))
    for t in (gd, sp, yw, pt, rl, b):
        t.finish()
    return gains


def load_profile(name: str, config_file: str | Path = DEFAULT_AUTOPILOT,
                 profile_dir: str | Path = PROFILE_DIR) -> Profile:
    """Read and validate profile `name` over `config_file` (errors name the file and key)."""
    if name not in PROFILE_NAMES:
        raise ConfigError(f"{PROFILE_PARAM}: unknown profile {name!r}; choose one of {', '.join(PROFILE_NAMES)}")
    file_name, extra = _DERIVED.get(name, (name, {}))
    file = Path(profile_dir) / f"{file_name}.toml"
    top = Table.load(file)
    base = Table.load(config_file)
    meta = top.table("profile")
    kind = meta.string("kind", choices=("tracking", "baseline"))
    description = meta.string("description", "")
    meta.finish()
    allowed = set(_CONTROLLER_TABLES) | {"profile"} | ({"baseline"} if kind == "baseline" else set())
    for key in top._data:
        if key not in allowed:
            raise top.error(key, f"is not a table a {kind} profile may set "
                                 f"(allowed: {', '.join(sorted(allowed))})")
    data = _overlay(base._data, {k: v for k, v in top._data.items() if k != "profile"})
    data = _overlay(data, extra)
    source = f"{file} (over {config_file})"
    root = Table(data, source, top._text)
    if kind == "baseline":
        tracking = controller_from_table(root)   # validates the shared [model] and [limits]
        params = BaselineParams(model=tracking.model, gains=_baseline_gains(root), limits=tracking.limits)
    else:
        params = controller_from_table(root)
    return Profile(name=name, kind=kind, description=description, params=params, source=source)


def make_controller(profile: str = DEFAULT_PROFILE, config_file: str | Path = DEFAULT_AUTOPILOT,
                    profile_dir: str | Path = PROFILE_DIR) -> TrackingController | BaselineController:
    """The controller object of profile `profile` (the value of `controller.profile`)."""
    return load_profile(profile, config_file, profile_dir).controller()


def controller_for(config: AutopilotConfig, profile: str | None = None,
                   profile_dir: str | Path = PROFILE_DIR) -> TrackingController | BaselineController:
    """The controller the autopilot flies for `config` (profile: `config.profile` by default).

    `paper` and `simple` fly `config.controller` itself, so the gain parameters (CTL_*, INT_*,
    INR_*, DRV_*) set over MAVLink act on them; `tuned` and `baseline` fly their profile file
    laid over `config.source` (the gain parameters do not touch them). The limits
    (LIM_THRUST, LIM_TORQUE_*) are the vehicle's actuators and apply to every profile.
    """
    name = profile or config.profile or CONFIG_PROFILE_DEFAULT
    if name == "paper":
        return TrackingController(config.controller)
    if name == "simple":
        return TrackingController(config.controller._replace(law="simple"))
    source = Path(config.source)
    prof = load_profile(name, source if source.is_file() else DEFAULT_AUTOPILOT, profile_dir)
    params = prof.params._replace(limits=config.controller.limits)
    return BaselineController(params) if prof.kind == "baseline" else TrackingController(params)
