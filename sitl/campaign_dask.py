#!/usr/bin/env python3
"""Run the shards of a `quadsitl campaign` on a Dask distributed cluster and
merge them (SPEC §10; issue 15).

Each shard K/N is one Dask task: the worker writes the campaign file (and
the scenario or mission file it names, at the same relative place) into a
temporary directory, runs `quadsitl campaign FILE --shard K/N`, and returns
the shard's `campaign.json` and `journal.jsonl`. The client writes them into
OUT/shards/K/ and joins them with `quadsitl campaign merge`, so OUT ends up
with the `flights.csv` and `summary.json` a single local run writes. Nothing
here distributes work itself: scheduling, retries and placement are Dask's.

    # on this machine (a LocalCluster with one worker per core)
    python3 sitl/campaign_dask.py missions/campaigns/circle-noise.toml --shards 8 --out campaigns/circle-noise
    # on a real cluster: start `dask scheduler` and `dask worker tcp://HOST:8786`
    # on each machine (with quadsitl on the worker's PATH or --quadsitl PATH), then
    python3 sitl/campaign_dask.py FILE.toml --scheduler tcp://HOST:8786 --shards 64 --out DIR
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import tomllib
from pathlib import Path

SITL = Path(__file__).resolve().parent
sys.path.insert(0, str(SITL))


def campaign_files(path: Path) -> tuple[dict[str, bytes], str]:
    """The files a worker needs, by path relative to its work directory (the
    campaign file and, when `scenario` names a file, that file), and the
    campaign file's path among them. Relative paths are kept (the campaign's
    fingerprint covers both files' bytes)."""
    text = path.read_bytes()
    files = {}
    scenario = tomllib.loads(text.decode()).get("scenario")
    rel_dir = Path("c")
    if isinstance(scenario, str):
        target = path.parent / scenario
        if target.is_file():
            # Enough directory levels that "../" in the scenario path stays inside.
            ups = sum(1 for p in Path(scenario).parts if p == "..")
            rel_dir = Path(*(["c"] * (ups + 1)))
            files[os.path.normpath(rel_dir / scenario)] = target.read_bytes()
    files[str(rel_dir / path.name)] = text
    return files, str(rel_dir / path.name)


def run_shard(files: dict[str, bytes], campaign: str, k: int, n: int, quadsitl: str, jobs: int) -> dict[str, str]:
    """One Dask task: fly shard k/n on this worker; returns its manifest and
    journal (text), or raises with quadsitl's message."""
    with tempfile.TemporaryDirectory(prefix=f"quadsitl-shard-{k}-") as tmp:
        for rel, data in files.items():
            p = Path(tmp) / rel
            p.parent.mkdir(parents=True, exist_ok=True)
            p.write_bytes(data)
        out = Path(tmp) / "out"
        cmd = [quadsitl, "campaign", str(Path(tmp) / campaign), "--shard", f"{k}/{n}", "--out", str(out)]
        if jobs:
            cmd += ["--jobs", str(jobs)]
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"shard {k}/{n}: {' '.join(cmd)}: exit {r.returncode}: {r.stderr.strip()}")
        return {
            "campaign.json": (out / "campaign.json").read_text(),
            "journal.jsonl": (out / "journal.jsonl").read_text(),
        }


def run(path: Path, out: Path, shards: int, client, quadsitl: str, local_quadsitl: str, jobs: int = 1) -> Path:
    """Runs `path` as `shards` Dask tasks on `client` and merges into `out`."""
    files, campaign = campaign_files(path)
    futures = [client.submit(run_shard, files, campaign, k, shards, quadsitl, jobs, pure=False)
               for k in range(1, shards + 1)]
    results = client.gather(futures)
    dirs = []
    for k, res in enumerate(results, start=1):
        d = out / "shards" / str(k)
        d.mkdir(parents=True, exist_ok=True)
        for name, text in res.items():
            (d / name).write_text(text)
        dirs.append(str(d))
    r = subprocess.run([local_quadsitl, "campaign", "merge", *dirs, "--out", str(out)], capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"merge: exit {r.returncode}: {r.stderr.strip()}")
    return out


def main(argv=None) -> int:
    from quadsitl_gcs.paths import quadsitl_bin

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("campaign", type=Path, help="campaign file (.toml)")
    ap.add_argument("--out", type=Path, help="output directory (default campaigns/<file stem>/)")
    ap.add_argument("--shards", type=int, default=0, help="number of shards (default: 4 per worker thread)")
    ap.add_argument("--scheduler", help="address of a running Dask scheduler (default: a LocalCluster here)")
    ap.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="LocalCluster workers (default: cores)")
    ap.add_argument("--quadsitl", default=None,
                    help="quadsitl binary on the workers (default: this repository's build for a LocalCluster, "
                         "`quadsitl` on the PATH for a scheduler)")
    ap.add_argument("--jobs", type=int, default=1, help="quadsitl threads per shard task (default 1)")
    a = ap.parse_args(argv)
    from dask.distributed import Client, LocalCluster

    local_bin = str(quadsitl_bin())
    out = a.out or Path("campaigns") / a.campaign.stem
    if a.scheduler:
        client, cluster = Client(a.scheduler), None
        worker_bin = a.quadsitl or "quadsitl"
    else:
        cluster = LocalCluster(n_workers=a.workers, threads_per_worker=1, processes=False)
        client = Client(cluster)
        worker_bin = a.quadsitl or local_bin
    try:
        threads = sum(client.nthreads().values()) or 1
        shards = a.shards or 4 * threads
        run(a.campaign, out, shards, client, worker_bin, local_bin, a.jobs)
        print(f"campaign_dask: {shards} shards on {threads} worker threads merged into {out}", file=sys.stderr)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
