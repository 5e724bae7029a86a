"""MAVLink 2 message signing (issue 12, SPEC §10) with the real clients.

The daemon runs with `--signing-key` (MAV_SIGN_CFG 1, the default):
- pymavlink signing with the key (`setup_signing`) arms, and every frame the
  daemon sends it verifies against the key (no unsigned frame is let in);
- pymavlink without the key, and a replayed capture of the signed arm, are
  ignored (no COMMAND_ACK, still disarmed);
- MAVSDK-Python 4.1.0 has no signing API (nothing in `mavsdk` nor in its
  C++ core, libcmavsdk, sets a key; mavlink/MAVSDK#1060): an unsigned MAVSDK
  client sees the vehicle (heartbeats are accepted unsigned) but its arm is
  ignored, and the daemon's report (STATUSTEXT and log) counts what it
  refused;
- through `sitl/signing_proxy.py` (what a signing radio or router does) the
  same MAVSDK client arms, flies a mission and lands; the capture of its
  signed traffic, replayed, is ignored: every frame counted as a replay,
  nothing sent back to the replaying address, no arming.
"""

from __future__ import annotations

import asyncio
import math
import re
import socket
import time

import pytest
from conftest import SPEED
from pymavlink import mavutil
from signing_proxy import SigningProxy
from signing_proxy import mavlink as mavlink2

from quadsitl_gcs import actions
from quadsitl_gcs.link import Vehicle, mavsdk_system
from quadsitl_gcs.trajectory import ned_to_global

mavlink = mavutil.mavlink
KEY = bytes(range(32))
# At most one signing report per this many seconds (src/link/mod.rs
# SIGNING_REPORT_WINDOW).
SIGNING_REPORT_WINDOW_S = 10.0
ARM_FORCE = 21196


def _conn(url, sysid, key=None):
    m = mavutil.mavlink_connection(url, source_system=sysid, source_component=190)
    if key is not None:
        # No unsigned frame accepted by this client either.
        m.setup_signing(key, sign_outgoing=True, allow_unsigned_callback=None, link_id=3)
    hb = m.wait_heartbeat(timeout=10)
    assert hb is not None, "no heartbeat from the vehicle"
    return m


def _arm(m, arm=True):
    m.mav.command_long_send(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                            1 if arm else 0, ARM_FORCE, 0, 0, 0, 0, 0)


def _ack(m, timeout):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        a = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=0.2)
        if a is not None and a.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return a.result
    return None


def _armed(m, timeout=3.0):
    """The armed flag of the next vehicle heartbeat."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=0.5)
        if hb is not None and m.target_system == 1 and hb.get_srcComponent() == 1:
            return bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    raise AssertionError("no vehicle heartbeat")


def _signed_observer(d):
    """A pymavlink GCS with the key on the GCS link (sysid 246), verifying
    every frame's signature: position and arming state for the flights."""
    v = Vehicle(d.gcs_pymavlink, daemon=d, speed_hint=SPEED, source_system=246)
    v.m.setup_signing(KEY, sign_outgoing=True, allow_unsigned_callback=None, link_id=3)
    v.wait_heartbeat()
    return v


REPORT = re.compile(r"Signing: ignored (\d+) unsigned, (\d+) badly signed, (\d+) replayed")


def _reports(d):
    """(unsigned, badly signed, replayed) of every signing report so far, from
    the daemon's log (the same text as its STATUSTEXT, which a client on a
    loaded machine may miss: one datagram, at most one per 10 s)."""
    return [tuple(map(int, m.groups())) for m in REPORT.finditer(d.stderr())]


async def _wait_report(d, pred, timeout, what):
    deadline = time.monotonic() + timeout
    while not any(pred(r) for r in _reports(d)):
        assert time.monotonic() < deadline, f"no {what} within {timeout:.0f} s: {_reports(d)}"
        d.check()
        await asyncio.sleep(0.2)


def test_pymavlink_signed_arms_unsigned_and_replay_ignored(daemon, tmp_path):
    d = daemon(extra_args=["--signing-key", KEY.hex()], state_dir=tmp_path)
    # Both on the GCS link: the unsigned one first.
    plain = _conn(d.gcs_pymavlink, 245)
    _arm(plain)
    assert _ack(plain, 1.5) is None, "an unsigned arm was answered"
    assert not _armed(plain)
    plain.close()

    gcs = _conn(d.gcs_pymavlink, 246, KEY)
    _arm(gcs)
    capture = gcs.mav.command_long_encode(1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0,
                                          1, ARM_FORCE, 0, 0, 0, 0, 0)
    assert _ack(gcs, 3.0) == mavlink.MAV_RESULT_ACCEPTED
    assert _armed(gcs)
    # A signed arm, captured as sent, then disarm, then the capture replayed.
    gcs.mav.send(capture)
    raw = bytes(capture.get_msgbuf())
    assert raw[2] & 0x01, "pymavlink did not sign"
    assert _ack(gcs, 2.0) == mavlink.MAV_RESULT_ACCEPTED
    _arm(gcs, False)
    assert _ack(gcs, 2.0) == mavlink.MAV_RESULT_ACCEPTED
    assert not _armed(gcs)
    gcs.write(raw)
    assert _ack(gcs, 1.5) is None, "a replayed arm was answered"
    assert not _armed(gcs)
    # pymavlink refuses badly signed and unsigned frames itself (no
    # allow_unsigned_callback): receiving all of the above means the
    # daemon's frames carry valid signatures.
    assert gcs.mav.signing.goodsig_count > 10
    assert gcs.mav.signing.badsig_count == 0
    assert gcs.mav.signing.unsigned_count == 0
    gcs.close()
    assert (tmp_path / "signing.key").stat().st_mode & 0o777 == 0o600


