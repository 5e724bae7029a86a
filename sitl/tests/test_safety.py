"""Failure injection and failsafes through MAVSDK-Python 4.x, the flow of
MAVSDK's official `failure_injection.py` (enable SYS_FAILURE_EN, arm, take
off, switch the GPS off; then the battery off), checked where its users
look: the failure plugin's result, `telemetry.status_text`,
`telemetry.battery`, the landing, and the flight record (`.tlog`)."""

from __future__ import annotations

import asyncio
import time

import pytest
from conftest import SPEED
from pymavlink import mavutil

from quadsitl_gcs.link import Vehicle, mavlink, mavsdk_system


async def _collect_texts(tel, out: list):
    async for s in tel.subscribe_status_text():
        out.append(s.text)


async def _wait_for(pred, what: str, timeout: float, seen=()):
    deadline = time.monotonic() + timeout
    while not pred():
        assert time.monotonic() < deadline, f"no {what} within {timeout:.0f} s; texts: {seen}"
        await asyncio.sleep(0.1)


def _tlog_texts(paths) -> list[str]:
    texts = []
    for p in paths:
        m = mavutil.mavlink_connection(str(p))
        while (msg := m.recv_match(type="STATUSTEXT")) is not None:
            texts.append(msg.text)
    return texts


async def test_mavsdk_gps_failure_is_gated_fires_the_failsafe_and_is_recorded(daemon):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.failure import FailureAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.failure import FailureError, FailureResult, FailureType, FailureUnit

    # Sensor failures act on the sensor models and the estimator.
    d = daemon(params={"SIM_SENSORS": 1})
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, tel, par, fail = (ActionAsync(drone), TelemetryAsync(drone),
                               ParamAsync(drone), FailureAsync(drone))
        texts: list[str] = []
        collector = asyncio.create_task(_collect_texts(tel, texts))
        await asyncio.sleep(0.5)  # let the subscription start
        try:
            deadline = time.monotonic() + 20
            while True:
                h = await tel.health()
                if h.is_global_position_ok and h.is_home_position_ok and h.is_armable:
                    break
                assert time.monotonic() < deadline, f"health: {h}"
                await asyncio.sleep(0.3)

            # SYS_FAILURE_EN is 0 by default: refused, by the daemon (DENIED)
            # or by MAVSDK itself, which reads the parameter first (DISABLED).
            assert await par.get_param_int("SYS_FAILURE_EN") == 0
            with pytest.raises(FailureError) as e:
                await fail.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            assert e.value.result in (FailureResult.DENIED, FailureResult.DISABLED)
            await par.set_param_int("SYS_FAILURE_EN", 1)
            # MAVSDK 4.1 reads SYS_FAILURE_EN when the plugin is created and
            # does not follow a change made through the param plugin: a new
            # plugin instance reads the enabled value.
            fail = FailureAsync(drone)
            # Not simulated: UNSUPPORTED, with the reason in a STATUSTEXT.
            with pytest.raises(FailureError) as e:
                await fail.inject(FailureUnit.SYSTEM_BATTERY, FailureType.STUCK, 0)
            assert e.value.result == FailureResult.UNSUPPORTED
            await _wait_for(lambda: any("battery stuck not simulated" in t for t in texts),
                            "reason for the unsupported injection", 5, texts)

            await act.arm()
            await act.takeoff()
            await _wait_for(lambda: "Takeoff complete" in texts, "takeoff", 60 / SPEED + 15, texts)

            await fail.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
            await _wait_for(lambda: "Failsafe: GPS lost, Land" in texts, "GPS-loss failsafe",
                            10 / SPEED + 5, texts)
            async for armed in tel.subscribe_armed():
                if not armed:
                    break
            assert "Failure injected: GPS off" in texts
            assert texts.index("Failure injected: GPS off") < texts.index("Failsafe: GPS lost, Land")
            await _wait_for(lambda: "Landed, disarmed" in texts, "auto-disarm text", 5, texts)
        finally:
            collector.cancel()
    # The flight record (armed to disarmed) holds the same story.
    await asyncio.sleep(0.5)
    recorded = _tlog_texts(d.records("*.tlog"))
    for want in ("Failure injected: GPS off", "Failsafe: GPS lost, Land"):
        assert want in recorded, f"{want!r} not in the tlog: {recorded}"


async def test_mavsdk_battery_off_reads_empty_and_the_battery_failsafe_lands(daemon):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.failure import FailureAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync
    from mavsdk.plugins.failure import FailureType, FailureUnit

    # Battery faults need no sensor models: the paper's measurement.
    d = daemon(params={"SIM_SENSORS": 0, "SYS_FAILURE_EN": 1, "COM_LOW_BAT_ACT": 3})
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, tel, fail = ActionAsync(drone), TelemetryAsync(drone), FailureAsync(drone)
        texts: list[str] = []
        collector = asyncio.create_task(_collect_texts(tel, texts))
        await asyncio.sleep(0.5)
        try:
            await act.arm()
            await act.takeoff()
            await _wait_for(lambda: "Takeoff complete" in texts, "takeoff", 60 / SPEED + 15, texts)
            async for b in tel.subscribe_battery():
                assert b.remaining_percent > 90, b
                break
            await fail.inject(FailureUnit.SYSTEM_BATTERY, FailureType.OFF, 0)
            await _wait_for(lambda: "Failsafe: Emergency battery (0% left), Land" in texts,
                            "battery failsafe", 5, texts)
            async for b in tel.subscribe_battery():
                if b.remaining_percent < 1:
                    break
            async for armed in tel.subscribe_armed():
                if not armed:
                    break
            assert texts.index("Failure injected: battery off") < texts.index(
                "Failsafe: Emergency battery (0% left), Land")
        finally:
            collector.cancel()
    await asyncio.sleep(0.5)
    recorded = _tlog_texts(d.records("*.tlog"))
    for want in ("Failure injected: battery off", "Failsafe: Emergency battery (0% left), Land"):
        assert want in recorded, f"{want!r} not in the tlog: {recorded}"


def test_no_gps_loss_is_reported_while_the_first_fix_is_acquired(daemon):
    """A client attached at start-up saw "GPS lost", then "GPS regained" 0.1 s
    later: between the estimator's alignment and its first fix. As PX4, no
    loss of a GPS never had. At speed 1, so that the alignment (about 1 s of
    sim time) comes after the client is listening."""
    d = daemon(speed=1, params={"SIM_SENSORS": 1})
    with Vehicle(d.gcs_pymavlink, daemon=d) as v:
        v.wait_heartbeat()
        horiz = mavlink.ESTIMATOR_POS_HORIZ_ABS
        v.wait_msg("ESTIMATOR_STATUS", timeout=15, cond=lambda m: m.flags & horiz)
        v.wait_sim(1.5)
        texts = [t for _, _, t in list(v.statustext)]
    assert not [t for t in texts if "GPS" in t], texts
