"""SITL tier: MAVSDK-Python 4.x (the native binding, from the test extra) against the simulated
vehicle: it must be seen as an autopilot (HEARTBEAT from component 1), stream telemetry, take a
`mission_raw` upload (it needs MISSION_REQUEST_INT), give the same items back on download,
and arm."""

from __future__ import annotations

import asyncio
import dataclasses
import math

import pytest

from autopilot.mission.items import MissionItem
from auv_tools import missions as mf
from ground_vehicle import REPO, GroundVehicle

from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
from mavsdk.asyncio.plugins.action import ActionAsync
from mavsdk.asyncio.plugins.mission_raw import MissionItem as RawItem, MissionRawAsync
from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

FIELDS = [f.name for f in dataclasses.fields(MissionItem)]


@pytest.fixture
def vehicle(tmp_path):
    v = GroundVehicle(tmp_path).start()
    yield v
    v.close()


async def first(stream, timeout: float, what: str, condition=lambda value: True):
    """The first value of an async generator meeting `condition`, closing the generator."""
    async def take():
        async for value in stream:
            if condition(value):
                return value
    try:
        return await asyncio.wait_for(take(), timeout)
    except asyncio.TimeoutError:
        raise AssertionError(f"MAVSDK: no {what} within {timeout:g} s") from None
    finally:
        await stream.aclose()


async def fly_with_mavsdk(url: str):
    items = mf.read_mission(REPO / "config" / "missions" / "box.toml")
    config = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(config) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=20.0)
        assert system is not None, "MAVSDK did not see an autopilot (HEARTBEAT from component 1) within 20 s"
        telemetry, mission, action = TelemetryAsync(system), MissionRawAsync(system), ActionAsync(system)

        pv = await first(telemetry.subscribe_position_velocity_ned(), 10, "LOCAL_POSITION_NED")
        ned = (pv.position.north_m, pv.position.east_m, pv.position.down_m)
        assert ned == pytest.approx((-20.0, 15.0, 10.0), abs=0.5), f"vehicle at {ned}; the calm scenario starts at (-20, 15, 10)"
        position = await first(telemetry.subscribe_position(), 10, "GLOBAL_POSITION_INT",
                               lambda p: math.isfinite(p.latitude_deg))
        north_deg = math.degrees(-20.0 / 6378137.0)
        assert position.latitude_deg == pytest.approx(43.5 + north_deg, abs=2e-6), position.latitude_deg
        assert position.relative_altitude_m == pytest.approx(-10.0, abs=0.5), "altitude must be −depth"
        assert await first(telemetry.subscribe_armed(), 10, "HEARTBEAT") is False

        # MAVSDK insists on exactly one item with current = 1 (CURRENT_INVALID otherwise)
        await mission.upload_mission([RawItem(**{**{f: getattr(item, f) for f in FIELDS}, "current": int(item.seq == 0)})
                                      for item in items])
        downloaded = await mission.download_mission()
        back = [MissionItem(**{f: getattr(m, f) for f in FIELDS}) for m in downloaded]
        diffs = mf.item_differences(items, back)
        assert not diffs, f"MAVSDK downloaded another mission than it uploaded: {diffs}"

        await action.arm()
        assert await first(telemetry.subscribe_armed(), 10, "armed HEARTBEAT", bool) is True
        await action.disarm()
        assert await first(telemetry.subscribe_armed(), 10, "disarmed HEARTBEAT", lambda a: not a) is False


def test_mavsdk_connects_streams_telemetry_round_trips_a_mission_and_arms(vehicle):
    url = f"udpin://127.0.0.1:{vehicle.gcs_port}"
    asyncio.run(asyncio.wait_for(fly_with_mavsdk(url), 120))
    assert vehicle.alive(), vehicle.tails()
