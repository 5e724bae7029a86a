"""The paper's flights end to end: each fly_*.py script starts its own
daemon, flies the paper's trajectory and reports the tracking error it
measured from telemetry (`--json`); the flight's records (SPEC §8) exist, the
tlog parses and `plot.py` draws the figures from it. The offboard sinusoid
and the DO_ORBIT circle are flown here.

Bounds: measured on this machine with `SITL_SPEED=4`, then given a margin;
each says where its number came from.
"""

from __future__ import annotations

import json
import math

import pytest
from conftest import OFFBOARD_SPEED, PLOTS, SPEED, run_script
from pymavlink import mavutil

from quadsitl_gcs.session import TELEMETRY_RATES

# LOCAL_POSITION_NED rate the scripts request (Hz of sim time: the daemon's
# streams follow the sim clock).
TELEMETRY_HZ = TELEMETRY_RATES[32]
# Before issue 16 the rate was 50 Hz of wall time and the suite ran at
# --speed 4: 12.5 samples per sim second. The sample bounds stay at least
# what they were then, whatever the speed: at 10x a loaded Python client
# receives only part of the 50 Hz (measured 24 per sim s on the mission
# circle, 9 on the offboard sinusoid, whose script also streams setpoints).
OLD_PER_S = TELEMETRY_HZ / 4


def samples_per_s(res) -> float:
    """Position samples the script received per second of sim time."""
    t0, t1 = res["window_s"]
    return res["samples"] / (t1 - t0)


def fly(script, tmp_path, *args, timeout=240, speed=SPEED, priority=False):
    out = tmp_path / "result.json"
    logs = tmp_path / "logs"
    r = run_script(script, "--speed", speed, "--json", out, "--log-dir", logs, *args, timeout=timeout,
                   priority=priority)
    assert r.returncode == 0, f"{script} failed:\n{r.stdout[-2000:]}\n{r.stderr[-3000:]}"
    res = json.loads(out.read_text())
    return res, logs, r


@pytest.fixture(scope="module")
def hover(tmp_path_factory):
    d = tmp_path_factory.mktemp("hover")
    res, logs, r = fly("fly_hover.py", d, "--tlog", d / "gcs.tlog")
    return res, logs, r, d / "gcs.tlog"


@pytest.mark.xdist_group(PLOTS)  # one hover flight, not one per worker; the plotting one at a time
def test_hover_holds_the_paper_set_point(hover):
    res, _, r, _ = hover
    assert "tracking error from telemetry" in r.stdout
    # Issue 6: within 5 cm of (0, 1, 2) after settling (mean of the hold's
    # last second, from LOCAL_POSITION_NED).
    assert res["final_err_m"] < 0.05, res
    # Over the whole hold after the 10 s transient window.
    assert res["pos_max_m"] < 0.05, res
    assert res["extra"]["final_yaw_err_rad"] < 0.02, res  # ~1 deg of pi/4


