"""Controller profiles: a name → a controller object behind one interface.

    paper     the paper's gains (39), config/autopilot.toml exactly
    tuned     the same equations, gains and open choices tuned for accuracy and robustness
    simple    the paper's comparison law (21) on the paper's gains
    baseline  the conventional constant-bearing + PID autopilot (autopilot.control.baseline)

A profile file (config/profiles/<name>.toml) holds a [profile] table (kind, description)
and only the keys it changes: the values of config/autopilot.toml are read first and the
profile's keys are laid over them, each checked by its declaration (autopilot.config.schema),
so the control model and limits are defined once. The profile in use is the parameter
`controller.profile` (PROFILE_PARAM); its MAVLink name is CTL_PROFILE (PROFILE_PARAM_ID),
an index into PROFILE_NAMES, so a ground station can switch it like any other parameter.

`load_profiles` reads every profile once, at start; its `Profiles.controller_for` then does no
file I/O, so a PARAM_SET on the event loop never reads a file.
"""

from __future__ import annotations

import math
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Mapping

from autopilot.config import (CONFIG_DIR, CONFIG_PROFILE_DEFAULT, CONTROLLER_KEYS, DEFAULT_AUTOPILOT, PROFILES,
                              AutopilotConfig, RuleError, controller_params, load_autopilot_config)
from autopilot.config.schema import (BASELINE_SECTIONS, CONTROLLER_SECTIONS, PROFILE_SECTIONS, Tables,
                                     read_values)
from autopilot.config_io import ConfigError, Table
from autopilot.control.baseline import BaselineController, BaselineGains, BaselineParams
from autopilot.control.controller import TrackingController
from autopilot.control.outputs import Actuators
from autopilot.control.params import ControllerParams

PROFILE_DIR = CONFIG_DIR / "profiles"
PROFILE_NAMES = PROFILES
DEFAULT_PROFILE = "tuned"
"""The default for missions (config/autopilot.toml and CONFIG_PROFILE_DEFAULT say the same)."""
PROFILE_PARAM = "controller.profile"
PROFILE_PARAM_ID = "CTL_PROFILE"
"""MAVLink parameter id (≤ 16 characters): an integer index into PROFILE_NAMES."""

_DERIVED = {"simple": ("paper", {"controller.law": "simple"})}
"""Profiles that are another profile's file with a few values changed."""

Controller = TrackingController | BaselineController


@dataclass(frozen=True)
class Profile:
    """A loaded profile: its name, kind ("tracking" or "baseline") and validated parameters,
    and the actuators of the configuration it was laid over (None: torque actuators)."""

    name: str
    kind: str
    description: str
    params: ControllerParams | BaselineParams
    source: str
    actuators: Actuators | None = None

    def controller(self) -> Controller:
        if self.kind == "baseline":
            return BaselineController(self.params, self.actuators)
        return TrackingController(self.params, self.actuators)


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


def _baseline_gains(v: Mapping[str, Any]) -> BaselineGains:
    """BaselineGains from the values of [baseline.*] (angles declared in degrees, flown in radians)."""
    def b(key: str) -> Any:
        return v[f"baseline.{key}"]

    return BaselineGains(
        U_a=b("guidance.U_a"), Delta=b("guidance.Delta"), speed_max=b("guidance.speed_max"),
        k_pu=b("speed.k_p"), k_iu=b("speed.k_i"), I_u_max=b("speed.I_max"),
        omega_psi=b("yaw.omega"), zeta_psi=b("yaw.zeta"), k_ipsi=b("yaw.k_i"), I_psi_max=b("yaw.I_max"),
        zone_psi=math.radians(b("yaw.zone_deg")),
        omega_theta=b("pitch.omega"), zeta_theta=b("pitch.zeta"), k_itheta=b("pitch.k_i"),
        I_theta_max=b("pitch.I_max"), zone_theta=math.radians(b("pitch.zone_deg")),
        theta_max=math.radians(b("pitch.theta_max_deg")),
        omega_phi=b("roll.omega"), zeta_phi=b("roll.zeta"),
        tau_drift=b("guidance.tau_drift"), drift_max=math.radians(b("guidance.drift_max_deg")),
        munk_feedforward=b("yaw.munk_feedforward"))


