"""Campaigns beyond one machine (issue 15): the Dask runner on a
LocalCluster merges into exactly what a local `quadsitl campaign` writes,
and plot_campaign.py draws the figures of a campaign directory."""

from __future__ import annotations

import csv
import json
import subprocess

import pytest
from conftest import PLOTS, run_script

from quadsitl_gcs.paths import MISSIONS_DIR, quadsitl_bin


def rows_without_wall(d):
    with open(d / "flights.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        r["wall_s"] = r["rtf"] = ""
    return rows


@pytest.fixture(scope="module")
def small_campaign(tmp_path_factory):
    """A short hover, two controllers, five seeds, a draw and a grid: 20
    flights of 4 s, about 0.1 s to fly."""
    d = tmp_path_factory.mktemp("campaign")
    hover = (MISSIONS_DIR / "hover.toml").read_text()
    (d / "scenarios").mkdir()
    (d / "scenarios" / "short-hover.toml").write_text(
        hover.replace("duration_s = 20.0", "duration_s = 4.0").replace("transient_s = 10.0", "transient_s = 2.0"))
    (d / "camp").mkdir()
    f = d / "camp" / "small.toml"
    # A scenario path with "..": the workers must rebuild the same layout.
    f.write_text('scenario = "../scenarios/short-hover.toml"\ncontrollers = ["smdo-hinf", "pid"]\nseeds = 5\n'
                 "[params]\nSIM_NOISE_VAR = 0.0001\n"
                 "[vary]\nSIM_UNC_PCT = { uniform = [-20, 20] }\nSIM_WIND_E = { grid = [0, 2] }\n")
    local = d / "local"
    subprocess.run([str(quadsitl_bin()), "campaign", str(f), "--out", str(local)], check=True,
                   capture_output=True)
    return f, local


@pytest.mark.xdist_group(PLOTS)  # one campaign run, not one per worker; the plotting one at a time
def test_dask_local_cluster_equals_the_local_run(small_campaign, tmp_path):
    import campaign_dask
    from dask.distributed import Client, LocalCluster

    f, local = small_campaign
    out = tmp_path / "dask"
    with LocalCluster(n_workers=2, threads_per_worker=1, processes=False, dashboard_address=None) as cluster, \
            Client(cluster) as client:
        campaign_dask.run(f, out, 3, client, str(quadsitl_bin()), str(quadsitl_bin()))
    # Three shards really ran as separate tasks, each a third of the flights.
    sizes = [len((out / "shards" / str(k) / "journal.jsonl").read_text().splitlines()) for k in (1, 2, 3)]
    assert sorted(sizes) == [6, 7, 7] and sum(sizes) == 20
    rows = rows_without_wall(out)
    assert len(rows) == 20
    assert rows == rows_without_wall(local)
    assert json.loads((out / "summary.json").read_text()) == json.loads((local / "summary.json").read_text())


def test_dask_command_line_reports_a_failing_shard(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('scenario = "hover"\n[params]\nSIM_NOPE = 1\n')
    r = run_script("campaign_dask.py", bad, "--shards", "2", "--workers", "1", "--out", tmp_path / "o")
    assert r.returncode != 0
    assert "field params.SIM_NOPE" in r.stderr


@pytest.mark.xdist_group(PLOTS)  # one campaign run, not one per worker; the plotting one at a time
def test_plot_campaign_draws_every_metric_and_the_failure_rate(small_campaign, tmp_path):
    _, local = small_campaign
    r = run_script("plot_campaign.py", local, "--out", tmp_path)
    assert r.returncode == 0, r.stderr
    written = {p.name for p in tmp_path.iterdir()}
    assert {"pos_rms_m.png", "settle_s.png", "tilt_max_deg.png", "failures.png"} <= written
    assert "wall_s.png" not in written and "SIM_UNC_PCT.png" not in written and "seed.png" not in written
    for name in written:
        assert (tmp_path / name).read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
