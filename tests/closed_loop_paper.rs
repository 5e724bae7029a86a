//! Closed-loop checks of the paper's controller against the targets of
//! issue 3 (CONTROL.md §6.4 with a 3–5× margin), on headless flights of the
//! scenario files: fixed simulated durations, never wall-clock timing.
//! Errors are measured on the true state, after the scenario's transient.

use std::path::PathBuf;

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly, FlightReport, FlyError, FlyOptions};
use quadsitl::scenario::Scenario;

fn options(kind: ControllerKind, overrides: &[(&str, f64)], seed: Option<u64>) -> FlyOptions {
    FlyOptions {
        controller: kind,
        overrides: overrides.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        seed,
        ..Default::default()
    }
}

fn run(scenario: &str, kind: ControllerKind, overrides: &[(&str, f64)]) -> FlightReport {
    run_seed(scenario, kind, overrides, None)
}

fn run_seed(
    scenario: &str,
    kind: ControllerKind,
    overrides: &[(&str, f64)],
    seed: Option<u64>,
) -> FlightReport {
    let sc = Scenario::load(scenario).expect("built-in scenario");
    let _cpu = crate::common::background();
    fly(&sc, &options(kind, overrides, seed), None).expect("flight starts")
}

fn ok(r: &FlightReport) -> &FlightReport {
    assert!(
        r.ok,
        "{} with {} failed at {:?}: {:?}",
        r.scenario, r.controller, r.failure_t, r.failure
    );
    r
}

const SMDO: ControllerKind = ControllerKind::SmdoHinf;

