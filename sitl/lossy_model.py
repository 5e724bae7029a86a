#!/usr/bin/env python3
"""Monte Carlo of a 50-item mission upload and download between MAVSDK's
mission transfer client and this vehicle's re-request policy (issue 12),
on a link that loses each datagram with probability `--loss` each way.
Not run in CI: it gives the figures behind the choices in
src/link/mission.rs (`resync`, `SERVE_WINDOW`, `ACK_REPEATS`).

The client side models MAVSDK's `mavlink_mission_transfer_client.cpp`
(UploadWorkItem / DownloadWorkItem): 0.5 s per step, 5 per item, counted by
sends and timeouts; on upload a request for an item already sent is a
retry, one for the item after the last sent a fresh start, one beyond
that ignored; on download every item received restarts the wait, only the
awaited one is kept. Delay 1 ms each way; no duplication or reordering.

    python sitl/lossy_model.py --loss 0.25 --trials 3000
"""

from __future__ import annotations

import argparse
import heapq
import random

RETRIES = 5
WAIT = 500.0  # ms
N = 50


class Sim:
    def __init__(self, loss: float, rng: random.Random, delay: float = 1.0):
        self.loss, self.rng, self.delay = loss, rng, delay
        self.q: list = []
        self.k = 0

    def at(self, t, kind, payload=None):
        self.k += 1
        heapq.heappush(self.q, (t, self.k, kind, payload))

    def send(self, t, to, msg):
        if self.rng.random() >= self.loss:
            self.at(t + self.delay, to, msg)


def upload(sim: Sim, resync_every: int, ack_copies: int, ack_every: float, req_copies: int = 1,
           last_alone: bool = False) -> str:
    """'ok' or why MAVSDK gave up. resync_every 0: plain re-requests;
    req_copies 2: every request sent twice, 5 ms apart; last_alone: the
    resync of the last item asks for the one before it alone (the last one
    at the next re-request)."""
    c = {"next": 0, "retries": 1, "counting": True, "gen": 0}
    v = {"have": 0, "backoff": 0, "gen": 0}

    def c_wait(t):
        c["gen"] += 1
        sim.at(t + WAIT, "c_timeout", c["gen"])

    def v_wait(t):
        # 80 ms first, then 150 ms (the bounds of the daemon's interval).
        v["gen"] += 1
        sim.at(t + (80.0 if v["backoff"] == 0 else 150.0), "v_timeout", v["gen"])

    sim.send(0.0, "v", ("count",))
    c_wait(0.0)
    while sim.q:
        t, _, kind, p = heapq.heappop(sim.q)
        if kind == "c_timeout" and p == c["gen"]:
            if c["retries"] >= RETRIES:
                return "timeout"
            c_wait(t)
            if c["counting"]:
                sim.send(t, "v", ("count",))
            c["retries"] += 1
        elif kind == "c" and p[0] == "req":
            c["counting"] = False
            seq = p[1]
            if c["next"] < seq:
                continue
            if c["next"] > seq:
                if c["retries"] >= RETRIES:
                    return "retries"
            else:
                c["retries"] = 0
            c_wait(t)
            c["next"] = seq
            sim.send(t, "v", ("item", seq))
            c["next"] += 1
            c["retries"] += 1
        elif kind == "c" and p[0] == "ack":
            return "ok" if c["next"] == N else "ack early"
        elif kind == "v" and p[0] == "count" and v["have"] == 0:
            sim.send(t, "c", ("req", 0))
            v_wait(t)
        elif kind == "v" and p[0] == "item" and p[1] == v["have"]:
            v["have"] += 1
            v["backoff"] = 0
            if v["have"] == N:
                v["gen"] += 1
                for k in range(ack_copies):
                    sim.at(t + k * ack_every, "v_ack")
                continue
            for k in range(req_copies):
                sim.send(t + 5.0 * k, "c", ("req", v["have"]))
            v_wait(t)
        elif kind == "v_ack":
            sim.send(t, "c", ("ack",))
        elif kind == "v_timeout" and p == v["gen"]:
            v["backoff"] += 1
            n = v["have"]
            if resync_every and v["backoff"] % resync_every == 0 and 0 < n < N - 1:
                sim.send(t, "c", ("req", n - 1))
            elif last_alone and resync_every and v["backoff"] % resync_every == 0 and n == N - 1:
                sim.send(t, "c", ("req", n - 1))
                v_wait(t)
                continue
            for k in range(req_copies):
                sim.send(t + 5.0 * k, "c", ("req", n))
            v_wait(t)
    return "stalled"


