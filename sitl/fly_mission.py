#!/usr/bin/env python3
"""Upload a mission file (QGC `.plan` or `QGC WPL 110` `.waypoints`) and
fly it, printing the progress.

    python sitl/fly_mission.py missions/FILE.plan|FILE.waypoints
        [--uploader mavsdk|pymavlink] [--connect URL] [--speed X] [--json FILE]

--uploader mavsdk     MAVSDK mission_raw: `.plan` through MAVSDK's own
                      import_qgroundcontrol_mission, `.waypoints` parsed here
                      (MAVSDK's importer would keep the home row 0 as an item)
--uploader pymavlink  the protocol item by item with pymavlink, then the
                      PX4 mode AUTO.MISSION

The error is measured from LOCAL_POSITION_NED against the reference the
daemon reports it is tracking (POSITION_TARGET_LOCAL_NED, its smooth path
between the items), after the first 10 s of the mission.
"""

from __future__ import annotations

import asyncio
import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs import actions, metrics, missionfile, session  # noqa: E402
from quadsitl_gcs.link import mavlink  # noqa: E402

# Commands after which the mission leaves the vehicle on the ground.
ENDS_ON_GROUND = {mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH}


def target_tracking(v, t0, t1, transient, path):
    s = [x for x in v.samples if t0 <= x.t <= t1]
    tg = [x for x in v.targets if t0 - 1 <= x[0] <= t1 + 1]
    if len(tg) < 2 or not s:
        raise RuntimeError("no POSITION_TARGET_LOCAL_NED during the mission: cannot measure tracking")
    tt = np.array([x[0] for x in tg])
    tp = np.array([x[1] for x in tg])
    t = np.array([x.t for x in s])
    pos = np.array([x.pos for x in s])
    ref = np.stack([np.interp(t, tt, tp[:, i]) for i in range(3)], axis=1)
    # A landing reference aims below the ground to keep the vehicle pressed
    # down; the ground is the real target (as `quadsitl fly FILE` measures).
    ref[:, 2] = np.maximum(ref[:, 2], 0.0)
    err = metrics.error_norm(pos, ref)
    tw, ew = metrics.window(t - t0, err, transient)
    return metrics.Tracking(
        script="fly_mission", metric=f"3-D distance to POSITION_TARGET_LOCAL_NED ({Path(path).name})",
        samples=int(tw.size), window_s=[float(tw[0]), float(tw[-1])] if tw.size else [0.0, 0.0],
        pos_rms_m=metrics.rms(ew), pos_max_m=float(ew.max()) if ew.size else math.nan,
        speed=v.clock.rate(),
        extra={"mission_s": float(t1 - t0), "file": str(path),
               "t_of_max_s": float(tw[np.argmax(ew)]) if ew.size else None,
               "pos_at_max_enu": pos[np.argmax(err * ((t - t0) >= transient))].tolist()},
    )


async def load_items_mavsdk(mr, path: Path):
    if path.suffix == ".plan":
        data = await mr.import_qgroundcontrol_mission(str(path))
        return list(data.mission_items)
    items, _home = missionfile.read(path)
    return [it.mavsdk_raw() for it in items]


async def fly_mavsdk(url, v, path, args, log):
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    from quadsitl_gcs.link import mavsdk_system

    async with mavsdk_system(url) as drone:
        mr = MissionRawAsync(drone)
        items = await load_items_mavsdk(mr, path)
        await mr.upload_mission(items)
        log(f"uploaded {len(items)} items from {path.name} (MAVSDK mission_raw)")
        first, last = items[0].command, items[-1].command
        await start_flight(drone, v, first, log, args)
        t0 = v.sim_time()
        await mr.start_mission()
        await actions.follow_progress(mr, v, args.timeout, log)
        t1 = v.sim_time()
        await finish_flight(drone, v, last, args, log)
        return t0, t1


async def start_flight(drone, v, first_cmd, log, args):
    if first_cmd == mavlink.MAV_CMD_NAV_TAKEOFF:
        from mavsdk.asyncio.plugins.action import ActionAsync

        await actions.wait_armable(drone)
        await ActionAsync(drone).arm()  # the mission's own takeoff item lifts off
        log("armed; the mission takes off")
    else:
        alt, _ = v.param_get("MIS_TAKEOFF_ALT")
        await actions.takeoff(drone, v, alt, timeout=args.timeout, log=log)


async def finish_flight(drone, v, last_cmd, args, log):
    if last_cmd in ENDS_ON_GROUND:
        deadline = time.monotonic() + args.timeout
        while v.armed and time.monotonic() < deadline:
            v._check_daemon()
            await asyncio.sleep(0.2)
        log("mission ended on the ground, disarmed" if not v.armed else "mission ended; still armed")
    elif not args.no_land:
        await actions.land(drone, v, timeout=args.timeout, log=log)


def fly_pymavlink(v, path, args, log):
    items, _home = missionfile.read(path)
    missionfile.upload_pymavlink(v, items)
    log(f"uploaded {len(items)} items from {path.name} (pymavlink, item by item)")
    if items[0].command != mavlink.MAV_CMD_NAV_TAKEOFF:
        v.arm()
        v.takeoff()
        alt, _ = v.param_get("MIS_TAKEOFF_ALT")
        v.wait_altitude(alt, tol=0.15, timeout=args.timeout)
    t0 = v.sim_time()
    v.set_mode("MISSION")
    if not v.armed:
        v.arm()
    n = len(items)
    last_seq = -1
    deadline = time.monotonic() + args.timeout
    while time.monotonic() < deadline:
        mc = v.wait_msg("MISSION_CURRENT", 10)
        if mc.seq != last_seq:
            log(f"  mission item {mc.seq + 1}/{n}")
            last_seq = mc.seq
        # mission_state 5 = MISSION_STATE_COMPLETED (MAVLink 2 extension)
        if getattr(mc, "mission_state", 0) == 5:
            break
    t1 = v.sim_time()
    if items[-1].command in ENDS_ON_GROUND:
        v.wait(lambda: not v.armed, args.timeout, "disarm at the end of the mission")
    elif not args.no_land:
        v.command_long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        v.wait(lambda: not v.armed, args.timeout, "disarm after landing")
    return t0, t1


def main(argv=None) -> int:
    ap = session.parser(__doc__.split("\n\n")[0], mavsdk=True)
    ap.add_argument("mission", type=Path, help="a .plan or .waypoints file")
    ap.add_argument("--uploader", choices=("mavsdk", "pymavlink"), default="mavsdk")
    ap.add_argument("--transient", type=float, default=10.0, help="seconds excluded at the start")
    ap.add_argument("--no-land", action="store_true")
    args = ap.parse_args(argv)
    if not args.mission.exists():
        print(f"fly_mission.py: {args.mission}: no such file", file=sys.stderr)
        return 2
    log = lambda s: print(s, flush=True)  # noqa: E731
    use_mavsdk = args.uploader == "mavsdk"
    with session.session(args, mavsdk=use_mavsdk, params=session.startup_params(args, {}, 0.0)) as (_d, url, v):
        if use_mavsdk:
            t0, t1 = asyncio.run(fly_mavsdk(url, v, args.mission, args, log))
        else:
            t0, t1 = fly_pymavlink(v, args.mission, args, log)
        result = target_tracking(v, t0, t1, args.transient, args.mission)
    return session.finish(result, args)


if __name__ == "__main__":
    sys.exit(session.run(main))
