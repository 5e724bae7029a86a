"""A MAVSDK mission flown on the `quadsitl_vehicle` fixture: wait until
armable, upload three waypoints, arm, start, follow the progress to the end,
land where the mission ends and see the flight record written."""

from __future__ import annotations

import asyncio
import math
import time

EARTH_R = 6_378_137.0


def offset(lat: float, lon: float, north_m: float, east_m: float) -> tuple[float, float]:
    """Latitude and longitude `north_m`, `east_m` away (flat earth, metres)."""
    dlat = math.degrees(north_m / EARTH_R)
    dlon = math.degrees(east_m / (EARTH_R * math.cos(math.radians(lat))))
    return lat + dlat, lon + dlon


async def fly_mission(url: str, wall_timeout_s: float) -> list[tuple[int, int]]:
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    deadline = time.monotonic() + wall_timeout_s
    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        drone = await sdk.first_autopilot(timeout_s=20)
        assert drone is not None, f"no autopilot on {url}"
        tel, act, mis = TelemetryAsync(drone), ActionAsync(drone), MissionAsync(drone)
        # Armable once the estimator has converged (SIM_SENSORS=1): polled,
        # not slept for.
        while not (await tel.health()).is_armable:
            assert time.monotonic() < deadline, "never armable"
            await asyncio.sleep(0.2)
        home = await tel.home()
        items = []
        for north, east in [(4.0, 0.0), (4.0, 4.0), (0.0, 4.0)]:
            lat, lon = offset(home.latitude_deg, home.longitude_deg, north, east)
            items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=3.0,
                                     speed_m_s=2.0, is_fly_through=False, acceptance_radius_m=0.5,
                                     yaw_deg=float("nan"), loiter_time_s=0.0))
        await mis.upload_mission(MissionPlan(items))
        await act.arm()
        await mis.start_mission()
        seen = []
        async for pr in mis.subscribe_mission_progress():
            seen.append((pr.current, pr.total))
            if pr.total and pr.current >= pr.total:
                break
            assert time.monotonic() < deadline, f"mission not finished: {seen}"
        assert await mis.is_mission_finished()
        pos = await tel.position()
        lat, lon = offset(home.latitude_deg, home.longitude_deg, 0.0, 4.0)
        north_err = math.radians(pos.latitude_deg - lat) * EARTH_R
        east_err = math.radians(pos.longitude_deg - lon) * EARTH_R * math.cos(math.radians(lat))
        assert math.hypot(north_err, east_err) < 1.0, (north_err, east_err)
        assert abs(pos.relative_altitude_m - 3.0) < 0.5, pos.relative_altitude_m
        await act.land()
        async for armed in tel.subscribe_armed():
            if not armed:
                break
            assert time.monotonic() < deadline, "never disarmed after landing"
        return seen


def test_mavsdk_mission_to_the_end(quadsitl_vehicle):
    seen = asyncio.run(fly_mission(quadsitl_vehicle.mavsdk_url, wall_timeout_s=120))
    assert seen[-1] == (3, 3), seen
    quadsitl_vehicle.stop()
    names = [p.suffix for p in quadsitl_vehicle.records()]
    assert ".tlog" in names and ".csv" in names, quadsitl_vehicle.records()
