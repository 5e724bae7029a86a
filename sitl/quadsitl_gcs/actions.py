"""MAVSDK action sequences the scripts share (take off, land)."""

from __future__ import annotations

import asyncio
import math
import time

import numpy as np

from . import trajectory


async def wait_armable(drone, timeout: float = 20.0) -> None:
    """MAVSDK's health: armable needs SYS_STATUS PREARM_CHECK (MAVLINK.md §1)."""
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    tel = TelemetryAsync(drone)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        h = await tel.health()
        if h.is_armable and h.is_local_position_ok:
            return
        await asyncio.sleep(0.3)
    raise TimeoutError(f"MAVSDK health not armable after {timeout:.0f} s: {h}")


async def takeoff(drone, v, alt: float, timeout: float = 60.0, log=print) -> None:
    """Arm and take off to `alt` m above home (MIS_TAKEOFF_ALT, PX4 style)."""
    from mavsdk.asyncio.plugins.action import ActionAsync

    act = ActionAsync(drone)
    await wait_armable(drone)
    await act.set_takeoff_altitude(float(alt))
    await act.arm()
    await act.takeoff()
    log(f"armed, taking off to {alt:.1f} m")
    deadline = time.monotonic() + timeout
    while True:
        v._check_daemon()
        p = v.position_enu()
        if p is not None and abs(p[2] - alt) < 0.15:
            break
        if time.monotonic() > deadline:
            raise TimeoutError(f"takeoff: altitude {p[2] if p is not None else '?'} after {timeout:.0f} s")
        await asyncio.sleep(0.1)


async def land(drone, v, timeout: float = 60.0, log=print) -> None:
    from mavsdk.asyncio.plugins.action import ActionAsync

    await ActionAsync(drone).land()
    deadline = time.monotonic() + timeout
    while v.armed:
        v._check_daemon()
        if time.monotonic() > deadline:
            raise TimeoutError("land: still armed")
        await asyncio.sleep(0.2)
    log("landed and disarmed")


async def goto_enu(drone, v, p_enu, yaw_enu: float, home, tol: float = 0.1, timeout: float = 120.0,
                   log=print) -> None:
    """Action.goto_location (DO_REPOSITION, the daemon's smooth trajectory)
    to a local ENU point, then 2 s of sim time to settle: how the scripts
    bring the vehicle onto r(0) before a trajectory starts."""
    from mavsdk.asyncio.plugins.action import ActionAsync

    p = np.asarray(p_enu, dtype=float)
    lat, lon, alt = trajectory.ned_to_global(p[1], p[0], -p[2], home)
    yaw_ned = math.degrees(float(trajectory.yaw_enu_to_ned(yaw_enu)))
    await ActionAsync(drone).goto_location(lat, lon, alt, yaw_ned)
    log(f"goto {tuple(round(float(c), 3) for c in p)} ENU, yaw {math.degrees(yaw_enu):.1f} deg")
    deadline = time.monotonic() + timeout
    while np.linalg.norm(v.position_enu() - p) > tol:
        v._check_daemon()
        if time.monotonic() > deadline:
            raise TimeoutError(f"goto {tuple(p)}: not reached")
        await asyncio.sleep(0.1)
    await asyncio.to_thread(v.wait_sim, 2.0)


async def follow_progress(mission_plugin, v, timeout: float, log=print) -> None:
    """subscribe_mission_progress until current == total, on a wall-clock
    deadline (a mission that stalls must fail the script, not hang it)."""
    async def follow():
        async for pr in mission_plugin.subscribe_mission_progress():
            log(f"  mission progress {pr.current}/{pr.total}")
            v._check_daemon()
            if pr.total and pr.current >= pr.total:
                return

    try:
        await asyncio.wait_for(follow(), timeout)
    except asyncio.TimeoutError:
        raise TimeoutError(f"mission not finished after {timeout:.0f} s; last STATUSTEXT: {v.last_text()}") from None
