"""Shared fixtures of the ground-station suite.

Every test talks to a real `target/release/quadsitl run` over real UDP
sockets with the real clients (pymavlink, MAVSDK-Python 4.x, MAVProxy).

- SITL_SPEED (env, default 4): the sim/wall factor daemons run at. MAVSDK's
  timeouts are wall-clock (3 s heartbeat, 0.5 s command ACK), so speeding
  up the simulation does not starve them; the limit is offboard streaming,
  where at 20-50 Hz wall the setpoints must still advance often in sim time.
- The session ends by checking that no daemon started from this repository
  is still running (issue 6: "no daemon process left behind").
"""

from __future__ import annotations

import math
import os
import queue
import subprocess
import sys
import time
from pathlib import Path

import pytest

SITL = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(SITL))

from quadsitl_gcs.daemon import Daemon, running_daemon_pids  # noqa: E402
from quadsitl_gcs.paths import REPO_DIR, quadsitl_bin  # noqa: E402

SPEED = float(os.environ.get("SITL_SPEED", "4"))
PYTHON = sys.executable


def _run_available() -> bool:
    if not quadsitl_bin().exists():
        return False
    r = subprocess.run([str(quadsitl_bin()), "run", "--help"], capture_output=True, text=True)
    return r.returncode == 0


RUN_AVAILABLE = _run_available()
needs_run = pytest.mark.skipif(
    not RUN_AVAILABLE,
    reason="waits on issue 4: `quadsitl run` (the MAVLink daemon, branch daemon) is not in this build")
needs_binary = pytest.mark.skipif(not quadsitl_bin().exists(),
                                  reason=f"{quadsitl_bin()} not built: run `cargo build --release`")


@pytest.fixture(scope="session", autouse=True)
def no_daemon_left_behind():
    before = set(running_daemon_pids())
    yield
    deadline = time.monotonic() + 5
    while True:
        left = set(running_daemon_pids()) - before
        if not left or time.monotonic() > deadline:
            break
        time.sleep(0.2)
    assert not left, f"quadsitl daemons left running after the suite: {sorted(left)}"


@pytest.fixture
def daemon():
    """Factory: daemon(speed=..., **kw) starts one, stopped after the test."""
    started = []

    def start(speed=SPEED, **kw):
        d = Daemon(speed, **kw).start()
        started.append(d)
        return d
    yield start
    for d in started:
        d.stop()


def run_script(name: str, *args, timeout: float = 240.0, env=None):
    """Run `python sitl/<name>.py args…`; returns CompletedProcess (text)."""
    cmd = [PYTHON, str(SITL / name), *map(str, args)]
    e = dict(os.environ)
    e.update(env or {})
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO_DIR, env=e)
    print(f"$ {' '.join(cmd)}\n--- stdout ---\n{r.stdout}\n--- stderr ---\n{r.stderr[-3000:]}")
    return r


def _probe_features() -> dict:
    """Ask a fresh daemon which issue-5/SPEC-§8 features it has, through the
    protocol itself, so a test is skipped only when its feature is provably
    absent (and runs by itself the day it lands):
    - offboard: after 0.5 s of SET_POSITION_TARGET_LOCAL_NED, DO_SET_MODE
      OFFBOARD is not "denied: no setpoint stream";
    - orbit: DO_ORBIT is not UNSUPPORTED;
    - mission_upload: MISSION_COUNT(1) is answered by MISSION_REQUEST_INT and
      the item by MISSION_ACK ACCEPTED;
    - records: the daemon writes something under --log-dir for an armed flight
      (checked by the test that flies, see test_paper_flights)."""
    from quadsitl_gcs.link import Vehicle, mavlink

    found = {}
    with Daemon(SPEED) as d, Vehicle(d.gcs_pymavlink, daemon=d) as v:
        v.wait_heartbeat()
        r = v.command_long(mavlink.MAV_CMD_DO_ORBIT, 4, 0.4, 0, 0, 0, 0, math.nan, check=False)
        found["orbit"] = r != mavlink.MAV_RESULT_UNSUPPORTED
        for _ in range(10):
            v.send("set_position_target_local_ned_send", 0, v.target_system, 1,
                   mavlink.MAV_FRAME_LOCAL_NED, 0x9F8, 0, 0, -2, 0, 0, 0, 0, 0, 0, 0, 0)
            time.sleep(0.05)
        v.statustext.clear()
        r = v.command_long(mavlink.MAV_CMD_DO_SET_MODE, 1, 6, 0, check=False)
        time.sleep(0.5)  # the STATUSTEXT saying why may come just after the ACK
        why = " ".join(t for _, _, t in v.statustext)
        found["offboard"] = not (r == mavlink.MAV_RESULT_DENIED and "setpoint stream" in why)
        v._drain(v._mission)
        v.send("mission_count_send", v.target_system, 1, 1, mavlink.MAV_MISSION_TYPE_MISSION)
        ok = False
        try:
            req = v._mission.get(timeout=1.5)
            if req.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST"):
                v.send("mission_item_int_send", v.target_system, 1, 0, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
                       mavlink.MAV_CMD_NAV_WAYPOINT, 1, 1, 0, 0.5, 0, math.nan, 465191000, 65668000, 3.0,
                       mavlink.MAV_MISSION_TYPE_MISSION)
                ack = v._mission.get(timeout=1.5)
                ok = ack.get_type() == "MISSION_ACK" and ack.type == mavlink.MAV_MISSION_ACCEPTED
        except queue.Empty:
            pass
        found["mission_upload"] = ok
    return found


@pytest.fixture(scope="session")
def features():
    if not RUN_AVAILABLE:
        pytest.skip("waits on issue 4: `quadsitl run` is not in this build")
    return _probe_features()


def require(features: dict, name: str) -> None:
    """Skip (with the daemon feature it waits on) if the probe found it absent."""
    why = {
        "offboard": "waits on issue 5 offboard: the daemon answers DO_SET_MODE OFFBOARD "
                    "'denied: no setpoint stream' while SET_POSITION_TARGET_LOCAL_NED streams",
        "orbit": "waits on issue 5 DO_ORBIT: the daemon answers MAV_CMD_DO_ORBIT UNSUPPORTED",
        "mission_upload": "waits on issue 5 mission protocol: the daemon does not accept a "
                          "MISSION_COUNT/MISSION_ITEM_INT upload",
    }
    if not features.get(name):
        pytest.skip(why[name])
