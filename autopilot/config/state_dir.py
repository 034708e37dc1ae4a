"""Where the autopilot keeps what it learns at run time: saved parameters and the stored mission.

Never beside the shipped configuration: a stale file there (CTL_EPS = 0.101 in a checkout)
silently overrode config/autopilot.toml on the next run. The default follows the XDG base
directory specification, one directory per vehicle so two autopilots on one computer never
share a file:

    $XDG_STATE_HOME/auv-autopilot/vehicle-<sysid>/    (~/.local/state/... when unset)
    $XDG_STATE_HOME/auv-autopilot/<name>-<sysid>/     for a vehicle other than paper (--vehicle NAME):
                                                      one vehicle's saved gains never reach another
        params.json     PARAM_SET values that differ from the configuration
        mission.json    the mission accepted over MAVLink
        signing.key     the MAVLink signing key set by SETUP_SIGNING (mode 0600)
        signing.json    the last signing timestamp, so it never goes backwards
        *.bak           the previous good copy of params.json and mission.json (autopilot.statefile)
        running.json    the lock of the autopilot using the directory, empty after a clean stop

`auv-autopilot --state-dir DIR` chooses another directory; `--params FILE` and
`--mission-store FILE` name one file explicitly (docs/autopilot.md, "State directory").
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path
from typing import Mapping

APP_NAME = "auv-autopilot"
PARAMS_FILE = "params.json"
MISSION_FILE = "mission.json"
SIGNING_KEY_FILE = "signing.key"
SIGNING_TIMESTAMP_FILE = "signing.json"
RUN_MARKER = "running.json"     # the lock and clean-stop marker (autopilot.runtime.boot)


def xdg_state_home(environ: Mapping[str, str] = os.environ) -> Path:
    """$XDG_STATE_HOME, or ~/.local/state when it is unset, empty or relative (the spec says a
    relative path is invalid and must be ignored)."""
    value = environ.get("XDG_STATE_HOME", "")
    if value and os.path.isabs(value):
        return Path(value)
    home = environ.get("HOME") or os.path.expanduser("~")
    return Path(home) / ".local" / "state"


def default_state_dir(sysid: int, environ: Mapping[str, str] = os.environ, vehicle: str = "paper") -> Path:
    """The state directory of vehicle `sysid` (its MAVLink system id toward the GCS) of kind
    `vehicle` (autopilot.vehicle_file: vehicle-<sysid> for the paper's, <name>-<sysid> else)."""
    return xdg_state_home(environ) / APP_NAME / (f"vehicle-{sysid}" if vehicle == "paper" else f"{vehicle}-{sysid}")


@dataclass(frozen=True)
class StateFiles:
    """The resolved state files of one autopilot process."""

    directory: Path           # the state directory (created at start when a file lives in it)
    params: Path              # saved parameters
    mission: Path             # stored mission

    @property
    def signing_key(self) -> Path:
        return self.directory / SIGNING_KEY_FILE

    @property
    def signing_timestamp(self) -> Path:
        return self.directory / SIGNING_TIMESTAMP_FILE

    @property
    def uses_directory(self) -> bool:
        return self.params.parent == self.directory or self.mission.parent == self.directory

    @property
    def marker(self) -> Path:
        """The run marker and lock: in the state directory, or beside an explicit --params."""
        if self.uses_directory:
            return self.directory / RUN_MARKER
        return self.params.with_name(f"{self.params.name}.{RUN_MARKER}")

    def describe(self) -> str:
        """One line for the start-up event."""
        if not self.uses_directory:
            return f"saved parameters {self.params}, mission {self.mission}"

        def name(p: Path) -> str:
            return p.name if p.parent == self.directory else str(p)
        return f"state directory {self.directory}: saved parameters {name(self.params)}, mission {name(self.mission)}"


def state_files(sysid: int, state_dir: Path | None = None, params: Path | None = None,
                mission: Path | None = None, environ: Mapping[str, str] = os.environ,
                vehicle: str = "paper") -> StateFiles:
    """The state files: explicit files win, then `state_dir`, then the XDG default."""
    directory = Path(state_dir) if state_dir is not None else default_state_dir(sysid, environ, vehicle)
    return StateFiles(directory=directory, params=Path(params) if params else directory / PARAMS_FILE,
                      mission=Path(mission) if mission else directory / MISSION_FILE)


def legacy_files(config_file: Path) -> list[Path]:
    """Files the autopilot used to keep beside its configuration and no longer reads
    (config/autopilot.params.json, config/autopilot.mission.json), if any exist."""
    config_file = Path(config_file)
    candidates = [config_file.with_name(config_file.stem + suffix) for suffix in (".params.json", ".mission.json")]
    return [p for p in candidates if p.exists()]


def start_report(files: StateFiles, applied: list[tuple[str, float, float]], legacy: list[Path]) -> list[str]:
    """The start-up event lines: where state lives, each saved value applied over the
    configuration (ParamTable.apply_overrides' list), and any old state file beside the
    configuration that is no longer read (a WARNING)."""
    lines = [files.describe()]
    lines += [f"saved parameter {name} = {value:g} (configuration {before:g}) from {files.params}"
              for name, before, value in applied]
    where = files.directory if files.uses_directory else "--params / --mission-store"
    lines += [f"WARNING {path} is ignored: state now lives in {where} (docs/autopilot.md, \"State directory\"); "
              "move or delete it" for path in legacy]
    return lines
