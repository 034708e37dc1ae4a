"""Persistent store of the accepted mission: one JSON file, replaced atomically.

Only a mission that passed validation reaches `save` (the protocol calls it after
`validate` returns Ok, and sends MISSION_ACK only once it returned), so a failed or
interrupted upload never touches the file. A write goes to a temporary file in the same
directory, is fsynced and renamed over the old one, whose previous content is kept as
`mission.json.bak` (autopilot.statefile.write_atomic): a crash leaves either the old or
the new mission, never half of one. The file carries the content hash of its items, so a
torn or bit-rotted file is detected on load; a damaged file is kept aside and the previous
good copy flown instead (`MissionStore.load`).
"""

from __future__ import annotations

import json
from pathlib import Path

from autopilot.statefile import DamagedStateFile, Loaded, load_state, parse_json, read_text, write_atomic
from autopilot.mission.items import Mission, MissionItem

FORMAT = "auv-mission"
VERSION = 1
_WHAT = "stored mission"


class MissionStoreError(DamagedStateFile):
    """The stored mission file cannot be read or does not hold a valid mission."""


class MissionStore:
    """The accepted mission on disk. `load()` never raises: a missing file is an empty mission;
    a damaged one is kept aside and its previous good copy (mission.json.bak) loaded, else an
    empty mission; `load_error` is then a sentence for STATUSTEXT / the log and `loaded` says
    what was found (autopilot.statefile.Loaded)."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.load_error: str | None = None
        self.loaded: Loaded[Mission] = Loaded(None)

    def load(self) -> Mission:
        self.loaded = load_state(self.path, read_mission)
        self.load_error = self.loaded.problem("mission restored", "starting with an empty mission")
        return self.loaded.value if self.loaded.value is not None else Mission()

    def save(self, mission: Mission) -> None:
        write_mission(self.path, mission)

    def clear(self) -> None:
        write_mission(self.path, Mission())


def read_mission(path: str | Path) -> Mission:
    """The mission in `path`; FileNotFoundError if absent, MissionStoreError if invalid."""
    path = Path(path)
    try:
        data = parse_json(path, read_text(path, _WHAT), _WHAT)
    except DamagedStateFile as exc:
        raise MissionStoreError(str(exc)) from None
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise MissionStoreError(f"{path}: not a stored mission (format must be {FORMAT!r})")
    if data.get("version") != VERSION:
        raise MissionStoreError(f"{path}: stored mission version {data.get('version')!r} is not {VERSION}")
    raw = data.get("items")
    if not isinstance(raw, list):
        raise MissionStoreError(f"{path}: 'items' must be a list")
    items = []
    for i, entry in enumerate(raw):
        if not isinstance(entry, dict):
            raise MissionStoreError(f"{path}: item {i} is not an object")
        try:
            item = MissionItem.from_json(entry)
        except (TypeError, ValueError) as exc:
            raise MissionStoreError(f"{path}: item {i}: {exc}") from None
        if item.seq != i:
            raise MissionStoreError(f"{path}: item {i} has seq {item.seq}")
        items.append(item)
    mission = Mission.of(items)
    if data.get("hash") != mission.content_hash:
        raise MissionStoreError(f"{path}: content hash does not match the items (file edited or damaged)")
    return mission


def write_mission(path: str | Path, mission: Mission) -> None:
    """Write atomically and durably, the previous file kept as `<name>.bak`
    (autopilot.statefile.write_atomic)."""
    payload = {"format": FORMAT, "version": VERSION, "hash": mission.content_hash,
               "items": [item.to_json() for item in mission.items]}
    write_atomic(Path(path), json.dumps(payload, indent=1, allow_nan=False))
