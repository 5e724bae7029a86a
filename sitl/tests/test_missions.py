"""Missions with the real clients: MAVSDK Mission and
MissionRaw (.plan import), pymavlink's item-by-item upload of a .waypoints
file, fly_mission.py, and MAVProxy (`wp load` + MISSION mode) headless.

(The offboard sinusoid and the do_orbit circle are flown by
test_paper_flights.py through fly_sinusoid.py and fly_circle.py.)
"""

from __future__ import annotations

import asyncio
import json
import math
import os
import queue
import subprocess
import sys
import threading
import time

import pytest
from conftest import MAVPROXY_ARGS, MAVPROXY_SPEED, SPEED, run_script

from quadsitl_gcs import missionfile
from quadsitl_gcs.link import Vehicle, mavlink, mavsdk_system
from quadsitl_gcs.paths import MISSIONS_DIR
from quadsitl_gcs.trajectory import ned_to_global

PLANS = sorted(MISSIONS_DIR.glob("*.plan"))
WAYPOINTS = sorted(MISSIONS_DIR.glob("*.waypoints"))


def test_missions_ship_in_both_formats():
    """The upload tests below loop over these; an empty list would pass them vacuously."""
    assert PLANS and WAYPOINTS, f"no *.plan or *.waypoints in {MISSIONS_DIR}"
    assert {p.stem for p in PLANS} <= {w.stem for w in WAYPOINTS}


def _pick(files, prefer=("hover", "circle")):
    for p in prefer:
        for f in files:
            if p in f.stem:
                return f
    return files[0]


async def _takeoff(drone, alt=None):
    from mavsdk.asyncio.plugins.action import ActionAsync
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    act, tel = ActionAsync(drone), TelemetryAsync(drone)
    deadline = time.monotonic() + 15
    while not (await tel.health()).is_armable:
        assert time.monotonic() < deadline, "never armable"
        await asyncio.sleep(0.3)
    if alt is not None:
        await act.set_takeoff_altitude(alt)
    alt = await act.get_takeoff_altitude()
    await act.arm()
    await act.takeoff()
    deadline = time.monotonic() + 60 / SPEED + 15
    async for p in tel.subscribe_position():
        if abs(p.relative_altitude_m - alt) < 0.15:
            return await tel.home()
        assert time.monotonic() < deadline, "takeoff: altitude not reached"


async def test_mavsdk_mission_upload_start_progress(daemon):
    """MissionAsync.upload_mission + start_mission + subscribe_mission_progress
    to the end, with a speed change on one item (MAVSDK adds a 178 item)."""
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan

    d = daemon()
    async with mavsdk_system(d.api_mavsdk) as drone:
        home = await _takeoff(drone, 3.0)
        h = (home.latitude_deg, home.longitude_deg, 0.0)
        items = []
        for i, (n, e) in enumerate([(3.0, 0.0), (3.0, 3.0), (0.0, 0.0)]):
            lat, lon, _ = ned_to_global(n, e, 0.0, h)
            it = MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=3.0,
                             speed_m_s=2.0 if i == 1 else float("nan"), is_fly_through=False,
                             acceptance_radius_m=0.3, yaw_deg=float("nan"), loiter_time_s=0.0)
            items.append(it)
        mis = MissionAsync(drone)
        await mis.upload_mission(MissionPlan(items))
        await mis.start_mission()
        seen = []
        deadline = time.monotonic() + 120 / SPEED + 20
        async for pr in mis.subscribe_mission_progress():
            seen.append((pr.current, pr.total))
            if pr.total and pr.current >= pr.total:
                break
            assert time.monotonic() < deadline, f"mission not finished: {seen}"
        assert seen[-1][0] == seen[-1][1] == 3, seen
        assert await mis.is_mission_finished()


async def _round_trip_raw(drone, items):
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    mr = MissionRawAsync(drone)
    await mr.upload_mission(items)
    back = await mr.download_mission()
    assert [(i.command, i.frame) for i in back] == [(i.command, i.frame) for i in items]
    for a, b in zip(back, items):
        assert (a.x, a.y) == (b.x, b.y) and math.isclose(a.z, b.z, abs_tol=1e-3)
    return mr


async def test_mission_raw_imports_and_uploads_a_shipped_plan(daemon):
    from mavsdk.asyncio.plugins.mission_raw import MissionRawAsync

    d = daemon()
    async with mavsdk_system(d.api_mavsdk) as drone:
        mr = MissionRawAsync(drone)
        for plan in PLANS:
            data = await mr.import_qgroundcontrol_mission(str(plan))
            assert data.mission_items, plan
            await _round_trip_raw(drone, list(data.mission_items))


