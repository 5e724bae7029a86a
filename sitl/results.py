#!/usr/bin/env python3
"""Regenerates the results tables (docs/results.md, issues 3 and 11): every
paper scenario flown headless by `quadsitl fly --json` with each controller
variant (errors and control effort), the per-seed paired statistics of the
noisy circle against the baselines (win counts and 95 % confidence
intervals of the differences), and the loop cost.

    cargo build --release
    python3 sitl/results.py [--bin target/release/quadsitl] [--seeds 20] > docs/results.md
    python3 sitl/results.py --ekf-only   # just the sensor-suite / EKF section
    python3 sitl/results.py --noise10-only   # just the noise-0.01 circle (z bias)

Standard library only. Deterministic: every flight is seeded (SIM_SEED,
default 1; --seed for the Monte-Carlo rows); only the wall-clock columns
(rtf, bench) change from run to run.
"""

import argparse
import csv
import json
import math
import os
import subprocess
import sys
import tempfile

VARIANTS = [
    ("smdo-hinf (closed form, default)", "smdo-hinf", []),
    ("smdo-hinf Taylor order 4", "smdo-hinf", ["HINF_METHOD=0", "HINF_ORDER=4"]),
    ("smdo-hinf Taylor order 2", "smdo-hinf", ["HINF_METHOD=0", "HINF_ORDER=2"]),
    ("pid (tuned, sitl/tune_pid.py)", "pid", []),
    ("se3 (Lee / RotorPy, with integral)", "se3", []),
    ("smdo-hinf as in issue 3 (sign() observer, raw feed-forward)", "smdo-hinf",
     ["SMC_SW=0", "CTL_CF_FF_TAU=0", "HINF_MEAS_TAU=0", "HINF_MEAS_KC=0", "SMC_MEAS_KC=0",
      "SMC_VZ_TAU=0"]),
    ("smdo-hinf without the measurement filters (raw position, angles, vz)", "smdo-hinf",
     ["HINF_MEAS_KC=0", "SMC_MEAS_KC=0", "SMC_VZ_TAU=0"]),
]
# Student t quantile 0.975 for n - 1 degrees of freedom (n = seeds).
T975 = {5: 2.776, 10: 2.262, 20: 2.093, 30: 2.045}

# (label, scenario, uncertainty %)
CASES = [
    ("hover", "hover", None),
    ("sinusoid, no shock, +30 %", "sinusoid-noshock", 30),
    ("sinusoid, no shock, −30 %", "sinusoid-noshock", -30),
    ("sinusoid, literal 10 ms shock, +30 %", "sinusoid", 30),
    ("sinusoid, literal 10 ms shock, −30 %", "sinusoid", -30),
    ("sinusoid, l-scaled 20 ms shock, +30 %", "sinusoid-lscaled", 30),
    ("sinusoid, l-scaled 20 ms shock, −30 %", "sinusoid-lscaled", -30),
    ("circle, no noise, +20 %", "circle-quiet", 20),
    ("circle, no noise, −20 %", "circle-quiet", -20),
    ("circle, noise 0.001, +20 % (seed 1)", "circle", 20),
    ("circle, noise 0.001, −20 % (seed 1)", "circle", -20),
]


def fly(binary, scenario, controller, params, seed=None, extra=()):
    cmd = [binary, "fly", scenario, "--controller", controller, "--json", *extra]
    for p in params:
        cmd += ["--param", p]
    if seed is not None:
        cmd += ["--seed", str(seed)]
    out = subprocess.run(cmd, capture_output=True, text=True)
    line = out.stdout.strip().splitlines()[-1] if out.stdout.strip() else ""
    if not line.startswith("{"):
        sys.exit(f"{' '.join(cmd)}: no JSON ({out.stderr.strip()})")
    return json.loads(line)


def num(v, scale=1.0, fmt="{:.3g}"):
    return "–" if v is None else fmt.format(v * scale)


def z_bias(binary, scenario, controller, params, seed, transient=10.0):
    """Mean of ref_z − z after the transient (the steady vertical bias), m."""
    fd, path = tempfile.mkstemp(suffix=".csv")
    os.close(fd)
    try:
        cmd = [binary, "fly", scenario, "--controller", controller, "--csv", path,
               "--seed", str(seed)]
        for p in params:
            cmd += ["--param", p]
        subprocess.run(cmd, capture_output=True, text=True)
        with open(path) as f:
            rows = [r for r in csv.DictReader(f) if float(r["t"]) >= transient]
        if not rows:
            return None
        return sum(float(r["ref_z"]) - float(r["z"]) for r in rows) / len(rows)
    finally:
        os.unlink(path)


