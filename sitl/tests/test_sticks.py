"""Stick flying, offboard attitude and follow-me through the real clients:
a pymavlink pilot flies a 10 m square on MANUAL_CONTROL alone and comes
back within 0.5 m, then lets go of the sticks (PX4's RC-loss failsafe);
MAVSDK-Python 4.x flies offboard attitude and body rates, Follow Me with
its `set_config`, and its `manual_control` plugin in Position mode (the
flows of MAVSDK-Python's `offboard_attitude.py`, `follow_me_example.py`
and `manual_control.py`)."""

from __future__ import annotations

import asyncio
import math
import time

from pymavlink import mavutil

from quadsitl_gcs.link import mavsdk_system
from quadsitl_gcs.trajectory import global_to_ned, ned_to_global

mavlink = mavutil.mavlink

# Sticks are sent at 25 Hz wall; at this sim/wall factor that is 12.5 Hz of
# sim time, well inside COM_RC_LOSS_T (0.5 s) even on a loaded machine.
STICK_SPEED = 2.0
PX4_RTL = 4 << 16 | 5 << 24
PX4_POSCTL = 3 << 16


class Pilot:
    """A pymavlink 'joystick': MANUAL_CONTROL at 25 Hz wall, a GCS
    heartbeat every second, and the latest telemetry kept."""

    def __init__(self, m, speed):
        self.m, self.speed = m, speed
        self.pos = None
        self.sim_t = None  # the vehicle's clock, s: the last LOCAL_POSITION_NED's time_boot_ms
        self.texts: list[str] = []
        self.custom_mode = None
        self._hb = 0.0

    def _drain(self):
        while (msg := self.m.recv_match(blocking=False)) is not None:
            if msg.get_srcComponent() != 1:
                continue
            t = msg.get_type()
            if t == "LOCAL_POSITION_NED":
                self.pos = (msg.x, msg.y, msg.z)
                self.sim_t = msg.time_boot_ms / 1e3
            elif t == "STATUSTEXT":
                self.texts.append(msg.text)
            elif t == "HEARTBEAT":
                self.custom_mode = msg.custom_mode

    def fly(self, sim_s, x=0, y=0, z=500, r=0, send=True):
        """Holds the sticks (MANUAL_CONTROL axes) for `sim_s` of sim time,
        by the vehicle's clock once telemetry is in: a loaded machine then
        lengthens a leg by how late the pilot sees it end, not by how late
        its loop wakes up, and sim time the daemon gives up (an overrun)
        does not shorten it. Before any telemetry, by wall time."""
        self._drain()
        start = self.sim_t
        end = time.monotonic() + sim_s / self.speed
        # If telemetry stops, the leg still ends (the RC-loss test sends none).
        give_up = time.monotonic() + 3 * sim_s / self.speed + 2.0
        tick = time.monotonic()
        while True:
            now = time.monotonic()
            if (now >= end if start is None else self.sim_t - start >= sim_s) or now >= give_up:
                break
            if now - self._hb >= 1.0:
                self.m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
                self._hb = now
            if send:
                self.m.mav.manual_control_send(self.m.target_system, x, y, z, r, 0)
            self._drain()
            tick += 0.04
            time.sleep(max(0.0, min(tick, end) - time.monotonic()))
        self._drain()

    def command(self, cmd, *p):
        self.m.mav.command_long_send(self.m.target_system, 1, cmd, 0, *p)
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            a = self.m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.05)
            self.m.mav.manual_control_send(self.m.target_system, 0, 0, 500, 0, 0)
            if a is not None and a.command == cmd:
                return a.result
        raise AssertionError(f"no COMMAND_ACK for {cmd}")


