"""Fuzzing the configuration files: the autopilot's TOML (through the declarations of
autopilot/config/schema.py and the cross-field rules), its profile files, and the simulator's
vehicle and scenario files, the trajectory missions (config/missions/, `auv-autopilot
--mission`), and the fault injector's option (`--faults SPEC`).

Each case starts from the shipped file and changes one to three things: a declared key set to
any value (wrong type, NaN, ±inf, huge, out of range, a list, a table), an unknown key added, a
key removed, a table replaced by a value. The property: either a `ConfigError` that names the
file, a key (the one changed, or the one a cross-field rule names) and, when that key is in
the file, its line — or a configuration that loads, holds exactly the values given, and whose
every number is finite. Never another exception."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
import re
import shutil
import tempfile
import threading
import tomllib
from pathlib import Path

import numpy as np
from hypothesis import example, given
from hypothesis import strategies as st

from fuzzing import budget, guarded, note

from autopilot.config import DEFAULT_AUTOPILOT, ConfigError, load_autopilot_config
from autopilot.config.profiles import PROFILE_DIR, load_profiles
from autopilot.config.schema import AUTOPILOT_SECTIONS, PARAM, SECTION
from autopilot.config_io import _key_line
from autopilot.links.faults import FaultSpec
from autopilot.mission.trajectory_file import load_trajectory_mission
from simulator.scenario import DEFAULT_SCENARIO, load_scenario
from simulator.vehicle import DEFAULT_VEHICLE, load_vehicle


# -- a TOML writer (tomllib reads only) --------------------------------------------------------------
def toml_value(v) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf") if math.isinf(v) else repr(v)
    if isinstance(v, str):      # JSON's escapes are TOML's, but for DEL and characters beyond the BMP
        return json.dumps(v, ensure_ascii=False).replace("\x7f", "\\u007f")
    if isinstance(v, list):
        return "[" + ", ".join(toml_value(x) for x in v) + "]"
    if isinstance(v, dict):
        return "{" + ", ".join(f"{json.dumps(k)} = {toml_value(x)}" for k, x in v.items()) + "}"
    raise TypeError(v)


def toml_text(data: dict) -> str:
    """TOML for nested dicts: scalars first, then one [table] per dict, recursively."""
    lines: list[str] = []

    def table(d: dict, path: tuple[str, ...]) -> None:
        if path:
            lines.append("[" + ".".join(path) + "]")
        for k, v in d.items():
            if not isinstance(v, dict):
                lines.append(f"{k} = {toml_value(v)}")
        for k, v in d.items():
            if isinstance(v, dict):
                lines.append("")
                table(v, (*path, k))

    table(data, ())
    return "\n".join(lines) + "\n"


#: any value a TOML file can give a key
scalars = st.one_of(
    st.sampled_from([math.nan, math.inf, -math.inf, 0.0, -0.0, -1.0, 1e308, -1e308, 1e-308, 5e-324, 1e30, 0,
                     -1, 1, 2, 65535, 2 ** 63 - 1, -2 ** 63, True, False, "", "paper", "tuned", "baseline",
                     "proposed", "simple", "model", "hybrid", "loiter", "surface", "continue", "rtl",
                     "constant", "circle", "tracking"]),
    st.floats(), st.integers(-2 ** 63, 2 ** 63 - 1), st.text(max_size=8))
values = st.one_of(
    scalars, scalars, st.lists(scalars, max_size=4),
    st.lists(st.floats(-1e3, 1e3), min_size=2, max_size=3),
    st.lists(st.lists(st.floats(-1e3, 1e3) | scalars, min_size=3, max_size=3), min_size=3, max_size=3),
    st.dictionaries(st.sampled_from(["a", "x"]), scalars, max_size=2))
names = st.sampled_from(["bogus", "k_p", "mass_kg", "Mass"]) | st.from_regex(r"[a-z_]{1,10}", fullmatch=True)


def leaves(d: dict, prefix=()) -> list[tuple[str, ...]]:
    out = []
    for k, v in d.items():
        out += leaves(v, (*prefix, k)) if isinstance(v, dict) else [(*prefix, k)]
    return out


def tables(d: dict, prefix=()) -> list[tuple[str, ...]]:
    out = [prefix]
    for k, v in d.items():
        if isinstance(v, dict):
            out += tables(v, (*prefix, k))
    return out


def _at(d: dict, path) -> dict:
    for k in path:
        d = d.setdefault(k, {})
        if not isinstance(d, dict):
            return {}
    return d


@st.composite
def mutations(draw, base: dict, declared: list[tuple[str, ...]]):
    """(document, changes): `base` with 1–3 changes; each change (kind, path, value)."""
    doc = copy.deepcopy(base)
    changes = []
    for _ in range(draw(st.integers(1, 3))):
        kinds = ["set", "set", "set", "unknown"] + ["remove"] * bool(leaves(doc)) + ["table"] * (len(tables(doc)) > 1)
        kind = draw(st.sampled_from(kinds))
        if kind == "set":
            path = draw(st.sampled_from(declared))
            value = draw(values)
            _at(doc, path[:-1])[path[-1]] = value
        elif kind == "unknown":
            path = (*draw(st.sampled_from(tables(doc))), draw(names))
            value = draw(scalars)
            _at(doc, path[:-1])[path[-1]] = value
        elif kind == "remove":
            path = draw(st.sampled_from(leaves(doc)))
            _at(doc, path[:-1]).pop(path[-1], None)
            value = None
        else:
            path = draw(st.sampled_from([t for t in tables(doc) if t]))
            value = draw(scalars)
            _at(doc, path[:-1])[path[-1]] = value
        changes.append((kind, path, value))
    return doc, changes


def check_error(exc: ConfigError, file: Path, text: str, known: set[str], changes) -> None:
    """The error names the file, a key or table we know (declared, or one changed), and the
    line of that key when it has one (of a missing key: the line of its table's header)."""
    msg = str(exc)
    m = re.match(rf"^{re.escape(str(file))}(?::(\d+))?: (?:missing key )?(\S+)(?: |$)", msg)
    assert m, f"the error does not start with the file and a key: {msg}"
    line, named = m.group(1), m.group(2)
    changed = {".".join(path) for _, path, _ in changes}
    assert named in known or named in changed or named.strip("[]") in known, \
        f"the error names {named!r}, neither a declared key nor one changed: {msg}"
    if line is not None:
        table, _, key = named.strip("[]").rpartition(".")
        missing = msg.startswith(f"{file}:{line}: missing key ")
        found = (_key_line(text, table, "") if missing else _key_line(text, table, key)) if not named.startswith("[") \
            else _key_line(text, named.strip("[]"), "")
        assert found == int(line), f"the error gives line {line}, {named} is on line {found}: {msg}"


def all_finite(obj, where="config") -> None:
    """Every number reachable from a loaded configuration is finite."""
    if isinstance(obj, (bool, str)) or obj is None:
        return
    if isinstance(obj, (int, float, np.floating, np.integer)):
        assert math.isfinite(obj), f"{where} = {obj} loaded"
    elif isinstance(obj, np.ndarray):
        assert np.all(np.isfinite(obj)), f"{where} = {obj} loaded"
    elif isinstance(obj, tuple) and hasattr(obj, "_fields"):
        for name in obj._fields:
            all_finite(getattr(obj, name), f"{where}.{name}")
    elif isinstance(obj, (list, tuple)):
        for i, v in enumerate(obj):
            all_finite(v, f"{where}[{i}]")
    elif isinstance(obj, dict):
        for k, v in obj.items():
            all_finite(v, f"{where}.{k}")
    elif hasattr(obj, "__dataclass_fields__"):
        for name in obj.__dataclass_fields__:
            if name != "values":
                all_finite(getattr(obj, name), f"{where}.{name}")


def scratch() -> Path:
    return Path(tempfile.mkdtemp(prefix="fuzz-config-", dir="/dev/shm" if Path("/dev/shm").is_dir() else None))


# -- the autopilot's configuration ---------------------------------------------------------------------
AUTOPILOT = tomllib.loads(DEFAULT_AUTOPILOT.read_text(encoding="utf-8"))
AUTOPILOT_KEYS = [tuple(p.key.split(".")) for s in AUTOPILOT_SECTIONS for p in s.params]
KNOWN = set(PARAM) | set(SECTION)


@budget(ci=200)
@given(m=mutations(AUTOPILOT, AUTOPILOT_KEYS))
@example(m=({**AUTOPILOT, "model": {**AUTOPILOT["model"], "mass": 1.7e308, "added_mass": [0.0, 1e308, 1e308]}},
            [("set", ("model", "mass"), 1.7e308), ("set", ("model", "added_mass"), [0.0, 1e308, 1e308])]))
@example(m=({**AUTOPILOT, "gains": {**AUTOPILOT["gains"], "k_p1": 1}},       # the fuzzer's own false alarm
            [("set", ("gains", "k_p1"), {}), ("table", ("gains", "k_p1"), 1)]))
@guarded
def test_fuzz_autopilot_config_is_a_named_error_or_a_sane_config(m):
    """config/autopilot.toml with any declared key set to anything, unknown keys, removed keys or
    tables: a ConfigError naming file, key and line, or a config holding the values given, all finite."""
    doc, changes = m
    tmp = scratch()
    try:
        file = tmp / "autopilot.toml"
        text = toml_text(doc)
        file.write_text(text, encoding="utf-8")
        try:
            config = load_autopilot_config(file)
        except ConfigError as exc:
            note("autopilot config: ConfigError")
            check_error(exc, file, text, KNOWN, changes)
            return
        note("autopilot config: loads")
        for kind, path, value in changes:
            key = ".".join(path)
            if kind in ("unknown", "table") and key in PARAM:
                kind = "set"        # the "unknown" name, or the "table" an earlier change made, is a declared key
            if kind in ("unknown", "table"):
                still = path[-1] in _at(doc, path[:-1]) and not isinstance(_at(doc, path[:-1])[path[-1]], dict)
                assert not still, f"{kind} {key} = {value!r} was accepted"
            if kind == "set" and key in PARAM and _at(doc, path[:-1]).get(path[-1]) is value:
                assert config.values[key] == PARAM[key].check(value), f"{key} = {value!r} loaded as {config.values[key]!r}"
            if kind == "remove" and key in PARAM and PARAM[key].required:
                assert path[-1] in _at(doc, path[:-1]), f"required {key} removed, and the file loaded"
        all_finite(config)
    finally:
        shutil.rmtree(tmp)


# -- profiles ------------------------------------------------------------------------------------------
PROFILE_FILES = {p.stem: tomllib.loads(p.read_text(encoding="utf-8")) for p in sorted(PROFILE_DIR.glob("*.toml"))}
PROFILE_KEYS = [tuple(p.key.split(".")) for p in PARAM.values()]


@budget(ci=100)
@given(name=st.sampled_from(sorted(PROFILE_FILES)), data=st.data())
@guarded
def test_fuzz_profile_files_are_a_named_error_or_load(name, data):
    """A profile file (config/profiles/) with any key set to anything, unknown keys, removed keys:
    load_profiles raises a ConfigError naming that file, a key and its line, or loads profiles
    whose every parameter is finite."""
    doc, changes = data.draw(mutations(PROFILE_FILES[name], PROFILE_KEYS), label="profile")
    tmp = scratch()
    try:
        shutil.copytree(PROFILE_DIR, tmp / "profiles")
        file = tmp / "profiles" / f"{name}.toml"
        text = toml_text(doc)
        file.write_text(text, encoding="utf-8")
        try:
            profiles = load_profiles(DEFAULT_AUTOPILOT, tmp / "profiles")
        except ConfigError as exc:
            note("profile: ConfigError")
            check_error(exc, file, text, KNOWN, changes)
            return
        note("profile: loads")
        for profile in profiles.names:
            all_finite(profiles.get(profile).params, f"profile {profile}")
    finally:
        shutil.rmtree(tmp)


# -- the simulator's vehicle and scenario -----------------------------------------------------------------
VEHICLE = tomllib.loads(DEFAULT_VEHICLE.read_text(encoding="utf-8"))
SCENARIO = tomllib.loads(DEFAULT_SCENARIO.read_text(encoding="utf-8"))
VEHICLE_KEYS = leaves(VEHICLE)
SCENARIO_KEYS = leaves(SCENARIO) + [("reference", "kind"), ("current", "kind"), ("name",)]


def _known(paths) -> set[str]:
    return {".".join(p) for p in paths} | {".".join(p[:i]) for p in paths for i in range(1, len(p))}


@budget(ci=200)
@given(m=mutations(VEHICLE, VEHICLE_KEYS))
@example(m=({**VEHICLE, "environment": {**VEHICLE["environment"], "g": 1e308}}, [("set", ("environment", "g"), 1e308)]))
@guarded
def test_fuzz_vehicle_file_is_a_named_error_or_finite_truth(m):
    """config/vehicle.toml (the simulator's truth) with any key set to anything: a ConfigError
    naming file, key and line, or parameters whose every number — the derived mass matrix and
    buoyancy included — is finite."""
    doc, changes = m
    tmp = scratch()
    try:
        file = tmp / "vehicle.toml"
        text = toml_text(doc)
        file.write_text(text, encoding="utf-8")
        try:
            params = load_vehicle(file)
        except ConfigError as exc:
            note("vehicle: ConfigError")
            check_error(exc, file, text, _known(VEHICLE_KEYS), changes)
            return
        note("vehicle: loads")
        all_finite(params, "vehicle")
        for derived in ("beta_gb", "M", "J", "D", "generalized_mass"):
            all_finite(getattr(params, derived), f"vehicle.{derived}")
    finally:
        shutil.rmtree(tmp)


@budget(ci=200)
@given(m=mutations(SCENARIO, SCENARIO_KEYS))
@guarded
def test_fuzz_scenario_file_is_a_named_error_or_a_finite_scenario(m):
    """A scenario file with any key set to anything: a ConfigError naming file, key and line,
    or a scenario whose every number (initial quaternion, body velocity) is finite."""
    doc, changes = m
    tmp = scratch()
    try:
        file = tmp / "scenario.toml"
        text = toml_text(doc)
        file.write_text(text, encoding="utf-8")
        try:
            scenario = load_scenario(file)
        except ConfigError as exc:
            note("scenario: ConfigError")
            check_error(exc, file, text, _known(SCENARIO_KEYS), changes)
            return
        note("scenario: loads")
        all_finite(scenario, "scenario")
        all_finite(scenario.V0, "scenario.V0")
        assert abs(np.linalg.norm(scenario.q0) - 1.0) < 1e-9
    finally:
        shutil.rmtree(tmp)


def test_the_writer_writes_what_tomllib_reads():
    """The fuzzer's own TOML writer round-trips the shipped files (else the cases would be noise)."""
    for base in (AUTOPILOT, VEHICLE, SCENARIO, TRAJECTORY, *PROFILE_FILES.values()):
        assert tomllib.loads(toml_text(base)) == base


# -- trajectory missions (config/missions/*.toml, auv-autopilot --mission) ---------------------------
TRAJECTORY_FILE = Path(DEFAULT_AUTOPILOT).parent / "missions" / "paper_circle.toml"
TRAJECTORY = tomllib.loads(TRAJECTORY_FILE.read_text(encoding="utf-8"))
TRAJECTORY_KEYS = leaves(TRAJECTORY)
#: reference times the controller can ask for: the start, a tick, a lap, a long mission, any
SAMPLE_TIMES = (0.0, 0.01, 1.0, 125.66, 3600.0, 1e6)


finite = st.floats(allow_nan=False, allow_infinity=False)
magnitudes = st.one_of(st.sampled_from([5e-324, 1e-308, 1e-300, 1e-100, 1e-3, 1.0, 20.0, 1e100, 1e154, 1e300, 1.7e308]),
                       st.floats(min_value=5e-324, max_value=1.7e308))


@st.composite
def numeric_circles(draw):
    """The shipped circle with any of radius, speed, heading and start set to any positive or
    finite number: documents that load, so the reference's arithmetic is what is tried."""
    mission, changes = dict(TRAJECTORY["mission"]), []
    for key, values in (("radius", magnitudes), ("speed", magnitudes), ("heading_deg", finite),
                        ("start", st.lists(finite, min_size=3, max_size=3))):
        if draw(st.booleans()):
            mission[key] = draw(values)
            changes.append(("set", ("mission", key), mission[key]))
    return {"mission": mission}, changes


@budget(ci=200)
@given(m=mutations(TRAJECTORY, TRAJECTORY_KEYS) | numeric_circles(), t=st.floats(-1e6, 1e6))
@example(m=({"mission": {**TRAJECTORY["mission"], "radius": 1e-100, "speed": 565.0}},
            [("set", ("mission", "radius"), 1e-100), ("set", ("mission", "speed"), 565.0)]), t=0.0)
@example(m=({"mission": {**TRAJECTORY["mission"], "radius": 1e-308}}, [("set", ("mission", "radius"), 1e-308)]),
         t=0.0)
@example(m=({"mission": {**TRAJECTORY["mission"], "radius": 1e308, "speed": 1e308}},
            [("set", ("mission", "radius"), 1e308), ("set", ("mission", "speed"), 1e308)]), t=math.pi)
@guarded
def test_fuzz_trajectory_mission_is_a_named_error_or_a_finite_reference(m, t):
    """A trajectory mission file (auv-autopilot --mission) with any key set to anything: a
    ConfigError naming file, key and line, or a mission whose reference — position and its
    three derivatives, the speed bounds — is finite at every time the controller can ask."""
    doc, changes = m
    tmp = scratch()
    try:
        file = tmp / "mission.toml"
        text = toml_text(doc)
        file.write_text(text, encoding="utf-8")
        try:
            mission = load_trajectory_mission(file)
        except ConfigError as exc:
            note("trajectory mission: ConfigError")
            check_error(exc, file, text, _known(TRAJECTORY_KEYS), changes)
            return
        note("trajectory mission: loads")
        ref = mission.reference
        all_finite([ref.max_speed, ref.min_speed], "reference speeds")
        for when in (*SAMPLE_TIMES, t):
            all_finite(ref.sample(when), f"reference at t = {when:g}")
    finally:
        shutil.rmtree(tmp)


# -- the fault injector's option (--faults SPEC on auv-sim run and auv-autopilot) ------------------------
FAULT_NAMES = [f.name for f in dataclasses.fields(FaultSpec)]
fault_values = st.one_of(
    st.sampled_from(["0", "1", "0.5", "-0", "nan", "inf", "-inf", "1e308", "1e400", "7", "-7", "0x10", "1_000",
                     "123456789", "0.123456789", "9" * 30, "9" * 5000, "", " ", "+1", "1e-320", "٣"]),
    st.floats().map(repr), st.integers().map(str), st.text(max_size=6))
fault_parts = st.one_of(
    st.tuples(st.sampled_from(FAULT_NAMES), fault_values).map(lambda kv: f"{kv[0]}={kv[1]}"),
    st.text(max_size=10))
fault_texts = st.one_of(
    st.lists(fault_parts, max_size=8).map(",".join),
    st.text(max_size=40),
    st.builds(FaultSpec, loss=st.floats(0, 1), duplicate=st.floats(0, 1), reorder=st.floats(0, 1),
              delay_ms=st.floats(0, 1e4), jitter_ms=st.floats(0, 1e4), corrupt=st.floats(0, 1),
              seed=st.integers(-2 ** 70, 2 ** 70)).map(
        lambda s: ",".join(f"{f}={getattr(s, f)!r}" for f in FAULT_NAMES)))


@budget(ci=300)
@given(text=fault_texts)
@example(text="delay_ms=inf,jitter_ms=0")
@example(text="seed=123456789")
@example(text="seed=" + "9" * 400)
@example(text="corrupt=0.5234375,seed=1000000")
@guarded
def test_fuzz_fault_spec_is_a_named_error_or_a_spec_that_reads_back(text):
    """Any --faults text: a ValueError naming the part that is wrong (argparse's message), or
    a spec of probabilities in [0, 1] and a finite delay the timer thread can wait for, that
    prints (the autopilot logs it at start) as a spec that reads back identical."""
    try:
        spec = FaultSpec.parse(text)
    except ValueError as exc:
        note("fault spec: ValueError")
        assert str(exc).startswith("fault "), exc
        return
    note("fault spec: " + ("active" if spec.active else "inactive"))
    for key in ("loss", "duplicate", "reorder", "corrupt"):
        assert 0.0 <= getattr(spec, key) <= 1.0, spec
    assert 0.0 <= spec.jitter_ms <= spec.delay_ms and math.isfinite(spec.delay_ms), spec
    assert (spec.delay_ms + spec.jitter_ms) * 1e-3 < threading.TIMEOUT_MAX, spec
    assert isinstance(spec.seed, int)
    assert FaultSpec.parse(str(spec)) == spec, f"{text!r} -> {spec} prints as {str(spec)!r}"