#[test]
fn hover_settles_within_3_5_s_without_overshoot() {
    // Given the step to (0, 1, 2) m, ψ = π/4 from rest on the ground, then
    // y and z are within 2 % of their step by 3.5 s, overshoot ≤ 1 cm, yaw
    // within 2 % by 3.5 s, and the commanded tilt never exceeds 35°.
    let sc = Scenario::load("hover").unwrap();
    let mut csv = Vec::new();
    let r = fly(&sc, &options(SMDO, &[], None), Some(&mut csv)).unwrap();
    ok(&r);
    let settle = r.settle_s.unwrap();
    let yaw = r.yaw_settle_s.unwrap();
    let overshoot = r.overshoot_m.unwrap();
    assert!(settle <= 3.5, "position settling {settle} s");
    assert!(yaw <= 3.5, "yaw settling {yaw} s");
    assert!(overshoot <= 0.01, "overshoot {overshoot} m");
    let text = String::from_utf8(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (cr, cp) = (col("att_ref_roll"), col("att_ref_pitch"));
    let mut tilt_max: f64 = 0.0;
    for l in lines {
        let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
        tilt_max = tilt_max.max((v[cr].cos() * v[cp].cos()).acos());
    }
    assert!(
        tilt_max.to_degrees() <= 35.0 + 1e-6,
        "commanded tilt {} deg",
        tilt_max.to_degrees()
    );
}

#[test]
fn noise_free_tracking_within_2_mm() {
    // Sinusoid ±30 % and circle ±20 % uncertainty, no noise, no shock:
    // position RMS after 10 s ≤ 2 mm.
    for (sc, pct) in [
        ("sinusoid-noshock", 30.0),
        ("sinusoid-noshock", -30.0),
        ("circle-quiet", 20.0),
        ("circle-quiet", -20.0),
    ] {
        let r = run(sc, SMDO, &[("SIM_UNC_PCT", pct)]);
        let rms = ok(&r).pos_rms_m.unwrap();
        assert!(rms <= 0.002, "{sc} {pct:+} %: RMS {rms} m");
    }
}

#[test]
fn noisy_circle_over_20_seeds_both_signs() {
    // Circle, ±20 %, noise variance 0.001 on all 12 measured states: no
    // crash over 20 seeds for either sign; RMS ≤ 1 cm and max ≤ 2 cm.
    let mut worst = (0.0f64, 0.0f64);
    for pct in [20.0, -20.0] {
        for seed in 1..=20 {
            let r = run_seed("circle", SMDO, &[("SIM_UNC_PCT", pct)], Some(seed));
            ok(&r);
            let (rms, max) = (r.pos_rms_m.unwrap(), r.pos_max_m.unwrap());
            assert!(rms <= 0.01, "{pct:+} % seed {seed}: RMS {rms} m");
            assert!(max <= 0.02, "{pct:+} % seed {seed}: max {max} m");
            worst = (worst.0.max(rms), worst.1.max(max));
        }
    }
    eprintln!(
        "noisy circle worst: RMS {:.4} m, max {:.4} m",
        worst.0, worst.1
    );
}

#[test]
fn literal_shock_is_survived_and_recovered_within_3_s() {
    // The literal 10 ms shock (F = (0,0,−8) N, τ = (9,4,0) N·m) at 20 s, for
    // ±30 % uncertainty: no crash, peak deviation ≤ 3 m, back within 5 cm
    // of the reference in ≤ 3 s.
    for pct in [30.0, -30.0] {
        let r = run("sinusoid", SMDO, &[("SIM_UNC_PCT", pct)]);
        ok(&r);
        let peak = r.shock_peak_m.unwrap();
        let rec = r.recovery_s.expect("recovers within the flight");
        assert!(peak <= 3.0, "{pct:+} %: peak {peak} m");
        assert!(rec <= 3.0, "{pct:+} %: recovery {rec} s");
    }
}

#[test]
fn taylor_variants_also_recover_from_the_literal_shock() {
    // Not an issue target (it binds the default), but the Taylor-series
    // laws of order 2 and 4 meet it too with the integrator anti-windup.
    for order in [2.0, 4.0] {
        for pct in [30.0, -30.0] {
            let r = run(
                "sinusoid",
                SMDO,
                &[
                    ("HINF_METHOD", 0.0),
                    ("HINF_ORDER", order),
                    ("SIM_UNC_PCT", pct),
                ],
            );
            ok(&r);
            let peak = r.shock_peak_m.unwrap();
            let rec = r.recovery_s.expect("recovers within the flight");
            assert!(
                peak <= 3.0 && rec <= 3.0,
                "order {order}, {pct:+} %: {peak} m, {rec} s"
            );
        }
    }
}

#[test]
fn l_scaled_shock_peak_within_5_cm() {
    for pct in [30.0, -30.0] {
        let r = run("sinusoid-lscaled", SMDO, &[("SIM_UNC_PCT", pct)]);
        let peak = ok(&r).shock_peak_m.unwrap();
        assert!(peak <= 0.05, "{pct:+} %: peak {peak} m");
    }
}

#[test]
fn beats_pid_and_se3_on_every_disturbed_scenario() {
    // Same plant, allocator, rates, noise and seed for all three: the
    // paper's controller has the lower RMS and the lower shock peak.
    let cases: [(&str, f64); 8] = [
        ("sinusoid", 30.0),
        ("sinusoid", -30.0),
        ("sinusoid-lscaled", 30.0),
        ("sinusoid-lscaled", -30.0),
        ("sinusoid-noshock", 30.0),
        ("sinusoid-noshock", -30.0),
        ("circle-quiet", 20.0),
        ("circle-quiet", -20.0),
    ];
    for (sc, pct) in cases {
        let ours = run(sc, SMDO, &[("SIM_UNC_PCT", pct)]);
        ok(&ours);
        for base in [ControllerKind::Pid, ControllerKind::Se3] {
            let b = run(sc, base, &[("SIM_UNC_PCT", pct)]);
            // A failed baseline flight is beaten by definition; a failed
            // smdo-hinf flight was caught above.
            if !b.ok {
                continue;
            }
            let (o, bb) = (ours.pos_rms_m.unwrap(), b.pos_rms_m.unwrap());
            assert!(o < bb, "{sc} {pct:+} %: RMS {o} vs {base} {bb}");
            if let (Some(o), Some(bb)) = (ours.shock_peak_m, b.shock_peak_m) {
                assert!(o < bb, "{sc} {pct:+} %: shock peak {o} vs {base} {bb}");
            }
        }
    }
}

#[test]
fn beats_pid_and_se3_on_the_noisy_circle_over_20_seeds() {
    // With noise a single seed is one sample: compare the mean RMS over the
    // 20 seeds. (Against the tuned PID of issue 11, PID's RMS is lower on 2
    // of 20 seeds at −20 %, the mean margin ~8 %; docs/results.md has the
    // per-seed statistics.)
    for pct in [20.0, -20.0] {
        let mean = |kind| {
            (1..=20)
                .map(|s| {
                    let r = run_seed("circle", kind, &[("SIM_UNC_PCT", pct)], Some(s));
                    ok(&r).pos_rms_m.unwrap()
                })
                .sum::<f64>()
                / 20.0
        };
        let ours = mean(SMDO);
        for base in [ControllerKind::Pid, ControllerKind::Se3] {
            let b = mean(base);
            assert!(ours < b, "{pct:+} %: mean RMS {ours} vs {base} {b}");
        }
    }
}

#[test]
fn gamma_at_the_bound_is_refused_with_a_message() {
    // γ ≤ W: no stabilising H∞ solution; the flight must not start.
    let sc = Scenario::load("hover").unwrap();
    let opt = options(
        SMDO,
        &[("HINF_METHOD", 0.0), ("HINF_W", 0.1), ("HINF_GAMMA", 0.1)],
        None,
    );
    match fly(&sc, &opt, None) {
        Err(FlyError::Setup(e)) => {
            let msg = e.to_string();
            assert!(msg.contains("HINF_GAMMA"), "{msg}");
        }
        other => panic!("expected a design refusal, got {other:?}"),
    }
}

// ---- golden regression of the hover flight ----

/// Columns kept in the golden file and their comparison tolerance.
const GOLDEN_COLS: [(&str, f64); 14] = [
    ("t", 1e-9),
    ("x", 1e-4),
    ("y", 1e-4),
    ("z", 1e-4),
    ("roll", 1e-4),
    ("pitch", 1e-4),
    ("yaw", 1e-4),
    ("w1", 0.5),
    ("w2", 0.5),
    ("w3", 0.5),
    ("w4", 0.5),
    ("dist_x", 0.2),
    ("dist_y", 0.2),
    ("dist_z", 0.2),
];
/// 50 Hz: every 20th physics step at 1 kHz.
const GOLDEN_EVERY: u64 = 20;

fn golden_path() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("tests/golden/hover_smdo-hinf.csv")
}

