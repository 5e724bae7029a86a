"""The client libraries against the built daemon: pymavlink and
MAVSDK-Python 4.x connect, arm, take off, switch modes, go to a point,
return and land, as their users write it (no helper in between, except the
daemon start/stop)."""

from __future__ import annotations

import asyncio
import math
import time

import pytest
from conftest import SPEED
from pymavlink import mavutil

from quadsitl_gcs.link import mavsdk_system
from quadsitl_gcs.trajectory import global_to_ned, ned_to_global

mavlink = mavutil.mavlink

# The paper's measurement (truth plus noise, no estimator) for the tests that
# check positions to decimetres: the daemon's default sensor suite puts the
# local position on a GPS whose slow error is about a metre.
PAPER = {"SIM_SENSORS": 0}


def _recv(m, mtype, timeout=5.0, cond=None):
    """recv_match until `mtype` (satisfying cond) or the wall-clock timeout."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        msg = m.recv_match(type=mtype, blocking=True, timeout=max(0.01, deadline - time.monotonic()))
        if msg is not None and msg.get_srcComponent() == 1 and (cond is None or cond(msg)):
            return msg
    raise AssertionError(f"no {mtype} within {timeout} s")


def _ack(m, command, timeout=3.0):
    return _recv(m, "COMMAND_ACK", timeout, lambda a: a.command == command)


def _gcs_heartbeat(m):
    m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def test_pymavlink_heartbeat_arm_takeoff_modes_land(daemon):
    # Decimetre checks of the local position: the paper's measurement (PAPER).
    d = daemon(params=PAPER)
    m = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    try:
        hb = m.wait_heartbeat(timeout=10)
        assert hb is not None, "no HEARTBEAT"
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
        # pymavlink keeps target_component 0 (broadcast), the daemon must accept it.
        assert m.target_system == d.sysid and hb.get_srcComponent() == 1
        assert m.mode_mapping() is not None and "MISSION" in m.mode_mapping()
        _gcs_heartbeat(m)

        # HEARTBEAT is on the wall clock (MAVLINK.md §4): 1 Hz whatever --speed.
        # Measured as the mean interval from the first to the last beat of a
        # 4.5 s window, not as a count: on a loaded machine a beat delayed
        # across the window's edge changes a count by one, while a delay only
        # moves the mean by delay / intervals. Beats that stop (fewer than 3),
        # or follow the sim clock (SPEED Hz), or come at 2 Hz still fail.
        stamps = []
        t0 = time.monotonic()
        while time.monotonic() - t0 < 4.5:
            hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
            if hb is not None and hb.get_srcComponent() == 1:
                stamps.append(time.monotonic())
        assert len(stamps) >= 3, f"{len(stamps)} heartbeats in 4.5 s wall at --speed {SPEED}"
        period = (stamps[-1] - stamps[0]) / (len(stamps) - 1)
        assert 1 / 1.2 < period < 1 / 0.8, f"heartbeat every {period:.3f} s wall at --speed {SPEED}"

        # Arm through pymavlink's own helper (a COMMAND_LONG 400, p1 = 1).
        deadline = time.monotonic() + 10
        while True:
            _gcs_heartbeat(m)
            m.arducopter_arm()
            ack = _ack(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM)
            if ack.result == mavlink.MAV_RESULT_ACCEPTED or time.monotonic() > deadline:
                break
            # Pre-arm checks may need the first sensor data. Read while
            # waiting: at sim-clock rates a client that sleeps overflows its
            # socket, and the next ACK is dropped.
            end = time.monotonic() + 0.5
            while time.monotonic() < end:
                m.recv_match(blocking=True, timeout=0.05)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED
        _recv(m, "HEARTBEAT", 3, lambda h: h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        assert m.motors_armed()

        # Takeoff with NaN altitude: MIS_TAKEOFF_ALT (2.5 m default).
        m.mav.command_long_send(m.target_system, m.target_component, mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                                math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert _ack(m, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
        lp = _recv(m, "LOCAL_POSITION_NED", 60 / SPEED + 10, lambda p: abs(p.z + 2.5) < 0.1)
        assert abs(lp.x) < 0.2 and abs(lp.y) < 0.2

        # PX4 mode names through pymavlink's set_mode (DO_SET_MODE), checked
        # in the next heartbeat as QGC and MAVSDK do.
        for name in ("POSCTL", "LOITER"):
            _gcs_heartbeat(m)
            m.set_mode(name)
            assert _ack(m, mavlink.MAV_CMD_DO_SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
            _recv(m, "HEARTBEAT", 3, lambda h: mavutil.interpret_px4_mode(h.base_mode, h.custom_mode) == name)
            assert m.flightmode == name

        # A refusal: an unknown command is UNSUPPORTED at once.
        m.mav.command_long_send(m.target_system, m.target_component, 31999, 0, 0, 0, 0, 0, 0, 0, 0)
        assert _ack(m, 31999).result == mavlink.MAV_RESULT_UNSUPPORTED

        m.set_mode("LAND")
        _recv(m, "HEARTBEAT", 60 / SPEED + 15,
              lambda h: not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        lp = _recv(m, "LOCAL_POSITION_NED", 3)
        assert abs(lp.z) < 0.1, f"disarmed at {-lp.z:.2f} m"
    finally:
        m.close()


def test_qgc_one_click_takeoff_from_disarmed(daemon):
    """QGC's PX4 plugin: NAV_TAKEOFF while disarmed, then arm once it is
    ACCEPTED (PX4 takes it as a switch to Takeoff mode); the vehicle climbs
    to MIS_TAKEOFF_ALT. A refused command still says why."""
    d = daemon()
    m = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    try:
        m.wait_heartbeat(timeout=10)
        m.mav.command_long_send(m.target_system, 1, mavlink.MAV_CMD_NAV_LAND, 0,
                                0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert _ack(m, mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_DENIED
        st = _recv(m, "STATUSTEXT", 3)
        assert st.text, "a DENIED command comes with a STATUSTEXT saying why"

        m.mav.command_long_send(m.target_system, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                                math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan)
        assert _ack(m, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
        # PX4 AUTO.TAKEOFF: main 4, sub 2, still disarmed.
        _recv(m, "HEARTBEAT", 5, lambda h: h.custom_mode == (4 << 16 | 2 << 24)
              and not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        m.mav.command_long_send(m.target_system, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                1, 0, 0, 0, 0, 0, 0)
        assert _ack(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
        _recv(m, "LOCAL_POSITION_NED", 20 / SPEED + 10, lambda p: abs(-p.z - 2.5) < 0.15)
    finally:
        m.close()


async def _wait_alt(tel, rel_alt, tol=0.15, timeout=60.0):
    deadline = time.monotonic() + timeout
    async for p in tel.subscribe_position():
        if abs(p.relative_altitude_m - rel_alt) < tol:
            return p
        if time.monotonic() > deadline:
            raise AssertionError(f"altitude {p.relative_altitude_m:.2f} m, wanted {rel_alt} m")


async def _wait_pos(tel, lat, lon, tol_m=0.3, timeout=60.0):
    deadline = time.monotonic() + timeout
    async for p in tel.subscribe_position():
        n, e, _ = global_to_ned(p.latitude_deg, p.longitude_deg, 0.0, (lat, lon, 0.0))
        if math.hypot(n, e) < tol_m:
            return p
        if time.monotonic() > deadline:
            raise AssertionError(f"still {math.hypot(n, e):.2f} m from the goal")


async def _wait_armed(tel, armed: bool, timeout=60.0):
    deadline = time.monotonic() + timeout
    async for a in tel.subscribe_armed():
        if a == armed:
            return
        if time.monotonic() > deadline:
            raise AssertionError(f"armed is still {a}")


@pytest.mark.xdist_group("instance-ports")  # free_instance() is not atomic
async def test_mavsdk_instance_ports_health_arm_takeoff_goto_rtl_params(daemon):
    """MAVSDK on `udpin://0.0.0.0:14540+N` of a daemon started with
    `--instance N` (the flag-free PX4 port scheme, shifted)."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    from quadsitl_gcs.daemon import free_instance

    n = free_instance()
    # Decimetre checks of the local position: the paper's measurement (PAPER).
    d = daemon(instance=n, params=PAPER)
    async with mavsdk_system(f"udpin://0.0.0.0:{14540 + n}") as drone:
        act, tel, par = ActionAsync(drone), TelemetryAsync(drone), ParamAsync(drone)
        deadline = time.monotonic() + 15
        while not await tel.health_all_ok():
            assert time.monotonic() < deadline, f"health not all OK: {await tel.health()}"
            await asyncio.sleep(0.3)

        # Parameters: get, set (echoed bit-identically, or MAVSDK would fail), get back.
        alt = await par.get_param_float("MIS_TAKEOFF_ALT")
        assert alt == pytest.approx(2.5)
        await par.set_param_float("MIS_TAKEOFF_ALT", 3.0)
        assert await par.get_param_float("MIS_TAKEOFF_ALT") == pytest.approx(3.0)
        assert await act.get_takeoff_altitude() == pytest.approx(3.0)
        assert d.sysid == 1 + n and await par.get_param_int("MAV_SYS_ID") == 1 + n

        await act.arm()
        await act.takeoff()
        await _wait_alt(tel, 3.0, timeout=60 / SPEED + 15)
        await act.hold()
        await asyncio.sleep(1.0)
        assert await tel.flight_mode() == FlightMode.HOLD
        p = await _wait_alt(tel, 3.0)

        home = await tel.home()
        lat, lon, _ = ned_to_global(3.0, 2.0, 0.0, (home.latitude_deg, home.longitude_deg, 0.0))
        await act.goto_location(lat, lon, home.absolute_altitude_m + 3.0, 0.0)
        await _wait_pos(tel, lat, lon, timeout=60 / SPEED + 15)

        await act.return_to_launch()
        await _wait_armed(tel, False, timeout=120 / SPEED + 20)
        p = await tel.position()
        n_, e_, _ = global_to_ned(p.latitude_deg, p.longitude_deg, 0.0,
                                  (home.latitude_deg, home.longitude_deg, 0.0))
        assert math.hypot(n_, e_) < 0.5 and abs(p.relative_altitude_m) < 0.2


