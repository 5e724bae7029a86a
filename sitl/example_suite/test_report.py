"""The fixture's promise to a failing test: the report carries the flight
record. An inner pytest session (pytester) arms the vehicle and fails; its
output must show the record section, the CSV of the flight, and the JUnit
XML the record's paths."""

from __future__ import annotations


ARM_AND_FAIL = r'''
import asyncio
import time


async def arm(url):
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        drone = await sdk.first_autopilot(timeout_s=20)
        tel = TelemetryAsync(drone)
        deadline = time.monotonic() + 60
        while not (await tel.health()).is_armable:
            assert time.monotonic() < deadline
            await asyncio.sleep(0.2)
        await ActionAsync(drone).arm()
        async for armed in tel.subscribe_armed():
            if armed:
                return


def test_fails_while_armed(quadsitl_vehicle):
    asyncio.run(arm(quadsitl_vehicle.mavsdk_url))
    time.sleep(0.5)
    assert False, "the mission script under test went wrong"


def test_passes(quadsitl_vehicle):
    assert quadsitl_vehicle.alive()
'''


def test_failing_test_report_has_the_flight_record(pytester):
    pytester.makepyfile(test_inner=ARM_AND_FAIL)
    xml = pytester.path / "junit.xml"
    result = pytester.runpytest_subprocess("--quadsitl-speed", "5", f"--junitxml={xml}")
    result.assert_outcomes(passed=1, failed=1)
    out = result.stdout.str()
    assert "quadsitl flight record" in out, out
    # The record section lists both files and ends with the CSV's rows.
    assert ".tlog (" in out and ".csv (" in out, out
    assert "--- end of " in out, out
    # Only the failing test gets the section.
    assert out.count("quadsitl flight record") == 1, out
    junit = xml.read_text()
    assert 'name="quadsitl_record"' in junit and ".tlog" in junit, junit