def check_tlog(path, tmp_path):
    """The tlog parses with pymavlink and holds HEARTBEAT, ATTITUDE and
    position for the whole flight; plot.py draws the figures from it."""
    m = mavutil.mavlink_connection(str(path))
    seen = {}
    armed = False
    while True:
        msg = m.recv_match(blocking=False)
        if msg is None:
            break
        t = msg.get_type()
        if t == "BAD_DATA":
            continue
        ts = getattr(msg, "_timestamp", 0.0)
        first, _ = seen.get(t, (ts, ts))
        seen[t] = (first, ts)
        if t == "HEARTBEAT" and msg.get_srcComponent() == 1:
            armed |= bool(msg.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    m.close()
    for need in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED", "GLOBAL_POSITION_INT"):
        assert need in seen, f"{need} missing from {path.name}: {sorted(seen)}"
    t_first = min(v[0] for v in seen.values())
    t_last = max(v[1] for v in seen.values())
    for need in ("HEARTBEAT", "ATTITUDE", "LOCAL_POSITION_NED"):
        a, b = seen[need]
        # "for the whole flight": from within 2 s of the log's start to within
        # 2 s of its end (wall-clock tlog stamps; HEARTBEAT is 1 Hz).
        assert a - t_first < 2.0 and t_last - b < 2.0, (need, a, b, t_first, t_last)
    assert armed, "the tlog never shows the vehicle armed"

    import plot

    pngs = plot.plot(path, tmp_path)
    want = {f"{path.stem}-tlog_{n}.png" for n in ("position_3d", "position", "euler", "rotors", "disturbance")}
    assert want <= {p.name for p in pngs}, pngs


@pytest.mark.xdist_group(PLOTS)  # one hover flight, not one per worker; the plotting one at a time
def test_ground_side_tlog_parses_and_plots(hover, tmp_path):
    """The tlog the script wrote of its own link (--tlog, as QGC does)."""
    check_tlog(hover[3], tmp_path)


@pytest.mark.xdist_group(PLOTS)  # one hover flight, not one per worker; the plotting one at a time
def test_daemon_flight_records(hover, tmp_path):
    """SPEC §8: one .tlog + .csv pair per arm-to-disarm flight under --log-dir."""
    _, logs, _, _ = hover
    assert logs.exists(), "the daemon wrote nothing under --log-dir for a full arm-to-disarm flight"
    tlogs = sorted(logs.rglob("*.tlog"))
    csvs = sorted(logs.rglob("*.csv"))
    assert len(tlogs) == 1 and len(csvs) == 1, sorted(logs.rglob("*"))
    check_tlog(tlogs[0], tmp_path)
    import plot

    assert len(plot.plot(csvs[0], tmp_path / "csv")) == 5


def test_sinusoid_offboard_with_shock(tmp_path):
    # Latency-bound: raised above the rest of the suite (conftest module docs).
    res, _, _ = fly("fly_sinusoid.py", tmp_path, speed=OFFBOARD_SPEED, priority=True)
    # ~48 s of sim (the recovery excluded), at least half of the samples at 12.5 Hz.
    assert res["samples"] > 0.5 * OLD_PER_S * 48, res
    # Tracking RMS from telemetry outside the shock's recovery. Measured
    # 0.39-0.48 cm at --speed 2 and 4 (the headless run: a few mm, the rest is
    # offboard setpoints arriving every 80 ms of sim time); bound 3x that.
    assert res["pos_rms_m"] < 0.015, res
    # The literal 10 ms shock: measured peak 20-22 cm, back within 5 cm for
    # good after 1.2-1.3 s; bounds are CONTROL.md §6.4's goals (peak <= 3 m,
    # recovery <= 5 s).
    assert res["shock_peak_m"] is not None and 0.05 < res["shock_peak_m"] < 3.0, res
    assert res["recovery_s"] is not None and res["recovery_s"] < 5.0, res


# The circle's telemetry is the measured state, with SIM_NOISE_VAR = 0.001
# white noise (sigma 3.2 cm per axis): noise alone gives an RMS of 4.47 cm on
# the distance to the circle (2 axes) and 5.48 cm on the distance to r(t)
# (3 axes). Measured at --speed 4: mission 4.63, orbit 4.28-4.55, offboard
# 5.39 cm. Bound: the noise floor plus 3 cm of tracking error in quadrature.
# The 1 s average of the error divides the noise by sqrt(samples per second),
# 50 Hz wall / SITL_SPEED: residual 1.26 cm (2-D) / 1.55 cm (3-D) at --speed 4,
# measured 1.14-1.53 cm (2.29 cm offboard at --speed 8); bound: that residual
# plus 2 cm of tracking error in quadrature. Max: ~700 samples of 3-D noise
# reach 4-4.5 sigma (measured 10.5-15.1 cm); bound 6 sigma + 1 cm.
CIRCLE_NOISE_FLOOR_M = {"mission": math.sqrt(2e-3), "orbit": math.sqrt(2e-3), "offboard": math.sqrt(3e-3)}


@pytest.mark.parametrize("method", ["mission", "orbit", "offboard"])
def test_circle_with_noise_and_uncertainty(tmp_path, method):
    speed = OFFBOARD_SPEED if method == "offboard" else SPEED
    res, _, _ = fly("fly_circle.py", tmp_path, "--method", method, speed=speed, priority=method == "offboard")
    assert res["samples"] > 0.5 * OLD_PER_S * 50, res  # >= 50 s of circle after the transient
    # The 1 s average divides the noise by sqrt(samples averaged): the bound
    # takes those received, and never more noise than at 12.5 per second.
    per_s = max(samples_per_s(res), OLD_PER_S)
    floor = CIRCLE_NOISE_FLOOR_M[method]
    assert res["extra"]["noise_floor_rms_m"] == pytest.approx(floor)
    assert res["pos_rms_m"] < math.hypot(floor, 0.03), res
    assert res["extra"]["smoothed_rms_m"] < math.hypot(floor / math.sqrt(per_s), 0.02), res
    assert res["pos_max_m"] < 6 * math.sqrt(1e-3) + 0.01, res
