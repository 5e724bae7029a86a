"""Issue 12, lossy links, with the real clients: a 50-item mission round
trip and the full parameter list through a seeded proxy that drops 15 % and
25 % of the datagrams each way (3 % duplicated, 3 % reordered), with
MAVSDK-Python (MissionRaw, Param) and pymavlink transfers that time out
and retry as MAVSDK does (0.5 s, 5 sends per step).

One round trip per client and loss rate keeps the suite lean; the issue's
20 per rate are `sitl/lossy_roundtrips.py --rounds 20` (figures in
docs/daemon.md).
"""

from __future__ import annotations

import pytest

from quadsitl_gcs import lossy
from quadsitl_gcs.link import mavsdk_system


@pytest.mark.parametrize("loss", [0.15, 0.25])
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


@pytest.mark.parametrize("loss", [0.15, 0.25])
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
