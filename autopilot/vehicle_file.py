"""Vehicle files (config/vehicles/NAME.toml): which files belong to one vehicle.

`--vehicle NAME|FILE` on every command that simulates or controls resolves here: NAME is
`config/vehicles/NAME.toml`, anything with a suffix or a slash is a file. A vehicle file's
`[vehicle]` table says what belongs to the vehicle, so no other flag is needed to fly it:

    [vehicle]
    name = "remus100"
    description = "REMUS 100 class torpedo: propeller and four fins"
    dynamics = "remus100"                      # the simulator's plug-in (simulator/dynamics.py)
    autopilot = "remus100/autopilot.toml"      # the autopilot's estimates, limits, gains, rates
    profiles = "remus100/profiles"             # its controller profiles (paper, tuned, baseline)
    scenario = "../scenarios/remus100.toml"    # the default scenario
    mission = "../missions/remus100_circle.toml"  # the default trajectory mission (auv demo)

Paths are relative to the vehicle file. The other tables of the file are the simulator's
truth for its `dynamics` plug-in; the autopilot reads only `[vehicle]` (the simulator shares
TOML reading with the autopilot, never the autopilot's estimates: docs/architecture.md).

A file without a `[vehicle]` table is a Table I truth file of the paper's kind (the format
before vehicle files existed): the paper's dynamics, autopilot, profiles and scenario.
Errors name the file, line and key (autopilot.config_io).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from autopilot.config_io import ConfigError, Table

CONFIG_DIR = Path(__file__).resolve().parent.parent / "config"
VEHICLE_DIR = CONFIG_DIR / "vehicles"
DEFAULT_VEHICLE_NAME = "paper"
DEFAULT_VEHICLE_FILE = VEHICLE_DIR / f"{DEFAULT_VEHICLE_NAME}.toml"
DYNAMICS = ("paper", "remus100")
"""The simulator's dynamics plug-ins (simulator/dynamics.py registers one per name)."""

_PAPER_DEFAULTS = {
    "autopilot": CONFIG_DIR / "autopilot.toml",
    "profiles": CONFIG_DIR / "profiles",
    "scenario": CONFIG_DIR / "scenarios" / "paper.toml",
    "mission": CONFIG_DIR / "missions" / "paper_circle.toml",
}


@dataclass(frozen=True)
class VehicleFile:
    """What `[vehicle]` of one vehicle file names (absolute paths)."""

    name: str
    file: Path                 # the vehicle file itself (the simulator's truth is in it)
    dynamics: str              # one of DYNAMICS
    autopilot: Path            # autopilot TOML (auv-autopilot --config)
    profiles: Path             # profile directory (auv --profile-dir)
    scenario: Path             # default scenario (--scenario)
    mission: Path | None       # default trajectory mission (auv demo --mission), if any
    description: str = ""


def vehicle_path(name_or_file: str | Path) -> Path:
    """The file of `--vehicle NAME|FILE`: a bare name (no suffix, no directory) is
    config/vehicles/NAME.toml; anything else is taken as a path. ConfigError for an unknown name."""
    text = str(name_or_file)
    candidate = Path(text)
    if isinstance(name_or_file, Path) or candidate.suffix or "/" in text or "\\" in text:
        return candidate
    file = VEHICLE_DIR / f"{text}.toml"
    if not file.is_file():
        known = sorted(p.stem for p in VEHICLE_DIR.glob("*.toml"))
        raise ConfigError(f"unknown vehicle {text!r}: no {file} (vehicles: {', '.join(known)}; "
                          f"or give a vehicle file's path)")
    return file


def read_vehicle_file(name_or_file: str | Path = DEFAULT_VEHICLE_NAME) -> VehicleFile:
    """The `[vehicle]` table of a vehicle file, every path checked to exist (errors name the
    file, line and key). The truth tables are left to the simulator's plug-in."""
    file = vehicle_path(name_or_file)
    root = Table.load(file)
    if not root.has("vehicle"):
        return VehicleFile(name=file.stem, file=file, dynamics="paper", mission=_PAPER_DEFAULTS["mission"],
                           **{k: v for k, v in _PAPER_DEFAULTS.items() if k != "mission"},
                           description="Table I truth file (paper dynamics)")
    t = root.table("vehicle")
    base = file.resolve().parent

    def path(key: str, *, directory: bool = False, required: bool = True) -> Path | None:
        if not required and not t.has(key):
            t.raw(key)
            return None
        raw = t.string(key)
        p = (base / raw).resolve()
        ok = p.is_dir() if directory else p.is_file()
        if not ok:
            raise t.error(key, f"names {'a directory' if directory else 'a file'} that does not exist: {p}")
        return p

    spec = VehicleFile(
        name=t.string("name", file.stem),
        file=file,
        dynamics=t.string("dynamics", choices=DYNAMICS),
        autopilot=path("autopilot"),
        profiles=path("profiles", directory=True),
        scenario=path("scenario"),
        mission=path("mission", required=False),
        description=t.string("description", ""),
    )
    t.finish()
    return spec


def dynamics_of(root: Table) -> str:
    """The dynamics plug-in named in an open vehicle file (marks `[vehicle]` as read; the
    simulator's loaders call it so their `finish()` accepts the table)."""
    if not root.has("vehicle"):
        return "paper"
    t = root.table("vehicle")
    for key in t.keys():
        t.raw(key)
    raw = t.raw("dynamics")
    if raw is None:
        raise ConfigError(f"{root.source}: missing key vehicle.dynamics")
    if raw not in DYNAMICS:
        raise t.error("dynamics", f"must be one of {', '.join(DYNAMICS)}; got {raw!r}")
    return raw
