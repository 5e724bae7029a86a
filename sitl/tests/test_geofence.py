"""Geofence and rally points (issue 13 item 3) with the real clients:

- MAVSDK 4.x Geofence plugin: upload (with MAVSDK's zero "no circle", as
  its official geofence.py example sends it), download, a goto outside
  refused, and an offboard velocity stream out of the inclusion polygon
  stopped by GF_ACTION=2 (Hold) inside it, with the failsafe STATUSTEXT.
- MAVSDK MissionRaw: a QGC .plan with rally points imported and uploaded
  (the official mission_import.py flow), rally points downloaded back, and
  RTL landing at the nearest rally point.
- pymavlink: `quadsitl run --mission FILE.plan` preloads the plan's
  geoFence; a mission across its exclusion zone is refused with
  MAV_MISSION_INVALID and a STATUSTEXT naming the item.
"""

from __future__ import annotations

import asyncio
import json
import math
import time

from conftest import SPEED

from quadsitl_gcs.link import Vehicle, mavlink, mavsdk_system
from quadsitl_gcs.trajectory import ned_to_global

# PX4 SITL's default home, the daemon's.
HOME = (47.397742, 8.545594, 488.0)
NAV_ACC_RAD = 0.3


def _local(lat, lon, home):
    """(east, north) m of a point from home (small distances)."""
    r = 6378137.0
    return (math.radians(lon - home[1]) * r * math.cos(math.radians(home[0])),
            math.radians(lat - home[0]) * r)


async def _airborne(drone, alt=4.0):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    act, tel = ActionAsync(drone), TelemetryAsync(drone)
    deadline = time.monotonic() + 20
    while not (await tel.health()).is_armable:
        assert time.monotonic() < deadline, "never armable"
        await asyncio.sleep(0.3)
    await act.set_takeoff_altitude(alt)
    await act.arm()
    await act.takeoff()
    deadline = time.monotonic() + 40 / SPEED + 15
    async for p in tel.subscribe_position():
        if abs(p.relative_altitude_m - alt) < 0.2:
            return act, tel
        assert time.monotonic() < deadline, "takeoff: altitude not reached"


def _texts(v):
    return [t for _, _, t in v.statustext]


async def test_mavsdk_geofence_upload_download_refused_goto_and_offboard_breach_holds(daemon):
    from mavsdk.asyncio.plugins.action import ActionError
    from mavsdk.asyncio.plugins.geofence import Circle, FenceType, GeofenceAsync, GeofenceData, Point, Polygon
    from mavsdk.asyncio.plugins.offboard import OffboardAsync, VelocityNedYaw

    d = daemon()
    # Half side 0.0001° as geofence.py: about 11 m north-south, 7.5 m east-west.
    lat, lon = HOME[0], HOME[1]
    pts = [Point(lat - 1e-4, lon - 1e-4), Point(lat + 1e-4, lon - 1e-4),
           Point(lat + 1e-4, lon + 1e-4), Point(lat - 1e-4, lon + 1e-4)]
    with Vehicle(d.gcs_pymavlink, speed_hint=SPEED, daemon=d) as v:
        v.wait_heartbeat()
        async with mavsdk_system(d.api_mavsdk) as drone:
            gf = GeofenceAsync(drone)
            # (MAVSDK 4 refuses geofence.py's zero circle on the client side
            # as INVALID_ARGUMENT; the 3.x example that sends it is run
            # against the daemon as documented in docs/daemon.md.)
            data = GeofenceData([Polygon(pts, FenceType.INCLUSION)],
                                [Circle(Point(lat + 1e-3, lon), 10.0, FenceType.EXCLUSION)])
            await gf.upload_geofence(data)
            back = await gf.download_geofence()
            got = [(round(p.latitude_deg, 7), round(p.longitude_deg, 7)) for p in back.polygons[0].points]
            assert got == [(round(p.latitude_deg, 7), round(p.longitude_deg, 7)) for p in pts]
            assert back.polygons[0].fence_type == FenceType.INCLUSION
            assert back.circles[0].fence_type == FenceType.EXCLUSION and back.circles[0].radius == 10.0
            act, tel = await _airborne(drone)
            # A goto outside the fence is refused (PX4's navigator does too).
            far = ned_to_global(0.0, 30.0, 0.0, HOME)
            try:
                await act.goto_location(far[0], far[1], HOME[2] + 4.0, float("nan"))
                raise AssertionError("goto outside the fence accepted")
            except ActionError:
                pass
            v.wait(lambda: any("outside the geofence" in t for t in _texts(v)), 3, "the refusal")
            # Offboard east at 3 m/s: the breach action stops it inside.
            off = OffboardAsync(drone)
            await off.set_velocity_ned(VelocityNedYaw(0.0, 3.0, 0.0, 90.0))
            await off.start()
            deadline = time.monotonic() + 20 / SPEED + 10
            while not any("fence breach" in t for t in _texts(v)):
                assert time.monotonic() < deadline, f"no breach: {_texts(v)}"
                await asyncio.sleep(0.1)
            v.wait_sim(6.0)
            assert v.mode == "LOITER", v.mode  # PX4's AUTO.LOITER: Hold
            east_limit = _local(lat, lon + 1e-4, HOME)[0]
            worst = max(s.pos[0] for s in v.samples) - east_limit
            print(f"offboard east at 3 m/s: farthest {worst:+.2f} m beyond the fence (estimate)")
            assert worst <= NAV_ACC_RAD + 1.0, worst
            crit = [t for t in _texts(v) if t.startswith("Failsafe: fence breach")]
            assert crit and "Hold" in crit[0], crit


