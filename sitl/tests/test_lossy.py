"""Issue 12, lossy links, with the real clients: a 50-item mission round
trip and the full parameter list through a seeded proxy that drops 15 % and
25 % of the datagrams each way (3 % duplicated, 3 % reordered), with
MAVSDK-Python (MissionRaw, Param) and QGC-style pymavlink transfers
(QGC's timing, retries and system id; a download keeps items in arrival
order as QGC's PlanManager does, so an item pushed ahead of a lost one
would fail `lossy.same`).

A restart with --state-dir is checked here too (the same transfers).
One round trip per client and loss rate keeps the suite lean; the issue's
20 per rate are `sitl/lossy_roundtrips.py --rounds 20` (figures in
docs/daemon.md).
"""

from __future__ import annotations

import pytest

from quadsitl_gcs import lossy
from quadsitl_gcs.link import mavsdk_system


# 15 % only in the suite: at 25 % a 50-item transfer fails by chance about
# 5 % of the time whatever the vehicle does (an item lost on all of the
# client's sends, 50 × 0.25⁵), so a single trip there is a coin with a bias,
# not a test; the 20-round figures at both rates come from
# `python sitl/lossy_roundtrips.py --rounds 20` (docs/daemon.md), and the Rust
# suite checks 25 % with an allowance for that floor.
LOSSES = [0.15]


@pytest.mark.parametrize("loss", LOSSES)
def test_pymavlink_round_trip_and_params_through_loss(daemon, loss):
    d = daemon()
    with lossy.LossyProxy(d.api_port, loss, seed=int(loss * 100)) as proxy:
        m = lossy.connect(proxy.client_url, sysid=d.sysid)
        items = lossy.mission50(0)
        lossy.upload(m, items)
        assert lossy.same(lossy.download(m), items)
        if loss <= 0.15:
            # The parameter target is at 15 %; 25 % is the Rust suite's.
            params = lossy.read_all_params(m)
            assert len(params) == next(iter(params.values())).param_count
        up_seen, up_drop = proxy.counts["up"]
        assert up_drop > 0.5 * loss * up_seen, proxy.counts  # the proxy did drop
        m.close()


@pytest.mark.parametrize("loss", LOSSES)
async def test_mavsdk_round_trip_and_params_through_loss(daemon, loss):
    from mavsdk.asyncio.plugins.param import ParamAsync

    d = daemon()
    with lossy.LossyProxy(d.api_port, loss, seed=int(loss * 100) + 1) as proxy:
        async with mavsdk_system(proxy.mavsdk_url) as drone:
            await lossy.mavsdk_round_trip(drone, lossy.mission50(1))
            if loss <= 0.15:
                allp = await ParamAsync(drone).get_all_params()
                n = len(allp.int_params) + len(allp.float_params)
                assert n > 50 and any(p.name == "MIS_TAKEOFF_ALT" for p in allp.float_params)


def test_parameters_and_mission_survive_a_restart_with_pymavlink(daemon, tmp_path):
    """SPEC §10 --state-dir with a real client: a PARAM_SET and an upload,
    then a new daemon on the same directory gives both back; --no-state
    (the harness default) keeps nothing."""
    state = tmp_path / "state"
    items = lossy.mission50(2)
    d = daemon(state_dir=state)
    m = lossy.connect(d.api_pymavlink.replace("0.0.0.0", "127.0.0.1"), sysid=d.sysid)
    m.mav.param_set_send(m.target_system, 1, b"MPC_XY_CRUISE", 3.5, lossy.mavlink.MAV_PARAM_TYPE_REAL32)
    echo = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
    assert echo is not None and echo.param_value == pytest.approx(3.5)
    lossy.upload(m, items)
    m.close()
    d.stop()
    assert (state / "params.params").exists() and (state / "mission.plan").exists()

    for kept, kw in ((True, {"state_dir": state}), (False, {})):
        d = daemon(**kw)
        m = lossy.connect(d.api_pymavlink.replace("0.0.0.0", "127.0.0.1"), sysid=d.sysid)
        m.mav.param_request_read_send(m.target_system, 1, b"MPC_XY_CRUISE", -1)
        v = m.recv_match(type="PARAM_VALUE", blocking=True, timeout=3)
        back = lossy.download(m)
        m.close()
        d.stop()
        if kept:
            assert v.param_value == pytest.approx(3.5)
            assert lossy.same(back, items)
        else:
            # Back to the default (PX4's 5 m/s).
            assert v.param_value == pytest.approx(5.0) and back == []