def test_pymavlink_uploads_waypoints_item_by_item(daemon):
    d = daemon()
    with Vehicle(d.gcs_pymavlink, daemon=d, speed_hint=SPEED) as v:
        v.wait_heartbeat()
        for wp in WAYPOINTS:
            items, home = missionfile.read_waypoints(wp)
            missionfile.upload_pymavlink(v, items)
            # Download it back with the same protocol and compare.
            v._drain(v._mission)
            v.send("mission_request_list_send", v.target_system, 1, mavlink.MAV_MISSION_TYPE_MISSION)
            count = v._mission.get(timeout=3)
            while count.get_type() != "MISSION_COUNT":
                count = v._mission.get(timeout=3)
            assert count.count == len(items), wp
            for it in items:
                v.send("mission_request_int_send", v.target_system, 1, it.seq, mavlink.MAV_MISSION_TYPE_MISSION)
                got = v._mission.get(timeout=3)
                while got.get_type() != "MISSION_ITEM_INT":
                    got = v._mission.get(timeout=3)
                assert (got.seq, got.command) == (it.seq, it.command), wp
                assert (got.x, got.y) == it.wire_xy(), wp
            v.send("mission_ack_send", v.target_system, 1, mavlink.MAV_MISSION_ACCEPTED,
                   mavlink.MAV_MISSION_TYPE_MISSION)


@pytest.mark.parametrize("uploader,kind", [("mavsdk", "plan"), ("pymavlink", "waypoints")])
def test_fly_mission_script(tmp_path, uploader, kind):
    f = _pick(PLANS if kind == "plan" else WAYPOINTS)
    out = tmp_path / "r.json"
    r = run_script("fly_mission.py", f, "--uploader", uploader, "--speed", SPEED, "--json", out,
                   "--log-dir", tmp_path / "logs")
    assert r.returncode == 0, r.stderr[-3000:]
    assert "mission" in r.stdout
    res = json.loads(out.read_text())
    assert res["samples"] > 10
    # Against the daemon's own reference (POSITION_TARGET_LOCAL_NED, 25 Hz
    # wall, interpolated to the position stamps), measured at --speed 4:
    # hover.plan/.waypoints RMS 0.03 cm, max 0.37 cm; circle.plan 0.11 / 1.1 cm;
    # survey.waypoints (4 m/s legs) 0.64 / 1.95 cm. Bounds: 3x the worst.
    assert res["pos_rms_m"] < 0.02, res
    assert res["pos_max_m"] < 0.06, res


def test_mavproxy_wp_load_and_mission_completes(daemon, tmp_path):
    """MAVProxy, a real GCS, headless: `wp load FILE`, AUTO.MISSION, arm; the
    mission runs to completion (MISSION_CURRENT COMPLETED, landed, disarmed).

    Two MAVProxy 1.8.75 facts shape this test:
    - `--cmd` runs before MAVProxy has heard the vehicle; its udpin master
      has nowhere to send yet, so a `wp load` there is lost. `--cmd` only
      turns the heartbeat on here; the commands go to MAVProxy's stdin once it
      prints "online system".
    - `mode MISSION` fails for PX4 ("required argument is not a float": it
      passes pymavlink's px4_map tuple to set_mode), so AUTO.MISSION is set
      with `long DO_SET_MODE 1 4 4`, the command MAVSDK sends.
    MAVProxy uploads the file's home row as item 0 (ArduPilot style); the
    daemon takes it as a waypoint at home."""
    wp = _pick(WAYPOINTS)
    items, _ = missionfile.read_waypoints(wp)
    # The paper's measurement: the landed-altitude check reads the local
    # position, which on the sensor suite carries the barometer's slow drift
    # (metres over a long mission).
    d = daemon(speed=MAVPROXY_SPEED, params={"SIM_SENSORS": 0}, extra_args=MAVPROXY_ARGS)
    cmd = [sys.executable, "-m", "MAVProxy.mavproxy", f"--master={d.gcs_pymavlink}",
           "--no-state", "--cmd=set heartbeat 1"]
    p = subprocess.Popen(cmd, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                         text=True, cwd=tmp_path, env=dict(os.environ, TERM="dumb"))
    lines: queue.Queue = queue.Queue()
    log = []

    def pump():
        for ln in p.stdout:
            log.append(ln)
            lines.put(ln)
    threading.Thread(target=pump, daemon=True).start()

    def expect(pattern, timeout):
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            try:
                ln = lines.get(timeout=0.5)
            except queue.Empty:
                continue
            if pattern in ln:
                return ln
        raise AssertionError(f"MAVProxy never said {pattern!r}:\n{''.join(log)[-3000:]}")

    def say(command):
        p.stdin.write(command + "\n")
        p.stdin.flush()

    try:
        with Vehicle(d.api_pymavlink, daemon=d, speed_hint=MAVPROXY_SPEED) as v:
            v.wait_heartbeat()
            expect("online system", 20)
            say(f"wp load {wp}")
            expect(f"Sent all {len(items) + 1} waypoints", 20)  # + the home row
            expect("MISSION_ACK: TYPE_MISSION: ACCEPTED", 10)
            say("long DO_SET_MODE 1 4 4")
            v.wait(lambda: v.mode == "MISSION", 10, "MISSION mode set by MAVProxy")
            say("arm throttle")
            v.wait(lambda: v.armed, 10, "armed by MAVProxy")
            v.wait(lambda: (mc := v.latest.get("MISSION_CURRENT")) is not None
                   and getattr(mc, "mission_state", 0) == 5, 240 / MAVPROXY_SPEED + 30, "mission complete")
            if items[-1].command in (mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH):
                v.wait(lambda: not v.armed, 120 / MAVPROXY_SPEED + 20, "disarm at the end")
                assert abs(v.position_enu()[2]) < 0.1
    finally:
        if p.poll() is None:
            p.kill()
            p.wait(5)
