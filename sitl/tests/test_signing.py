"""MAVLink 2 message signing (issue 12, SPEC §10) with the real clients.

The daemon runs with `--signing-key` (MAV_SIGN_CFG 1, the default):
- pymavlink signing with the key (`setup_signing`) arms, and every frame the
  daemon sends it verifies against the key (no unsigned frame is let in);
- pymavlink without the key, and a replayed capture of the signed arm, are
  ignored (no COMMAND_ACK, still disarmed);
- MAVSDK-Python 4.1.0 has no signing API (nothing in `mavsdk` sets a key),
  so the test is the other half: an unsigned MAVSDK client sees the vehicle
  (heartbeats are accepted unsigned) but its arm is ignored.
"""

from __future__ import annotations

import asyncio
import time

import pytest
from pymavlink import mavutil

from quadsitl_gcs.link import mavsdk_system

mavlink = mavutil.mavlink
KEY = bytes(range(32))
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
