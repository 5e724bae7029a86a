#!/usr/bin/env python3
"""COMMAND_ACK latency of `quadsitl run --speed 1` on loopback with three
clients attached (issue 16 item 4; figures in docs/daemon.md):

- MAVSDK-Python telemetry (position, attitude, battery) on the API link;
- a pymavlink parameter reader on the GCS link, reading the whole table
  every --param-period seconds (PARAM_REQUEST_LIST);
- the measuring client on a third link (`--link udpin:...`): pymavlink
  sends COMMAND_LONG MAV_CMD_REQUEST_MESSAGE(AUTOPILOT_VERSION), one at a
  time, and the ACK is timed from the send to (a) its arrival in the
  client's socket (kernel timestamp) and (b) the client's read of it.

The background clients run in their own processes so that their Python work
does not hold the measuring client's interpreter. Between two commands the
client also times a round trip to a trivial Python UDP echo process: on a
shared, loaded machine the scheduler's wake-up delay dominates every such
figure, and the echo, measured at the same moments, shows how much.

    python sitl/ack_latency.py --samples 2000
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import socket
import statistics
import struct
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))

from pymavlink import mavutil  # noqa: E402

from quadsitl_gcs.daemon import Daemon, free_udp_port  # noqa: E402
from quadsitl_gcs.link import mavsdk_system  # noqa: E402

REQUEST_MESSAGE = mavutil.mavlink.MAV_CMD_REQUEST_MESSAGE
AUTOPILOT_VERSION = mavutil.mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION


def mavsdk_telemetry(url: str, stop, ready) -> None:
    """Client 1: MAVSDK subscribed to three telemetry streams until `stop`."""

    async def run() -> None:
        from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

        async with mavsdk_system(url) as drone:
            tel = TelemetryAsync(drone)
            counts = [0, 0, 0]

            async def drain(k: int, gen) -> None:
                async for _ in gen:
                    counts[k] += 1

            tasks = [
                asyncio.create_task(drain(0, tel.subscribe_position())),
                asyncio.create_task(drain(1, tel.subscribe_attitude_euler())),
                asyncio.create_task(drain(2, tel.subscribe_battery())),
            ]
            while sum(counts) == 0:
                await asyncio.sleep(0.05)
            ready.set()
            while not stop.is_set():
                await asyncio.sleep(0.1)
            for t in tasks:
                t.cancel()

    asyncio.run(run())


def param_reader(url: str, stop, ready, rounds, period_s: float) -> None:
    """Client 2: pymavlink reading the whole parameter table every
    `period_s` until `stop` (0: back to back, a stress test)."""
    m = mavutil.mavlink_connection(url, source_system=251)
    m.wait_heartbeat(timeout=20)
    ready.set()
    while not stop.is_set():
        start = time.monotonic()
        m.mav.param_request_list_send(m.target_system, m.target_component)
        total, got = None, set()
        until = time.monotonic() + 5.0
        while time.monotonic() < until and (total is None or len(got) < total):
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=0.5)
            if msg is not None:
                total = msg.param_count
                got.add(msg.param_index)
        rounds.value += 1
        while not stop.is_set() and time.monotonic() < start + period_s:
            m.recv_match(blocking=True, timeout=0.05)
    m.close()


# Linux: kernel receive timestamps (struct timespec) on a datagram socket.
SO_TIMESTAMPNS = getattr(socket, "SO_TIMESTAMPNS", 35)


def measure(url: str, samples: int, gap_s: float, raw: bool,
            echo_port: int) -> tuple[list[float], list[float], list[float]]:
    """Client 3: send -> COMMAND_ACK times, ms, twice: as this client reads
    the ACK, and as the kernel put it in this client's socket (SO_TIMESTAMPNS;
    the daemon's wake-up, handling and send, without this client's own
    wake-up). With `raw` the ACK is picked out of the datagrams by its
    MAVLink v2 header (message id 77) without decoding the telemetry around
    it, so that the first figure is not pymavlink's parsing either; without
    it, pymavlink's recv_match waits for it (and only the first figure is
    measured).

    Between two commands it also times a round trip to `echo_server` (same
    machine, same moment): the third list, the scheduling floor that any
    process answering a datagram on this machine pays."""
    echo = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    echo.settimeout(1.0)
    echo_rtt = []
    m = mavutil.mavlink_connection(url, source_system=252)
    # The daemon learns a peer on an udpin link from its first datagram.
    m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    m.wait_heartbeat(timeout=20)
    sock = m.port
    sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
    read, arrived, lost = [], [], 0
    for _ in range(samples):
        # Drain what queued up while waiting, so the clock starts at the send.
        if raw:
            sock.setblocking(False)
            try:
                while sock.recv(65536):
                    pass
            except BlockingIOError:
                pass
            sock.settimeout(1.0)
        else:
            while m.recv_msg() is not None:
                pass
        t0_ns = time.time_ns()
        t0 = time.perf_counter()
        m.mav.command_long_send(m.target_system, m.target_component, REQUEST_MESSAGE, 0,
                                AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        got = False
        while time.perf_counter() < t0 + 1.0:
            if raw:
                try:
                    d, anc, _, _ = sock.recvmsg(65536, 64)
                except TimeoutError:
                    break
                # v2 frame: 0xFD, len, incompat, compat, seq, sysid, compid,
                # message id (3 bytes LE), then COMMAND_ACK's command (2 bytes LE).
                if len(d) >= 12 and d[0] == 0xFD and d[7] | d[8] << 8 | d[9] << 16 == 77 \
                        and d[10] | d[11] << 8 == REQUEST_MESSAGE:
                    read.append((time.perf_counter() - t0) * 1e3)
                    for level, kind, data in anc:
                        if level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS:
                            sec, nsec = struct.unpack("qq", data[:16])
                            arrived.append((sec * 1_000_000_000 + nsec - t0_ns) / 1e6)
                    got = True
                    break
            else:
                msg = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=1.0)
                if msg is None:
                    break
                if msg.command == REQUEST_MESSAGE:
                    read.append((time.perf_counter() - t0) * 1e3)
                    got = True
                    break
        lost += not got
        time.sleep(gap_s / 2)
        t0 = time.perf_counter()
        echo.sendto(b"x" * 40, ("127.0.0.1", echo_port))
        try:
            echo.recvfrom(2048)
            echo_rtt.append((time.perf_counter() - t0) * 1e3)
        except TimeoutError:
            pass
        time.sleep(gap_s / 2)
    m.close()
    echo.close()
    if lost:
        print(f"  {lost} commands without an ACK within 1 s", file=sys.stderr)
    return read, arrived, echo_rtt


def echo_server(port: int, stop) -> None:
    """The machine's floor: a Python UDP echo in its own process that, like
    the daemon, also wakes on a 5 ms timer."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", port))
        s.settimeout(0.005)
        while not stop.is_set():
            try:
                data, addr = s.recvfrom(2048)
            except TimeoutError:
                continue
            s.sendto(data, addr)


