"""Read a MAVLink telemetry log into the CSV's column names (ENU/FLU), so
`plot.py` draws the same figures from a `.tlog` as from the daemon's CSV.

Time base: the vehicle's `time_boot_ms` (simulation time), taken from
LOCAL_POSITION_NED; every other stream is interpolated onto it. Messages:
- LOCAL_POSITION_NED          -> t, x, y, z, vx, vy, vz
- POSITION_TARGET_LOCAL_NED   -> ref_x, ref_y, ref_z (and ref_v*, ref_a*, ref_yaw)
- ATTITUDE                    -> roll, pitch, yaw, p, q, r
- ATTITUDE_TARGET             -> att_ref_roll, att_ref_pitch, att_ref_yaw
- ACTUATOR_OUTPUT_STATUS      -> w1..w4 (rotor speeds, rad/s)
- SERVO_OUTPUT_RAW            -> w1..w4 when there is no ACTUATOR_OUTPUT_STATUS
- DEBUG_VECT "DIST_EST"       -> dist_x, dist_y, dist_z (the SMDO's v_hat,
                                 NED on the wire, as the CSV's dist_*)
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from pymavlink import mavutil

# SERVO_OUTPUT_RAW carries PWM in microseconds; the daemon maps 0..Omega_max
# linearly onto 1000..2000 us (the PX4/ArduPilot convention for a motor).
PWM_MIN, PWM_MAX = 1000.0, 2000.0
ROTOR_MAX_RAD_S = 330.0

# POSITION_TARGET_LOCAL_NED type_mask bits: set = field ignored.
_IGN_POS = 0x7
_IGN_VEL = 0x38
_IGN_ACC = 0x1C0
_IGN_YAW = 0x400


def _quat_to_euler(q):
    """(w, x, y, z) -> ZYX (roll, pitch, yaw)."""
    w, x, y, z = q
    roll = math.atan2(2 * (w * x + y * z), 1 - 2 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2 * (w * y - z * x))))
    yaw = math.atan2(2 * (w * z + x * y), 1 - 2 * (y * y + z * z))
    return roll, pitch, yaw


def messages(path: Path, types=None):
    """Yield (type, msg) from a tlog, skipping bad frames."""
    m = mavutil.mavlink_connection(str(path), robust_parsing=True)
    try:
        while True:
            msg = m.recv_match(type=types, blocking=False)
            if msg is None:
                break
            t = msg.get_type()
            # The daemon logs what it received too: keep the autopilot's own
            # messages (component 1), not the ground stations' (190, 230...).
            if t == "BAD_DATA" or msg.get_srcComponent() != 1:
                continue
            yield t, msg
    finally:
        m.close()


def read(path: Path) -> dict:
    """The record as {column: array} on LOCAL_POSITION_NED's time base."""
    cols = {k: [] for k in ("lp", "pt", "att", "attt", "act", "servo", "dbg")}
    for t, m in messages(Path(path)):
        if t == "LOCAL_POSITION_NED":
            cols["lp"].append((m.time_boot_ms / 1e3, m.x, m.y, m.z, m.vx, m.vy, m.vz))
        elif t == "POSITION_TARGET_LOCAL_NED":
            mask = m.type_mask
            nan = math.nan
            p = (m.x, m.y, m.z) if not mask & _IGN_POS else (nan,) * 3
            v = (m.vx, m.vy, m.vz) if not mask & _IGN_VEL else (nan,) * 3
            a = (m.afx, m.afy, m.afz) if not mask & _IGN_ACC else (nan,) * 3
            yaw = m.yaw if not mask & _IGN_YAW else nan
            cols["pt"].append((m.time_boot_ms / 1e3, *p, *v, *a, yaw))
        elif t == "ATTITUDE":
            cols["att"].append((m.time_boot_ms / 1e3, m.roll, m.pitch, m.yaw,
                                m.rollspeed, m.pitchspeed, m.yawspeed))
        elif t == "ATTITUDE_TARGET":
            cols["attt"].append((m.time_boot_ms / 1e3, *_quat_to_euler(m.q)))
        elif t == "ACTUATOR_OUTPUT_STATUS":
            cols["act"].append((m.time_usec / 1e6, *list(m.actuator)[:4]))
        elif t == "SERVO_OUTPUT_RAW":
            pwm = (m.servo1_raw, m.servo2_raw, m.servo3_raw, m.servo4_raw)
            w = [(p - PWM_MIN) / (PWM_MAX - PWM_MIN) * ROTOR_MAX_RAD_S for p in pwm]
            cols["servo"].append((m.time_usec / 1e6, *w))
        elif t == "DEBUG_VECT":
            name = m.name if isinstance(m.name, str) else m.name.decode(errors="ignore")
            if name.rstrip("\0") == "DIST_EST":
                cols["dbg"].append((m.time_usec / 1e6, m.x, m.y, m.z))
    if not cols["lp"]:
        raise ValueError(f"{path}: no LOCAL_POSITION_NED in the log")
    lp = np.array(cols["lp"])
    # Keep time strictly increasing (a second flight in one log restarts no
    # clock, but duplicates from two links would break interpolation).
    lp = lp[np.concatenate(([True], np.diff(lp[:, 0]) > 0))]
    t = lp[:, 0]
    d = {"t": t, "x": lp[:, 2], "y": lp[:, 1], "z": -lp[:, 3],
         "vx": lp[:, 5], "vy": lp[:, 4], "vz": -lp[:, 6]}

    def interp(rows, col, angle=False):
        a = np.array(rows)
        keep = np.concatenate(([True], np.diff(a[:, 0]) > 0))
        a = a[keep]
        y = a[:, col]
        ok = np.isfinite(y)
        if ok.sum() < 2:
            return np.full_like(t, np.nan)
        y = np.unwrap(y[ok]) if angle else y[ok]
        out = np.interp(t, a[ok, 0], y, left=np.nan, right=np.nan)
        return (out + math.pi) % (2 * math.pi) - math.pi if angle else out

    if cols["pt"]:
        pt = cols["pt"]
        d["ref_x"], d["ref_y"], d["ref_z"] = interp(pt, 2), interp(pt, 1), -interp(pt, 3)
        d["ref_vx"], d["ref_vy"], d["ref_vz"] = interp(pt, 5), interp(pt, 4), -interp(pt, 6)
        d["ref_ax"], d["ref_ay"], d["ref_az"] = interp(pt, 8), interp(pt, 7), -interp(pt, 9)
        d["ref_yaw"] = (math.pi / 2 - interp(pt, 10, angle=True) + math.pi) % (2 * math.pi) - math.pi
    if cols["att"]:
        at = cols["att"]
        # NED/FRD -> ENU/FLU for ZYX Euler angles: roll kept, pitch and the
        # body y/z rates negated, yaw = pi/2 - yaw.
        d["roll"] = interp(at, 1, angle=True)
        d["pitch"] = -interp(at, 2, angle=True)
        d["yaw"] = (math.pi / 2 - interp(at, 3, angle=True) + math.pi) % (2 * math.pi) - math.pi
        d["p"], d["q"], d["r"] = interp(at, 4), -interp(at, 5), -interp(at, 6)
    if cols["attt"]:
        a = cols["attt"]
        d["att_ref_roll"] = interp(a, 1, angle=True)
        d["att_ref_pitch"] = -interp(a, 2, angle=True)
        d["att_ref_yaw"] = (math.pi / 2 - interp(a, 3, angle=True) + math.pi) % (2 * math.pi) - math.pi
    rot = cols["act"] or cols["servo"]
    if rot:
        for i in range(4):
            d[f"w{i + 1}"] = interp(_retime(rot, t), i + 1)
    if cols["dbg"]:
        dbg = _retime(cols["dbg"], t)
        d["dist_x"], d["dist_y"], d["dist_z"] = interp(dbg, 2), interp(dbg, 1), -interp(dbg, 3)
    return d


def _retime(rows, t):
    """Streams stamped with time_usec: use them as sim time if they share the
    position clock's range, else (a wall-clock stamp) map them linearly onto it."""
    a = np.array(rows, dtype=float)
    ts = a[:, 0]
    if ts.size and t.size and (ts[0] > t[-1] + 5 or ts[-1] < t[0] - 5):
        span = ts[-1] - ts[0]
        a[:, 0] = t[0] + (ts - ts[0]) / span * (t[-1] - t[0]) if span > 0 else t[0]
    return [tuple(r) for r in a]
