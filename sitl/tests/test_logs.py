"""Flight logs, as PX4 users fetch and read them: every flight is written as
a PX4 ULog that pyulog opens (the estimate, the setpoints and the rotor
speeds under PX4's topic names), and the MAVLink log protocol lists and
serves those files to pymavlink (LOG_REQUEST_LIST / LOG_REQUEST_DATA /
LOG_ERASE, as QGC's Log Download page uses them) and to MAVSDK's log_files
plugin, byte for byte. Also the links: a message from a client on one link
that is not for the vehicle alone reaches the clients of the other link, as
PX4 forwards it, and the daemon's first words on stdout say how to connect."""

from __future__ import annotations

import asyncio

import math
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import SPEED
from pymavlink import mavutil
from pyulog import ULog
from test_clients import _ack, _gcs_heartbeat, _recv

from quadsitl_gcs.link import mavsdk_system

mavlink = mavutil.mavlink

TAKEOFF_ALT = 2.5


def _fly_one_hop(m) -> float:
    """Arm, take off to MIS_TAKEOFF_ALT, land; returns the highest altitude
    LOCAL_POSITION_NED reported."""
    m.wait_heartbeat(timeout=10)
    deadline = time.monotonic() + 15
    while True:
        _gcs_heartbeat(m)
        m.arducopter_arm()
        if _ack(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED:
            break
        assert time.monotonic() < deadline, "arming refused for 15 s"
        _drain(m, 0.5)
    m.mav.command_long_send(m.target_system, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0,
                            math.nan, 0, 0, math.nan, math.nan, math.nan, math.nan)
    assert _ack(m, mavlink.MAV_CMD_NAV_TAKEOFF).result == mavlink.MAV_RESULT_ACCEPTED
    top = -_recv(m, "LOCAL_POSITION_NED", 60 / SPEED + 10, lambda p: abs(p.z + TAKEOFF_ALT) < 0.1).z
    # Within 10 cm the takeoff reference may still be ramping: hover 3 s of
    # sim time so the record holds the reached setpoint.
    until = time.monotonic() + 3.0 / SPEED
    while time.monotonic() < until:
        p = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.2)
        if p is not None:
            top = max(top, -p.z)
    _gcs_heartbeat(m)
    m.set_mode("LAND")
    _recv(m, "HEARTBEAT", 60 / SPEED + 15, lambda h: not h.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    return top


def _drain(m, secs: float) -> None:
    """Wait `secs` while reading: telemetry on the sim clock at --speed 10
    fills a client's receive buffer within a second, and a full buffer drops
    the next ACK."""
    end = time.monotonic() + secs
    while time.monotonic() < end:
        m.recv_match(blocking=True, timeout=0.05)


def _ulogs(d) -> list[Path]:
    # The records are closed right after disarming; give the daemon a moment.
    deadline = time.monotonic() + 5
    while time.monotonic() < deadline:
        files = sorted(Path(d.log_dir).glob("*.ulg"))
        if files and all(f.with_suffix(".csv").exists() for f in files):
            return files
        time.sleep(0.1)
    return sorted(Path(d.log_dir).glob("*.ulg"))


def _download(m, log_id: int, size: int, timeout=20.0) -> bytes:
    """QGC's way: ask for the whole log, then re-ask for whatever did not
    arrive (LOG_DATA travels over UDP like everything else)."""
    got: dict[int, bytes] = {}
    deadline = time.monotonic() + timeout
    missing = [(0, size)]
    while missing:
        assert time.monotonic() < deadline, f"{len(missing)} ranges still missing after {timeout} s"
        ofs, n = missing[0]
        m.mav.log_request_data_send(m.target_system, 1, log_id, ofs, n)
        quiet_until = time.monotonic() + 0.5
        while time.monotonic() < quiet_until:
            msg = m.recv_match(type="LOG_DATA", blocking=True, timeout=0.1)
            if msg is None:
                continue
            assert msg.id == log_id
            if msg.count:
                got[msg.ofs] = bytes(msg.data[: msg.count])
                quiet_until = time.monotonic() + 0.3
        missing = []
        pos = 0
        for o in sorted(got):
            if o > pos:
                missing.append((pos, o - pos))
            pos = max(pos, o + len(got[o]))
        if pos < size:
            missing.append((pos, size - pos))
    out = bytearray()
    for o in sorted(got):
        out[o : o + len(got[o])] = got[o]
    return bytes(out[:size])


def test_ulog_and_log_protocol_with_pymavlink(daemon):
    # The paper's measurement: the record is checked against exact
    # values (takeoff setpoint, heights), which the sensor suite's
    # baro offset at arming (~0.2 m) would move.
    d = daemon(params={"SIM_SENSORS": 0})
    m = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    try:
        top = _fly_one_hop(m)
        # A log is listed once its writer has put it all on the disk
        # (src/link/logs.rs): on a busy machine that can be after the
        # disarm, so the client asks again, as QGC's Refresh does.
        deadline = time.monotonic() + 5.0
        while True:
            m.mav.log_request_list_send(m.target_system, 1, 0, 0xFFFF)
            e = m.recv_match(type="LOG_ENTRY", blocking=True, timeout=3)
            assert e is not None, "no LOG_ENTRY"
            if e.num_logs or time.monotonic() > deadline:
                break
            time.sleep(0.1)
        files = _ulogs(d)
        assert len(files) == 1, f"one flight, one .ulg: {files}"
        ulg = files[0]
        assert ulg.with_suffix(".tlog").exists() and ulg.with_suffix(".csv").exists()

        # --- the ULog, read by pyulog -------------------------------------
        log = ULog(str(ulg))
        topics = {d.name: d for d in log.data_list}
        for name in ("vehicle_local_position", "vehicle_attitude", "vehicle_local_position_setpoint",
                     "actuator_outputs", "vehicle_status", "vehicle_global_position"):
            assert name in topics, f"{name} missing from {sorted(topics)}"
        assert log.msg_info_dict["sys_name"] == "quadsitl"
        assert log.initial_parameters["MIS_TAKEOFF_ALT"] == pytest.approx(TAKEOFF_ALT)
        lp = topics["vehicle_local_position"].data
        t = lp["timestamp"]
        assert np.all(np.diff(t) > 0), "timestamps increase"
        # 50 Hz of sim time: the flight's duration in samples.
        dt = np.median(np.diff(t)) * 1e-6
        assert dt == pytest.approx(0.02, rel=0.01)
        # The estimate climbed to the height telemetry reported, and came down.
        assert -lp["z"].min() == pytest.approx(top, abs=0.15)
        assert abs(lp["z"][-1]) < 0.2
        q = np.stack([topics["vehicle_attitude"].data[f"q[{i}]"] for i in range(4)])
        assert np.allclose(np.linalg.norm(q, axis=0), 1.0, atol=1e-4), "unit quaternions"
        sp = topics["vehicle_local_position_setpoint"].data
        assert np.nanmin(sp["z"]) == pytest.approx(-TAKEOFF_ALT, abs=0.05), "the takeoff setpoint"
        out = topics["actuator_outputs"].data
        assert np.all(out["noutputs"] == 4)
        rotor = np.stack([out[f"output[{i}]"] for i in range(4)])
        assert rotor.max() > 100, f"rotor speeds in rad/s, max {rotor.max():.0f}"
        st = topics["vehicle_status"].data
        assert 17 in st["nav_state"] and 18 in st["nav_state"], "Takeoff and Land (PX4 nav_state)"
        # Armed throughout (the last samples may show the disarm).
        assert (st["arming_state"] == 2).mean() > 0.95
        texts = [m.message for m in log.logged_messages]
        assert texts, "commander events are logged as text"

        # --- the log protocol ---------------------------------------------
        size = ulg.stat().st_size
        assert (e.id, e.num_logs, e.last_log_num, e.size) == (0, 1, 0, size)
        assert abs(e.time_utc - ulg.stat().st_mtime) < 5
        t0 = time.monotonic()
        data = _download(m, 0, size)
        wall = time.monotonic() - t0
        print(f"downloaded {size} bytes in {wall:.2f} s ({size / wall / 1e3:.0f} kB/s)")
        assert data == ulg.read_bytes()

        # Past the end, and a log that does not exist: an empty LOG_DATA.
        m.mav.log_request_data_send(m.target_system, 1, 0, size, 90)
        assert m.recv_match(type="LOG_DATA", blocking=True, timeout=3).count == 0
        m.mav.log_request_data_send(m.target_system, 1, 7, 0, 90)
        assert m.recv_match(type="LOG_DATA", blocking=True, timeout=3).count == 0

        # Erase: the flight's records are gone and the list is empty.
        m.mav.log_erase_send(m.target_system, 1)
        _drain(m, 0.3)
        assert not list(Path(d.log_dir).iterdir())
        m.mav.log_request_list_send(m.target_system, 1, 0, 0xFFFF)
        e = m.recv_match(type="LOG_ENTRY", blocking=True, timeout=3)
        assert e is not None and e.num_logs == 0
    finally:
        m.close()


async def test_mavsdk_log_files_list_and_download(daemon, tmp_path):
    from mavsdk.asyncio.plugins.log_files import LogFilesAsync
    from mavsdk.plugins.log_files import LogFilesResult

    # The paper's measurement: the record is checked against exact
    # values (takeoff setpoint, heights), which the sensor suite's
    # baro offset at arming (~0.2 m) would move.
    d = daemon(params={"SIM_SENSORS": 0})
    m = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    try:
        _fly_one_hop(m)
        _drain(m, 0.5)
        _gcs_heartbeat(m)
        m.arducopter_arm()
        assert _ack(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
        _drain(m, 1.0)
        m.arducopter_disarm()
        assert _ack(m, mavlink.MAV_CMD_COMPONENT_ARM_DISARM).result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        m.close()
    files = _ulogs(d)
    assert len(files) == 2, files
    async with mavsdk_system(d.api_mavsdk) as drone:
        lf = LogFilesAsync(drone)
        # Listed once on the disk whole (test above): asked again meanwhile.
        deadline = time.monotonic() + 5.0
        entries = await lf.get_entries()
        while len(entries) < 2 and time.monotonic() < deadline:
            await asyncio.sleep(0.2)
            entries = await lf.get_entries()
        assert [e.id for e in entries] == [0, 1]
        assert [e.size_bytes for e in entries] == [f.stat().st_size for f in files]
        for e, f in zip(entries, files):
            dest = tmp_path / f"{e.id}.ulg"
            last = None
            async for result, progress in lf.download_log_file(e, str(dest)):
                last = result
            assert last == LogFilesResult.SUCCESS
            assert dest.read_bytes() == f.read_bytes(), f"{f.name}: downloaded bytes differ"
            assert ULog(str(dest)).data_list, "the download opens in pyulog"


def test_forwarding_between_links_and_first_contact(daemon):
    """A STATUSTEXT from a client of the API link reaches the GCS link's
    clients (MAVSDK's send_status_message example, seen by QGC); a command
    for the autopilot alone is not passed on; HEARTBEATs are not forwarded."""
    d = daemon()
    gcs = mavutil.mavlink_connection(d.gcs_pymavlink, source_system=254)
    api = mavutil.mavlink_connection(d.api_pymavlink, source_system=245, source_component=190)
    try:
        # The API client first: while one client waits for a heartbeat the
        # other's socket fills with telemetry (sim-clock rates at --speed 10
        # are ~900 datagrams per wall second, past a default receive buffer
        # within a second), and a full buffer drops what is forwarded next.
        api.wait_heartbeat(timeout=10)
        gcs.wait_heartbeat(timeout=10)
        while gcs.recv_match(blocking=False) is not None:
            pass
        _gcs_heartbeat(gcs)  # the daemon learns the GCS peer's address
        api.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        api.mav.statustext_send(mavlink.MAV_SEVERITY_INFO, b"hello from the API link")
        api.mav.command_long_send(1, 1, mavlink.MAV_CMD_REQUEST_MESSAGE, 0,
                                  mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0)
        seen = []
        deadline = time.monotonic() + 3
        while time.monotonic() < deadline:
            msg = gcs.recv_match(blocking=True, timeout=0.2)
            if msg is not None and msg.get_srcSystem() == 245:
                seen.append(msg.get_type())
        assert "STATUSTEXT" in seen, f"from sysid 245 on the GCS link: {seen}"
        assert "COMMAND_LONG" not in seen, "a command for our autopilot is ours alone"
        assert "HEARTBEAT" not in seen, "heartbeats are not forwarded (PX4's default)"
    finally:
        gcs.close()
        api.close()
    out = d.stdout()
    assert out.startswith("quadsitl "), out
    assert "system id 1" in out
    assert f"udpin://0.0.0.0:{d.api_port}" in out and f"udpin:0.0.0.0:{d.gcs_port}" in out
    assert len(out.strip().splitlines()) <= 12, out
