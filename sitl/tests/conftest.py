"""Shared fixtures of the ground-station suite.

Every test talks to a real `target/release/quadsitl run` over real UDP
sockets with the real clients (pymavlink, MAVSDK-Python 4.x, MAVProxy).

- SITL_SPEED (env, default 10): the sim/wall factor daemons run at, the
  highest the clients allow (sitl/README.md "Speeds"): MAVSDK's, pymavlink's
  and MAVProxy's timeouts are wall-clock (3 s heartbeat, 0.5 s command ACK,
  mission retries), telemetry rates follow sim time (the same samples per
  simulated second at any speed), so only the traffic grows with the speed.
- SITL_OFFBOARD_SPEED (env, default 2): offboard flights. Their setpoints
  are stamped with the script's estimate of the vehicle's sim time, from
  the telemetry the same script receives (speed times the sim rate per
  wall second), so every wall millisecond the estimate or the send lags
  is `speed` ms of lag of the reference. With the least-delayed-sample
  clock (link.SimClock) at 4, under a load average of 15-17 with the suite
  at nice 19, the circle's reference lagged 32-37 ms of sim time on
  average (RMS 5.78-6.07 cm, bound 6.24 cm) and the sinusoid's RMS was
  0.78-0.81 cm (bound 1.5 cm), each flown alone; in the suite at a load
  of 11-15 they failed in 2 of 3 runs (circle RMS up to 40 cm), while at
  2 the suite passed at the same load in 140 s against 134 s at 4 (the
  load, not the offboard circle, set the pace). At 8 the client fell
  0.2-1.5 s of sim time behind in receiving its own telemetry (RMS 26 cm).
- SITL_MAVPROXY_SPEED (env, default 10) with MAVPROXY_ARGS: MAVProxy
  handles and prints every message in Python, so its daemon keeps its
  streams on the wall clock (`--stream-clock wall`, the daemon's option
  for a client that cannot take X times the traffic): it gets the traffic
  of 1x at any speed. With sim-clock streams it lost its MISSION_ACK at 4
  (3 of 4 runs, load average 16-18) and at 10 (once).
- Tests run in parallel (pytest-xdist, sitl/pytest.ini, six workers): most
  of their time is waiting on sim time, not CPU. The tests add up to about
  330 s; alone on the 2-core machine the suite took 110 s with three
  workers and 79-81 s with six (2026-12-18, beside two helpers' builds at
  autogroup nice 19), where the offboard circle (60 s) and the daemons'
  start-up set the floor. Each worker tags its daemons (RUN_TAG in their
  environment), and its session ends by checking that none of its daemons
  is still running ("no daemon process left behind").
- Latency-bound flights: the offboard flights (their setpoints follow the
  script's estimate of the vehicle's clock) and the pymavlink stick pilot
  (a leg lasts until its loop centres the sticks) measure the client's
  timing as much as the vehicle. At six workers, among flights at 10x
  whose Python clients parse several thousand messages a second, they
  failed their bounds (offboard circle 1 s-average 2.20 cm against 2.14, a
  12.0 m stick leg against 10 +- 1.5): so they run PRIORITY_NICE below the
  rest (`run_script(priority=True)`, the `priority` fixture), where the
  process may raise itself (root, as in CI); elsewhere they run as they
  are. The same runs showed the daemon giving up 100-135 ms of sim time
  (overruns) while a wake-up probe at the same priority never waited over
  25 ms: the cause is not found (docs/daemon.md). The scripts' clock
  (link.SimClock) follows such a slip within 0.15 s of wall time.
- The CPU-bound tests (matplotlib: the figures of the hover flight, of the
  headless CSVs and of the small campaign) are one xdist group, PLOTS:
  one worker draws them one after another, so at most one core goes to
  plotting and the flights on the other workers, which wait on sim time
  and are the load-sensitive ones, keep the other. xdist dispatches the
  largest group first, then single tests in collection order.
- Long tests first: the suite's wall time is its longest tests plus
  whatever is left for the workers after them, so the long ones
  (LONGEST_FIRST, measured with `--durations`) are dispatched first and the
  short ones fill the gaps. A test missing from the list just runs in file
  order.
- Nothing here skips: a test exercises its feature and fails without it.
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

from quadsitl_gcs.daemon import RUN_TAG, Daemon, running_daemon_pids  # noqa: E402
from quadsitl_gcs.paths import REPO_DIR, quadsitl_bin  # noqa: E402

SPEED = float(os.environ.get("SITL_SPEED", "10"))
OFFBOARD_SPEED = float(os.environ.get("SITL_OFFBOARD_SPEED", "2"))
MAVPROXY_SPEED = float(os.environ.get("SITL_MAVPROXY_SPEED", "10"))
MAVPROXY_ARGS = ("--stream-clock", "wall")
# xdist_group of every test that plots (module docs).
PLOTS = "plots"
# This process's tag (every xdist worker imports conftest in its own process).
TAG = str(os.getpid())
os.environ[RUN_TAG] = TAG
PYTHON = sys.executable


# Node-id prefixes in dispatch order (durations from pytest --durations=0,
# SITL_SPEED 10 / offboard 2 and 4 / MAVProxy 10 with wall-clock streams); the
# PLOTS group goes first whatever its place here (xdist sends the largest
# group first), then the long flights that wait on sim time, longest
# first. Order only: nothing is selected or left out by it.
LONGEST_FIRST = (
    "test_paper_flights.py::test_hover_holds_the_paper_set_point",  # PLOTS: the hover flight, then its plots
    "test_offline.py::test_plot_csv",
    "test_campaign.py::test_plot_campaign",
    "test_paper_flights.py::test_circle_with_noise_and_uncertainty[offboard]",
    "test_paper_flights.py::test_sinusoid_offboard_with_shock",
    "test_missions.py::test_mavproxy_wp_load",
    "test_sticks.py::test_pymavlink_flies_a_10_m_square",
    "test_paper_flights.py::test_circle_with_noise_and_uncertainty",
    "test_lossy.py::test_mavsdk_round_trip_and_params_through_loss",
    "test_lossy.py::test_pymavlink_round_trip_and_params_through_loss",
    "test_logs.py::test_ulog_and_log_protocol",
    "test_sticks.py::test_mavsdk_follow_me",
    "test_missions.py::test_fly_mission_script",
    "test_campaign.py::test_dask_command_line",
)


def _rank(item) -> int:
    nodeid = item.nodeid.split("tests/", 1)[-1]
    for k, prefix in enumerate(LONGEST_FIRST):
        if nodeid.startswith(prefix):
            return k
    return len(LONGEST_FIRST)


def pytest_collection_modifyitems(session, config, items):
    """Longest first (module docs); a stable sort, the same on every worker.

    And the xdist groups: `--dist loadgroup` sends the tests whose node id
    ends in the same `@name` to one worker. pytest-xdist 3.8.0 adds that
    suffix by assigning `item._nodeid`, and pytest 9.2 no longer reads it
    (the id is `item._id`, a NodeId), so every `xdist_group` mark had no
    effect (a minimal two-test group ran on two workers): the hover flight
    and the small campaign ran once per worker that drew one of their
    tests. The suffix is set here, where pytest reads it, and not twice
    should xdist's own assignment work again."""
    items.sort(key=_rank)
    # A worker's own `dist` is "no"; xdist leaves `loadgroup` set for it.
    if os.environ.get("PYTEST_XDIST_WORKER") and getattr(config.option, "loadgroup", False):
        for item in items:
            names = sorted({str(m.args[0] if m.args else m.kwargs.get("name", "default"))
                            for m in item.iter_markers("xdist_group")})
            suffix = "@" + "_".join(names)
            if names and not item.nodeid.endswith(suffix):
                _set_nodeid(item, item.nodeid + suffix)


