"""Unit tier: boot after an unclean stop — the run marker and lock of a state directory, the
boot report, the GCS greeting (first heartbeat, PARAM_REQUEST_LIST), a PARAM_SET saved before
its echo, and nothing arming or flying by itself after a restart."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

os.environ.setdefault("MAVLINK20", "1")
from pymavlink.dialects.v20 import common as M  # noqa: E402

from autopilot.config import load_autopilot_config  # noqa: E402
from autopilot.statefile import backup_path  # noqa: E402
from autopilot.control.controller import TrackingController  # noqa: E402
from autopilot.frames import StateFrame  # noqa: E402
from autopilot.links.gcs import service as service_module  # noqa: E402
from autopilot.links.gcs.params import ParamTable, load_saved_parameters, read_overrides, save_overrides  # noqa: E402
from autopilot.links.gcs.service import GcsService  # noqa: E402
from autopilot.links.gcs.telemetry import Snapshot  # noqa: E402
from autopilot.mission.items import GeodeticOrigin, Mission, waypoint_item  # noqa: E402
from autopilot.mission.runner import MissionRunner  # noqa: E402
from autopilot.mission.store import MissionStore, write_mission  # noqa: E402
from autopilot.requests import Event, Severity  # noqa: E402
from autopilot.runtime.boot import BootReport, PreviousRun, RunMarker, StateDirectoryInUse, boot_report  # noqa: E402
from autopilot.vehicle.core import ControlCore  # noqa: E402
from autopilot.vehicle.modes import Mode  # noqa: E402
from gcs_fakes import FakeLink, QuietVehicle, wire  # noqa: E402
from autopilot.vehicle.supervisor import Supervisor  # noqa: E402

CONFIG = load_autopilot_config()
ORIGIN = GeodeticOrigin(43.5, -2.0, 0.0)


def square(depth: float = 5.0) -> Mission:
    return Mission.of([waypoint_item(i, p, ORIGIN) for i, p in
                       enumerate([(40.0, 0.0, depth), (40.0, 40.0, depth), (0.0, 40.0, depth)])])


def test_the_boot_report_says_why_and_what_was_kept(tmp_path):
    path = tmp_path / "params.json"
    save_overrides(path, {"CTL_EPS": 0.101})
    save_overrides(path, {"CTL_EPS": 0.102})
    path.write_text("garbage")
    marker = RunMarker.acquire(tmp_path / "running.json")
    report = boot_report(marker, load_saved_parameters(path), 1, ["p.json: LIM_THRUST: -5 out of range"])
    marker.stopped(0)
    assert report.previous is None and [e.severity for e in report.problems] == [Severity.WARNING] * 2
    assert "restored from the previous good copy" in report.problems[0].text
    assert report.problems[1].text == "WARNING saved parameter skipped: p.json: LIM_THRUST: -5 out of range"
    clean = report.summary(3, arm=False)
    assert clean == Event("Booted: disarmed, STANDBY; mission 3 items, 1 saved parameters")
    unclean = BootReport(PreviousRun(4242, "2026-12-15T06:40:01Z"), 0).summary(12, arm=False)
    assert unclean.severity == Severity.WARNING and unclean.text == (
        "Rebooted after an unclean stop (pid 4242, started 2026-12-15T06:40:01Z): disarmed, STANDBY; "
        "mission 12 items kept, 0 saved parameters")
    assert "arming at the first state (--arm)" in BootReport().summary(0, arm=True).text
    path.unlink()
    backup_path(path).write_text("{")
    path.write_text("{")
    lost = boot_report(RunMarker.acquire(tmp_path / "m2"), load_saved_parameters(path), 0, [])
    assert lost.problems[0].severity == Severity.CRITICAL and "flying the configuration's parameters" in \
        lost.problems[0].text


# -- the run marker and lock ------------------------------------------------------------------------------------
def test_the_marker_tells_a_clean_stop_from_an_unclean_one(tmp_path):
    path = tmp_path / "running.json"
    first = RunMarker.acquire(path)
    assert first.first and first.previous is None and json.loads(path.read_text())["pid"] == os.getpid()
    assert first.stopped(0) == 0 and path.read_text() == "", "a clean stop empties the marker"
    second = RunMarker.acquire(path)
    assert not second.first and second.previous is None
    os.close(second._fd)                         # the process dies: the kernel drops the lock, the record stays
    third = RunMarker.acquire(path)
    assert third.previous is not None and third.previous.pid == os.getpid() and third.previous.started
    third.stopped(0)
    path.write_text('{"pid": 12')                # torn by the crash itself
    torn = RunMarker.acquire(path)
    assert torn.previous == PreviousRun() and "pid unknown" in torn.previous.describe()
    torn.stopped(0)


def test_a_second_autopilot_on_one_state_directory_is_refused_naming_the_first(tmp_path):
    holder = RunMarker.acquire(tmp_path / "running.json")
    with pytest.raises(StateDirectoryInUse) as err:
        RunMarker.acquire(tmp_path / "running.json")
    assert str(tmp_path) in str(err.value) and f"pid {os.getpid()}" in str(err.value)
    holder.stopped(0)
    RunMarker.acquire(tmp_path / "running.json").stopped(0)


def test_main_exits_2_when_the_state_directory_is_in_use(tmp_path, capsys):
    from autopilot.runtime.main import main

    holder = RunMarker.acquire(tmp_path / "running.json")
    try:
        assert main(["--vehicle-link", "udpout:127.0.0.1:9", "--state-dir", str(tmp_path)]) == 2
    finally:
        holder.stopped(0)
    err = capsys.readouterr().err
    assert f"the state directory {tmp_path} is in use by another auv-autopilot (pid {os.getpid()}" in err, err


def test_a_configuration_error_is_a_clean_stop(tmp_path, capsys):
    from autopilot.runtime.main import main

    bad = tmp_path / "bad.toml"
    bad.write_text("[controller]\nprofile = 3\n")
    assert main(["--vehicle-link", "udpout:127.0.0.1:9", "--state-dir", str(tmp_path), "--config", str(bad)]) == 2
    assert "configuration error" in capsys.readouterr().err
    assert (tmp_path / "running.json").read_text() == "", "an exit on a configuration error is a clean stop"


# -- the GCS greeting and the order of save and echo ----------------------------------------------------------------
class Vehicle(QuietVehicle):
    def handle(self, request):
        raise AssertionError(request)


Link = FakeLink


def make_service(params_path=None):
    links = [Link(), Link()]
    snap = Snapshot(time_boot_ms=1, custom_mode=0, armed=False, critical=False, flying=False, auto=False)
    service = GcsService(links, CONFIG, ParamTable(CONFIG), Vehicle(), lambda: snap, lambda c: None,
                         sysid=1, compid=1, params_path=params_path)
    return service, links


def test_the_boot_report_reaches_each_gcs_at_its_first_heartbeat_and_on_param_list():
    service, (a, b) = make_service()
    service.greeting = (Event.warning("Rebooted after an unclean stop (pid 1): disarmed, STANDBY"),
                        Event.critical("CRITICAL params.json damaged"))
    heartbeat = wire(M.MAVLink_heartbeat_message(M.MAV_TYPE_GCS, M.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3))
    service.handle(a, heartbeat, 0.0)
    service.handle(a, heartbeat, 1.0)
    assert a.texts() == ["Rebooted after an unclean stop (pid 1): disarmed, STANDBY",
                         "CRITICAL params.json damaged"], a.texts()
    severities = [m.severity for m in a.sent if m.get_type() == "STATUSTEXT"]
    assert severities[0] == M.MAV_SEVERITY_WARNING and severities[-1] == M.MAV_SEVERITY_CRITICAL
    assert not b.texts(), "the greeting goes to the link the GCS spoke on"
    service.handle(b, wire(M.MAVLink_param_request_list_message(1, 1)), 2.0)
    assert b.texts() == a.texts(), "PARAM_REQUEST_LIST brings the boot report, as ArduPilot's banner"
    assert len(a.texts()) == 2, "a second heartbeat on a greeted link sends nothing"


def test_a_param_set_is_saved_before_it_is_echoed(tmp_path, monkeypatch):
    service, (a, b) = make_service(tmp_path / "params.json")
    seen_at_save = []
    real = service_module.save_overrides

    def save(path, values):
        seen_at_save.append([m.get_type() for m in a.sent + b.sent])
        real(path, values)

    monkeypatch.setattr(service_module, "save_overrides", save)
    service.handle(a, wire(M.MAVLink_param_set_message(1, 1, b"CTL_EPS", 0.125, M.MAV_PARAM_TYPE_REAL32)), 0.0)
    assert seen_at_save == [[]], f"the echo went out before the value was saved: {seen_at_save}"
    assert [m.param_value for m in a.sent if m.get_type() == "PARAM_VALUE"] == [0.125]
    assert read_overrides(tmp_path / "params.json") == {"CTL_EPS": 0.125}


# -- nothing arms or flies by itself after a restart ------------------------------------------------------------------
def test_a_restart_with_a_stored_mission_stays_disarmed_in_standby(tmp_path):
    path = tmp_path / "mission.json"
    write_mission(path, square())
    controller_for = lambda c: TrackingController(c.controller)  # noqa: E731
    core = ControlCore(controller_for(CONFIG), None, CONFIG.controller.limits)

    class View:
        lockstep = False
        frame = None

        def link_age(self):
            return 0.0

        def state_age(self):
            return 0.0

    view = View()
    runner = MissionRunner(MissionStore(path), lambda: sup.envelope(), ORIGIN)
    events: list = []
    sup = Supervisor(core, view, CONFIG, runner, controller_for, events.append)
    runner.load()
    for k in range(50):
        view.frame = StateFrame(k * 10_000, 3, np.array([1.0, 2.0, 5.0]), np.array([1.0, 0.0, 0.0, 0.0]),
                                np.array([0.8, 0.0, 0.0]), np.zeros(3))
        sup.on_state(view.frame, new_epoch=False, gap=None if k == 0 else 0.01)
    assert len(runner.items) == 3 and not sup.armed and sup.mode is Mode.STANDBY and core.reference is None, \
        f"after a restart with a stored mission: armed {sup.armed}, mode {sup.mode.name}, events {events}"