def _plan(path, home, items, rally, fence=None):
    doc = {
        "fileType": "Plan", "version": 1, "groundStation": "QGroundControl",
        "mission": {"version": 2, "firmwareType": 12, "vehicleType": 2, "cruiseSpeed": 15,
                    "hoverSpeed": 5, "plannedHomePosition": list(home), "items": items},
        "geoFence": fence or {"version": 2, "polygons": [], "circles": []},
        "rallyPoints": {"version": 2, "points": rally},
    }
    path.write_text(json.dumps(doc))
    return path


def _item(seq, command, lat=0.0, lon=0.0, alt=0.0, frame=3):
    return {"type": "SimpleItem", "autoContinue": True, "command": command, "doJumpId": seq + 1,
            "frame": frame, "params": [0, 0, 0, None, lat, lon, alt]}


async def test_mission_import_with_rally_points_and_rtl_lands_at_the_nearest(daemon, tmp_path):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    rally_pt = ned_to_global(12.0, 0.0, 0.0, HOME)
    far_pt = ned_to_global(-80.0, 0.0, 0.0, HOME)
    wp = ned_to_global(8.0, 0.0, 0.0, HOME)
    plan = _plan(tmp_path / "rally.plan", HOME,
                 [_item(0, 22, HOME[0], HOME[1], 4.0), _item(1, 16, wp[0], wp[1], 4.0)],
                 [[rally_pt[0], rally_pt[1], 0.0], [far_pt[0], far_pt[1], 0.0]])
    d = daemon()
    with Vehicle(d.gcs_pymavlink, speed_hint=SPEED, daemon=d) as v:
        v.wait_heartbeat()
        async with mavsdk_system(d.api_mavsdk) as drone:
            mr = MissionRawAsync(drone)
            out = await mr.import_qgroundcontrol_mission(str(plan))
            assert len(out.mission_items) == 2 and len(out.rally_items) == 2
            await mr.upload_mission(list(out.mission_items))
            await mr.upload_rally_points(list(out.rally_items))
            back = await mr.download_rallypoints()
            assert [(i.x, i.y) for i in back] == [(i.x, i.y) for i in out.rally_items]
            await _airborne(drone)
            act = ActionAsync(drone)
            await act.goto_location(wp[0], wp[1], HOME[2] + 4.0, float("nan"))
            v.wait_sim(8.0)
            await act.return_to_launch()
            deadline = time.monotonic() + 60 / SPEED + 15
            while v.armed:
                assert time.monotonic() < deadline, f"RTL did not land: {_texts(v)}"
                await asyncio.sleep(0.2)
            e, n, _ = v.position_enu()
            print(f"RTL landed at ({e:.2f}, {n:.2f}) m; rally point at (0, 12) m")
            assert math.hypot(e, n - 12.0) < 1.0, (e, n, _texts(v))
            assert "RTL: landing at rally point 0" in _texts(v), _texts(v)


def test_preloaded_plan_fence_refuses_a_crossing_mission_with_pymavlink(daemon, tmp_path):
    excl = ned_to_global(0.0, 20.0, 0.0, HOME)
    fence = {"version": 2, "polygons": [],
             "circles": [{"version": 1, "inclusion": False,
                          "circle": {"center": [excl[0], excl[1]], "radius": 5.0}}]}
    plan = _plan(tmp_path / "fenced.plan", HOME, [_item(0, 22, HOME[0], HOME[1], 4.0)], [], fence)
    d = daemon(mission=plan)
    with Vehicle(d.gcs_pymavlink, speed_hint=SPEED, daemon=d) as v:
        v.wait_heartbeat()
        sysid = v.target_system or 1
        v.send("mission_request_list_send", sysid, 1, mavlink.MAV_MISSION_TYPE_FENCE)
        c = v.wait(lambda: v.latest.get("MISSION_COUNT"), 5, "MISSION_COUNT of the fence")
        assert c.mission_type == mavlink.MAV_MISSION_TYPE_FENCE and c.count == 1, c
        # Takeoff, then a waypoint 40 m east: through the exclusion circle.
        target = ned_to_global(0.0, 40.0, 0.0, HOME)
        items = [(mavlink.MAV_CMD_NAV_TAKEOFF, int(HOME[0] * 1e7), int(HOME[1] * 1e7)), (mavlink.MAV_CMD_NAV_WAYPOINT,
                                                     int(target[0] * 1e7), int(target[1] * 1e7))]
        v.send("mission_count_send", sysid, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        for seq, (cmd, x, y) in enumerate(items):
            v.wait(lambda s=seq: (r := v.latest.get("MISSION_REQUEST_INT")) and r.seq == s, 5,
                   f"MISSION_REQUEST_INT {seq}")
            v.send("mission_item_int_send", sysid, 1, seq, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                   cmd, 0, 1, 0, 0, 0, math.nan, x, y, 4.0, mavlink.MAV_MISSION_TYPE_MISSION)
        ack = v.wait(lambda: v.latest.get("MISSION_ACK"), 5, "MISSION_ACK")
        assert ack.type == mavlink.MAV_MISSION_INVALID, ack
        # Long texts come in 50-character chunks (STATUSTEXT id/chunk_seq).
        v.wait(lambda: "Mission refused: item 1: path violates the geofence: in exclusion item 0"
               in "".join(_texts(v)), 3, "the refusal STATUSTEXT")
