"""pymavlink and MAVSDK connection helpers.

`Vehicle` wraps one pymavlink connection with a reader thread, so a script can
send commands and wait for their COMMAND_ACK while every LOCAL_POSITION_NED is
recorded with its simulation timestamp (`time_boot_ms`): the ground truth for
the tracking error a script reports is what the telemetry says, stamped by the
vehicle's clock, never by when Python happened to read it.

`mavsdk_system()` is the MAVSDK-Python 4.x connection (`mavsdk.asyncio`).
"""

from __future__ import annotations

import contextlib
import math
import queue
import struct
import threading
import time
from collections import deque
from dataclasses import dataclass

import numpy as np
from pymavlink import mavutil

from .trajectory import ned_to_enu, yaw_ned_to_enu

mavlink = mavutil.mavlink

# PX4 custom_mode = main << 16 | sub << 24 (MAVLINK.md §1 "Mode encoding").
PX4_MODES = {
    "MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "OFFBOARD": (6, 0),
    "STABILIZED": (7, 0), "ACRO": (5, 0),
    "READY": (4, 1), "TAKEOFF": (4, 2), "LOITER": (4, 3), "HOLD": (4, 3),
    "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6),
}


def px4_mode(custom_mode: int) -> str:
    main, sub = (custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF
    for name, (m, s) in PX4_MODES.items():
        if name == "HOLD":
            continue
        if m == main and (m != 4 or s == sub):
            return name
    return f"UNKNOWN({main},{sub})"


class CommandError(RuntimeError):
    pass


@dataclass
class Sample:
    """One LOCAL_POSITION_NED, converted to ENU."""

    t: float  # vehicle time, s (time_boot_ms)
    wall: float  # time.monotonic() when received
    pos: tuple  # ENU, m
    vel: tuple  # ENU, m/s


class SimClock:
    """Estimates the vehicle's simulation time between telemetry messages:
    a received `time_boot_ms` plus the wall time since, times the measured
    sim/wall rate (a least-squares fit over the last few seconds, so it
    follows `--speed` without being told).

    The stamp extrapolated is the least delayed of the last ENVELOPE_S of
    wall time, not the last one: a sample is only ever received late (the
    socket, the reader thread waiting for the GIL on a loaded machine), never
    early, so the sample with the largest sim - rate * wall is the one
    closest to when the vehicle sent it. Taking the last one put the
    estimate 77 ms of sim time (mean; p90 108 ms) behind the vehicle at
    --speed 4 under a load average of 15, which an offboard stream then
    carries as a constant lag of its setpoints (3 cm on the paper's circle).

    A slip of the vehicle's clock is the other way round: when the daemon
    falls more than 100 ms behind `--speed` it gives the lost time up
    (src/daemon/clock.rs, an overrun), so every later sample is late by the
    same amount and the least-delayed one is from before the slip. Kept, it
    put the estimate up to 250 ms of sim time ahead of the vehicle for the
    whole envelope, and through the rate fit for seconds after (the offboard
    circle in the six-worker suite, two overruns of 100-135 ms). So when
    every sample of the last SLIP_CONFIRM_S is behind the envelope's best by
    more than SLIP_S of wall time, the samples before them are dropped, and
    the rate stays at its last fitted value until enough new ones are in."""

    # Wall seconds of samples the least-delayed one is chosen from: long
    # enough to hold an undelayed sample (50 Hz), short enough that a rate
    # error or a stall of the vehicle's clock ages out quickly.
    ENVELOPE_S = 1.0
    # A slip is at least the daemon's catch-up limit (100 ms of wall time);
    # receive delays of every sample for this long are far rarer than that.
    SLIP_S = 0.08
    SLIP_CONFIRM_S = 0.15

    def __init__(self, speed_hint: float = 1.0):
        self.speed_hint = speed_hint
        self._fitted = None  # the last rate fitted from enough samples
        self._pts = deque(maxlen=400)
        self._lock = threading.Lock()

    def add(self, wall: float, sim: float) -> None:
        with self._lock:
            if self._pts and sim < self._pts[-1][1] - 1.0:
                self._pts.clear()  # the vehicle clock restarted
            self._pts.append((wall, sim))

    def rate(self) -> float:
        with self._lock:
            pts = list(self._pts)
        if len(pts) < 10 or pts[-1][0] - pts[0][0] < 1.0:
            return self._fitted or self.speed_hint
        w = np.array([p[0] for p in pts])
        s = np.array([p[1] for p in pts])
        w = w - w.mean()
        r = float((w * (s - s.mean())).sum() / (w * w).sum())
        if r > 0:
            self._fitted = r
        return r if r > 0 else self._fitted or self.speed_hint

    def now(self) -> float:
        with self._lock:
            if not self._pts:
                return math.nan
            last_wall = self._pts[-1][0]
            recent = [p for p in reversed(self._pts) if last_wall - p[0] <= self.ENVELOPE_S]
        rate = self.rate()
        offset = lambda p: p[1] - rate * p[0]  # noqa: E731
        best = max(recent, key=offset)
        tail = [p for p in recent if last_wall - p[0] <= self.SLIP_CONFIRM_S]
        if len(tail) >= 3 and max(map(offset, tail)) < offset(best) - self.SLIP_S * rate:
            tail_start = min(p[0] for p in tail)
            with self._lock:
                while self._pts and self._pts[0][0] < tail_start:
                    self._pts.popleft()
            best = max(tail, key=offset)
        wall, sim = best
        return sim + (time.monotonic() - wall) * rate


class Vehicle:
    """A pymavlink connection to the daemon with a background reader."""

    def __init__(self, url: str, *, sysid: int | None = None, source_system: int = 250,
                 speed_hint: float = 1.0, heartbeat: bool = True, daemon=None, tlog=None):
        self.url = url
        self.daemon = daemon  # a Daemon, checked while waiting: fail fast with its stderr
        self.m = mavutil.mavlink_connection(url, source_system=source_system,
                                            source_component=mavlink.MAV_COMP_ID_MISSIONPLANNER,
                                            autoreconnect=True, robust_parsing=True)
        # The ground side's own telemetry log (what QGC and MAVProxy write):
        # every message received from the vehicle, prefixed with a big-endian
        # u64 wall-clock timestamp in µs (the .tlog format). Written here,
        # because pymavlink's setup_logfile() is not honoured by UDP links.
        self._tlog = open(tlog, "wb") if tlog else None
        self.target_system = sysid
        self.clock = SimClock(speed_hint)
        self.samples: list[Sample] = []
        self.targets: list[tuple] = []  # (t, pos_enu) of POSITION_TARGET_LOCAL_NED
        self.latest: dict[str, object] = {}
        self.counts: dict[str, int] = {}
        self.statustext: deque = deque(maxlen=200)
        self._acks: queue.Queue = queue.Queue()
        self._params: queue.Queue = queue.Queue()
        self._mission: queue.Queue = queue.Queue()
        self._cv = threading.Condition()
        self._stop = threading.Event()
        self._send_lock = threading.Lock()
        self._listeners = []
        self._reader = threading.Thread(target=self._read_loop, name="mav-reader", daemon=True)
        self._reader.start()
        self._hb = None
        if heartbeat or url.startswith("udpout"):
            # A GCS heartbeat at 1 Hz: udpout peers are learnt from it, and the
            # daemon's link-loss failsafe (COM_DL_LOSS_T) watches for it.
            self._hb = threading.Thread(target=self._hb_loop, name="mav-heartbeat", daemon=True)
            self._hb.start()

    # --- reader ----------------------------------------------------------------
    def _read_loop(self) -> None:
        while not self._stop.is_set():
            try:
                msg = self.m.recv_match(blocking=True, timeout=0.2)
            except (OSError, ValueError):
                if self._stop.is_set():
                    return
                time.sleep(0.05)
                continue
            if msg is None:
                continue
            t = msg.get_type()
            if t == "BAD_DATA":
                continue
            if self.target_system is None:
                if t == "HEARTBEAT" and msg.get_srcComponent() == 1 and msg.type != mavlink.MAV_TYPE_GCS:
                    self.target_system = msg.get_srcSystem()
                else:
                    continue
            if msg.get_srcSystem() != self.target_system:
                continue
            now = time.monotonic()
            if self._tlog is not None:
                self._tlog.write(struct.pack(">Q", int(time.time() * 1e6)) + msg.get_msgbuf())
            self.counts[t] = self.counts.get(t, 0) + 1
            if t == "LOCAL_POSITION_NED":
                tb = msg.time_boot_ms / 1e3
                self.clock.add(now, tb)
                self.samples.append(Sample(tb, now, tuple(ned_to_enu([msg.x, msg.y, msg.z])),
                                           tuple(ned_to_enu([msg.vx, msg.vy, msg.vz]))))
            elif t == "POSITION_TARGET_LOCAL_NED":
                if not msg.type_mask & 0x7:  # position fields valid
                    self.targets.append((msg.time_boot_ms / 1e3, tuple(ned_to_enu([msg.x, msg.y, msg.z]))))
            elif t == "COMMAND_ACK":
                self._acks.put(msg)
            elif t in ("PARAM_VALUE", "PARAM_ERROR"):
                self._params.put(msg)
            elif t.startswith("MISSION_") and t not in ("MISSION_CURRENT", "MISSION_ITEM_REACHED"):
                self._mission.put(msg)
            elif t == "STATUSTEXT":
                self.statustext.append((now, msg.severity, msg.text))
            for f in list(self._listeners):
                f(msg)
            with self._cv:
                self.latest[t] = msg
                self._cv.notify_all()

    def _hb_loop(self) -> None:
        while not self._stop.wait(1.0 if self.latest else 0.2):
            with contextlib.suppress(OSError):
                with self._send_lock:
                    self.m.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    def close(self) -> None:
        self._stop.set()
        self._reader.join(1.0)
        if self._hb:
            self._hb.join(1.5)
        if self._tlog is not None:
            self._tlog.close()
            self._tlog = None
        with contextlib.suppress(OSError):
            self.m.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    # --- waiting ---------------------------------------------------------------
    def _check_daemon(self):
        if self.daemon is not None:
            self.daemon.check()

    def wait(self, pred, timeout: float, what: str = "condition"):
        """Wait (wall clock) until pred() is truthy; returns its value."""
        deadline = time.monotonic() + timeout
        with self._cv:
            while True:
                v = pred()
                if v:
                    return v
                left = deadline - time.monotonic()
                if left <= 0:
                    self._check_daemon()
                    raise TimeoutError(f"timed out after {timeout:.0f} s waiting for {what}; "
                                       f"last STATUSTEXT: {self.last_text()}")
                self._cv.wait(min(left, 0.5))
                if self.daemon is not None and not self.daemon.alive():
                    self._check_daemon()

    def wait_heartbeat(self, timeout: float = 15.0):
        return self.wait(lambda: self.latest.get("HEARTBEAT"), timeout, "HEARTBEAT")

    def wait_msg(self, mtype: str, timeout: float = 5.0, cond=None):
        """Wait for the next `mtype` message (received after the call)."""
        start = self.counts.get(mtype, 0)

        def ready():
            m = self.latest.get(mtype)
            if self.counts.get(mtype, 0) > start and (cond is None or cond(m)):
                return m
            return None
        return self.wait(ready, timeout, mtype)

    def sim_time(self) -> float:
        return self.clock.now()

    def wait_sim(self, seconds: float) -> None:
        """Sleep for `seconds` of vehicle (simulation) time."""
        t_end = self.wait(lambda: self.sim_time() if not math.isnan(self.sim_time()) else None,
                          10, "LOCAL_POSITION_NED") + seconds
        while True:
            self._check_daemon()
            now = self.sim_time()
            if now >= t_end:
                return
            time.sleep(min(0.1, max(0.005, (t_end - now) / max(self.clock.rate(), 1e-3))))

    def last_text(self) -> str:
        return self.statustext[-1][2] if self.statustext else "(none)"

    # --- state -----------------------------------------------------------------
    @property
    def armed(self) -> bool:
        hb = self.latest.get("HEARTBEAT")
        return bool(hb and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    @property
    def mode(self) -> str:
        hb = self.latest.get("HEARTBEAT")
        return px4_mode(hb.custom_mode) if hb else "?"

    def position_enu(self):
        return np.array(self.samples[-1].pos) if self.samples else None

    def yaw_enu(self) -> float:
        a = self.latest.get("ATTITUDE")
        return float(yaw_ned_to_enu(a.yaw)) if a else math.nan

    def home(self):
        """(lat, lon, alt_amsl) of HOME_POSITION (streamed by the daemon)."""
        h = self.wait(lambda: self.latest.get("HOME_POSITION"), 15, "HOME_POSITION")
        return h.latitude / 1e7, h.longitude / 1e7, h.altitude / 1e3

    # --- sending ---------------------------------------------------------------
    def send(self, fn_name: str, *args) -> None:
        with self._send_lock:
            getattr(self.m.mav, fn_name)(*args)

    def _drain(self, q: queue.Queue) -> None:
        while True:
            try:
                q.get_nowait()
            except queue.Empty:
                return

    def command_long(self, command: int, *params, timeout: float = 0.5, retries: int = 3,
                     check: bool = True) -> int:
        """COMMAND_LONG with MAVSDK's retry policy (0.5 s, 3 retries);
        returns MAV_RESULT, raises CommandError unless ACCEPTED (if check)."""
        p = list(params) + [0.0] * (7 - len(params))
        return self._command(lambda conf: self.send(
            "command_long_send", self.target_system, 1, command, conf, *p), command, timeout, retries, check)

    def command_int(self, command: int, frame: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0,
                    x: int = 0, y: int = 0, z: float = 0.0, *, timeout: float = 0.5,
                    retries: int = 3, check: bool = True) -> int:
        return self._command(lambda conf: self.send(
            "command_int_send", self.target_system, 1, frame, command, 0, 0, p1, p2, p3, p4, x, y, z),
            command, timeout, retries, check)

    def _command(self, send, command, timeout, retries, check) -> int:
        self._drain(self._acks)
        for attempt in range(retries + 1):
            send(attempt)
            deadline = time.monotonic() + timeout
            while True:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                try:
                    ack = self._acks.get(timeout=left)
                except queue.Empty:
                    break
                if ack.command != command:
                    continue
                if ack.result == mavlink.MAV_RESULT_IN_PROGRESS:
                    deadline = time.monotonic() + timeout
                    continue
                if check and ack.result != mavlink.MAV_RESULT_ACCEPTED:
                    name = mavlink.enums["MAV_RESULT"][ack.result].name
                    raise CommandError(f"command {command} refused: {name}; STATUSTEXT: {self.last_text()}")
                return ack.result
        self._check_daemon()
        raise CommandError(f"command {command}: no COMMAND_ACK after {retries + 1} tries")

    def set_rate(self, msg_id: int, hz: float) -> None:
        """MAV_CMD_SET_MESSAGE_INTERVAL for this link (wall-clock Hz)."""
        self.command_long(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, 1e6 / hz)

    def set_mode(self, name: str) -> None:
        """PX4 mode by name through DO_SET_MODE, confirmed by the heartbeat."""
        main, sub = PX4_MODES[name.upper()]
        self.command_long(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, main, sub)
        want = px4_mode(main << 16 | sub << 24)
        self.wait(lambda: self.mode == want, 5, f"mode {want} in HEARTBEAT")

    def arm(self, timeout: float = 10.0) -> None:
        # Pre-arm checks may need the first seconds of sensor data: retry while denied.
        deadline = time.monotonic() + timeout
        while True:
            try:
                self.command_long(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
                break
            except CommandError:
                if time.monotonic() > deadline:
                    raise
                time.sleep(0.5)
        self.wait(lambda: self.armed, 5, "armed HEARTBEAT")

    def takeoff(self, alt_rel: float | None = None) -> None:
        """NAV_TAKEOFF; NaN altitude = MIS_TAKEOFF_ALT (PX4 semantics)."""
        alt = math.nan
        if alt_rel is not None:
            self.param_set("MIS_TAKEOFF_ALT", alt_rel)
        self.command_long(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, 0, 0, math.nan, math.nan, math.nan, alt)

    def wait_altitude(self, z_enu: float, tol: float = 0.1, timeout: float = 60.0) -> None:
        self.wait(lambda: self.samples and abs(self.samples[-1].pos[2] - z_enu) < tol,
                  timeout, f"altitude {z_enu:.2f} m")

    def reposition_enu(self, x: float, y: float, z: float, yaw_enu: float | None = None) -> None:
        """DO_REPOSITION (goto) to a local ENU point, sent as AMSL lat/lon
        around HOME_POSITION (frame 0, as MAVSDK and QGC send it)."""
        from .trajectory import ned_to_global, yaw_enu_to_ned

        lat, lon, alt = ned_to_global(y, x, -z, self.home())
        yaw = math.nan if yaw_enu is None else float(yaw_enu_to_ned(yaw_enu))
        self.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL,
                         -1, mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0, yaw,
                         int(round(lat * 1e7)), int(round(lon * 1e7)), alt)

    # --- parameters ------------------------------------------------------------
    def _param_wait(self, name: str, timeout: float):
        deadline = time.monotonic() + timeout
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                return None
            try:
                m = self._params.get(timeout=left)
            except queue.Empty:
                return None
            pid = m.param_id if isinstance(m.param_id, str) else m.param_id.decode()
            if pid.rstrip("\0") == name:
                return m

    def param_get(self, name: str, retries: int = 3):
        """(value, MAV_PARAM_TYPE) of a parameter, decoded bytewise."""
        self._drain(self._params)
        for _ in range(retries + 1):
            self.send("param_request_read_send", self.target_system, 1, name.encode(), -1)
            m = self._param_wait(name, 1.0)
            if m is not None:
                if m.get_type() == "PARAM_ERROR":
                    raise CommandError(f"PARAM_REQUEST_READ {name}: error {m.error}")
                return decode_param(m.param_value, m.param_type), m.param_type
        self._check_daemon()
        raise CommandError(f"no PARAM_VALUE for {name}")

    def param_set(self, name: str, value: float, retries: int = 3) -> float:
        """PARAM_SET with the parameter's own type (PX4 bytewise encoding),
        checked against the echo; raises CommandError if refused."""
        _, ptype = self.param_get(name)
        wire = encode_param(value, ptype)
        self._drain(self._params)
        for _ in range(retries + 1):
            self.send("param_set_send", self.target_system, 1, name.encode(), wire, ptype)
            m = self._param_wait(name, 1.0)
            if m is None:
                continue
            if m.get_type() == "PARAM_ERROR":
                raise CommandError(f"PARAM_SET {name}={value} refused (error {m.error}): {self.last_text()}")
            got = decode_param(m.param_value, m.param_type)
            if not math.isclose(got, value, rel_tol=1e-6, abs_tol=1e-9):
                raise CommandError(f"PARAM_SET {name}={value} refused, still {got}: {self.last_text()}")
            return got
        self._check_daemon()
        raise CommandError(f"PARAM_SET {name}: no echo")


_INT_TYPES = {
    mavlink.MAV_PARAM_TYPE_UINT8: "<B", mavlink.MAV_PARAM_TYPE_INT8: "<b",
    mavlink.MAV_PARAM_TYPE_UINT16: "<H", mavlink.MAV_PARAM_TYPE_INT16: "<h",
    mavlink.MAV_PARAM_TYPE_UINT32: "<I", mavlink.MAV_PARAM_TYPE_INT32: "<i",
}


def decode_param(wire: float, ptype: int) -> float:
    """PX4 bytewise encoding: an integer parameter's bytes sit in the float."""
    if ptype in _INT_TYPES:
        raw = struct.pack("<f", wire)
        size = struct.calcsize(_INT_TYPES[ptype])
        return float(struct.unpack(_INT_TYPES[ptype], raw[:size])[0])
    return float(wire)


def encode_param(value: float, ptype: int) -> float:
    if ptype in _INT_TYPES:
        fmt = _INT_TYPES[ptype]
        raw = struct.pack(fmt, int(round(value))).ljust(4, b"\0")
        return struct.unpack("<f", raw)[0]
    return float(value)


# --- MAVSDK ------------------------------------------------------------------

@contextlib.asynccontextmanager
async def mavsdk_system(url: str, timeout: float = 20.0):
    """`async with mavsdk_system("udpin://0.0.0.0:14540") as drone:` — the
    MAVSDK-Python 4.x connection (`mavsdk.asyncio`) to the first autopilot."""
    from mavsdk.asyncio import ComponentType, Configuration, Mavsdk

    cfg = Configuration.create_with_component_type(ComponentType.GROUND_STATION)
    async with Mavsdk(cfg) as sdk:
        await sdk.add_any_connection(url)
        system = await sdk.first_autopilot(timeout_s=timeout)
        if system is None:
            raise TimeoutError(f"MAVSDK: no autopilot on {url} within {timeout:.0f} s")
        yield system
