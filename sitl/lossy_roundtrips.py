#!/usr/bin/env python3
"""Mission round trips (50 items) and full parameter reads through the
seeded lossy proxy, with pymavlink (QGC-style: quadsitl_gcs/lossy.py) and MAVSDK-Python: the
issue 12 figures. Not run in CI (the suite runs one per case).

    python sitl/lossy_roundtrips.py --rounds 20 --loss 0.15 0.25 --seed S
    python sitl/lossy_roundtrips.py --rounds 0 --reads 10 --loss 0.25   # parameters only
"""

from __future__ import annotations

import argparse
import asyncio
import os
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from quadsitl_gcs import lossy  # noqa: E402
from quadsitl_gcs.daemon import Daemon  # noqa: E402
from quadsitl_gcs.link import mavsdk_system  # noqa: E402


class StallMeter:
    """The longest this process (pymavlink, and MAVSDK-Python 4's in-process
    libcmavsdk) went unscheduled, from a thread sleeping 10 ms at a time: a
    stall beyond a client's wait (MAVSDK 0.5 s, QGC 0.25 s) fails a
    transfer whatever the link or the vehicle do. The daemon's own stalls
    are not seen here."""

    def __init__(self):
        self.worst = 0.0
        threading.Thread(target=self._run, daemon=True).start()

    def _run(self):
        while True:
            t = time.monotonic()
            time.sleep(0.01)
            self.worst = max(self.worst, time.monotonic() - t - 0.01)

    def take_ms(self) -> float:
        w, self.worst = self.worst, 0.0
        return 1000.0 * w


STALLS = StallMeter()


def run_pymavlink(loss: float, rounds: int, seed: int, reads: int) -> tuple[int, int, float]:
    with Daemon(1) as d, lossy.LossyProxy(d.api_port, loss, seed) as proxy:
        m = lossy.connect(proxy.client_url, sysid=d.sysid)
        ok, t0 = 0, time.monotonic()
        for r in range(rounds):
            items = lossy.mission50(r)
            STALLS.take_ms()
            try:
                lossy.upload(m, items)
                if not lossy.same(lossy.download(m), items):
                    raise RuntimeError("download: items differ or out of order")
                ok += 1
            except (TimeoutError, RuntimeError) as e:
                print(f"  pymavlink {loss:.0%} round {r}: {e} (worst stall {STALLS.take_ms():.0f} ms)",
                      file=sys.stderr)
        params_ok = 0
        for _ in range(reads):
            try:
                params_ok += len(lossy.read_all_params(m)) > 0
            except TimeoutError as e:
                print(f"  pymavlink params: {e}", file=sys.stderr)
        m.close()
        return ok, params_ok, time.monotonic() - t0


async def run_mavsdk(loss: float, rounds: int, seed: int, reads: int) -> tuple[int, int, float]:
    from mavsdk.asyncio.plugins.param import ParamAsync

    with Daemon(1) as d, lossy.LossyProxy(d.api_port, loss, seed) as proxy:
        async with mavsdk_system(proxy.mavsdk_url) as drone:
            ok, t0 = 0, time.monotonic()
            for r in range(rounds):
                STALLS.take_ms()
                try:
                    await lossy.mavsdk_round_trip(drone, lossy.mission50(r))
                    ok += 1
                except Exception as e:  # MAVSDK raises its own error types
                    print(f"  MAVSDK {loss:.0%} round {r}: {e!r} (worst stall {STALLS.take_ms():.0f} ms)",
                          file=sys.stderr)
            params_ok = 0
            for _ in range(reads):
                try:
                    allp = await ParamAsync(drone).get_all_params()
                    params_ok += len(allp.float_params) + len(allp.int_params) > 50
                except Exception as e:
                    print(f"  MAVSDK params: {e!r}", file=sys.stderr)
            return ok, params_ok, time.monotonic() - t0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=20)
    ap.add_argument("--loss", type=float, nargs="+", default=[0.15, 0.25])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--reads", type=int, default=3, help="full parameter reads per client")
    ap.add_argument("--clients", nargs="+", choices=["pymavlink", "mavsdk"], default=["pymavlink", "mavsdk"])
    a = ap.parse_args()
    print(f"load average at start: {os.getloadavg()[0]:.1f}")
    for loss in a.loss:
        if "pymavlink" in a.clients:
            ok, p, t = run_pymavlink(loss, a.rounds, a.seed, a.reads)
            print(f"pymavlink loss {loss:.0%} seed {a.seed}: {ok}/{a.rounds} round trips, "
                  f"{p}/{a.reads} full parameter reads, {t:.0f} s, load {os.getloadavg()[0]:.1f}")
        if "mavsdk" in a.clients:
            ok, p, t = asyncio.run(run_mavsdk(loss, a.rounds, a.seed + 1, a.reads))
            print(f"MAVSDK    loss {loss:.0%} seed {a.seed + 1}: {ok}/{a.rounds} round trips, "
                  f"{p}/{a.reads} full parameter reads, {t:.0f} s, load {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
