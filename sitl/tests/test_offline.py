"""Tests that need no running daemon: the shared reference trajectories
agree with what `quadsitl fly` flies, the metrics, `plot.py` on a headless
CSV, and the helper failing loudly when the daemon cannot start."""

from __future__ import annotations

import math
import subprocess

import numpy as np
import pytest
from conftest import PLOTS, run_script

from quadsitl_gcs import metrics, trajectory
from quadsitl_gcs.daemon import Daemon, DaemonDied
from quadsitl_gcs.paths import quadsitl_bin

PAPER = ("hover", "sinusoid", "circle")


@pytest.fixture(scope="module")
def headless_csv(tmp_path_factory):
    """The three paper flights, headless, as CSV (a few tens of ms each)."""
    out = {}
    d = tmp_path_factory.mktemp("headless")
    for sc in PAPER:
        p = d / f"{sc}.csv"
        subprocess.run([str(quadsitl_bin()), "fly", sc, "--csv", str(p)], check=True,
                       capture_output=True)
        out[sc] = p
    return out


@pytest.mark.parametrize("name", PAPER + ("sinusoid-lscaled", "circle-quiet"))
def test_reference_matches_the_daemons(name, tmp_path):
    """Scripts and daemon read the same missions/*.toml: the reference the
    script computes equals the ref_* columns `quadsitl fly` logs."""
    import plot

    csv = tmp_path / "f.csv"
    subprocess.run([str(quadsitl_bin()), "fly", name, "--csv", str(csv)], check=True, capture_output=True)
    d = plot.read_csv(csv)
    sc = trajectory.load(name)
    ref = sc.pos_enu(d["t"])
    for i, c in enumerate("xyz"):
        np.testing.assert_allclose(d[f"ref_{c}"], ref[:, i], atol=1e-9, err_msg=c)
    np.testing.assert_allclose(d["ref_vx"], sc.vel_enu(d["t"])[:, 0], atol=1e-9)
    np.testing.assert_allclose(d["ref_ax"], sc.acc_enu(d["t"])[:, 0], atol=1e-9)
    np.testing.assert_allclose(d["ref_yaw"], sc.yaw_enu(d["t"]), atol=1e-9)


def test_frames_round_trip():
    p = np.array([1.0, 2.0, 3.0])  # ENU
    assert np.allclose(trajectory.enu_to_ned(p), [2.0, 1.0, -3.0])
    assert np.allclose(trajectory.ned_to_enu(trajectory.enu_to_ned(p)), p)
    assert math.isclose(float(trajectory.yaw_enu_to_ned(math.pi / 4)), math.pi / 4)
    assert math.isclose(float(trajectory.yaw_enu_to_ned(math.pi / 3)), math.pi / 6)
    assert math.isclose(float(trajectory.yaw_enu_to_ned(0.0)), math.pi / 2)
    home = (47.397742, 8.545594, 488.0)
    lat, lon, alt = trajectory.ned_to_global(1.0, 4.0, -5.0, home)
    n, e, dn = trajectory.global_to_ned(lat, lon, alt, home)
    assert abs(n - 1.0) < 1e-9 and abs(e - 4.0) < 1e-9 and abs(dn + 5.0) < 1e-9
    # One metre north is ~9e-6 deg of latitude anywhere (111 km per degree).
    assert 8.9e-6 < lat - home[0] < 9.1e-6


def test_metrics():
    t = np.arange(0, 30, 0.1)
    err = np.where((t > 20) & (t < 22), 0.5, 0.01)
    peak, rec = metrics.recovery(t, err, 20.0)
    assert peak == 0.5 and rec == pytest.approx(2.0, abs=0.11)
    assert metrics.rms([3.0, 4.0]) == pytest.approx(math.sqrt(12.5))
    pos = np.array([[4.0, 0.0, 5.0], [0.0, 4.1, 5.0], [-3.9, 0.0, 5.0]])
    assert np.allclose(metrics.circle_error(pos, (0, 0), 4.0, 5.0), [0.0, 0.1, 0.1])


def test_sim_clock_extrapolates_the_least_delayed_sample(monkeypatch):
    """link.SimClock at 4x: samples received 20-60 ms late, one in 25 on
    time. The estimate follows the on-time ones (within 5 ms of sim time:
    the rate fitted through the delays is off by a fraction of a percent),
    where extrapolating the last sample would lag by 4x its delay (80-240
    ms)."""
    from quadsitl_gcs import link

    rng = np.random.default_rng(1)
    clock = link.SimClock(speed_hint=4.0)
    wall = 100.0
    for k in range(200):  # 50 Hz of sim time = 200 Hz of wall time at 4x
        sent = 100.0 + k / 200
        delay = 0.0 if k % 25 == 0 else rng.uniform(0.02, 0.06)
        wall = sent + delay
        clock.add(wall, 4.0 * (sent - 100.0))
    now = wall + 0.005
    monkeypatch.setattr(link.time, "monotonic", lambda: now)
    assert clock.rate() == pytest.approx(4.0, rel=0.02)
    truth = 4.0 * (now - 100.0)
    assert clock.now() == pytest.approx(truth, abs=5e-3)
    last_wall, last_sim = clock._pts[-1]
    assert truth - (last_sim + (now - last_wall) * clock.rate()) > 0.05


