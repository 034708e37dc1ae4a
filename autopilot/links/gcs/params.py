"""The MAVLink parameter set: every controller gain and limit and every failsafe, declared once.

Each `ParamSpec` names where its value lives in `AutopilotConfig` (section, field, vector
index), so the same declaration reads the default from config/autopilot.toml, writes a new
value into a rebuilt config (NamedTuple `_replace`, dataclass `replace`), feeds the PARAM_VALUE
list and generates the table in docs/gcs.md (`markdown_table`). Every value is published as
MAV_PARAM_TYPE_REAL32: MAVSDK decodes integers byte-wise and MAVProxy by C cast, only REAL32
reads the same in both (../shared/ground-tools.md); enumerations are small whole numbers.

`ParamTable.propose` is the whole decision on a PARAM_SET and does no I/O; persistence
(`load_overrides`, `save_overrides`) is a small JSON file of the values that differ from
the configuration, written atomically.
"""

from __future__ import annotations

import dataclasses
import json
import math
import os
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from autopilot.config import GCS_LOSS_ACTIONS, PROFILES, AutopilotConfig
from autopilot.config_io import ConfigError
from autopilot.control.conditions import check_gain_conditions
from autopilot.guidance.envelope import END_ACTIONS

CONTROLLER_SECTIONS = ("gains", "integrator", "inner", "limits", "derivatives")


@dataclass(frozen=True)
class ParamSpec:
    name: str                 # ≤ 16 characters (PARAM_VALUE.param_id)
    section: str              # a ControllerParams field, "failsafes", "gcs", "mission", or "config" (a top-level field)
    field: str
    index: int | None         # element of a vector field
    min: float
    max: float
    unit: str
    description: str
    choices: tuple[str, ...] = ()   # for an enumeration stored as a string: value = index

    @property
    def integral(self) -> bool:
        return bool(self.choices)


def _vec(prefix: str, section: str, field: str, lo: float, hi: float, unit: str, what: str) -> list[ParamSpec]:
    return [ParamSpec(f"{prefix}_{axis}", section, field, i, lo, hi, unit, f"{what}, {axis.lower()} axis")
            for i, axis in enumerate("XYZ")]


PROFILE_SPEC = ParamSpec("CTL_PROFILE", "config", "profile", None, 0, len(PROFILES) - 1, "",
                         "controller profile flown: " + ", ".join(f"{i} {c}" for i, c in enumerate(PROFILES))
                         + "; only while disarmed (the new controller starts fresh)", PROFILES)