def pct(xs: list[float], p: float) -> float:
    s = sorted(xs)
    return s[min(len(s) - 1, int(round(p / 100.0 * (len(s) - 1))))]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=2000)
    ap.add_argument("--gap", type=float, default=0.005, help="pause between commands, s")
    ap.add_argument("--speed", default="1")
    ap.add_argument("--param-period", type=float, default=1.0,
                    help="s between full parameter reads (0: back to back)")
    ap.add_argument("--alone", action="store_true",
                    help="no background clients (to tell the daemon's share from the clients')")
    ap.add_argument("--target-ms", type=float, default=2.0, help="p99 target (exit 1 above it)")
    ap.add_argument("--decode", action="store_true",
                    help="wait for the ACK with pymavlink's recv_match (decoding all telemetry)")
    a = ap.parse_args()
    cmd_port, echo_port = free_udp_port(), free_udp_port()
    ctx = mp.get_context("spawn")
    stop, ready_sdk, ready_par = ctx.Event(), ctx.Event(), ctx.Event()
    rounds = ctx.Value("i", 0)
    with Daemon(a.speed, extra_args=["--link", f"udpin:127.0.0.1:{cmd_port}"]) as d:
        procs = [ctx.Process(target=echo_server, args=(echo_port, stop))]
        procs += [] if a.alone else [
            ctx.Process(target=mavsdk_telemetry, args=(d.api_mavsdk, stop, ready_sdk)),
            ctx.Process(target=param_reader, args=(d.gcs_pymavlink, stop, ready_par, rounds, a.param_period)),
        ]
        if a.alone:
            ready_sdk.set()
            ready_par.set()
        for p in procs:
            p.start()
        try:
            for name, ev in (("MAVSDK telemetry", ready_sdk), ("parameter reader", ready_par)):
                if not ev.wait(30):
                    print(f"{name} client did not come up", file=sys.stderr)
                    return 2
            t0 = time.monotonic()
            lat, arrived, echo_rtt = measure(f"udpout:127.0.0.1:{cmd_port}", a.samples, a.gap,
                                             not a.decode, echo_port)
            wall = time.monotonic() - t0
        finally:
            stop.set()
            for p in procs:
                p.join(10)
                if p.is_alive():
                    p.terminate()
    if not lat:
        print("no ACK received", file=sys.stderr)
        return 2
    who = ("1 client (this one)" if a.alone else
           f"3 clients (MAVSDK telemetry, pymavlink parameter reader: {rounds.value} full reads, this client)")
    print(f"COMMAND_ACK latency, --speed {a.speed}, {who}, {len(lat)} commands in {wall:.0f} s:")
    rows = [("read by the client", lat)]
    if arrived:
        rows.append(("in the client's socket", arrived))
    if echo_rtt:
        rows.append(("UDP echo (machine floor)", echo_rtt))
    for name, xs in rows:
        print(f"  {name:>25}: median {statistics.median(xs):.3f} ms  p90 {pct(xs, 90):.3f} ms  "
              f"p99 {pct(xs, 99):.3f} ms  p99.9 {pct(xs, 99.9):.3f} ms  max {max(xs):.3f} ms")
    p99 = pct(arrived or lat, 99)
    ok = p99 <= a.target_ms
    print(f"  target p99 <= {a.target_ms} ms ({'socket' if arrived else 'read'}): "
          f"{'met' if ok else 'NOT met'}")
    return 0 if ok else 1


if __name__ == "__main__":
    sys.exit(main())