def download(sim: Sim, window: int, tries: int) -> str:
    c = {"next": None, "retries": 1, "gen": 0}
    v = {"seq": 0, "count": True, "tries": 0, "gen": 0}

    def c_wait(t):
        c["gen"] += 1
        sim.at(t + WAIT, "c_timeout", c["gen"])

    def v_serve(t, seq, count):
        v.update(seq=seq, count=count, tries=0)
        v["gen"] += 1
        sim.at(t + 80.0, "v_timeout", v["gen"])

    sim.send(0.0, "v", ("list",))
    c_wait(0.0)
    while sim.q:
        t, _, kind, p = heapq.heappop(sim.q)
        if kind == "c_timeout" and p == c["gen"]:
            if c["retries"] >= RETRIES:
                return "timeout"
            c_wait(t)
            sim.send(t, "v", ("list",) if c["next"] is None else ("req", c["next"]))
            c["retries"] += 1
        elif kind == "c" and p[0] == "count":
            c.update(next=0, retries=1)
            c_wait(t)
            sim.send(t, "v", ("req", 0))
        elif kind == "c" and p[0] == "item":
            c_wait(t)
            if c["next"] is not None and p[1] == c["next"]:
                if c["next"] + 1 == N:
                    return "ok"
                c["next"] += 1
                c["retries"] = 1
                sim.send(t, "v", ("req", c["next"]))
        elif kind == "v" and p[0] == "list":
            sim.send(t, "c", ("count",))
            v_serve(t, 0, True)
        elif kind == "v" and p[0] == "req":
            sim.send(t, "c", ("item", p[1]))
            v_serve(t, p[1], False)
        elif kind == "v_timeout" and p == v["gen"]:
            v["tries"] += 1
            if v["tries"] > tries:
                continue
            if v["count"]:
                sim.send(t, "c", ("count",))
            else:
                for s in range(v["seq"], min(N, v["seq"] + window)):
                    sim.send(t, "c", ("item", s))
            sim.at(t + 150.0, "v_timeout", p)
    return "stalled"


def rate(trials: int, seed: int, run) -> float:
    rng = random.Random(seed)
    lost = sum(run(Sim(args.loss, rng)) != "ok" for _ in range(trials))
    return 100.0 * lost / trials


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--loss", type=float, default=0.25)
    ap.add_argument("--trials", type=int, default=3000)
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args()
    print(f"loss {args.loss:.0%} each way, {args.trials} transfers of {N} items each")
    for name, every, copies, spacing, req, last in [
        ("upload, plain re-requests, ACK x4 at 80 ms", 0, 4, 80.0, 1, False),
        ("upload, resync every re-request, ACK x4 at 80 ms", 1, 4, 80.0, 1, False),
        ("upload, resync every 2nd re-request, ACK x4 at 80 ms", 2, 4, 80.0, 1, False),
        ("upload, resync every 2nd re-request, ACK x7 at 250 ms", 2, 7, 250.0, 1, False),
        # MAVSDK counts the second copy as a retry of the item it just sent.
        ("upload, as above, every request sent twice 5 ms apart", 2, 7, 250.0, 2, False),
        ("upload, resync every 2nd, ACK x7, the last item's resync alone", 2, 7, 250.0, 1, True),
    ]:
        lost = rate(args.trials, args.seed, lambda s: upload(s, every, copies, spacing, req, last))
        print(f"  {name}: {lost:.2f} % lost")
    for window in (2, 3):
        lost = rate(args.trials, args.seed, lambda s: download(s, window, 10))
        print(f"  download, {window} items pushed: {lost:.2f} % lost")
