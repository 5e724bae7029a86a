#!/usr/bin/env python3
"""Tunes the PID baseline once, by a fixed and repeatable procedure (issue 11),
so the comparison in docs/results.md is against a tuned PID, not its first
gains.

    cargo build --release
    python3 sitl/tune_pid.py [--bin target/release/quadsitl]

Procedure (coordinate search, standard library only, deterministic):

1. Start from PX4's defaults (the MPC_*/MC_* rows of src/params/table.rs as
   first written).
2. Training set, disjoint from the evaluation seeds of docs/results.md
   (1..20): circle-quiet at +-20 %, sinusoid-noshock at +-30 %, the literal
   shock (sinusoid) at +-30 %, and the noisy circle (noise 0.001) at +-20 %
   with seeds 101..103.
3. Cost: the mean of log(position RMS) over the training flights plus the
   mean of log(shock peak) over the shock flights (scale-free, so no case
   dominates). A candidate is refused if any flight is not ok, or if its
   mean rotor_hf_rms_rad_s on the noisy flights exceeds 1.25x that of the
   starting gains (better tracking bought with chatter is not a fair
   baseline either).
4. For each gain in GAINS in turn, try it x1.5 and /1.5 (clamped to the
   table's range); keep the best candidate that lowers the cost. Two passes.
5. The result is printed as `--param` lines and as table defaults; it was
   written into src/params/table.rs once (the commit says so).
"""

import argparse
import math
import sys

from results import fly

# (name, min, max) as in the table; MC_ROLL_P drives MC_PITCH_P too.
GAINS = [
    ("MPC_XY_P", 0.0, 10.0),
    ("MPC_XY_VEL_P_ACC", 0.0, 20.0),
    ("MPC_XY_VEL_I_ACC", 0.0, 20.0),
    ("MPC_XY_VEL_D_ACC", 0.0, 5.0),
    ("MPC_Z_P", 0.0, 10.0),
    ("MPC_Z_VEL_P_ACC", 0.0, 20.0),
    ("MPC_Z_VEL_I_ACC", 0.0, 20.0),
    ("MC_ROLL_P", 0.0, 20.0),
]
START = {
    "MPC_XY_P": 0.95, "MPC_XY_VEL_P_ACC": 1.8, "MPC_XY_VEL_I_ACC": 0.4,
    "MPC_XY_VEL_D_ACC": 0.2, "MPC_Z_P": 1.0, "MPC_Z_VEL_P_ACC": 4.0,
    "MPC_Z_VEL_I_ACC": 2.0, "MC_ROLL_P": 6.5,
}
TRAIN = (
    [("circle-quiet", p, None) for p in (20, -20)]
    + [("sinusoid-noshock", p, None) for p in (30, -30)]
    + [("sinusoid", p, None) for p in (30, -30)]
    + [("circle", p, s) for p in (20, -20) for s in (101, 102, 103)]
)
HF_GROWTH_MAX = 1.25


def fly_pid(binary, scenario, params, seed):
    return fly(binary, scenario, "pid", [f"{k}={v}" for k, v in params.items()], seed)


def with_pitch(g):
    p = dict(g)
    p["MC_PITCH_P"] = g["MC_ROLL_P"]
    return p


def evaluate(binary, gains):
    """(cost, mean noisy hf) or (inf, hf) when a flight fails."""
    logs, shock, hf = [], [], []
    for sc, pct, seed in TRAIN:
        params = with_pitch(gains)
        params["SIM_UNC_PCT"] = pct
        r = fly_pid(binary, sc, params, seed)
        if not r["ok"]:
            return math.inf, math.inf
        logs.append(math.log(r["pos_rms_m"]))
        if r["shock_peak_m"] is not None:
            shock.append(math.log(r["shock_peak_m"]))
        if seed is not None:
            hf.append(r["rotor_hf_rms_rad_s"])
    cost = sum(logs) / len(logs) + (sum(shock) / len(shock) if shock else 0.0)
    return cost, sum(hf) / len(hf)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/release/quadsitl")
    ap.add_argument("--passes", type=int, default=2)
    a = ap.parse_args()
    best = dict(START)
    cost, hf0 = evaluate(a.bin, best)
    print(f"start: cost {cost:.4f}, noisy hf {hf0:.2f} rad/s", file=sys.stderr)
    for n in range(a.passes):
        for name, lo, hi in GAINS:
            trial = []
            for f in (1.5, 1 / 1.5):
                g = dict(best)
                g[name] = round(min(hi, max(lo, best[name] * f)), 4)
                if g[name] == best[name]:
                    continue
                c, hf = evaluate(a.bin, g)
                if hf <= HF_GROWTH_MAX * hf0:
                    trial.append((c, hf, g))
            trial.sort(key=lambda t: t[0])
            if trial and trial[0][0] < cost:
                cost, hf, best = trial[0]
                print(f"pass {n + 1}: {name} -> {best[name]} (cost {cost:.4f}, hf {hf:.2f})",
                      file=sys.stderr)
    print(f"final cost {cost:.4f} (start {evaluate(a.bin, START)[0]:.4f})")
    for k, v in with_pitch(best).items():
        print(f"--param {k}={v}")


if __name__ == "__main__":
    main()