async def test_unsigned_mavsdk_is_ignored(daemon):
    from mavsdk.asyncio.plugins.action import ActionAsync, ActionError
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    d = daemon(extra_args=["--signing-key", KEY.hex()])
    async with mavsdk_system(d.api_mavsdk) as drone:
        act, tel = ActionAsync(drone), TelemetryAsync(drone)
        # It finds the vehicle (signed frames parse without the key) ...
        deadline = time.monotonic() + 15
        while not await tel.health_all_ok():
            assert time.monotonic() < deadline, f"no telemetry: {await tel.health()}"
            await asyncio.sleep(0.3)
        # ... but nothing it commands is obeyed.
        with pytest.raises(ActionError):
            await act.arm()
        await asyncio.sleep(1.0)
        assert not await tel.armed()
    # The daemon says what it ignored (first report at the first refusal).
    await _wait_report(d, lambda r: True, 5.0, "signing report")
    unsigned, bad, replayed = _reports(d)[-1]
    assert unsigned > 0 and bad == 0 and replayed == 0, _reports(d)


async def test_mavsdk_through_signing_proxy_flies_and_its_replay_is_ignored(daemon):
    from mavsdk.asyncio.plugins.mission import MissionAsync, MissionItem, MissionPlan
    from mavsdk.asyncio.plugins.telemetry import TelemetryAsync

    d = daemon(extra_args=["--signing-key", KEY.hex()])
    obs = _signed_observer(d)
    with SigningProxy(KEY, d.api_port) as proxy:
        async with mavsdk_system(proxy.mavsdk_url) as drone:
            # (A TelemetryAsync made after the takeoff once answered home() with NaN.)
            tel = TelemetryAsync(drone)
            await actions.takeoff(drone, obs, 2.0, timeout=60 / SPEED + 15)
            home = await tel.home()
            h = (home.latitude_deg, home.longitude_deg, 0.0)
            assert all(map(math.isfinite, h)), home
            items = []
            for n, e in [(2.0, 0.0), (0.0, 0.0)]:
                lat, lon, _ = ned_to_global(n, e, 0.0, h)
                items.append(MissionItem(latitude_deg=lat, longitude_deg=lon, relative_altitude_m=2.0,
                                         speed_m_s=float("nan"), is_fly_through=False,
                                         acceptance_radius_m=0.3, yaw_deg=float("nan"),
                                         loiter_time_s=0.0))
            mis = MissionAsync(drone)
            await mis.upload_mission(MissionPlan(items))
            await mis.start_mission()
            await actions.follow_progress(mis, obs, 60 / SPEED + 20, log=lambda _: None)
            await actions.land(drone, obs, timeout=60 / SPEED + 15, log=lambda _: None)
            # Everything MAVSDK sent went through the proxy, signed, and the
            # daemon refused none of it.
            assert proxy.counts["unsignable"] == 0, proxy.counts
            assert _reports(d) == [], "the daemon refused signed MAVSDK traffic"

            # The capture of all of it (arm, takeoff, mission, land), replayed
            # to the daemon from another socket.
            capture = list(proxy.captured)
            parser = mavlink2.MAVLink(None)
            parser.signing.secret_key = KEY  # verifies every signature
            sent = [m for dg in capture for m in parser.parse_buffer(dg) or []]
            assert sent and all(m.get_signed() for m in sent)
            commands = {m.command for m in sent if m.get_type() == "COMMAND_LONG"}
            assert mavlink.MAV_CMD_COMPONENT_ARM_DISARM in commands, commands
            assert sum(m.get_type() == "MISSION_ITEM_INT" for m in sent) >= len(items)
            frames = len(sent)
            replayer = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            replayer.bind(("127.0.0.1", 0))
            # Batched into datagrams of up to 4000 bytes (the daemon takes
            # 4096), so that one report counts them all (the report is
            # rate-limited: a count spread over several datagrams may be
            # completed one window later).
            batch = b""
            for dg in capture + [b""]:
                if batch and (not dg or len(batch) + len(dg) > 4000):
                    replayer.sendto(batch, proxy.vehicle_addr)
                    batch = b""
                batch += dg
            # Every frame counted as a replay, nothing answered, not armed.
            await _wait_report(d, lambda r: r[2] >= frames, SIGNING_REPORT_WINDOW_S + 5,
                               f"report of {frames} replays")
            assert _reports(d)[-1] == (0, 0, frames), (_reports(d), frames)
            print(f"replayed {frames} frames ({sum(map(len, capture))} bytes): reports {_reports(d)}")
            # Nothing answered, nor streamed: an address whose datagrams
            # were all refused is not learnt as a peer.
            replayer.settimeout(1.5)
            with pytest.raises(socket.timeout):
                dg = replayer.recv(65536)
                pytest.fail(f"the daemon sent the replayer {mavlink2.MAVLink(None).parse_buffer(dg)}")
            assert not obs.armed
            assert not await tel.armed()
            replayer.close()
    obs.close()