def paired(ours, base, key):
    """(ours better on k of n seeds, mean of base − ours, 95 % CI half-width)."""
    d = [b[key] - o[key] for o, b in zip(ours, base)]
    n = len(d)
    mean = sum(d) / n
    sd = math.sqrt(sum((x - mean) ** 2 for x in d) / (n - 1)) if n > 1 else 0.0
    t = T975.get(n, 1.96)
    return sum(x > 0 for x in d), n, mean, t * sd / math.sqrt(n)


def paired_cells(ours, base):
    """Table cells of the paired comparison of two seed lists (the flights
    both flew ok): RMS, max and chatter as `wins/n, Δ ± half-width`."""
    pairs = [(x, y) for x, y in zip(ours, base) if x["ok"] and y["ok"]]
    if len(pairs) < 2:
        return ["–"] * 3
    oo, bb = [x for x, _ in pairs], [y for _, y in pairs]
    cells = []
    for key, scale in (("pos_rms_m", 1e3), ("pos_max_m", 1e3), ("rotor_hf_rms_rad_s", 1.0)):
        w, n, m, h = paired(oo, bb, key)
        cells.append(f"{w}/{n}, {m * scale:+.3g} ± {h * scale:.2g}")
    return cells


def mean(v):
    """Mean of a list, None when empty."""
    return sum(v) / len(v) if v else None


# The paper's three flights on the sensor suite and the EKF (issue 10):
# (label, scenario, uncertainty %), each flown at +pct and −pct.
EKF_CASES = [
    ("hover-ekf", "hover-ekf", 20),
    ("sinusoid-ekf (literal shock)", "sinusoid-ekf", 30),
    ("circle-ekf", "circle-ekf", 20),
]
# The GPS's slow error alone reaches 3 m (95 % radius 3.1 m horizontally):
# `ok`'s end-of-flight distance allows for it, as tests/closed_loop_ekf.rs.
EKF_MAX_ERROR = ["--max-error", "6"]


def ekf_tables(binary, n_seeds):
    """The -ekf rows: every controller over `n_seeds` seeds and both signs,
    then smdo-hinf against each baseline seed by seed."""
    seeds = range(1, n_seeds + 1)
    print(f"\n### On the sensor suite and the EKF (issue 10; `SIM_SENSORS=1`, {n_seeds} seeds)\n")
    print("The same three flights as above, started at rest on the ground so the estimator can "
          "align, flown on the IMU, GPS, barometer and magnetometer models and the EKF instead of "
          "noise on the true state. Tracking RMS is the true error after the transient; est. = the "
          "estimate's own error against the truth (position, velocity, attitude angle); excess = "
          "tracking RMS − estimate position RMS (the issue's target: ≤ 20 mm). `--max-error 6` "
          "(the GPS's slow error reaches 3 m). Means over the flights that are ok; worst = max.\n")
    print("| scenario | controller | uncertainty | flights ok | mean RMS mm | worst RMS mm | "
          "mean est. pos mm | worst excess mm | mean est. vel mm/s | mean est. att ° | "
          "mean shock peak m | mean chatter rad/s |")
    print("|---|---|---|---|---|---|---|---|---|---|---|---|")
    flown = {}
    for label, sc, pct in EKF_CASES:
        for vname, ctl, params in (VARIANTS[0], VARIANTS[3], VARIANTS[4]):
            for sign in (1, -1):
                ps = list(params) + [f"SIM_UNC_PCT={sign * pct}"]
                rs = [fly(binary, sc, ctl, ps, seed=s, extra=EKF_MAX_ERROR) for s in seeds]
                flown[(label, vname, sign)] = rs
                good = [r for r in rs if r["ok"]]
                rms = [r["pos_rms_m"] for r in good]
                exc = [r["pos_rms_m"] - r["est_pos_rms_m"] for r in good]
                shock = [r["shock_peak_m"] for r in good if r["shock_peak_m"] is not None]
                print(f"| {label} | {vname} | {sign * pct:+d} % | {len(good)}/{len(rs)} | "
                      f"{num(mean(rms), 1e3)} | {num(max(rms) if rms else None, 1e3)} | "
                      f"{num(mean([r['est_pos_rms_m'] for r in good]), 1e3)} | "
                      f"{num(max(exc) if exc else None, 1e3)} | "
                      f"{num(mean([r['est_vel_rms_mps'] for r in good]), 1e3)} | "
                      f"{num(mean([r['est_att_rms_deg'] for r in good]))} | "
                      f"{num(mean(shock))} | "
                      f"{num(mean([r['rotor_hf_rms_rad_s'] for r in good]))} |")
    print(f"\nPer seed on the EKF, smdo-hinf against each baseline (same seed, same plant and "
          f"sensor noise): wins = seeds on which smdo-hinf is lower; Δ = baseline − smdo-hinf, "
          f"mean ± the 95 % confidence half-width (t, {n_seeds - 1} d.o.f.); Δ > 0 favours "
          f"smdo-hinf.\n")
    print("| scenario | uncertainty | baseline | RMS: wins, Δ mm | max: wins, Δ mm | "
          "chatter: wins, Δ rad/s |")
    print("|---|---|---|---|---|---|")
    for label, _sc, pct in EKF_CASES:
        for sign in (1, -1):
            for bname in (VARIANTS[3][0], VARIANTS[4][0]):
                o, b = flown[(label, VARIANTS[0][0], sign)], flown[(label, bname, sign)]
                print(f"| {label} | {sign * pct:+d} % | {bname} | " + " | ".join(paired_cells(o, b)) + " |")


