#!/usr/bin/env python3
"""Soak (issue 12; not in CI): the daemon at `--speed 10` flying missions
for a given wall time with three clients attached, reporting what drifts.

- MAVSDK-Python telemetry (API link): position, attitude, battery, armed,
  flight mode subscriptions, messages counted;
- a pymavlink parameter reader (its own `udpin` link on the daemon): full
  parameter list reads back to back;
- a pymavlink mission uploader (GCS link): a 50-item mission (takeoff, 48
  waypoints within 8 m, RTL) uploaded, downloaded and compared in a loop;
  whenever the vehicle is disarmed it selects Mission mode and arms, so the
  vehicle keeps flying (uploads replace the mission in flight).

Every 10 s: the daemon's resident memory (/proc) and its `stats:` log line
(overruns, physics steps given up, traffic). At the end a report, and a
JSON file with `--json`. Exit 1 when a target is missed: RSS not flat
within 10 % after warm-up, a panic or the daemon dying, any overrun or lost
step, or an upload not accepted.

    python sitl/soak.py --minutes 10 [--speed 10] [--json soak.json]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import math
import re
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pymavlink import mavutil  # noqa: E402

from quadsitl_gcs import lossy  # noqa: E402
from quadsitl_gcs.daemon import Daemon, free_udp_port  # noqa: E402
from quadsitl_gcs.link import mavsdk_system  # noqa: E402

mavlink = mavutil.mavlink
MISSION_MODE = (4 << 16) | (4 << 24)
STATS = re.compile(r"stats: (.*)$", re.M)
# Memory is judged after the warm-up (allocator and buffers settle).
WARMUP_S = 60.0


def mission(round_: int, home=lossy.PX4_HOME) -> list:
    """Takeoff, 48 waypoints within 8 m of home, RTL: about 30 s of wall
    time at --speed 10, so the vehicle lands, disarms and is re-armed."""
    out = []
    for k in range(50):
        a = k * 0.9 + round_
        r = 0.0 if k == 0 else 8.0
        lat = home[0] + r * math.cos(a) / 111_000.0
        lon = home[1] + r * math.sin(a) / (111_000.0 * math.cos(math.radians(home[0])))
        cmd = 22 if k == 0 else (20 if k == 49 else 16)
        out.append((k, 6, cmd, int(k == 0), 1, 0.0, 0.0, 0.0, 0.0,
                    int(round(lat * 1e7)), int(round(lon * 1e7)), float(3 + k % 3)))
    return out


def rss_kb(pid: int) -> int:
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1])
    return 0


def parse_stats(line: str) -> dict:
    out = {}
    for part in line.split(", "):
        k, _, v = part.partition(" ")
        v = v.removesuffix(" s")
        try:
            out[k] = float(v) if "." in v else int(v)
        except ValueError:
            out[k] = v
    return out


class Counters:
    def __init__(self):
        self.lock = threading.Lock()
        self.c = {}
        self.errors = []

    def add(self, k, n=1):
        with self.lock:
            self.c[k] = self.c.get(k, 0) + n

    def error(self, what):
        with self.lock:
            self.errors.append(f"{time.strftime('%H:%M:%S')} {what}")


def uploader(url: str, sysid: int, stop: threading.Event, cnt: Counters) -> None:
    m = lossy.connect(url, sysid=sysid)
    r = 0
    last_hb = 0.0
    while not stop.is_set():
        items = mission(r)
        r += 1
        try:
            lossy.upload(m, items)
            cnt.add("uploads_accepted")
        except (TimeoutError, RuntimeError) as e:
            cnt.add("uploads_failed")
            cnt.error(f"upload {r}: {e}")
            continue
        if r % 3 == 0:
            try:
                ok = lossy.same(lossy.download(m), items)
                cnt.add("downloads_same" if ok else "downloads_different")
            except (TimeoutError, RuntimeError) as e:
                cnt.add("downloads_failed")
                cnt.error(f"download {r}: {e}")
        if time.monotonic() - last_hb > 1.0:
            m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.monotonic()
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.5)
        if hb is not None and hb.get_srcComponent() == 1 and not (
                hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED):
            m.mav.command_long_send(sysid, 1, mavlink.MAV_CMD_DO_SET_MODE, 0,
                                    mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4, 0, 0, 0, 0)
            m.mav.command_long_send(sysid, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                    1, 0, 0, 0, 0, 0, 0)
            ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=2.0)
            cnt.add("arm_sent")
            if ack is not None and ack.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM \
                    and ack.result == mavlink.MAV_RESULT_ACCEPTED:
                cnt.add("flights_started")
        time.sleep(0.5)
    m.close()


def param_reader(url: str, sysid: int, stop: threading.Event, cnt: Counters) -> None:
    m = mavutil.mavlink_connection(url, source_system=244, source_component=190)
    m.target_system, m.target_component = sysid, 1
    last_hb = 0.0
    while not stop.is_set():
        if time.monotonic() - last_hb > 1.0:
            m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            last_hb = time.monotonic()
        try:
            got = lossy.read_all_params(m)
            cnt.add("param_reads_ok")
            cnt.add("param_values", len(got))
        except TimeoutError as e:
            cnt.add("param_reads_failed")
            cnt.error(f"param read: {e}")
        time.sleep(1.0)
    m.close()


async def telemetry(url: str, stop: threading.Event, cnt: Counters) -> None:
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    async with mavsdk_system(url) as drone:
        tel = TelemetryAsync(drone)

        async def count(name, gen):
            async for _ in gen:
                cnt.add(f"mavsdk_{name}")
                if stop.is_set():
                    return

        tasks = [asyncio.ensure_future(count(n, g)) for n, g in (
            ("position", tel.subscribe_position()),
            ("attitude", tel.subscribe_attitude_euler()),
            ("battery", tel.subscribe_battery()),
            ("armed", tel.subscribe_armed()),
            ("flight_mode", tel.subscribe_flight_mode()),
        )]
        while not stop.is_set():
            await asyncio.sleep(0.5)
        for t in tasks:
            t.cancel()
        await asyncio.gather(*tasks, return_exceptions=True)


async def soak(args) -> dict:
    param_port = free_udp_port()
    stop = threading.Event()
    cnt = Counters()
    samples = []  # (wall s, rss kB, stats dict)
    with Daemon(args.speed, extra_args=["--link", f"udpin:127.0.0.1:{param_port}"]) as d:
        pid = d.proc.pid
        threads = [
            threading.Thread(target=uploader, args=(d.gcs_pymavlink, d.sysid, stop, cnt), daemon=True),
            threading.Thread(target=param_reader,
                             args=(f"udpout:127.0.0.1:{param_port}", d.sysid, stop, cnt), daemon=True),
        ]
        tel = asyncio.ensure_future(telemetry(d.api_mavsdk, stop, cnt))
        for t in threads:
            t.start()
        t0 = time.monotonic()
        end = t0 + args.minutes * 60
        while time.monotonic() < end:
            await asyncio.sleep(min(10.0, max(0.0, end - time.monotonic())))
            d.check()
            lines = STATS.findall(d.stderr())
            st = parse_stats(lines[-1]) if lines else {}
            samples.append((round(time.monotonic() - t0, 1), rss_kb(pid), st))
            if args.verbose:
                print(f"{samples[-1][0]:7.0f} s  rss {samples[-1][1]} kB  {st}", flush=True)
        stop.set()
        await asyncio.wait_for(tel, 10)
        for t in threads:
            t.join(timeout=15)
        await asyncio.sleep(10.5)  # one more stats line, after the clients
        lines = STATS.findall(d.stderr())
        last = parse_stats(lines[-1]) if lines else {}
        stderr = d.stderr()
    warm = [s for s in samples if s[0] >= WARMUP_S] or samples
    rss = [s[1] for s in warm]
    rep = {
        "wall_s": round(time.monotonic() - t0, 1),
        "speed": args.speed,
        "rss_kb": {"first_after_warmup": rss[0], "min": min(rss), "max": max(rss), "last": rss[-1]},
        "rss_spread_pct": round(100.0 * (max(rss) - min(rss)) / min(rss), 1),
        "daemon": last,
        "clients": dict(sorted(cnt.c.items())),
        "errors": cnt.errors[:50],
        "panics": stderr.count("panicked"),
        "samples": [(t, r) for t, r, _ in samples],
    }
    c = cnt.c
    rep["targets"] = {
        "rss_flat_10pct": rep["rss_spread_pct"] <= 10.0,
        "no_panics": rep["panics"] == 0,
        "no_missed_ticks": last.get("overruns", 1) == 0 and last.get("lost_steps", 1) == 0,
        "every_upload_accepted": c.get("uploads_failed", 0) == 0 and c.get("uploads_accepted", 0) > 0,
    }
    return rep


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--minutes", type=float, default=60.0)
    p.add_argument("--speed", type=float, default=10.0)
    p.add_argument("--json", type=Path)
    p.add_argument("-v", "--verbose", action="store_true")
    a = p.parse_args(argv)
    rep = asyncio.run(soak(a))
    short = {k: v for k, v in rep.items() if k != "samples"}
    print(json.dumps(short, indent=2))
    if a.json:
        a.json.write_text(json.dumps(rep, indent=2))
    return 0 if all(rep["targets"].values()) else 1


if __name__ == "__main__":
    sys.exit(main())
