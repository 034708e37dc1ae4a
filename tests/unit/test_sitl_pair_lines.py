"""The launcher (auv_tools/sitl_pair.py) waits on the autopilot's own words without importing
it: the lines it matches are the ones the autopilot prints."""

from __future__ import annotations

from autopilot.runtime import app
from auv_tools import sitl_pair


def test_the_launcher_waits_on_the_lines_the_autopilot_prints():
    assert sitl_pair.WARMING_UP == app.WARMING_UP
    assert 'f"autopilot up: ' in open(app.__file__, encoding="utf-8").read()
    assert sitl_pair.AUTOPILOT_UP == "autopilot up:"
