"""Unit tier: state files survive crashes — atomic writes with the previous copy kept, damage
detected on load (truncation, bit flips, a wrong checksum), the damaged file kept aside and its
previous good copy used; saved parameters the configuration refuses are skipped."""

from __future__ import annotations

import json
import os

import pytest

from autopilot.config import load_autopilot_config
from autopilot.statefile import DamagedStateFile, backup_path, load_state, sealed_json, write_atomic
from autopilot.links.gcs.params import ParamTable, load_saved_parameters, read_overrides, save_overrides
from autopilot.mission.items import GeodeticOrigin, Mission, waypoint_item
from autopilot.mission.runner import MissionRunner
from autopilot.mission.store import MissionStore, MissionStoreError, read_mission, write_mission
from autopilot.requests import Severity

CONFIG = load_autopilot_config()
ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)


def square(depth: float = 5.0) -> Mission:
    return Mission.of([waypoint_item(i, p, ORIGIN) for i, p in
                       enumerate([(40.0, 0.0, depth), (40.0, 40.0, depth), (0.0, 40.0, depth)])])


# -- writing ----------------------------------------------------------------------------------------
def test_a_write_keeps_the_previous_copy_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "state.json"
    write_atomic(path, "one")
    assert path.read_text() == "one" and not backup_path(path).exists(), "a first write has no previous copy"
    write_atomic(path, "two")
    write_atomic(path, "three")
    assert path.read_text() == "three" and backup_path(path).read_text() == "two"
    assert sorted(p.name for p in tmp_path.iterdir()) == ["state.json", "state.json.bak"]


def test_a_write_that_fails_leaves_the_file_in_force(tmp_path, monkeypatch):
    path = tmp_path / "state.json"
    write_atomic(path, "old")
    real_replace = os.replace

    def replace(src, dst):
        if os.fspath(dst) == os.fspath(path):
            raise OSError(28, "No space left on device")
        return real_replace(src, dst)

    monkeypatch.setattr(os, "replace", replace)
    with pytest.raises(OSError):
        write_atomic(path, "new")
    assert path.read_text() == "old", "a failed write must leave the file in force untouched"
    assert not list(tmp_path.glob(".*.tmp")), "a failed write must remove its temporary file"


# -- damage detected --------------------------------------------------------------------------------------
def _every_prefix_and_flip(data: bytes):
    for n in range(len(data)):
        yield f"truncated to {n} bytes", data[:n]
    for i in range(len(data)):
        for bit in (0x01, 0x04, 0x20):
            b = bytearray(data)
            b[i] ^= bit
            yield f"byte {i} xor {bit:#x}", bytes(b)


@pytest.mark.parametrize("kind", ["params", "mission"])
def test_no_truncation_or_bit_flip_is_read_as_another_value(tmp_path, kind):
    """Every prefix and many single-bit flips of a file we wrote either fail the check or read
    back the very same value (a flip in a space, say): never a different value, silently."""
    path = tmp_path / f"{kind}.json"
    if kind == "params":
        value = {"CTL_EPS": 0.101, "INR_K1_Z": 1234.0}
        save_overrides(path, value)
        read = read_overrides
    else:
        value = square()
        write_mission(path, value)
        read = read_mission
    good = path.read_bytes()
    for what, data in _every_prefix_and_flip(good):
        path.write_bytes(data)
        try:
            got = read(path)
        except DamagedStateFile:
            continue
        assert got == value, f"{kind}.json {what} was read as {got}, not detected as damaged"


def test_params_file_format_checksum_and_the_plain_form(tmp_path):
    path = tmp_path / "params.json"
    save_overrides(path, {"CTL_EPS": 0.101})
    data = json.loads(path.read_text())
    assert data["format"] == "auv-params" and data["values"] == {"CTL_EPS": 0.101} and len(data["sha256"]) == 64
    data["values"]["CTL_EPS"] = 0.2
    path.write_text(json.dumps(data))
    with pytest.raises(DamagedStateFile, match="does not match its sha256 checksum"):
        read_overrides(path)
    del data["sha256"]
    path.write_text(json.dumps(data))
    with pytest.raises(DamagedStateFile, match="no sha256 checksum"):
        read_overrides(path)
    path.write_text('{"CTL_EPS": 0.2}')           # the plain form (older versions, or by hand) is read
    assert read_overrides(path) == {"CTL_EPS": 0.2}
    path.write_text('{"CTL_EPS": 0.2,\n "INT_KVI": ')
    with pytest.raises(DamagedStateFile, match=rf"{path}:2: saved parameters file is not valid JSON"):
        read_overrides(path)