# Extra variants of the noisy-circle tables (issue 11, steady z bias at
# noise 0.01): without the angle boost (the paper's U1 = m‖a‖) and with the
# plain floor.
NOISE10_EXTRA = [
    ("smdo-hinf, CTL_ANGLE_BOOST=0 (U1 = m‖a‖)", "smdo-hinf", ["CTL_ANGLE_BOOST=0"]),
    ("smdo-hinf, CTL_Z_CARRY=0 (plain floor)", "smdo-hinf", ["CTL_Z_CARRY=0"]),
]


def ci95(v):
    """(mean, 95 % CI half-width with Student t) of a list."""
    n = len(v)
    m = sum(v) / n
    sd = math.sqrt(sum((x - m) ** 2 for x in v) / (n - 1)) if n > 1 else 0.0
    return m, T975.get(n, 1.96) * sd / math.sqrt(n)


def noisy_circle_tables(binary, n_seeds, noise):
    """The noisy circle over seeds 1..n_seeds at one noise variance: every
    variant's summary, the paired comparison against the baselines and, at
    noise 0.01, the steady vertical bias per variant."""
    seeds = range(1, n_seeds + 1)
    # The boost at both noises (its effect on the paper's noisy circle too),
    # the plain floor only where it matters.
    variants = VARIANTS + (NOISE10_EXTRA if noise == "0.01" else NOISE10_EXTRA[:1])
    print(f"\n### Noisy circle over {n_seeds} seeds (noise variance {noise} on all 12 states)\n")
    print("| controller | uncertainty | flights ok | worst RMS mm | mean RMS mm | worst max mm | "
          "mean chatter rad/s | mean sat. % |")
    print("|---|---|---|---|---|---|---|---|")
    flown = {}
    for vname, ctl, params in variants:
        for pct in (20, -20):
            ps = list(params) + [f"SIM_UNC_PCT={pct}", f"SIM_NOISE_VAR={noise}"]
            rs = [fly(binary, "circle", ctl, ps, seed=s) for s in seeds]
            flown[(vname, pct)] = rs
            good = [r for r in rs if r["ok"]]
            rms = [r["pos_rms_m"] for r in good]
            mx = [r["pos_max_m"] for r in good]
            hf = [r["rotor_hf_rms_rad_s"] for r in good]
            sat = [r["saturated_frac"] for r in good]
            print(f"| {vname} | {pct:+d} % | {len(good)}/{len(rs)} | "
                  f"{num(max(rms) if rms else None, 1e3)} | {num(mean(rms), 1e3)} | "
                  f"{num(max(mx) if mx else None, 1e3)} | {num(mean(hf))} | "
                  f"{num(mean(sat), 100)} |")
    print(f"\nPer seed, smdo-hinf against each baseline (same seed, same plant): "
          f"wins = seeds on which smdo-hinf is lower; Δ = baseline − smdo-hinf, mean over "
          f"the seeds ± the 95 % confidence half-width (t, {n_seeds - 1} d.o.f.); Δ > 0 "
          f"favours smdo-hinf.\n")
    print("| smdo-hinf | uncertainty | baseline | RMS: wins, Δ mm | max: wins, Δ mm | "
          "chatter: wins, Δ rad/s |")
    print("|---|---|---|---|---|---|")
    ours = [VARIANTS[0][0], NOISE10_EXTRA[0][0]]
    for oname in ours:
        for pct in (20, -20):
            for bname in (VARIANTS[3][0], VARIANTS[4][0], VARIANTS[6][0]):
                o, b = flown[(oname, pct)], flown[(bname, pct)]
                print(f"| {oname} | {pct:+d} % | {bname} | " + " | ".join(paired_cells(o, b))
                      + " |")
    if noise != "0.01":
        return
    print(f"\nSteady vertical bias at noise 0.01: mean of ref_z − z after the transient, "
          f"per seed, then the mean over seeds 1..{n_seeds} ± the 95 % confidence half-width "
          f"(target: within ±10 mm).\n")
    print("| controller | +20 % mm | −20 % mm |")
    print("|---|---|---|")
    for vname, ctl, params in [VARIANTS[0]] + NOISE10_EXTRA + [VARIANTS[3], VARIANTS[4],
                                                              VARIANTS[5], VARIANTS[6]]:
        cells = []
        for pct in (20, -20):
            zs = [z_bias(binary, "circle", ctl, list(params) + [
                f"SIM_UNC_PCT={pct}", "SIM_NOISE_VAR=0.01"], s) for s in seeds]
            zs = [z for z in zs if z is not None]
            if len(zs) < 2:
                cells.append("–")
                continue
            m, h = ci95(zs)
            cells.append(f"{m * 1e3:+.3g} ± {h * 1e3:.2g}")
        print(f"| {vname} | " + " | ".join(cells) + " |")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--bin", default="target/release/quadsitl")
    ap.add_argument("--seeds", type=int, default=20)
    ap.add_argument("--ekf-only", action="store_true",
                    help="print only the sensor-suite / EKF section (issue 10)")
    ap.add_argument("--noise10-only", action="store_true",
                    help="print only the noise-0.01 circle section (issue 11, z bias)")
    a = ap.parse_args()
    if a.ekf_only:
        ekf_tables(a.bin, a.seeds)
        return
    if a.noise10_only:
        noisy_circle_tables(a.bin, a.seeds, "0.01")
        return

    print("## Results (issue 3)\n")
    print("Regenerate: `cargo build --release && python3 sitl/results.py > docs/results.md`.\n")
    print("Errors: 3-D position error on the true state after the 10 s transient. "
          "Settling: last time y or z is outside 2 % of its step (hover). "
          "Shock: peak 3-D error after the shock at 20 s and time until it stays within 5 cm "
          "(– = never). Tilt: true tilt over the whole flight. Sat.: control ticks in which the "
          "allocator cut something. All controllers fly the same plant, allocator, limits, "
          "rates (1 kHz) and noise.\n")
    print("Effort (issue 11, after the transient): chatter = `rotor_hf_rms_rad_s` (rotor "
          "command minus its centred 0.1 s moving average, RMS over the four rotors), "
          "TV = `rotor_tv_rad_s2` (total variation of the rotor commands per second).\n")
    hdr = ("| scenario | controller | ok | RMS mm | max mm | settle s | yaw settle s | "
           "overshoot mm | shock peak m | recovery s | max tilt ° | sat. % | chatter rad/s | "
           "TV rad/s² |")
    print(hdr)
    print("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    table = {}
    for label, sc, pct in CASES:
        for vname, ctl, params in VARIANTS:
            ps = list(params) + ([f"SIM_UNC_PCT={pct}"] if pct is not None else [])
            r = fly(a.bin, sc, ctl, ps)
            table[(label, vname)] = r
            fail = "" if r["ok"] else f" ({r['failure']} at {r['failure_t']:.2f} s)"
            print(f"| {label} | {vname} | {'yes' if r['ok'] else 'NO' + fail} | "
                  f"{num(r['pos_rms_m'], 1e3)} | {num(r['pos_max_m'], 1e3)} | "
                  f"{num(r['settle_s'], fmt='{:.2f}')} | {num(r['yaw_settle_s'], fmt='{:.2f}')} | "
                  f"{num(r['overshoot_m'], 1e3)} | {num(r['shock_peak_m'])} | "
                  f"{num(r['recovery_s'], fmt='{:.2f}')} | {r['tilt_max_deg']:.1f} | "
                  f"{r['saturated_frac'] * 100:.2f} | {num(r['rotor_hf_rms_rad_s'])} | "
                  f"{num(r['rotor_tv_rad_s2'], fmt='{:.0f}')} |")

    print("\n### smdo-hinf (default) against the baselines on the disturbed scenarios\n")
    print("Ratio baseline / smdo-hinf (> 1: smdo-hinf better; ∞: the baseline never recovered "
          "or failed).\n")
    print("| scenario | RMS: pid / ours | RMS: se3 / ours | shock peak: pid / ours | "
          "shock peak: se3 / ours | chatter: pid / ours | chatter: se3 / ours |")
    print("|---|---|---|---|---|---|---|")
    ours_name = VARIANTS[0][0]

    def ratio(b, o, key):
        if b is None or o is None or b[key] is None or o[key] is None:
            return "–"
        if not b["ok"]:
            return "∞ (failed)"
        return f"{b[key] / o[key]:.1f}×" if o[key] > 0 else "∞"

    for label, sc, pct in CASES:
        if sc == "hover":
            continue
        o = table[(label, ours_name)]
        p = table[(label, VARIANTS[3][0])]
        e = table[(label, VARIANTS[4][0])]
        print(f"| {label} | {ratio(p, o, 'pos_rms_m')} | {ratio(e, o, 'pos_rms_m')} | "
              f"{ratio(p, o, 'shock_peak_m')} | {ratio(e, o, 'shock_peak_m')} | "
              f"{ratio(p, o, 'rotor_hf_rms_rad_s')} | {ratio(e, o, 'rotor_hf_rms_rad_s')} |")

    print("\n### Without the attitude anti-windup (`--param HINF_AW=0`, the paper's law as written)\n")
    print("| scenario | controller | ok | RMS mm | shock peak m | recovery s | max tilt ° | "
          "yaw RMS rad |")
    print("|---|---|---|---|---|---|---|---|")
    for label, sc, pct in CASES:
        if sc not in ("sinusoid", "circle"):
            continue
        for vname, ctl, params in VARIANTS[:3]:
            for aw in ("1", "0"):
                r = fly(a.bin, sc, ctl, list(params) + [f"SIM_UNC_PCT={pct}", f"HINF_AW={aw}"])
                fail = "" if r["ok"] else f" ({r['failure']} at {r['failure_t']:.2f} s)"
                print(f"| {label} | {vname}, HINF_AW={aw} | {'yes' if r['ok'] else 'NO' + fail} | "
                      f"{num(r['pos_rms_m'], 1e3)} | {num(r['shock_peak_m'])} | "
                      f"{num(r['recovery_s'], fmt='{:.2f}')} | {r['tilt_max_deg']:.1f} | "
                      f"{num(r['yaw_rms_rad'])} |")

    for noise in ("0.001", "0.01"):
        noisy_circle_tables(a.bin, a.seeds, noise)

    ekf_tables(a.bin, a.seeds)

    print("\n### Loop cost (`quadsitl bench`, circle with noise, best of 5; machine-dependent)\n")
    print("```")
    for vname, ctl, params in VARIANTS:
        cmd = [a.bin, "bench", "--controller", ctl, "--repeat", "5"]
        if params:
            # bench takes no --param: fly --json reports rtf for the variants.
            r = fly(a.bin, "circle", ctl, params)
            print(f"{vname}: fly circle rtf {r['rtf']:.0f}x")
            continue
        out = subprocess.run(cmd, capture_output=True, text=True).stdout.strip()
        print(f"{vname}:\n{out}")
    print("```")


if __name__ == "__main__":
    main()