async def test_mavsdk_takeoff_land(daemon):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    d = daemon()
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, tel = ActionAsync(drone), TelemetryAsync(drone)
        deadline = time.monotonic() + 15
        while not (await tel.health()).is_armable:
            assert time.monotonic() < deadline
            await asyncio.sleep(0.3)
        await act.arm()
        await act.takeoff()
        await _wait_alt(tel, 2.5, timeout=60 / SPEED + 15)
        # in_air comes from EXTENDED_SYS_STATE, streamed at 1 Hz wall: allow 3 s.
        await _wait_in_air(tel, True)
        await act.land()
        await _wait_armed(tel, False, timeout=60 / SPEED + 15)
        await _wait_in_air(tel, False)


async def _wait_in_air(tel, want: bool, timeout=3.0):
    deadline = time.monotonic() + timeout
    async for a in tel.subscribe_in_air():
        if a == want:
            return
        assert time.monotonic() < deadline, f"in_air still {a}"


@pytest.mark.xdist_group("instance-ports")  # free_instance() is not atomic
def test_pymavlink_udpout_to_the_daemons_local_ports(daemon):
    """How the README connects pymavlink while QGC holds 14550: send to the
    daemon's own GCS socket (18570+N) or API socket (14580+N); the daemon
    learns the peer from our heartbeat and answers on that socket."""
    from quadsitl_gcs.daemon import free_instance
    from quadsitl_gcs.link import Vehicle

    n = free_instance()
    d = daemon(instance=n)
    for port in (18570 + n, 14580 + n):
        with Vehicle(f"udpout:127.0.0.1:{port}", daemon=d) as v:
            hb = v.wait_heartbeat(10)
            assert v.target_system == 1 + n and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
            assert v.param_get("MIS_TAKEOFF_ALT")[0] == pytest.approx(2.5)