def test_sim_clock_follows_a_slip_of_the_vehicle_clock(monkeypatch):
    """link.SimClock at 2x when the daemon gives 135 ms of wall time up (an
    overrun: 270 ms of sim time never simulated), as measured in the
    six-worker suite. 0.2 s of wall time after the slip the estimate is back
    on the vehicle's clock within 10 ms of sim time; keeping the samples from
    before the slip would put it 270 ms ahead for the whole 1 s envelope.
    Receive delays of 20-60 ms on every sample (the test above) are no slip."""
    from quadsitl_gcs import link

    rng = np.random.default_rng(2)
    clock = link.SimClock(speed_hint=2.0)
    lost = 0.0
    wall = 100.0
    for k in range(1000):  # 100 Hz of wall time, 5 s
        sent = 100.0 + k / 100
        if sent >= 104.0:
            lost = 0.27
        if 104.0 <= sent < 104.135:
            continue  # the daemon's loop stalled: nothing sent
        wall = sent + rng.uniform(0.0, 0.01)
        clock.add(wall, 2.0 * (sent - 100.0) - lost)
        if sent >= 104.2:
            break
    now = wall + 0.005
    monkeypatch.setattr(link.time, "monotonic", lambda: now)
    truth = 2.0 * (now - 100.0) - lost
    assert clock.now() == pytest.approx(truth, abs=0.01)
    assert clock.rate() == pytest.approx(2.0, rel=0.02)


@pytest.mark.xdist_group(PLOTS)  # the CPU-bound plotting one at a time (conftest PLOTS)
@pytest.mark.parametrize("sc", PAPER)
def test_plot_csv(headless_csv, tmp_path, sc):
    import plot

    for sc, csv in [(sc, headless_csv[sc])]:
        if sc == "sinusoid":  # once through the command line, the rest in-process
            r = run_script("plot.py", csv, "--out", tmp_path)
            assert r.returncode == 0, r.stderr
        else:
            plot.plot(csv, tmp_path)
        for fig in ("position_3d", "position", "euler", "rotors", "disturbance"):
            png = tmp_path / f"{sc}_{fig}.png"
            assert png.exists() and png.stat().st_size > 5000, png
            assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_helper_raises_with_stderr_when_the_daemon_cannot_start():
    """A daemon that exits at start-up (here: an unknown parameter, SPEC §9
    exit 2) makes Daemon.start() raise DaemonDied carrying its stderr."""
    d = Daemon(4, params={"NO_SUCH_PARAM": 1}, startup_timeout=10)
    with pytest.raises(DaemonDied) as ei:
        d.start()
    assert ei.value.returncode not in (None, 0)
    assert ei.value.stderr.strip(), "stderr should be captured"
    assert ei.value.stderr.strip()[-200:] in str(ei.value)
    assert not d.alive()


def test_helper_raises_with_stderr_when_the_daemon_dies_in_flight():
    """A daemon killed while a client waits on it: the wait raises DaemonDied
    (with whatever the daemon wrote to stderr), not a bare timeout, and the
    process is reaped."""
    import os
    import signal

    from quadsitl_gcs.link import Vehicle

    with Daemon(4) as d:
        with Vehicle(d.gcs_pymavlink, daemon=d) as v:
            v.wait_heartbeat()
            os.kill(d.proc.pid, signal.SIGKILL)
            with pytest.raises(DaemonDied) as ei:
                v.wait(lambda: False, 10, "something that never comes")
            assert ei.value.returncode == -signal.SIGKILL
            assert "quadsitl stderr" in str(ei.value)
    assert not d.alive()


def test_a_script_killed_mid_flight_takes_its_daemon_along(tmp_path):
    """SIGTERM to fly_hover.py while it flies: its daemon is stopped too."""
    import signal
    import sys
    import time

    from conftest import SITL, TAG

    from quadsitl_gcs.daemon import running_daemon_pids

    def running():
        return set(running_daemon_pids(TAG))

    before = running()
    p = subprocess.Popen([sys.executable, str(SITL / "fly_hover.py"), "--speed", "4", "--log-dir", str(tmp_path)],
                         stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 30
        for line in p.stdout:
            if line.startswith("armed") or time.monotonic() > deadline:
                break
        assert running() - before, "the script's daemon should be running"
        p.send_signal(signal.SIGTERM)
        p.wait(15)
    finally:
        if p.poll() is None:
            p.kill()
            p.wait()
    deadline = time.monotonic() + 5
    while running() - before and time.monotonic() < deadline:
        time.sleep(0.1)
    assert not running() - before


@pytest.mark.parametrize("plan", sorted(__import__("quadsitl_gcs.paths", fromlist=["x"]).MISSIONS_DIR.glob("*.plan")),
                         ids=lambda p: p.stem)
def test_plan_and_waypoints_readers_agree(plan):
    """Our readers (used for pymavlink uploads and .waypoints through MAVSDK)
    turn each shipped mission's two formats into the same items."""
    from quadsitl_gcs import missionfile

    a, ha = missionfile.read(plan)
    b, hb = missionfile.read(plan.with_suffix(".waypoints"))
    assert ha == pytest.approx(hb)
    assert len(a) == len(b) > 0
    for x, y in zip(a, b):
        assert (x.seq, x.frame, x.command, x.current) == (y.seq, y.frame, y.command, y.current)
        assert x.wire_xy() == y.wire_xy()
        for u, v in zip((x.p1, x.p2, x.p3, x.p4, x.z), (y.p1, y.p2, y.p3, y.p4, y.z)):
            unset_u, unset_v = (u is None or math.isnan(u)), (v is None or math.isnan(v))
            assert unset_u == unset_v and (unset_u or u == pytest.approx(v))
