#!/usr/bin/env python3
"""Telemetry samples per simulated and per wall second at several speeds
(issue 16: streams on the sim clock). Counts ATTITUDE (20 Hz) with
pymavlink for a few wall seconds per case, sim time from `time_boot_ms`.

    python sitl/stream_rates.py                 # speeds 1, 20, max; both clocks
    python sitl/stream_rates.py --speeds 50 --seconds 5
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from quadsitl_gcs.daemon import Daemon  # noqa: E402


def count(speed: str, clock: str, seconds: float, msg: str = "ATTITUDE") -> tuple[int, float]:
    """(samples, sim seconds they span) over `seconds` of wall time."""
    from pymavlink import mavutil

    with Daemon(speed, extra_args=["--stream-clock", clock]) as d:
        m = mavutil.mavlink_connection(d.api_pymavlink)
        n, first, last = 0, None, None
        t0 = time.monotonic()
        while time.monotonic() - t0 < seconds:
            r = m.recv_match(type=msg, blocking=True, timeout=1)
            if r is None:
                continue
            first = r.time_boot_ms if first is None else first
            last, n = r.time_boot_ms, n + 1
        m.close()
        return n, (last - first) / 1000 if n > 1 else 0.0


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--speeds", nargs="+", default=["1", "20", "max"])
    ap.add_argument("--clocks", nargs="+", default=["sim", "wall"], choices=["sim", "wall"])
    ap.add_argument("--seconds", type=float, default=3.0)
    a = ap.parse_args()
    print(f"{'speed':>6} {'clock':>5} {'samples':>8} {'per sim s':>10} {'per wall s':>11}")
    for s in a.speeds:
        for c in a.clocks:
            n, sim = count(s, c, a.seconds)
            per_sim = n / sim if sim else float("nan")
            print(f"{s:>6} {c:>5} {n:>8} {per_sim:>10.1f} {n / a.seconds:>11.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
