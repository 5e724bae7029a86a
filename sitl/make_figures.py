#!/usr/bin/env python3
"""Regenerate `sitl/figures/` — the paper's figures for its three flights —
in one command, from headless `quadsitl fly` runs (deterministic, seconds):

    cargo build --release && python sitl/make_figures.py [--controller C]

hover    (Figs. 4-6):  step to (0, 1, 2) m, yaw pi/4
sinusoid (Figs. 7-9):  x = 2 cos(0.1 t), z = 2, +30 %, shock at t = 20 s
circle   (Fig. 10):    r = 4 m at 5 m, 0.1 rad/s, +20 %, noise variance 0.001
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
import plot  # noqa: E402
from quadsitl_gcs.paths import FIGURES_DIR, quadsitl_bin  # noqa: E402

FLIGHTS = ("hover", "sinusoid", "circle")


def fly(scenario: str, controller: str, csv: Path) -> dict:
    cmd = [str(quadsitl_bin()), "fly", scenario, "--controller", controller,
           "--json", "--csv", str(csv)]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode not in (0, 1):  # 1: the flight failed; still plot it
        raise RuntimeError(f"{' '.join(cmd)} exited {r.returncode}: {r.stderr.strip()}")
    return json.loads(r.stdout.strip().splitlines()[-1])


def controller_available(controller: str) -> bool:
    r = subprocess.run([str(quadsitl_bin()), "fly", "hover", "--controller", controller, "--json"],
                       capture_output=True, text=True)
    return "unknown controller" not in r.stderr


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--controller", default="smdo-hinf",
                    help="controller to fly (default: the paper's smdo-hinf)")
    ap.add_argument("--out", type=Path, default=FIGURES_DIR)
    ap.add_argument("--dpi", type=int, default=90)
    a = ap.parse_args(argv)
    if not quadsitl_bin().exists():
        print(f"make_figures.py: {quadsitl_bin()} not found: run `cargo build --release`", file=sys.stderr)
        return 2
    controller = a.controller
    if not controller_available(controller):
        # The paper's controller may not be built into this binary yet;
        # the figures then show the baseline, and the summary says so.
        print(f"make_figures.py: controller '{controller}' not in this build, using 'pid'", file=sys.stderr)
        controller = "pid"
    a.out.mkdir(parents=True, exist_ok=True)
    summary = {}
    with tempfile.TemporaryDirectory() as tmp:
        for sc in FLIGHTS:
            csv = Path(tmp) / f"{sc}.csv"
            rep = fly(sc, controller, csv)
            summary[sc] = {k: rep.get(k) for k in (
                "controller", "pos_rms_m", "pos_max_m", "settle_s", "shock_peak_m", "recovery_s", "ok")}
            for p in plot.plot(csv, a.out, a.dpi, optimize=True):
                print(p)
    (a.out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    print(json.dumps(summary, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
