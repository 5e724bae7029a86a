#!/usr/bin/env python3
"""Draw the paper's figures from a flight record.

    python sitl/plot.py FILE.csv|FILE.tlog [--out DIR] [--dpi N]

Input:
- a CSV time series, from `quadsitl fly … --csv` or the daemon's per-flight
  CSV (columns: `src/sim/flight.rs` CSV_HEADER);
- a MAVLink telemetry log (`.tlog`) of the daemon or of any ground station,
  read with pymavlink: LOCAL_POSITION_NED, POSITION_TARGET_LOCAL_NED,
  ATTITUDE, ACTUATOR_OUTPUT_STATUS (or SERVO_OUTPUT_RAW) and DEBUG_VECT.

Output (PNG, in --out, default next to the input), `<stem>_<figure>.png`
(`<stem>-tlog_<figure>.png` from a tlog):
- `position_3d`  3-D path vs reference           (paper Figs. 4, 7, 10)
- `position`     x, y, z vs reference and the 3-D error
- `euler`        roll, pitch, yaw vs their references   (Figs. 5, 8)
- `rotors`       rotor speeds Omega_1..4               (Figs. 6, 9)
- `disturbance`  SMDO disturbance estimate vs the injected disturbance

Everything is in the daemon's frame (ENU world, FLU body); tlog data are
converted from MAVLink's NED/FRD on reading.
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: CI and ssh sessions have no display
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from quadsitl_gcs import tlog as tlog_reader  # noqa: E402

# The rotor-speed limit the plant clips at (SIM_ROTOR_MAX default), drawn as
# a dashed line so saturation is visible in the rotor figure.
ROTOR_MAX_RAD_S = 330.0


def read_csv(path: Path) -> dict:
    """CSV -> {column: float array}. Missing or empty cells become NaN."""
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    if not rows:
        raise SystemExit(f"{path}: empty file")
    head, body = rows[0], rows[1:]
    data = np.full((len(body), len(head)), np.nan)
    for i, r in enumerate(body):
        for j, v in enumerate(r[: len(head)]):
            try:
                data[i, j] = float(v)
            except ValueError:
                pass
    return {h: data[:, j] for j, h in enumerate(head)}


def load(path: Path) -> dict:
    if path.suffix.lower() in (".tlog", ".bin", ".mavlink"):
        return tlog_reader.read(path)
    return read_csv(path)


def _has(d: dict, *cols) -> bool:
    return all(c in d and np.isfinite(d[c]).any() for c in cols)


def _title(fig, stem: str, what: str):
    fig.suptitle(f"{stem}: {what}", fontsize=11)


def fig_position_3d(d, stem):
    fig = plt.figure(figsize=(6.4, 5.2))
    ax = fig.add_subplot(projection="3d")
    ax.plot(d["x"], d["y"], d["z"], lw=1.4, label="vehicle")
    if _has(d, "ref_x", "ref_y", "ref_z"):
        ax.plot(d["ref_x"], d["ref_y"], d["ref_z"], "--", lw=1.0, label="reference")
    ax.set_xlabel("x east [m]")
    ax.set_ylabel("y north [m]")
    ax.set_zlabel("z up [m]")
    ax.legend(loc="upper left")
    _title(fig, stem, "3-D position vs reference")
    return fig


def fig_position(d, stem):
    t = d["t"]
    fig, axs = plt.subplots(4, 1, figsize=(7.5, 8.0), sharex=True)
    for ax, c, lab in zip(axs, ("x", "y", "z"), ("x east", "y north", "z up")):
        ax.plot(t, d[c], lw=1.3, label="vehicle")
        if _has(d, f"ref_{c}"):
            ax.plot(t, d[f"ref_{c}"], "--", lw=1.0, label="reference")
        ax.set_ylabel(f"{lab} [m]")
        ax.grid(alpha=0.3)
    axs[0].legend(loc="best", fontsize=8)
    if _has(d, "ref_x", "ref_y", "ref_z"):
        e = np.sqrt(sum((d[c] - d[f"ref_{c}"]) ** 2 for c in "xyz"))
        axs[3].semilogy(t, np.maximum(e, 1e-6), lw=1.0, color="C3")
        axs[3].set_ylabel("|p - p_ref| [m]")
        axs[3].grid(alpha=0.3, which="both")
    else:
        axs[3].set_visible(False)
    axs[-1].set_xlabel("time [s]")
    _title(fig, stem, "position vs reference")
    fig.tight_layout()
    return fig


def fig_euler(d, stem):
    t = d["t"]
    fig, axs = plt.subplots(3, 1, figsize=(7.5, 6.5), sharex=True)
    for ax, c, lab in zip(axs, ("roll", "pitch", "yaw"), ("roll phi", "pitch theta", "yaw psi")):
        ax.plot(t, np.degrees(d[c]), lw=1.3, label="vehicle")
        if _has(d, f"att_ref_{c}"):
            ax.plot(t, np.degrees(d[f"att_ref_{c}"]), "--", lw=1.0, label="attitude reference")
        if c == "yaw" and _has(d, "ref_yaw"):
            ax.plot(t, np.degrees(d["ref_yaw"]), ":", lw=1.0, label="yaw command")
        ax.set_ylabel(f"{lab} [deg]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    _title(fig, stem, "Euler angles (ENU/FLU) vs references")
    fig.tight_layout()
    return fig


def fig_rotors(d, stem):
    t = d["t"]
    fig, ax = plt.subplots(figsize=(7.5, 4.0))
    for i in range(1, 5):
        ax.plot(t, d[f"w{i}"], lw=1.0, label=f"Omega_{i}")
    ax.axhline(ROTOR_MAX_RAD_S, color="k", ls="--", lw=0.8, label="Omega_max")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("rotor speed [rad/s]")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8, ncol=5)
    _title(fig, stem, "rotor speeds")
    fig.tight_layout()
    return fig


def fig_disturbance(d, stem):
    t = d["t"]
    torque = _has(d, "inj_mx") or _has(d, "inj_my") or _has(d, "inj_mz")
    fig, axs = plt.subplots(4 if torque else 3, 1, figsize=(7.5, 8.0 if torque else 6.5), sharex=True)
    if torque:
        # The SMDO estimates the translational disturbance only; the shock's
        # torque is drawn so the attitude excursion it causes can be read.
        for c, lab in zip("xyz", ("roll x", "pitch y", "yaw z")):
            axs[3].plot(t, d[f"inj_m{c}"], lw=1.0, label=f"injected torque {lab}")
        axs[3].set_ylabel("torque (FLU) [N m]")
        axs[3].grid(alpha=0.3)
        axs[3].legend(loc="best", fontsize=8)
    for ax, c, lab in zip(axs, "xyz", ("x east", "y north", "z up")):
        if _has(d, f"dist_{c}"):
            # The CSV logs the observer's v_hat, which converges to -d with the
            # e = r - p sign convention (src/control/smdo.rs); -v_hat is the
            # disturbance estimate in the same sign as what was injected.
            ax.plot(t, -d[f"dist_{c}"], lw=1.0, label="SMDO estimate d_hat = -v_hat")
        if _has(d, f"inj_a{c}"):
            ax.plot(t, d[f"inj_a{c}"], "--", lw=1.0, label="injected (shock force / m)")
        ax.set_ylabel(f"{lab} [m/s^2]")
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    axs[-1].set_xlabel("time [s]")
    _title(fig, stem, "disturbance estimate vs injected disturbance")
    fig.tight_layout()
    return fig


FIGURES = {
    "position_3d": (fig_position_3d, ("t", "x", "y", "z")),
    "position": (fig_position, ("t", "x", "y", "z")),
    "euler": (fig_euler, ("t", "roll", "pitch", "yaw")),
    "rotors": (fig_rotors, ("t", "w1", "w2", "w3", "w4")),
    "disturbance": (fig_disturbance, ("t",)),
}


def plot(path: Path, out: Path | None = None, dpi: int = 90, optimize: bool = False) -> list[Path]:
    """Write every figure the record has data for; returns the PNG paths.
    `optimize`: smallest PNGs (the committed figures), at several times the
    encoding time."""
    path = Path(path)
    d = load(path)
    out = Path(out) if out else path.parent
    out.mkdir(parents=True, exist_ok=True)
    # A flight's .csv and .tlog share a stem: keep their figures apart.
    stem = path.stem + ("-tlog" if path.suffix.lower() != ".csv" else "")
    written = []
    for name, (fn, need) in FIGURES.items():
        if not _has(d, *need):
            print(f"plot.py: {path.name}: no data for '{name}' (needs {', '.join(need)}), skipped", file=sys.stderr)
            continue
        if name == "disturbance" and not (
            _has(d, "dist_x") or _has(d, "inj_ax")
        ):
            print(f"plot.py: {path.name}: no disturbance data, skipped", file=sys.stderr)
            continue
        fig = fn(d, stem)
        p = out / f"{stem}_{name}.png"
        fig.savefig(p, dpi=dpi, pil_kwargs={"optimize": optimize})
        plt.close(fig)
        written.append(p)
    return written


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("record", type=Path, help="a .csv time series or a .tlog")
    ap.add_argument("--out", type=Path, help="output directory (default: next to the input)")
    ap.add_argument("--dpi", type=int, default=90)
    ap.add_argument("--optimize", action="store_true", help="smallest PNGs, slower")
    a = ap.parse_args(argv)
    if not a.record.exists():
        print(f"plot.py: {a.record}: no such file", file=sys.stderr)
        return 2
    paths = plot(a.record, a.out, a.dpi, a.optimize)
    for p in paths:
        print(p)
    return 0 if paths else 1


if __name__ == "__main__":
    sys.exit(main())
