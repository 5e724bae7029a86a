#!/usr/bin/env python3
"""The paper's circle flight with MAVSDK (Table 3, Fig. 10): radius 4 m
around home at 5 m, 0.1 rad/s (0.4 m/s), yaw 0.1 rad, with +20 % uncertainty
(SIM_UNC_PCT = 20) and white noise of variance 0.001 on every measured state
(SIM_NOISE_VAR), both set over the parameter protocol.

    python sitl/fly_circle.py [--method mission|orbit|offboard] [--connect URL]
                              [--speed X] [--json FILE] [--scenario circle|circle-quiet]

--method mission   a mission: waypoint at the circle's entry, DO_CHANGE_SPEED
                   0.4 m/s, NAV_LOITER_TURNS 1 turn radius 4 m (mission_raw)
--method orbit     Action.do_orbit (MAV_CMD_DO_ORBIT) from the entry point
--method offboard  the time-indexed reference x = 4 cos(0.1 t), y = 4 sin(0.1 t)
                   streamed with velocity and acceleration feed-forward

The error is measured from LOCAL_POSITION_NED after the 10 s transient. The
daemon's telemetry is the *measured* state (what the controller sees), so with
SIM_NOISE_VAR = 0.001 it carries white noise of sigma = 3.2 cm per axis: the
JSON gives that noise floor and a 1 s moving-average error next to the raw
one. For
offboard it is the distance to r(t); for mission and orbit, where the vehicle's
phase on the circle is its own, it is the distance to the circle itself
(radial and vertical error), which is what those commands promise.
"""

from __future__ import annotations

import asyncio
import math
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs import actions, metrics, offboard, session, trajectory  # noqa: E402
from quadsitl_gcs.link import mavlink  # noqa: E402

RADIUS = 4.0
SPEED = 0.4  # m/s: 0.1 rad/s on 4 m
# Sign per common.xml (DO_ORBIT p1, NAV_LOITER_TURNS p3): negative = counter-
# clockwise seen from above, the paper's direction (x = 4 cos, y = 4 sin, ENU).
SIGNED_RADIUS = -RADIUS
LAP_S = 2 * math.pi * RADIUS / SPEED


def circle_tracking(v, sc, t_start, t_end, method, transient):
    s = [x for x in v.samples if t_start <= x.t <= t_end]
    t = np.array([x.t - t_start for x in s])
    pos = np.array([x.pos for x in s])
    z = float(sc.pos_enu(0.0)[2])
    err = metrics.circle_error(pos, (0.0, 0.0), RADIUS, z)
    tw, ew = metrics.window(t, err, transient)
    # A circle's radial + vertical error, averaged over 1 s (noise / ~3.5).
    d = pos.copy()
    rxy = np.linalg.norm(d[:, :2], axis=1, keepdims=True)
    nearest = np.hstack([d[:, :2] / np.maximum(rxy, 1e-9) * RADIUS, np.full((len(d), 1), z)])
    smooth = metrics.window(*metrics.smoothed_error(t, pos, nearest), transient)[1]
    return metrics.Tracking(
        script="fly_circle", metric=f"distance to the circle r = {RADIUS} m at z = {z} m ({method})",
        samples=int(tw.size), window_s=[float(tw[0]), float(tw[-1])] if tw.size else [0.0, 0.0],
        pos_rms_m=metrics.rms(ew), pos_max_m=float(ew.max()) if ew.size else math.nan,
        speed=v.clock.rate(),
        extra={"method": method, "circle_s": float(t_end - t_start), "smoothed_rms_m": metrics.rms(smooth),
               "t_of_max_s": float(tw[np.argmax(ew)]) if ew.size else None,
               # The injected measurement noise alone gives this RMS on the
               # radial + vertical distance (2 axes of sigma^2 = SIM_NOISE_VAR).
               "noise_floor_rms_m": math.sqrt(2 * sc.params.get("SIM_NOISE_VAR", 0.0))},
    )


async def fly_orbit(drone, v, sc, home, args, log):
    from mavsdk.asyncio.plugins.action import ActionAsync, OrbitYawBehavior

    await actions.goto_enu(drone, v, sc.pos_enu(0.0), float(sc.yaw_enu(0.0)), home, log=log)
    t0 = v.sim_time()
    await ActionAsync(drone).do_orbit(SIGNED_RADIUS, SPEED, OrbitYawBehavior.HOLD_INITIAL_HEADING,
                                      home[0], home[1], home[2] + float(sc.pos_enu(0.0)[2]))
    log(f"orbit r = {RADIUS} m at {SPEED} m/s for one lap ({LAP_S:.0f} s)")
    while v.sim_time() - t0 < LAP_S:
        v._check_daemon()
        await asyncio.sleep(0.2)
    t1 = v.sim_time()
    await ActionAsync(drone).hold()
    return circle_tracking(v, sc, t0, t1, "orbit", sc.transient_s)


