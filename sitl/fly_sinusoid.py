#!/usr/bin/env python3
"""The paper's sinusoid flight with MAVSDK offboard (Table 2, Figs. 7-9):
x = 2 cos(0.1 t), y = 0, z = 2 m, yaw pi/3, with +30 % parametric
uncertainty (SIM_UNC_PCT = 30, set over the parameter protocol) and the
collision shock F = (0, 0, -8) N, tau = (9, 4, 0) N m for 10 ms at trajectory
t = 20 s (SIM_SHOVE_*), streamed with velocity and acceleration feed-forward.

    python sitl/fly_sinusoid.py [--connect URL] [--speed X] [--json FILE]
                                [--scenario sinusoid|sinusoid-lscaled|sinusoid-noshock]

The error is measured from LOCAL_POSITION_NED (vehicle-stamped) against
r(t) after the 10 s transient; the shock's peak and the time until the error
is back within 5 cm for good are reported on their own.
"""

from __future__ import annotations

import asyncio
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs import actions, offboard, session, trajectory  # noqa: E402


async def fly(url, v, sc, args):
    from mavsdk.asyncio.plugins.param import ParamAsync

    from quadsitl_gcs.link import mavsdk_system

    async with mavsdk_system(url) as drone:
        print(f"MAVSDK connected on {url}", flush=True)
        async with offboard.RestoredParams(ParamAsync(drone)) as params:
            return await fly_with(drone, v, sc, args, params)


async def fly_with(drone, v, sc, args, params):
    for k in ("SIM_UNC_PCT", "SIM_UNC_MODE", "SIM_NOISE_VAR"):
        if k in sc.params:
            await params.set(k, sc.params[k])
            print(f"{k} = {sc.params[k]:g}", flush=True)
    z0 = float(sc.pos_enu(0.0)[2])
    home = v.home()
    await actions.takeoff(drone, v, z0, timeout=args.timeout)
    # Onto r(0) with the daemon's smooth goto, then offboard takes over.
    await actions.goto_enu(drone, v, sc.pos_enu(0.0), float(sc.yaw_enu(0.0)), home)
    shock = sc.shock if not args.no_shock else None
    t0 = await offboard.stream(drone, v, sc, args.duration, shock=shock, params=params)
    result = offboard.tracking(v, sc, t0, args.duration, "fly_sinusoid",
                               shock_t=shock["SIM_SHOVE_T"] if shock else None)
    if not args.no_land:
        await actions.land(drone, v, timeout=args.timeout)
    return result


def main(argv=None) -> int:
    ap = session.parser(__doc__.split("\n\n")[0], mavsdk=True)
    ap.add_argument("--scenario", default="sinusoid", help="missions/<name>.toml (default sinusoid)")
    ap.add_argument("--duration", type=float, help="trajectory seconds (default: the scenario's)")
    ap.add_argument("--no-shock", action="store_true")
    ap.add_argument("--no-land", action="store_true")
    args = ap.parse_args(argv)
    sc = trajectory.load(args.scenario)
    args.duration = args.duration or sc.duration_s
    with session.session(args, mavsdk=True, params=session.startup_params(args, sc.params)) as (_d, url, v):
        result = asyncio.run(fly(url, v, sc, args))
    return session.finish(result, args)


if __name__ == "__main__":
    sys.exit(session.run(main))