fn hover_golden_rows() -> (String, Vec<Vec<f64>>) {
    let sc = Scenario::load("hover").unwrap();
    let mut opt = options(SMDO, &[], None);
    opt.csv_every = GOLDEN_EVERY;
    let mut csv = Vec::new();
    let r = fly(&sc, &opt, Some(&mut csv)).unwrap();
    ok(&r);
    let text = String::from_utf8(csv).unwrap();
    let mut lines = text.lines();
    let header: Vec<&str> = lines.next().unwrap().split(',').collect();
    let idx: Vec<usize> = GOLDEN_COLS
        .iter()
        .map(|(n, _)| header.iter().position(|h| h == n).unwrap())
        .collect();
    let rows = lines
        .map(|l| {
            let v: Vec<f64> = l.split(',').map(|x| x.parse().unwrap()).collect();
            idx.iter().map(|i| v[*i]).collect()
        })
        .collect();
    let names: Vec<&str> = GOLDEN_COLS.iter().map(|(n, _)| *n).collect();
    (names.join(","), rows)
}

#[test]
fn hover_matches_the_golden_csv() {
    let (header, rows) = hover_golden_rows();
    let path = golden_path();
    if std::env::var("UPDATE_GOLDEN").is_ok_and(|v| v == "1") {
        let mut out = header.clone() + "\n";
        for r in &rows {
            let cells: Vec<String> = r.iter().map(|v| format!("{v:.6e}")).collect();
            out += &(cells.join(",") + "\n");
        }
        std::fs::write(&path, out).unwrap();
        eprintln!("wrote {}", path.display());
        return;
    }
    let text = std::fs::read_to_string(&path)
        .unwrap_or_else(|e| panic!("{}: {e} (regenerate with UPDATE_GOLDEN=1)", path.display()));
    let mut lines = text.lines();
    assert_eq!(lines.next().unwrap(), header, "golden columns changed");
    let golden: Vec<Vec<f64>> = lines
        .map(|l| l.split(',').map(|x| x.parse().unwrap()).collect())
        .collect();
    assert_eq!(golden.len(), rows.len(), "golden row count");
    for (k, (g, r)) in golden.iter().zip(&rows).enumerate() {
        for (j, (name, tol)) in GOLDEN_COLS.iter().enumerate() {
            assert!(
                (g[j] - r[j]).abs() <= *tol,
                "row {k} (t = {}), {name}: golden {} vs now {} (tolerance {tol})",
                g[0],
                g[j],
                r[j]
            );
        }
    }
}