def test_pymavlink_flies_a_10_m_square_on_manual_control_and_rc_loss_returns(priority, daemon):
    # Full stick = 2 m/s (MPC_VEL_MANUAL), so 5 s of full stick is 10 m.
    # Latency-bound (conftest `priority`): a leg lasts as long as the pilot's
    # loop takes to centre the sticks; in the six-worker suite without the
    # priority one leg came out 12.0 m long.
    d = daemon(speed=STICK_SPEED, params={"MPC_VEL_MANUAL": 2.0})
    m = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    try:
        assert m.wait_heartbeat(timeout=10) is not None
        p = Pilot(m, STICK_SPEED)
        p.fly(1.0)
        assert p.command(mavlink.MAV_CMD_DO_SET_MODE, 1, 3, 0, 0, 0, 0, 0) == mavlink.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 15
        while p.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1, 0, 0, 0, 0, 0, 0) != mavlink.MAV_RESULT_ACCEPTED:
            assert time.monotonic() < deadline, "arming refused"
            p.fly(1.0)
        # Throttle up lifts off (no takeoff command), then centred holds.
        p.fly(2.5, z=1000)
        p.fly(3.0)
        assert p.pos is not None and -p.pos[2] > 2.0, f"lifted off on the throttle: {p.pos}"
        assert p.custom_mode == PX4_POSCTL
        start = p.pos
        corners = []
        # NED: the vehicle faces east after takeoff, so forward is east (+y).
        for x, y in ((1000, 0), (0, 1000), (-1000, 0), (0, -1000)):
            p.fly(5.0, x=x, y=y)
            p.fly(4.0)
            corners.append(tuple(a - b for a, b in zip(p.pos, start)))
        n1, e1, _ = corners[0]
        assert abs(e1 - 10.0) < 1.5 and abs(n1) < 0.5, f"first leg 10 m east: {corners[0]}"
        n2, _, _ = corners[1]
        assert abs(n2 + 10.0) < 1.5, f"second leg 10 m south (right): {corners[1]}"
        back = math.dist(p.pos, start)
        print(f"square on sticks: back within {back:.3f} m; corners {corners}")
        assert back < 0.5, f"came back within {back:.2f} m"

        # The pilot lets go: COM_RC_LOSS_T later, NAV_RCL_ACT 2 = Return.
        p.fly(3.0, send=False)
        assert any("manual control lost" in t for t in p.texts), p.texts
        assert p.custom_mode == PX4_RTL, hex(p.custom_mode)
    finally:
        m.close()


async def _health_ok(tel, timeout=15.0):
    deadline = time.monotonic() + timeout
    while not await tel.health_all_ok():
        assert time.monotonic() < deadline, f"health not all OK: {await tel.health()}"
        await asyncio.sleep(0.3)


async def _wait(cond, timeout, what):
    deadline = time.monotonic() + timeout
    while True:
        v = await cond()
        if v:
            return v
        assert time.monotonic() < deadline, what
        await asyncio.sleep(0.1)


