"""A seeded lossy UDP proxy and QGC-style pymavlink transfers, for the
lossy-link tests (issue 12) and `sitl/lossy_roundtrips.py`.

Topology: the daemon sends its API link to `daemon.api_port`; once it has
started, the proxy binds that port, forwards to `client_port` where the
client listens (`udpin`), and sends the client's answers back to the daemon
from the same socket. Each way it drops, duplicates and reorders datagrams
with the given probabilities from its own seeded stream (a reordered
datagram is sent after the next one, or after 30 ms).

The pymavlink transfers are QGC's (PlanManager, ParameterManager), with
QGC's timing and retry counts (a client's choice; QGC's are
`_retryTimeoutMilliseconds` 250, `_ackTimeoutMilliseconds` 1500,
`_maxRetryCount` 5: a step is sent up to 7 times) and QGC's system id 255:
- upload: the COUNT resent while no request comes within 1.5 s; every
  request answered, again if repeated; 1.5 s without a request once items
  flow is a failure ("Vehicle did not request all items");
- download: the list request resent after 1.5 s, each item request after
  0.25 s; any requested item that has not come yet is kept, appended in
  arrival order as QGC's `_handleMissionItem` does (so a vehicle that
  pushes item n + 1 before n got through scrambles the mission: `same`
  catches it), an unrequested one restarts the wait;
- parameters: the list, then every missing index read up to 5 times
  (QGC's `_maxInitialLoadRetrySingleParam`), 0.5 s per read.
"""

from __future__ import annotations

import random
import socket
import threading
import time

from pymavlink import mavutil

from .daemon import free_udp_port

mavlink = mavutil.mavlink

TIMEOUT = 0.5  # a parameter read
RETRIES = 5  # reads per missing parameter, list requests
QGC_RETRY = 0.25  # s, an item request (QGC's _retryTimeoutMilliseconds)
QGC_ACK = 1.5  # s, COUNT, list, next request (QGC's _ackTimeoutMilliseconds)
QGC_SENDS = 7  # first send + 6 retries (QGC: give up when retries > 5)
QGC_SYSID = 255
HOLD = 0.03


class LossyProxy:
    def __init__(self, daemon_port: int, drop: float, seed: int,
                 duplicate: float = 0.03, reorder: float = 0.03):
        self.client_port = free_udp_port()
        self.drop, self.duplicate, self.reorder = drop, duplicate, reorder
        self.back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.back.bind(("127.0.0.1", daemon_port))
        self.front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.front.bind(("127.0.0.1", 0))
        for s in (self.back, self.front):
            s.settimeout(0.01)
        self.daemon_addr = None
        self.counts = {"up": [0, 0], "down": [0, 0]}  # seen, dropped
        self._stop = threading.Event()
        self._threads = [
            threading.Thread(target=self._pump, args=("down", self.back, self.front, seed), daemon=True),
            threading.Thread(target=self._pump, args=("up", self.front, self.back, seed ^ 0x5A5A), daemon=True),
        ]
        for t in self._threads:
            t.start()

    def _dest(self, way, src):
        if way == "down":
            self.daemon_addr = src
            return ("127.0.0.1", self.client_port)
        return self.daemon_addr

    def _pump(self, way, rx, tx, seed):
        rng = random.Random(seed)
        held = None
        while not self._stop.is_set():
            if held and time.monotonic() - held[2] > HOLD:
                tx.sendto(held[0], held[1])
                held = None
            try:
                data, src = rx.recvfrom(65536)
            except (socket.timeout, OSError):
                continue
            to = self._dest(way, src)
            if to is None:
                continue
            self.counts[way][0] += 1
            if rng.random() < self.drop:
                self.counts[way][1] += 1
                continue
            if held is None and rng.random() < self.reorder:
                held = (data, to, time.monotonic())
                continue
            tx.sendto(data, to)
            if rng.random() < self.duplicate:
                tx.sendto(data, to)
            if held:
                tx.sendto(held[0], held[1])
                held = None

    @property
    def client_url(self) -> str:
        return f"udpin:127.0.0.1:{self.client_port}"

    @property
    def mavsdk_url(self) -> str:
        return f"udpin://127.0.0.1:{self.client_port}"

    def close(self):
        self._stop.set()
        for t in self._threads:
            t.join(timeout=1)
        self.back.close()
        self.front.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def connect(url: str, sysid: int = 1, timeout: float = 15.0):
    """A pymavlink connection that has heard the vehicle (heartbeating, since
    the first beats may be lost)."""
    m = mavutil.mavlink_connection(url, source_system=QGC_SYSID, source_component=190)
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and hb.get_srcSystem() == sysid:
            m.target_system, m.target_component = sysid, 1
            return m
    raise TimeoutError(f"no HEARTBEAT on {url}")


def _recv(m, types, until):
    left = until - time.monotonic()
    if left <= 0:
        return None
    return m.recv_match(type=types, blocking=True, timeout=left)