def circle_mission(sc, home):
    """Items (mission_raw) of the paper's circle as a mission."""
    from quadsitl_gcs.missionfile import Item

    p = np.array(sc.pos_enu(0.0))
    z = float(p[2])
    lat, lon, _ = trajectory.ned_to_global(p[1], p[0], 0.0, home)
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    yaw_ned = math.degrees(float(trajectory.yaw_enu_to_ned(float(sc.yaw_enu(0.0)))))
    return [
        Item(0, rel, mavlink.MAV_CMD_NAV_WAYPOINT, 1, 1, 2.0, 0.2, 0, yaw_ned, lat, lon, z),
        Item(1, mavlink.MAV_FRAME_MISSION, mavlink.MAV_CMD_DO_CHANGE_SPEED, 0, 1, 1, SPEED, -1, 0, 0, 0, 0),
        Item(2, rel, mavlink.MAV_CMD_NAV_LOITER_TURNS, 0, 1, 1.0, 0, SIGNED_RADIUS, 0, home[0], home[1], z),
    ]


async def fly_mission(drone, v, sc, home, args, log):
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    mr = MissionRawAsync(drone)
    items = circle_mission(sc, home)
    await mr.upload_mission([it.mavsdk_raw() for it in items])
    log(f"uploaded {len(items)} items: waypoint, DO_CHANGE_SPEED {SPEED} m/s, LOITER_TURNS 1 x r {RADIUS} m")
    loiter_start = {}

    def on_msg(m):
        if m.get_type() == "MISSION_CURRENT" and m.seq == 2 and "t" not in loiter_start:
            loiter_start["t"] = v.sim_time()
    v._listeners.append(on_msg)
    await mr.start_mission()
    await actions.follow_progress(mr, v, args.timeout, log)
    t1 = v.sim_time()
    if "t" not in loiter_start:
        raise RuntimeError("mission finished without MISSION_CURRENT reaching the LOITER_TURNS item")
    return circle_tracking(v, sc, loiter_start["t"], t1, "mission LOITER_TURNS", sc.transient_s)


async def fly(url, v, sc, args, log=print):
    from mavsdk.asyncio.plugins.param import ParamAsync

    from quadsitl_gcs.link import mavsdk_system

    async with mavsdk_system(url) as drone:
        log(f"MAVSDK connected on {url}")
        async with offboard.RestoredParams(ParamAsync(drone)) as params:
            return await fly_with(drone, v, sc, args, params, log)


async def fly_with(drone, v, sc, args, params, log):
    for k in ("SIM_UNC_PCT", "SIM_UNC_MODE", "SIM_NOISE_VAR"):
        if k in sc.params:
            await params.set(k, sc.params[k])
            log(f"{k} = {sc.params[k]:g}")
    home = v.home()
    await actions.takeoff(drone, v, float(sc.pos_enu(0.0)[2]), timeout=args.timeout, log=log)
    if args.method == "offboard":
        await actions.goto_enu(drone, v, sc.pos_enu(0.0), float(sc.yaw_enu(0.0)), home, log=log)
        t0 = await offboard.stream(drone, v, sc, args.duration, log=log)
        result = offboard.tracking(v, sc, t0, args.duration, "fly_circle")
        result.extra["method"] = "offboard"
        # 3 axes of noise on the 3-D distance to r(t).
        result.extra["noise_floor_rms_m"] = math.sqrt(3 * sc.params.get("SIM_NOISE_VAR", 0.0))
    elif args.method == "orbit":
        result = await fly_orbit(drone, v, sc, home, args, log)
    else:
        result = await fly_mission(drone, v, sc, home, args, log)
    if not args.no_land:
        await actions.land(drone, v, timeout=args.timeout, log=log)
    return result


def main(argv=None) -> int:
    ap = session.parser(__doc__.split("\n\n")[0], mavsdk=True)
    ap.add_argument("--method", choices=("mission", "orbit", "offboard"), default="mission")
    ap.add_argument("--scenario", default="circle", help="missions/<name>.toml (default circle)")
    ap.add_argument("--duration", type=float, help="offboard: trajectory seconds (default: the scenario's)")
    ap.add_argument("--no-land", action="store_true")
    args = ap.parse_args(argv)
    sc = trajectory.load(args.scenario)
    args.duration = args.duration or sc.duration_s
    with session.session(args, mavsdk=True, params=session.startup_params(args, sc.params)) as (_d, url, v):
        result = asyncio.run(fly(url, v, sc, args, log=lambda s: print(s, flush=True)))
    return session.finish(result, args)


if __name__ == "__main__":
    sys.exit(session.run(main))
