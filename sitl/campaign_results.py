#!/usr/bin/env python3
"""The tables of docs/results.md from the campaigns in missions/campaigns/
(issue 15): every cell is a campaign's summary.json (mean and 95 % bootstrap
CI over the seeds; noise-free cells fly one seed, since every seed flies the
same flight there).

    cargo build --release && python3 sitl/campaign_results.py > /tmp/tables.md
    cargo build --release && python3 sitl/campaign_results.py --update-docs   # rewrites docs/results.md

Each campaign runs into campaigns/<stem>/ (resumable: a second call reuses
finished campaigns and completes interrupted ones); about 2,600 flights,
a minute or two on two cores. `--jobs N` is passed on to quadsitl.
"""

from __future__ import annotations

import argparse
import contextlib
import csv
import io
import json
import subprocess
import sys
from pathlib import Path

SITL = Path(__file__).resolve().parent
sys.path.insert(0, str(SITL))

from quadsitl_gcs.paths import MISSIONS_DIR, REPO_DIR, quadsitl_bin  # noqa: E402

CAMPAIGNS = MISSIONS_DIR / "campaigns"
LABEL = {"smdo-hinf": "smdo-hinf (closed form, default)", "pid": "pid (PX4-style)", "se3": "se3 (Lee / RotorPy)"}
# (campaign stem, scenario label with {unc} for the uncertainty cell)
MAIN = [
    ("hover", "hover"),
    ("sinusoid-noshock", "sinusoid, no shock, {unc}"),
    ("sinusoid", "sinusoid, literal 10 ms shock, {unc}"),
    ("sinusoid-lscaled", "sinusoid, l-scaled 20 ms shock, {unc}"),
    ("circle-quiet", "circle, no noise, {unc}"),
    ("circle", "circle, noise 0.001, {unc}"),
]
ANTI_WINDUP = [("anti-windup-sinusoid", "sinusoid, literal 10 ms shock, {unc}"),
               ("anti-windup-circle", "circle, noise 0.001, {unc}")]


def run_campaign(binary: str, stem: str, out_root: Path, jobs: int | None) -> dict:
    out = out_root / stem
    cmd = [binary, "campaign", str(CAMPAIGNS / f"{stem}.toml"), "--out", str(out)]
    if jobs:
        cmd += ["--jobs", str(jobs)]
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    return json.loads((out / "summary.json").read_text())


def rows(summary: dict, taylor: bool):
    """(variant label, cell) for every controller and grid cell."""
    for ctl, s in summary.items():
        for cell in s.get("cells", [s]):
            if taylor:
                label = f"smdo-hinf Taylor order {int(cell['HINF_ORDER'])}"
            else:
                label = LABEL.get(ctl, ctl)
            yield label, cell


def unc(cell) -> str:
    p = cell.get("SIM_UNC_PCT")
    return "" if p is None else f"{p:+.0f} %".replace("-", "−")


def stat(cell, key, scale=1.0, fmt="{:.3g}") -> str:
    """mean, with the 95 % CI when the cell has more than one distinct value."""
    m = cell.get(key)
    if not m:
        return "–"
    mean, (lo, hi) = m["mean"] * scale, m["ci95"]
    text = fmt.format(mean)
    if hi > lo:
        text += f" [{fmt.format(lo * scale)}, {fmt.format(hi * scale)}]"
    return text


def ok(cell, out: Path | None = None) -> str:
    """ok/flights, with the distinct failures of the cell read from its flights.csv."""
    text = f"{cell['ok']}/{cell['flights']}"
    if cell["failed"] and out is not None:
        grid = json.loads((out / "campaign.json").read_text())["grid"]
        with open(out / "flights.csv", newline="") as f:
            why = {r["failure"] for r in csv.DictReader(f)
                   if r["ok"] != "true" and all(float(r[g]) == cell[g] for g in grid)}
        text += " (" + "; ".join(sorted(why)) + ")"
    return text


DOC = REPO_DIR / "docs" / "results.md"
# The campaign part of docs/results.md: from this heading to the next kept one
# (the "Generated tables" above it belong to sitl/results.py).
BEGIN, END = "## Campaign tables\n", "## Campaign scaling"


def update_docs(tables: str, doc: Path = DOC) -> None:
    """Replaces the generated tables of docs/results.md with `tables`."""
    text = doc.read_text()
    a, b = text.index(BEGIN), text.index(END)
    intro = ("\nThe campaigns of `missions/campaigns/` (issue 15), printed by `python3 sitl/campaign_results.py` and "
             "pasted verbatim; deterministic (seeded draws and bootstrap). The noisy cells are 100 seeds each.\n\n")
    doc.write_text(text[:a] + BEGIN + intro + tables.rstrip("\n") + "\n\n" + text[b:])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default=str(quadsitl_bin()))
    ap.add_argument("--out", type=Path, default=REPO_DIR / "campaigns",
                    help="campaign directories (default campaigns/)")
    ap.add_argument("--jobs", type=int)
    ap.add_argument("--update-docs", action="store_true",
                    help="write the tables into docs/results.md instead of printing them")
    a = ap.parse_args(argv)
    if not a.update_docs:
        return tables(a)
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        tables(a)
    update_docs(buf.getvalue())
    return 0