PARAMS: tuple[ParamSpec, ...] = (
    ParamSpec("CTL_KP1", "gains", "k_p1", None, 0.01, 100.0, "1/s", "k_p1 of K_P (36): momentum-error gain; (19)/(38) bound it below"),
    ParamSpec("CTL_KP2", "gains", "k_p2", None, 0.01, 100.0, "1/s", "k_p2 of K_P (36): extra along-axis momentum gain; (19)/(38) bound it below"),
    *_vec("CTL_KXI", "gains", "K_xi", 1.0, 1e5, "kg/s", "K_xi of (31): position-error gain"),
    *_vec("CTL_KI", "gains", "K_I", 0.0, 10.0, "1/s", "K_I of (30): weight of the bounded integral"),
    ParamSpec("CTL_ETA", "gains", "eta", None, 1.0, 1e5, "kg", "eta of h(s) = 1/sqrt(1 + s/eta^2) (36)"),
    ParamSpec("CTL_KU", "gains", "k_u", None, 0.01, 100.0, "1/s", "k_u of (24)/(27): rate at which R^T gamma is steered onto u"),
    ParamSpec("CTL_EPS", "gains", "epsilon", None, 1e-4, 1000.0, "kg.m/s", "epsilon of sigma (28): regularisation of alpha_r"),
    ParamSpec("CTL_KLAMBDA", "gains", "k_lambda", None, 0.0, 100.0, "1/s", "gain on the roll term lambda (1 = as printed)"),
    ParamSpec("INT_IDD_MAX", "integrator", "I_ddot_max", None, 1e-4, 10.0, "m/s^2", "I_ddot_max of (29): bound on the integrator's acceleration"),
    ParamSpec("INT_DELTA", "integrator", "delta_I", None, 0.01, 100.0, "m", "delta_I of (29): saturation width of the integrator"),
    ParamSpec("INT_KPI", "integrator", "k_pI", None, 1e-3, 100.0, "1/s^2", "k_pI of (29)"),
    ParamSpec("INT_KVI", "integrator", "k_vI", None, 1e-3, 100.0, "1/s", "k_vI of (29); enters (38)"),
    *_vec("INR_K1", "inner", "K1", 0.1, 1e5, "N.m.s", "K1 of the torque loop (14)"),
    *_vec("INR_K2", "inner", "K2", 0.0, 1e6, "N.m", "K2 of the torque loop (14), integral gain"),
    ParamSpec("DRV_TAU", "derivatives", "tau", None, 1e-3, 10.0, "s", "filter time constant of the f_p derivative (filtered, hybrid)"),
    ParamSpec("LIM_THRUST", "limits", "thrust_max", None, 1.0, 2000.0, "N", "|T| limit, the thrust actuator's full scale"),
    *_vec("LIM_TORQUE", "limits", "torque_max", 1.0, 2000.0, "N.m", "|Gamma| limit, the torque actuator's full scale"),
    ParamSpec("FS_STALE_TMO", "failsafes", "stale_state_timeout", None, 0.01, 10.0, "s",
              "no fresh vehicle state for this long (clock in use) -> zero output, then SURFACE"),
    ParamSpec("FS_LINK_TMO", "failsafes", "link_timeout", None, 0.05, 60.0, "s",
              "no frame at all from the vehicle for this long (wall clock) -> link lost"),
    ParamSpec("FS_GCS_TMO", "gcs", "heartbeat_timeout", None, 0.5, 600.0, "s",
              "no GCS HEARTBEAT for this long (wall clock) -> gcs_lost"),
    ParamSpec("FS_GCS_ACT", "gcs", "loss_action", None, 0, len(GCS_LOSS_ACTIONS) - 1, "",
              "on gcs_lost: " + ", ".join(f"{i} {c}" for i, c in enumerate(GCS_LOSS_ACTIONS)), GCS_LOSS_ACTIONS),
    ParamSpec("MIS_END_ACT", "mission", "end_action", None, 0, len(END_ACTIONS) - 1, "",
              "after the last mission item: " + ", ".join(f"{i} {c}" for i, c in enumerate(END_ACTIONS)),
              END_ACTIONS),
    PROFILE_SPEC,
)
BY_NAME = {p.name: p for p in PARAMS}
assert all(len(p.name) <= 16 for p in PARAMS), "a parameter name is longer than PARAM_VALUE.param_id"
assert len(BY_NAME) == len(PARAMS), "duplicate parameter name"


# -- reading and writing a config ----------------------------------------------------------------
def _section(config: AutopilotConfig, section: str):
    if section in CONTROLLER_SECTIONS:
        return getattr(config.controller, section)
    if section == "config":
        return config
    return getattr(config, section)


def read(config: AutopilotConfig, spec: ParamSpec) -> float:
    raw = getattr(_section(config, spec.section), spec.field)
    if spec.choices:
        return float(spec.choices.index(raw))
    return float(raw[spec.index]) if spec.index is not None else float(raw)


def write(config: AutopilotConfig, spec: ParamSpec, value: float) -> AutopilotConfig:
    """A new config with this one value changed (nothing else is touched)."""
    sec = _section(config, spec.section)
    if spec.choices:
        new = spec.choices[int(round(value))]
    elif spec.index is not None:
        new = np.array(getattr(sec, spec.field), dtype=float)
        new[spec.index] = value
    else:
        new = float(value)
    if spec.section == "config":
        return dataclasses.replace(config, **{spec.field: new})
    if spec.section in CONTROLLER_SECTIONS:
        sec = sec._replace(**{spec.field: new})
        return dataclasses.replace(config, controller=config.controller._replace(**{spec.section: sec}))
    return dataclasses.replace(config, **{spec.section: dataclasses.replace(sec, **{spec.field: new})})


def consistency(config: AutopilotConfig) -> list[str]:
    """Rules that tie several parameters together (the same ones the TOML loader enforces)."""
    problems = []
    if config.failsafes.stale_state_timeout < 2.0 / config.rates.control_hz:
        problems.append(f"FS_STALE_TMO must cover two control periods ({2.0 / config.rates.control_hz:g} s)")
    return problems


# -- the decision on a PARAM_SET -----------------------------------------------------------------
@dataclass(frozen=True)
class SetResult:
    accepted: bool
    value: float              # the value in force afterwards (the old one when rejected)
    config: AutopilotConfig   # the config in force afterwards
    reason: str = ""          # why it was rejected, or a warning when accepted