def _set_nodeid(item, nodeid: str) -> None:
    # pytest 9.2 keeps the id as a NodeId in `_id` (`nodeid` is its str);
    # xdist 3.8.0 still writes `_nodeid`, which nothing reads any more.
    if hasattr(item, "_id"):
        from _pytest.nodeid import NodeId

        item._id = NodeId.parse(nodeid)
    else:
        item._nodeid = nodeid


def pytest_sessionstart(session):
    """Every daemon test needs the release build; without it the run fails
    here, loudly, instead of test by test with a bare FileNotFoundError."""
    if not quadsitl_bin().exists():
        pytest.exit(f"{quadsitl_bin()} not built: run `cargo build --release`", returncode=1)


@pytest.hookimpl(hookwrapper=True)
def pytest_runtest_makereport(item, call):
    """No test of this suite may skip (an empty parametrization, a stray
    `pytest.skip`): a missing feature is a failure, reported as one."""
    outcome = yield
    rep = outcome.get_result()
    if rep.skipped and not hasattr(rep, "wasxfail"):
        rep.outcome = "failed"
        rep.longrepr = f"skipped, and this suite does not skip: {rep.longrepr}"


@pytest.fixture(scope="session", autouse=True)
def no_daemon_left_behind():
    before = set(running_daemon_pids(TAG))
    yield
    deadline = time.monotonic() + 5
    while True:
        left = set(running_daemon_pids(TAG)) - before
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


# How much the latency-bound flights are raised above the rest of the suite
# (module docs, "Latency-bound flights"): a nice difference of 10 is a CPU
# weight ratio of about 9 to 1 in the kernel's scheduler.
PRIORITY_NICE = -10


def raise_priority() -> None:
    """In a child before exec: nice PRIORITY_NICE below its parent, where
    allowed (root, or CAP_SYS_NICE); elsewhere it runs as it is."""
    try:
        os.setpriority(os.PRIO_PROCESS, 0, os.getpriority(os.PRIO_PROCESS, 0) + PRIORITY_NICE)
    except OSError:
        pass


@pytest.fixture
def priority():
    """For a latency-bound test flown in the worker's own process (a
    pymavlink pilot timing its sticks): this process, and the daemons it
    starts meanwhile, PRIORITY_NICE below the suite for the test's length."""
    old = os.getpriority(os.PRIO_PROCESS, 0)
    raise_priority()
    yield
    os.setpriority(os.PRIO_PROCESS, 0, old)


def run_script(name: str, *args, timeout: float = 240.0, env=None, priority: bool = False):
    """Run `python sitl/<name>.py args…`; returns CompletedProcess (text).

    priority: the script and everything it starts (its daemon, mavsdk_server)
    run PRIORITY_NICE below the suite, for flights whose result depends on
    the client's timing."""
    cmd = [PYTHON, str(SITL / name), *map(str, args)]
    e = dict(os.environ)
    e.update(env or {})
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout, cwd=REPO_DIR, env=e,
                       preexec_fn=raise_priority if priority else None)
    print(f"$ {' '.join(cmd)}\n--- stdout ---\n{r.stdout}\n--- stderr ---\n{r.stderr[-3000:]}")
    return r
