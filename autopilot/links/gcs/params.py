"""The MAVLink parameter set: the configuration keys that carry a MAVLink id.

The parameters are derived from the declarations of autopilot.config.schema (id, PARAM_VALUE
index, range, unit, doc), so a parameter has the same range over MAVLink as in the TOML file,
and the table in docs/gcs.md is generated (`markdown_table`). A vector key is three parameters
(_X, _Y, _Z). Every value is published as MAV_PARAM_TYPE_REAL32: MAVSDK decodes integers
byte-wise and MAVProxy by C cast, only REAL32 reads the same in both (../shared/ground-tools.md);
an enumeration (a string choice in the file) is its index, a small whole number.

`ParamTable.propose` is the whole decision on a PARAM_SET and does no I/O: it changes one
value of the configuration's validated values and rebuilds the typed configuration with the
loader's own cross-field rules (`AutopilotConfig.with_values`). Persistence (`load_overrides`,
`save_overrides`) is a small JSON file of the values that differ from the configuration,
with a checksum, written atomically with its previous copy kept, in the state directory
(autopilot.config.state_dir, autopilot.statefile).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Callable

from autopilot.config import AutopilotConfig
from autopilot.config.reference import cell
from autopilot.config.schema import CHOICE, MAVLINK_PARAMS, VECTOR, Param
from autopilot.statefile import (DamagedStateFile, Loaded, load_state, parse_json, read_text, sealed_json,
                                        unseal_json, write_atomic)
from autopilot.config_io import ConfigError
from autopilot.control.conditions import check_gain_conditions


@dataclass(frozen=True)
class ParamSpec:
    """One MAVLink parameter: a configuration key, or one entry of a vector key."""

    name: str                 # ≤ 16 characters (PARAM_VALUE.param_id)
    key: str                  # its configuration key path (autopilot.config.schema)
    index: int | None         # entry of a vector key
    min: float
    max: float
    unit: str
    description: str
    choices: tuple[str, ...] = ()   # for an enumeration stored as a string: value = index

    @property
    def integral(self) -> bool:
        return bool(self.choices)

    def read(self, values: dict[str, Any]) -> float:
        """This parameter's REAL32 value in a configuration's values."""
        raw = values[self.key]
        if self.choices:
            return float(self.choices.index(raw))
        return float(raw[self.index]) if self.index is not None else float(raw)

    def encode(self, values: dict[str, Any], value: float) -> Any:
        """The configuration value of `self.key` with this parameter set to `value`."""
        if self.choices:
            return self.choices[int(round(value))]
        if self.index is not None:
            entries = list(values[self.key])
            entries[self.index] = float(value)
            return tuple(entries)
        return float(value)


def _specs(p: Param) -> list[ParamSpec]:
    if p.kind == CHOICE:
        enumeration = ", ".join(f"{i} {c}" for i, c in enumerate(p.choices))
        return [ParamSpec(p.mavlink, p.key, None, 0, len(p.choices) - 1, "", f"{p.doc}: {enumeration}", p.choices)]
    if p.kind == VECTOR:
        return [ParamSpec(name, p.key, i, p.range.lo, p.range.hi, p.unit, f"{p.doc}, {axis.lower()} axis")
                for i, (name, axis) in enumerate(zip(p.mavlink_names(), "XYZ"))]
    return [ParamSpec(p.mavlink, p.key, None, p.range.lo, p.range.hi, p.unit, p.doc)]


PARAMS: tuple[ParamSpec, ...] = tuple(spec for p in MAVLINK_PARAMS for spec in _specs(p))
BY_NAME = {p.name: p for p in PARAMS}
PROFILE_SPEC = BY_NAME["CTL_PROFILE"]


# -- the decision on a PARAM_SET -----------------------------------------------------------------
@dataclass(frozen=True)
class SetResult:
    accepted: bool
    value: float              # the value in force afterwards (the old one when rejected)
    config: AutopilotConfig   # the config in force afterwards
    reason: str = ""          # why it was rejected, or a warning when accepted


class ParamTable:
    """The parameter values in force, as a view on the current AutopilotConfig's values."""

    def __init__(self, config: AutopilotConfig):
        if not config.values:
            raise ConfigError(f"{config.source}: a parameter table needs a configuration built from "
                              "declared values (load_autopilot_config, AutopilotConfig.with_values)")
        self.config = config
        self.defaults = {p.name: p.read(config.values) for p in PARAMS}

    def __len__(self) -> int:
        return len(PARAMS)

    def value(self, name: str) -> float:
        return BY_NAME[name].read(self.config.values)

    def index(self, name: str) -> int:
        return PARAMS.index(BY_NAME[name])

    def overrides(self) -> dict[str, float]:
        """Values that differ from the configuration file's (what persists)."""
        return {p.name: self.value(p.name) for p in PARAMS if self.value(p.name) != self.defaults[p.name]}

    def propose(self, name: str, value: float, *, armed: bool, max_ref_speed: float | None,
                gain_problem: Callable[[AutopilotConfig], str | None] | None = None) -> SetResult:
        """Check a PARAM_SET. Rejected: unknown name, NaN/inf, out of [min, max], not one of an
        enumeration's values, a broken cross-field rule, or — while armed — a violated gain
        condition (19)/(38) for the reference speed in use, or gains that admit no speed the
        mission envelope allows (`gain_problem` of the candidate configuration). Accepted disarmed
        with either comes with a warning: the pre-arm check will refuse to arm until it is fixed."""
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
        try:
            candidate = self.config.with_values({spec.key: spec.encode(self.config.values, value)})
        except ConfigError as exc:     # a cross-field rule (RuleError names the key)
            return SetResult(False, old, self.config, f"{name}: {exc}")
        warning = ""
        if candidate.actuators is not None and candidate.actuators.problems:
            warning = f"{name}: output channel map {candidate.actuators.problems[0]}: arming will be refused"
        if max_ref_speed is not None:
            violations = check_gain_conditions(candidate.controller, max_ref_speed)
            if violations and armed:
                return SetResult(False, old, self.config, f"{name}: {violations[0].message} "
                                                          f"({max_ref_speed:g} m/s) while armed")
            if violations:
                warning = f"{name}: {violations[0].message} ({max_ref_speed:g} m/s): arming will be refused"
        if gain_problem is not None and (problem := gain_problem(candidate)) is not None:
            if armed:
                return SetResult(False, old, self.config, f"{name}: {problem}; refused while armed")
            warning = warning or f"{name}: {problem}: arming will be refused"
        self.config = candidate
        return SetResult(True, self.value(name), candidate, warning)

    def apply_overrides(self, values: dict[str, float], source: str) -> list[tuple[str, float, float]]:
        """Start-up: the persisted values, each checked as a PARAM_SET while disarmed; a bad
        one is a configuration error naming the file and the parameter. Returns what changed:
        (name, configuration value, saved value) in file order."""
        applied, rejected = self.apply_saved(values, source)
        if rejected:
            raise ConfigError(rejected[0])
        return applied

    def apply_saved(self, values: dict[str, float], source: str) -> tuple[list[tuple[str, float, float]], list[str]]:
        """Start-up, as ArduPilot boots whatever its storage holds: every saved value the
        configuration accepts (each checked as a PARAM_SET while disarmed) is applied; one it
        refuses (an unknown name, out of range, a broken cross-field rule: the configuration
        changed since it was saved) is skipped. Returns (applied as in `apply_overrides`, one
        sentence per skipped value naming the file and the parameter)."""
        applied, rejected = [], []
        for name, value in values.items():
            before = self.value(name) if name in BY_NAME else math.nan
            result = self.propose(name, float(value), armed=False, max_ref_speed=None)
            if not result.accepted:
                rejected.append(f"{source}: {result.reason}")
                continue
            applied.append((name, before, result.value))
        return applied, rejected


