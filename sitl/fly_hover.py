#!/usr/bin/env python3
"""The paper's hover flight with pymavlink (Table 1, Figs. 4-6): arm, take
off, go to (0, 1, 2) m ENU with yaw pi/4, hold 20 s, land.

    python sitl/fly_hover.py [--connect URL] [--speed X] [--json FILE]

The error is measured from LOCAL_POSITION_NED (vehicle-stamped) against the
set point, over the hold after the scenario's 10 s transient window; "final"
is the mean error over the last second of the hold (the "within 5 cm after
settling" figure of issue 6).
"""

from __future__ import annotations

import math
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs import metrics, session, trajectory  # noqa: E402
from quadsitl_gcs.link import mavlink  # noqa: E402

HOLD_S = 20.0


def fly(v, sc, args) -> metrics.Tracking:
    target = np.array(sc.pos_enu(0.0), dtype=float)
    yaw = float(sc.yaw_enu(0.0))
    print(f"connected: sysid {v.target_system}, mode {v.mode}", flush=True)
    v.arm()
    print("armed", flush=True)
    v.takeoff(alt_rel=float(target[2]))
    v.wait_altitude(target[2], tol=0.15, timeout=args.timeout)
    print(f"took off to {target[2]:.1f} m", flush=True)
    v.reposition_enu(*target, yaw_enu=yaw)
    t0 = v.sim_time()
    print(f"going to {tuple(target)} ENU, yaw {math.degrees(yaw):.0f} deg; holding {HOLD_S:.0f} s", flush=True)
    v.wait_sim(HOLD_S)
    t1 = v.sim_time()
    s = [x for x in v.samples if t0 <= x.t <= t1]
    t = np.array([x.t - t0 for x in s])
    pos = np.array([x.pos for x in s])
    err = metrics.error_norm(pos, target)
    tw, ew = metrics.window(t, err, sc.transient_s)
    final = float(np.mean(err[t >= t[-1] - 1.0]))
    yaw_err = abs(float(trajectory.wrap_pi(v.yaw_enu() - yaw)))
    if not args.no_land:
        v.command_long(mavlink.MAV_CMD_NAV_LAND, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        v.wait(lambda: not v.armed, args.timeout, "disarm after landing")
        print("landed and disarmed", flush=True)
    return metrics.Tracking(
        script="fly_hover", metric="3-D distance to the set point (0, 1, 2) m",
        samples=int(tw.size), window_s=[float(tw[0]), float(tw[-1])] if tw.size else [0, 0],
        pos_rms_m=metrics.rms(ew), pos_max_m=float(ew.max()) if ew.size else math.nan,
        final_err_m=final, speed=v.clock.rate(),
        extra={"final_yaw_err_rad": yaw_err, "setpoint_enu": target.tolist(), "yaw_enu": yaw,
               "hold_s": HOLD_S, "wall_s": time.monotonic() - START},
    )


START = time.monotonic()


def main(argv=None) -> int:
    ap = session.parser(__doc__.split("\n\n")[0], mavsdk=False)
    ap.add_argument("--no-land", action="store_true", help="stay in the air at the end")
    args = ap.parse_args(argv)
    sc = trajectory.load("hover")
    params = {**sc.params, **session.startup_params(args, sc.params)}
    with session.session(args, mavsdk=False, params=params) as (_daemon, _url, v):
        result = fly(v, sc, args)
    return session.finish(result, args)


if __name__ == "__main__":
    sys.exit(session.run(main))