class ParamTable:
    """The parameter values in force, as a view on the current AutopilotConfig."""

    def __init__(self, config: AutopilotConfig):
        self.config = config
        self.defaults = {p.name: read(config, p) for p in PARAMS}

    def __len__(self) -> int:
        return len(PARAMS)

    def value(self, name: str) -> float:
        return read(self.config, BY_NAME[name])

    def index(self, name: str) -> int:
        return PARAMS.index(BY_NAME[name])

    def overrides(self) -> dict[str, float]:
        """Values that differ from the configuration file's (what persists)."""
        return {p.name: self.value(p.name) for p in PARAMS if self.value(p.name) != self.defaults[p.name]}

    def propose(self, name: str, value: float, *, armed: bool, max_ref_speed: float | None) -> SetResult:
        """Check a PARAM_SET. Rejected: unknown name, NaN/inf, out of [min, max], not one of an
        enumeration's values, a broken cross-rule, or — while armed — a violated gain condition
        (19)/(38) for the reference speed in use. Accepted disarmed with a violated condition
        comes with a warning: the pre-arm check will refuse to arm until it is fixed."""
        spec = BY_NAME.get(name)
        if spec is None:
            return SetResult(False, math.nan, self.config, f"unknown parameter {name!r}")
        old = self.value(name)
        if not math.isfinite(value):
            return SetResult(False, old, self.config, f"{name}: {value} is not a finite number")
        if not spec.min <= value <= spec.max:
            return SetResult(False, old, self.config,
                             f"{name}: {value:g} out of range [{spec.min:g}, {spec.max:g}] {spec.unit}".rstrip())
        if spec.integral and value != round(value):
            return SetResult(False, old, self.config, f"{name}: {value:g} is not one of 0..{len(spec.choices) - 1}")
        if spec is PROFILE_SPEC and armed and value != old:
            return SetResult(False, old, self.config, f"{name}: refused while armed; disarm first")   # one STATUSTEXT
        candidate = write(self.config, spec, value)
        problems = consistency(candidate)
        if problems:
            return SetResult(False, old, self.config, f"{name}: {problems[0]}")
        warning = ""
        if max_ref_speed is not None:
            violations = check_gain_conditions(candidate.controller, max_ref_speed)
            if violations and armed:
                return SetResult(False, old, self.config, f"{name}: {violations[0].message} "
                                                          f"({max_ref_speed:g} m/s) while armed")
            if violations:
                warning = f"{name}: {violations[0].message} ({max_ref_speed:g} m/s): arming will be refused"
        self.config = candidate
        return SetResult(True, self.value(name), candidate, warning)

    def apply_overrides(self, values: dict[str, float], source: str) -> None:
        """Start-up: the persisted values, each checked as a PARAM_SET while disarmed; a bad
        one is a configuration error naming the file and the parameter."""
        for name, value in values.items():
            result = self.propose(name, float(value), armed=False, max_ref_speed=None)
            if not result.accepted:
                raise ConfigError(f"{source}: {result.reason}")


# -- persistence ---------------------------------------------------------------------------------
def default_params_path(config_source: str | Path) -> Path:
    """Next to the configuration file: config/autopilot.params.json for config/autopilot.toml."""
    p = Path(config_source)
    return p.with_name(p.stem + ".params.json")


def load_overrides(path: Path) -> dict[str, float]:
    if not path.exists():
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as exc:
        raise ConfigError(f"{path}: cannot read the saved parameters ({exc})") from None
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, (int, float))
                                             and not isinstance(v, bool) for k, v in data.items()):
        raise ConfigError(f"{path}: saved parameters must be a JSON object of name: number")
    return {k: float(v) for k, v in data.items()}


def save_overrides(path: Path, values: dict[str, float]) -> None:
    """Atomically (a crash mid-write must not lose the previous file)."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(json.dumps(dict(sorted(values.items())), indent=1) + "\n", encoding="utf-8")
    os.replace(tmp, path)


# -- documentation --------------------------------------------------------------------------------
def markdown_table(config: AutopilotConfig) -> str:
    """The parameter table of docs/gcs.md (a test keeps the document in sync with this)."""
    lines = ["| name | default | min | max | unit | description |", "|---|---|---|---|---|---|"]
    for p in PARAMS:
        lines.append(f"| `{p.name}` | {read(config, p):g} | {p.min:g} | {p.max:g} | {p.unit} | {p.description} |")
    return "\n".join(lines)


if __name__ == "__main__":
    from autopilot.config import load_autopilot_config

    print(markdown_table(load_autopilot_config()))