# -- persistence ---------------------------------------------------------------------------------
PARAMS_FORMAT = "auv-params"
PARAMS_VERSION = 1
_WHAT = "saved parameters file"


def read_overrides(path: Path) -> dict[str, float]:
    """The saved values in `path`: FileNotFoundError when absent, DamagedStateFile (naming the
    file, and the line of broken JSON) when it cannot be trusted. Two forms are read: ours,
    `{"format": "auv-params", "version": 1, "values": {...}, "sha256": ...}` (`save_overrides`),
    and a plain `{"NAME": value}` object without checksum (older versions, or written by hand)."""
    path = Path(path)
    data = parse_json(path, read_text(path, _WHAT), _WHAT)
    if isinstance(data, dict) and "format" in data:
        if data["format"] != PARAMS_FORMAT:
            raise DamagedStateFile(f"{path}: not a saved parameters file (format must be {PARAMS_FORMAT!r})")
        data = unseal_json(path, data, _WHAT)
        if data.get("version") != PARAMS_VERSION:
            raise DamagedStateFile(f"{path}: saved parameters version {data.get('version')!r} is not {PARAMS_VERSION}")
        data = data.get("values")
    if not isinstance(data, dict) or not all(isinstance(k, str) and isinstance(v, (int, float))
                                             and not isinstance(v, bool) for k, v in data.items()):
        raise DamagedStateFile(f"{path}: saved parameters must be a JSON object of name: number")
    return {k: float(v) for k, v in data.items()}


def load_overrides(path: Path) -> dict[str, float]:
    """The saved values, {} when there is no file; DamagedStateFile when it is damaged."""
    try:
        return read_overrides(Path(path))
    except FileNotFoundError:
        return {}


def load_saved_parameters(path: Path) -> Loaded[dict[str, float]]:
    """Start-up: the saved values, a damaged file kept aside and its previous good copy
    (params.json.bak) used instead (autopilot.statefile.load_state). Never raises on a
    damaged file: with no good copy the configuration's values apply, as ArduPilot loads its
    defaults when its parameter storage is corrupt."""
    return load_state(Path(path), read_overrides)


def save_overrides(path: Path, values: dict[str, float]) -> None:
    """Atomically and durably, the previous file kept as params.json.bak, with a checksum."""
    document = {"format": PARAMS_FORMAT, "version": PARAMS_VERSION,
                "values": {k: float(v) for k, v in sorted(values.items())}}
    write_atomic(Path(path), sealed_json(document))


# -- documentation --------------------------------------------------------------------------------
def markdown_table(config: AutopilotConfig) -> str:
    """The parameter table of docs/gcs.md (a test keeps the document in sync with this)."""
    lines = ["| name | default | min | max | unit | description |", "|---|---|---|---|---|---|"]
    for p in PARAMS:
        lines.append(f"| `{p.name}` | {p.read(config.values):g} | {p.min:g} | {p.max:g} | {p.unit} "
                     f"| {cell(p.description)} |")
    return "\n".join(lines)


if __name__ == "__main__":
    from autopilot.config import load_autopilot_config

    print(markdown_table(load_autopilot_config()))
