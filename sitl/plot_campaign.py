#!/usr/bin/env python3
"""Figures of a `quadsitl campaign` directory (issue 15): per metric a box
plot and the empirical CDF of each controller over its ok flights (with the
summary's 95 % bootstrap CI of the mean as a bar), and the failure rate of
each controller.

    python3 sitl/plot_campaign.py campaigns/circle-noise [--out DIR] [--metric pos_rms_m ...]

Writes DIR/plots/<metric>.png and DIR/plots/failures.png (or into --out).
Metrics are the numeric columns of flights.csv other than the inputs
(controller, seed, varied parameters) and the wall-clock columns, as in
summary.json.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

NOT_METRICS = {"controller", "seed", "wall_s", "rtf"}


def read(dirpath: Path):
    """(rows as dicts of text, varied parameter names, summary)."""
    with open(dirpath / "flights.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    manifest = json.loads((dirpath / "campaign.json").read_text())
    summary = json.loads((dirpath / "summary.json").read_text())
    return rows, manifest["varied"], manifest["controllers"], summary


def number(text: str):
    try:
        return float(text)
    except ValueError:
        return None


def metrics_of(rows, varied) -> list[str]:
    skip = NOT_METRICS | set(varied)
    cols = list(rows[0].keys()) if rows else []
    ok = [r for r in rows if r.get("ok") == "true"]
    return [c for c in cols if c not in skip and any(number(r[c]) is not None and r[c] != "" for r in ok)]


def values(rows, controller: str, metric: str) -> np.ndarray:
    xs = [number(r[metric]) for r in rows if r["controller"] == controller and r.get("ok") == "true"]
    return np.array([x for x in xs if x is not None], dtype=float)


def plot(dirpath: Path, out: Path | None = None, metrics: list[str] | None = None) -> list[Path]:
    rows, varied, controllers, summary = read(dirpath)
    out = out or dirpath / "plots"
    out.mkdir(parents=True, exist_ok=True)
    written = []
    for m in metrics or metrics_of(rows, varied):
        data = [values(rows, c, m) for c in controllers]
        fig, (box, cdf) = plt.subplots(1, 2, figsize=(11, 4))
        present = [(c, d) for c, d in zip(controllers, data) if d.size]
        if present:
            box.boxplot([d for _, d in present], tick_labels=[c for c, _ in present])
            for i, (c, _) in enumerate(present, start=1):
                ci = summary.get(c, {}).get(m, {}).get("ci95")
                if ci:
                    box.errorbar([i + 0.3], [summary[c][m]["mean"]], yerr=[[summary[c][m]["mean"] - ci[0]],
                                 [ci[1] - summary[c][m]["mean"]]], fmt="o", color="tab:red", capsize=4,
                                 label="mean, 95 % CI" if i == 1 else None)
            box.legend(loc="best")
        box.set_title(f"{m} (ok flights)")
        box.set_ylabel(m)
        for c, d in present:
            s = np.sort(d)
            cdf.step(s, np.arange(1, s.size + 1) / s.size, where="post", label=f"{c} (n={s.size})")
        cdf.set_xlabel(m)
        cdf.set_ylabel("fraction of flights ≤ x")
        cdf.set_title(f"CDF of {m}")
        cdf.grid(alpha=0.3)
        if present:
            cdf.legend(loc="lower right")
        fig.tight_layout()
        p = out / f"{m}.png"
        fig.savefig(p, dpi=90)
        plt.close(fig)
        written.append(p)
    fig, ax = plt.subplots(figsize=(5, 3.5))
    rates = [summary[c]["failed"] / max(summary[c]["flights"], 1) for c in controllers]
    ax.bar(controllers, [100 * r for r in rates], color="tab:red")
    for i, c in enumerate(controllers):
        ax.text(i, 100 * rates[i], f"{summary[c]['failed']}/{summary[c]['flights']}", ha="center", va="bottom")
    ax.set_ylabel("failed flights, %")
    ax.set_ylim(0, max(100 * max(rates, default=0) * 1.2, 1))
    ax.set_title("failure rate")
    fig.tight_layout()
    p = out / "failures.png"
    fig.savefig(p, dpi=90)
    plt.close(fig)
    written.append(p)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("dir", type=Path, help="campaign output directory")
    ap.add_argument("--out", type=Path, help="figure directory (default DIR/plots)")
    ap.add_argument("--metric", action="append", help="metric to plot (repeatable; default every metric)")
    a = ap.parse_args(argv)
    for p in plot(a.dir, a.out, a.metric):
        print(p)
    return 0


if __name__ == "__main__":
    sys.exit(main())