async def test_mavsdk_offboard_attitude_and_attitude_rate(daemon):
    """`offboard_attitude.py`'s flow: an attitude setpoint before start()
    (offboard start must be accepted), then roll and yaw-rate commands that
    the attitude law flies."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.offboard import Attitude, AttitudeRate, OffboardAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    from conftest import SPEED

    d = daemon()
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, off, tel = ActionAsync(drone), OffboardAsync(drone), TelemetryAsync(drone)
        await _health_ok(tel)
        await act.set_takeoff_altitude(15.0)
        await act.arm()
        await act.takeoff()
        await _wait(lambda: _rel_alt_above(tel, 14.5), 60 / SPEED + 15, "takeoff")
        # Hover thrust of the OS4 model: m g / (4 b Ω_max²) = 0.47.
        await off.set_attitude(Attitude(0.0, 0.0, 0.0, 0.47))
        await off.start()
        assert await tel.flight_mode() == FlightMode.OFFBOARD or await _wait(
            lambda: _mode_is(tel, FlightMode.OFFBOARD), 3, "offboard mode")
        await off.set_attitude(Attitude(20.0, 0.0, 90.0, 0.50))

        async def rolled():
            e = await tel.attitude_euler()
            return abs(e.roll_deg - 20.0) < 3.0 and abs(e.yaw_deg - 90.0) < 5.0

        await _wait(rolled, 10, "roll 20 deg, heading 90 deg flown")
        await off.set_attitude(Attitude(0.0, 0.0, 90.0, 0.47))
        await asyncio.sleep(2.0 / SPEED + 0.5)
        await off.set_attitude_rate(AttitudeRate(0.0, 0.0, 30.0, 0.47))
        await asyncio.sleep(2.0 / SPEED + 0.5)
        # Sum the wrapped heading steps over a second of wall time.
        y_prev, t0 = (await tel.attitude_euler()).yaw_deg, time.monotonic()
        turned = 0.0
        while time.monotonic() - t0 < 1.0:
            await asyncio.sleep(0.1)
            y = (await tel.attitude_euler()).yaw_deg
            turned += (y - y_prev + 180.0) % 360.0 - 180.0
            y_prev = y
        # 30 deg/s of sim time at SPEED sim seconds per wall second.
        rate = turned / ((time.monotonic() - t0) * SPEED)
        assert 25.0 < rate < 35.0, f"yaw rate {rate:.1f} deg/s (turned {turned:.0f} deg)"
        await off.stop()
        await act.land()


async def _rel_alt_above(tel, h):
    return (await tel.position()).relative_altitude_m > h


async def _mode_is(tel, mode):
    return await tel.flight_mode() == mode


async def test_mavsdk_follow_me_and_manual_control(daemon):
    """`follow_me_example.py`'s flow (set_config writes FLW_TGT_*, start()
    before any target, then targets), and `manual_control.py`'s (inputs
    before start_position_control, then sticks move the vehicle)."""
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.follow_me import Config, FollowMeAsync, TargetLocation
    from mavsdk.asyncio.plugins.manual_control import ManualControlAsync
    from mavsdk.asyncio.plugins.param import ParamAsync
    from mavsdk.asyncio.plugins.telemetry import FlightMode, TelemetryAsync

    d = daemon(speed=STICK_SPEED)
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, tel = ActionAsync(drone), TelemetryAsync(drone)
        fm, mc, par = FollowMeAsync(drone), ManualControlAsync(drone), ParamAsync(drone)
        await _health_ok(tel)
        await act.arm()
        await fm.set_config(Config(10.0, 4.0, 0.05, Config.FollowAltitudeMode.CONSTANT, 5.0, 90.0))
        assert await par.get_param_float("FLW_TGT_HT") == 10.0
        assert await par.get_param_float("FLW_TGT_FA") == 90.0
        assert await par.get_param_int("FLW_TGT_ALT_M") == 0
        await act.takeoff()
        await _wait(lambda: _rel_alt_above(tel, 2.3), 30, "takeoff")
        await fm.start()
        await _wait(lambda: _mode_is(tel, FlightMode.FOLLOW_ME), 3, "Follow Me mode")
        home = await tel.home()
        origin = (home.latitude_deg, home.longitude_deg, 0.0)
        # A target standing 15 m north of home: with angle 90 (its right) and
        # no course yet, the station is 4 m from it on the line from the
        # vehicle, turned 90 deg clockwise; 10 m up.
        lat, lon, _ = ned_to_global(15.0, 0.0, 0.0, origin)
        tgt = TargetLocation(lat, lon, home.absolute_altitude_m, 0.0, 0.0, 0.0)
        deadline = time.monotonic() + 40 / STICK_SPEED + 10
        while True:
            await fm.set_target_location(tgt)
            await asyncio.sleep(0.2)
            p = await tel.position()
            n, e, _ = global_to_ned(p.latitude_deg, p.longitude_deg, 0.0, origin)
            dist = math.hypot(n - 15.0, e)
            if abs(dist - 4.0) < 0.3 and e > 3.5 and abs(p.relative_altitude_m - 10.0) < 0.3:
                break
            assert time.monotonic() < deadline, f"station not reached: {n:.1f} {e:.1f} {p.relative_altitude_m:.1f}"
        await fm.stop()
        await _wait(lambda: _mode_is(tel, FlightMode.HOLD), 3, "Hold after follow me")

        # manual_control.py: inputs first, then Position mode, then sticks.
        await mc.set_manual_control_input(0.0, 0.0, 0.5, 0.0)
        await mc.start_position_control()
        await _wait(lambda: _mode_is(tel, FlightMode.POSCTL), 3, "Position mode")
        p0 = await tel.position_velocity_ned()
        t_end = time.monotonic() + 3.0
        while time.monotonic() < t_end:
            # Full throttle: climb at MPC_Z_VEL_MAX_UP.
            await mc.set_manual_control_input(0.0, 0.0, 1.0, 0.0)
            await asyncio.sleep(0.05)
        p1 = await tel.position_velocity_ned()
        assert p1.position.down_m < p0.position.down_m - 3.0, f"{p0.position} -> {p1.position}"
        assert await tel.flight_mode() == FlightMode.POSCTL
        await act.land()