# -- reading back: the previous good copy ------------------------------------------------------------
def test_a_damaged_file_is_kept_and_its_previous_copy_put_back(tmp_path):
    path = tmp_path / "params.json"
    save_overrides(path, {"CTL_EPS": 0.101})
    save_overrides(path, {"CTL_EPS": 0.102})
    path.write_text(path.read_text()[:40])                 # torn
    (tmp_path / ".params.json.x1y2.tmp").write_text("{")   # what a crash mid-write leaves
    loaded = load_saved_parameters(path)
    assert loaded.value == {"CTL_EPS": 0.101} and loaded.restored and loaded.source == backup_path(path)
    damaged = list(tmp_path.glob("params.json.damaged-*"))
    assert len(damaged) == 1 and damaged[0] == loaded.kept_as and len(damaged[0].read_text()) == 40
    assert read_overrides(path) == {"CTL_EPS": 0.101}, "the good copy must be in force again"
    assert not list(tmp_path.glob(".*.tmp")), "a crash's temporary files are removed at start"
    text = loaded.problem("saved parameters restored", "defaults")
    assert text.startswith(f"{path}:") and "not valid JSON" in text and damaged[0].name in text \
        and "restored from the previous good copy params.json.bak" in text, text


def test_both_copies_damaged_means_defaults_said_loudly_and_nothing_deleted(tmp_path):
    path = tmp_path / "mission.json"
    write_mission(path, square(5.0))
    write_mission(path, square(6.0))
    backup_path(path).write_text("{")
    path.write_text('{"format": "auv-mission"')
    store = MissionStore(path)
    assert store.load() == Mission() and store.loaded.lost
    assert "no good previous copy" in store.load_error and "starting with an empty mission" in store.load_error
    assert not path.exists() and backup_path(path).read_text() == "{"
    assert list(tmp_path.glob("mission.json.damaged-*"))[0].read_text() == '{"format": "auv-mission"'
    events = MissionRunner(MissionStore(path), lambda: CONFIG.mission, ORIGIN).load()
    assert events == [], "after the damage was reported, the next start finds nothing stored"
    path.write_text("{")
    events = MissionRunner(MissionStore(path), lambda: CONFIG.mission, ORIGIN).load()
    assert len(events) == 1 and events[0].severity == Severity.CRITICAL and str(path) in events[0].text
    assert len(list(tmp_path.glob("mission.json.damaged-*"))) == 2, "a second damaged copy gets its own name"


def test_a_damaged_mission_flies_its_previous_copy_with_a_warning(tmp_path):
    path = tmp_path / "mission.json"
    write_mission(path, square(5.0))
    write_mission(path, square(6.0))
    text = path.read_text()
    assert '"z": -6.0' in text
    path.write_text(text.replace('"z": -6.0', '"z": -7.0', 1))        # a bit-rotted coordinate
    runner = MissionRunner(MissionStore(path), lambda: CONFIG.mission, ORIGIN)
    events = runner.load()
    assert runner.items == square(5.0) and read_mission(path) == square(5.0)
    assert len(events) == 1 and events[0].severity == Severity.WARNING, events
    assert "content hash does not match" in events[0].text and "(3 items)" in events[0].text


def test_a_deleted_file_is_nothing_stored_even_with_a_previous_copy(tmp_path):
    path = tmp_path / "params.json"
    save_overrides(path, {"CTL_EPS": 0.101})
    save_overrides(path, {"CTL_EPS": 0.102})
    path.unlink()                                # how an operator returns to the configuration
    loaded = load_saved_parameters(path)
    assert loaded.value is None and loaded.damaged is None and loaded.problem("", "") is None


def test_load_state_reads_a_good_file_untouched(tmp_path):
    path = tmp_path / "x.json"
    write_atomic(path, "1")
    write_atomic(path, "2")
    loaded = load_state(path, lambda p: int(p.read_text()))
    assert (loaded.value, loaded.source, loaded.damaged) == (2, path, None)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["x.json", "x.json.bak"]
    with pytest.raises(ValueError):
        sealed_json({"sha256": 1})


def test_mission_store_error_is_a_damaged_state_file(tmp_path):
    (tmp_path / "m.json").write_text("[]")
    with pytest.raises(MissionStoreError, match="not a stored mission"):
        read_mission(tmp_path / "m.json")
    assert issubclass(MissionStoreError, DamagedStateFile)


# -- saved parameters the configuration refuses -----------------------------------------------------------------
def test_a_refused_saved_value_is_skipped_and_named(tmp_path):
    table = ParamTable(CONFIG)
    applied, rejected = table.apply_saved({"CTL_EPS": 0.101, "LIM_THRUST": -5.0, "NO_SUCH": 1.0}, "p.json")
    assert [name for name, _, _ in applied] == ["CTL_EPS"] and table.value("CTL_EPS") == pytest.approx(0.101)
    assert len(rejected) == 2 and rejected[0].startswith("p.json: LIM_THRUST") and "NO_SUCH" in rejected[1]