def tables(a) -> int:

    def get(stem):
        return run_campaign(a.bin, stem, a.out, a.jobs)

    print("Every cell: mean over the campaign's flights with its 95 % bootstrap CI in brackets (noise-free cells fly "
          "one seed: every seed flies the same flight). Errors: 3-D position error on the true state after the 10 s "
          "transient; settling: last time y or z is outside 2 % of its step (hover); shock: peak 3-D error after the "
          "shock at 20 s and time until it stays within 5 cm. Campaign files: `missions/campaigns/`.\n")
    print("| scenario | controller | ok | RMS mm | max mm | settle s | yaw settle s | overshoot mm | shock peak m "
          "| recovery s | max tilt ° | sat. % |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    by_cell = {}
    for stem, sc in MAIN:
        cells = list(rows(get(stem), False)) + list(rows(get(f"{stem}-taylor"), True))
        # Group by the uncertainty cell, controllers in a fixed order.
        order = [LABEL["smdo-hinf"], "smdo-hinf Taylor order 4", "smdo-hinf Taylor order 2", LABEL["pid"], LABEL["se3"]]
        for u in dict.fromkeys(unc(c) for _, c in cells):
            group = sorted([(lab, c) for lab, c in cells if unc(c) == u], key=lambda x: order.index(x[0]))
            name = sc.format(unc=u)
            for lab, c in group:
                by_cell[(name, lab)] = c
                print(f"| {name} | {lab} | {ok(c)} | {stat(c, 'pos_rms_m', 1e3)} | {stat(c, 'pos_max_m', 1e3)} | "
                      f"{stat(c, 'settle_s')} | {stat(c, 'yaw_settle_s')} | {stat(c, 'overshoot_m', 1e3)} | "
                      f"{stat(c, 'shock_peak_m')} | {stat(c, 'recovery_s', fmt='{:.2f}')} | "
                      f"{stat(c, 'tilt_max_deg', fmt='{:.1f}')} | {stat(c, 'saturated_frac', 100, '{:.2f}')} |")

    print("\n### smdo-hinf (default) against the baselines on the disturbed scenarios\n")
    print("Ratio of the campaign means, baseline / smdo-hinf (> 1: smdo-hinf better).\n")
    print("| scenario | RMS: pid / ours | RMS: se3 / ours | shock peak: pid / ours | shock peak: se3 / ours |")
    print("|---|---|---|---|---|")
    for name in dict.fromkeys(n for n, _ in by_cell):
        if name == "hover":
            continue
        ours = by_cell[(name, LABEL["smdo-hinf"])]

        def ratio(base, key):
            b, o = by_cell[(name, LABEL[base])].get(key), ours.get(key)
            return f"{b['mean'] / o['mean']:.1f}×" if b and o and o["mean"] > 0 else "–"
        print(f"| {name} | {ratio('pid', 'pos_rms_m')} | {ratio('se3', 'pos_rms_m')} | "
              f"{ratio('pid', 'shock_peak_m')} | {ratio('se3', 'shock_peak_m')} |")

    print("\n### Without the attitude anti-windup (`HINF_AW=0`, the paper's law as written)\n")
    print("| scenario | controller | ok | RMS mm | shock peak m | recovery s | max tilt ° | yaw RMS rad |")
    print("|---|---|---|---|---|---|---|---|")
    for stem, sc in ANTI_WINDUP:
        cells = [(lab, c, a.out / stem) for lab, c in rows(get(stem), False)]
        cells += [(lab, c, a.out / f"{stem}-taylor") for lab, c in rows(get(f"{stem}-taylor"), True)]
        for lab, c, d in cells:
            print(f"| {sc.format(unc=unc(c))} | {lab}, HINF_AW={int(c['HINF_AW'])} | {ok(c, d)} | "
                  f"{stat(c, 'pos_rms_m', 1e3)} | {stat(c, 'shock_peak_m')} | {stat(c, 'recovery_s', fmt='{:.2f}')} | "
                  f"{stat(c, 'tilt_max_deg', fmt='{:.1f}')} | {stat(c, 'yaw_rms_rad')} |")

    print("\n### Noisy circle over the seeds (noise variance 0.001 on all 12 states)\n")
    print("| controller | uncertainty | flights ok | mean RMS mm [95 % CI] | p95 RMS mm | worst RMS mm "
          "| worst max mm |")
    print("|---|---|---|---|---|---|---|")
    for (name, lab), c in by_cell.items():
        if name.startswith("circle, noise"):
            r = c.get("pos_rms_m")
            mx = c.get("pos_max_m")
            print(f"| {lab} | {unc(c)} | {ok(c)} | {stat(c, 'pos_rms_m', 1e3)} | "
                  f"{r['p95'] * 1e3:.3g} | {r['max'] * 1e3:.3g} | {mx['max'] * 1e3:.3g} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