def upload(m, items) -> None:
    """items: (seq, frame, command, current, autocontinue, p1..p4, x, y, z)."""
    ts, tc = m.target_system, m.target_component
    n = len(items)
    m.mav.mission_count_send(ts, tc, n, 0)
    sends, requested, until = 1, False, time.monotonic() + QGC_ACK
    last = False
    while True:
        msg = _recv(m, ["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], until)
        if msg is None:
            if requested:
                raise TimeoutError("upload: vehicle did not request all items" if not last
                                   else "upload: no final ACK")
            if sends >= QGC_SENDS:
                raise TimeoutError("upload: no answer to MISSION_COUNT")
            sends += 1
            until = time.monotonic() + QGC_ACK
            m.mav.mission_count_send(ts, tc, n, 0)
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                raise RuntimeError(f"upload refused: {msg.type}")
            if not last:
                raise RuntimeError("upload: ACK before the last item")
            return
        if msg.seq >= n:
            raise RuntimeError(f"upload: request for item {msg.seq} of {n}")
        requested, last = True, last or msg.seq == n - 1
        until = time.monotonic() + QGC_ACK
        seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, z = items[msg.seq]
        m.mav.mission_item_int_send(ts, tc, seq, frame, cmd, cur, auto, p1, p2, p3, p4, x, y, z, 0)


def download(m) -> list:
    """The items in the order they were kept (QGC's order), not sorted."""
    ts, tc = m.target_system, m.target_component
    m.mav.mission_request_list_send(ts, tc, 0)
    retries, until = 0, time.monotonic() + QGC_ACK
    count, out, to_read = None, [], []
    while True:
        msg = _recv(m, ["MISSION_COUNT", "MISSION_ITEM_INT"], until)
        if msg is None:
            if retries >= QGC_SENDS - 1:
                raise TimeoutError(f"download: no answer at item {to_read[0] if to_read else 'count'}")
            retries += 1
            if count is None:
                until = time.monotonic() + QGC_ACK
                m.mav.mission_request_list_send(ts, tc, 0)
            else:
                until = time.monotonic() + QGC_RETRY
                m.mav.mission_request_int_send(ts, tc, to_read[0], 0)
            continue
        if msg.get_type() == "MISSION_COUNT":
            if count is None:
                count, retries = msg.count, 0
                if count == 0:
                    m.mav.mission_ack_send(ts, tc, mavlink.MAV_MISSION_ACCEPTED, 0)
                    return out
                to_read = list(range(count))
                until = time.monotonic() + QGC_RETRY
                m.mav.mission_request_int_send(ts, tc, 0, 0)
            continue
        if count is None:
            continue
        until = time.monotonic() + QGC_RETRY
        if msg.seq not in to_read:
            continue
        to_read.remove(msg.seq)
        out.append(msg)
        retries = 0
        if not to_read:
            m.mav.mission_ack_send(ts, tc, mavlink.MAV_MISSION_ACCEPTED, 0)
            return out
        m.mav.mission_request_int_send(ts, tc, to_read[0], 0)


def read_all_params(m) -> dict:
    """Index -> PARAM_VALUE: the list, then every missing index by read."""
    ts, tc = m.target_system, m.target_component
    got, total = {}, None
    for _ in range(RETRIES):
        m.mav.param_request_list_send(ts, tc)
        while True:
            msg = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=TIMEOUT)
            if msg is None:
                break
            total = msg.param_count
            got[msg.param_index] = msg
        if total is not None:
            break
    if total is None:
        raise TimeoutError("no PARAM_VALUE")
    for index in range(total):
        tries = 0
        while index not in got:
            if tries == RETRIES:
                raise TimeoutError(f"param {index}: no answer")
            m.mav.param_request_read_send(ts, tc, b"", index)
            tries += 1
            until = time.monotonic() + TIMEOUT
            while index not in got:
                msg = _recv(m, ["PARAM_VALUE"], until)
                if msg is None:
                    break
                got[msg.param_index] = msg
    return got


# The daemon's default home (PX4 SITL's, SPEC §3).
PX4_HOME = (47.397742, 8.545594)


def mission50(round_: int, home=PX4_HOME) -> list:
    """Takeoff then 49 waypoints within 30 m of home (frame 6, relative alt)."""
    import math

    out = []
    for k in range(50):
        a = k * 0.7 + round_
        n, e = (0.0, 0.0) if k == 0 else (30 * math.cos(a), 30 * math.sin(a))
        lat = home[0] + n / 111_000.0
        lon = home[1] + e / (111_000.0 * math.cos(math.radians(home[0])))
        cmd = 22 if k == 0 else 16
        out.append((k, 6, cmd, int(k == 0), 1, 0.0, 0.0, 0.0, 0.0,
                    int(round(lat * 1e7)), int(round(lon * 1e7)), float(5 + k % 7)))
    return out


def same(back, items) -> bool:
    return len(back) == len(items) and all(
        (b.seq, b.frame, b.command, b.x, b.y) == (i[0], i[1], i[2], i[9], i[10])
        and abs(b.z - i[11]) < 1e-3 for b, i in zip(back, items))


async def mavsdk_round_trip(drone, items) -> None:
    from mavsdk.asyncio.plugins.mission_raw import MissionItem, MissionRawAsync

    mr = MissionRawAsync(drone)
    raw = [MissionItem(s, f, c, cur, a, p1, p2, p3, p4, x, y, z, 0)
           for (s, f, c, cur, a, p1, p2, p3, p4, x, y, z) in items]
    await mr.upload_mission(raw)
    back = await mr.download_mission()
    assert [(b.seq, b.command, b.x, b.y) for b in back] == [(i[0], i[2], i[9], i[10]) for i in items]
