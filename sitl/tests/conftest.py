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

import os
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