def _read_profile(name: str, base: AutopilotConfig, profile_dir: str | Path) -> Profile:
    """Profile `name`'s file validated and laid over `base` (errors name the profile file and key)."""
    if name not in PROFILE_NAMES:
        raise ConfigError(f"{PROFILE_PARAM}: unknown profile {name!r}; choose one of {', '.join(PROFILE_NAMES)}")
    file_name, extra = _DERIVED.get(name, (name, {}))
    file = Path(profile_dir) / f"{file_name}.toml"
    root = Table.load(file)
    tables = Tables(root)
    meta = read_values(tables, PROFILE_SECTIONS)
    kind = meta["profile.kind"]
    sections = (*CONTROLLER_SECTIONS, *PROFILE_SECTIONS, *(BASELINE_SECTIONS if kind == "baseline" else ()))
    allowed = {s.path.partition(".")[0] for s in sections}
    for key in root.keys():
        if key not in allowed:
            raise root.error(key, f"is not a table a {kind} profile may set (allowed: {', '.join(sorted(allowed))})")
    values = {key: base.values[key] for key in CONTROLLER_KEYS}
    values.update(read_values(tables, CONTROLLER_SECTIONS, partial=True))
    values.update(extra)
    if kind == "baseline":
        values.update(read_values(tables, BASELINE_SECTIONS))
    tables.finish()
    try:
        tracking = controller_params(values)
    except RuleError as exc:
        raise tables.error_at(exc.key, exc.message) from None
    if kind == "baseline":
        params = BaselineParams(model=tracking.model, gains=_baseline_gains(values), limits=tracking.limits)
    else:
        params = tracking
    return Profile(name=name, kind=kind, description=meta["profile.description"], params=params,
                   source=f"{file} (over {base.source})", actuators=base.actuators)


def _tracking(config: AutopilotConfig, name: str) -> TrackingController:
    """`paper` and `simple`: the config's own tables, so the gain parameters act on them."""
    params = config.controller if name == "paper" else config.controller._replace(law="simple")
    return TrackingController(params, config.actuators)


class Profiles:
    """Every profile of one configuration file and profile directory, read and validated once
    (`load_profiles`); nothing here touches the disk afterwards."""

    def __init__(self, profiles: Mapping[str, Profile], config_file: str | Path, profile_dir: str | Path):
        self._profiles = dict(profiles)
        self.config_file, self.profile_dir = str(config_file), str(profile_dir)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(self._profiles)

    def get(self, name: str) -> Profile:
        if name not in self._profiles:
            raise ConfigError(f"{PROFILE_PARAM}: unknown profile {name!r}; choose one of {', '.join(self.names)}")
        return self._profiles[name]

    def controller_for(self, config: AutopilotConfig, profile: str | None = None) -> Controller:
        """The controller the autopilot flies for `config` (profile: `config.profile` by default).

        `paper` and `simple` fly `config.controller` itself, so the gain parameters (CTL_*, INT_*,
        INR_*, DRV_*) set over MAVLink act on them; `tuned` and `baseline` fly their profile file
        laid over the configuration file these profiles were loaded with (the gain parameters do
        not touch them). The limits (LIM_THRUST, LIM_TORQUE_*) are the vehicle's actuators and
        apply to every profile.
        """
        name = profile or config.profile or CONFIG_PROFILE_DEFAULT
        if name in ("paper", "simple"):
            return _tracking(config, name)
        prof = self.get(name)
        params = prof.params._replace(limits=config.controller.limits)
        if prof.kind == "baseline":
            return BaselineController(params, config.actuators)
        return TrackingController(params, config.actuators)


def load_profiles(config_file: str | Path = DEFAULT_AUTOPILOT, profile_dir: str | Path = PROFILE_DIR) -> Profiles:
    """Read and validate every profile over `config_file` (a bad file fails here, at start)."""
    base = load_autopilot_config(config_file)
    return Profiles({name: _read_profile(name, base, profile_dir) for name in PROFILE_NAMES},
                    config_file, profile_dir)


_LOADED: dict[tuple[str, str], Profiles] = {}


def profiles_for(config_file: str | Path = DEFAULT_AUTOPILOT, profile_dir: str | Path = PROFILE_DIR) -> Profiles:
    """`load_profiles` once per (configuration file, profile directory) in this process."""
    key = (os.path.abspath(config_file), os.path.abspath(profile_dir))
    if key not in _LOADED:
        _LOADED[key] = load_profiles(config_file, profile_dir)
    return _LOADED[key]


def load_profile(name: str, config_file: str | Path = DEFAULT_AUTOPILOT,
                 profile_dir: str | Path = PROFILE_DIR) -> Profile:
    """Read and validate profile `name` over `config_file` now (errors name the file and key)."""
    return _read_profile(name, load_autopilot_config(config_file), profile_dir)


def make_controller(profile: str = DEFAULT_PROFILE, config_file: str | Path = DEFAULT_AUTOPILOT,
                    profile_dir: str | Path = PROFILE_DIR) -> Controller:
    """The controller object of profile `profile` (the value of `controller.profile`)."""
    return load_profile(profile, config_file, profile_dir).controller()


def controller_for(config: AutopilotConfig, profile: str | None = None,
                   profile_dir: str | Path = PROFILE_DIR) -> Controller:
    """`Profiles.controller_for` over the profiles of `config.source` (DEFAULT_AUTOPILOT when that
    is not a file), read on the first call for that file and directory and cached after it.
    Prefer an explicit `load_profiles(...)` object loaded at start."""
    name = profile or config.profile or CONFIG_PROFILE_DEFAULT
    if name in ("paper", "simple"):
        return _tracking(config, name)
    key = (os.path.abspath(config.source), os.path.abspath(profile_dir))
    if key not in _LOADED:
        source = config.source if Path(config.source).is_file() else DEFAULT_AUTOPILOT
        _LOADED[key] = load_profiles(source, profile_dir)
    return _LOADED[key].controller_for(config, name)
