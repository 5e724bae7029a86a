//! Issue 11, noise 0.01 (10× the paper's variance) on the circle at ±20 %:
//! no steady z bias over 1 cm, and position RMS no worse than PID's.
//!
//! The SMDO law settles where the mean of u − u_applied is K0 σ, so a
//! steady error e_z = mean(u − u_applied)/(c K0) (docs/results.md, issue
//! 11 note B). Two sources were measured: U1 = m‖a‖ carries the commanded
//! tilt's jitter that the attitude does not follow (fixed by
//! `CTL_ANGLE_BOOST=1`, the default), and the `CTL_AZ_MIN` floor that the
//! noisy u_z dips under at −20 % on the raw measurement (fixed by
//! `CTL_Z_CARRY=1`, the default; with the default measurement filters the
//! floor is rarely reached, so its test flies the raw measurement).
//! Seeds 1–3 here; docs/results.md has seeds 1–20.

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly_recorded, FlyOptions};
use quadsitl::scenario::Scenario;

/// Target of issue 11, m.
const BIAS_MAX: f64 = 0.01;
const SEEDS: [u64; 3] = [1, 2, 3];

/// (mean ref_z − z after the 10 s transient, position RMS) of one flight.
fn fly(ctl: ControllerKind, pct: f64, seed: u64, extra: &[(&str, f64)]) -> (f64, f64) {
    let _cpu = crate::common::background();
    let sc = Scenario::load("circle").unwrap();
    let mut overrides = vec![
        ("SIM_UNC_PCT".to_string(), pct),
        ("SIM_NOISE_VAR".to_string(), 0.01),
    ];
    overrides.extend(extra.iter().map(|(n, v)| (n.to_string(), *v)));
    let opt = FlyOptions {
        controller: ctl,
        overrides,
        seed: Some(seed),
        ..FlyOptions::default()
    };
    let mut rows = Vec::new();
    let r = fly_recorded(&sc, &opt, None, Some(&mut rows)).unwrap();
    assert!(r.ok, "{ctl:?} {pct:+} % seed {seed} did not fly");
    let header: Vec<&str> = quadsitl::sim::record::CSV_HEADER.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (t, z, rz) = (col("t"), col("z"), col("ref_z"));
    let late: Vec<_> = rows.iter().filter(|row| row[t] >= 10.0).collect();
    assert!(late.len() > 1000);
    let bias = late.iter().map(|row| row[rz] - row[z]).sum::<f64>() / late.len() as f64;
    (bias, r.pos_rms_m.expect("circle has an RMS"))
}

#[test]
fn the_default_has_no_bias_and_beats_pid() {
    for pct in [20.0, -20.0] {
        for seed in SEEDS {
            let (bias, rms) = fly(ControllerKind::SmdoHinf, pct, seed, &[]);
            let (_, pid_rms) = fly(ControllerKind::Pid, pct, seed, &[]);
            assert!(
                bias.abs() <= BIAS_MAX,
                "{pct:+} % seed {seed}: z bias {:.1} mm",
                bias * 1e3
            );
            assert!(
                rms <= pid_rms,
                "{pct:+} % seed {seed}: RMS {:.1} mm, PID {:.1} mm",
                rms * 1e3,
                pid_rms * 1e3
            );
        }
    }
}

#[test]
fn the_floor_carry_cuts_the_bias_at_minus_20() {
    // Carry on against the plain clamp, on the raw measurement and the
    // paper's U1 (where the floor is hit): the floor's share of the bias
    // (−17 mm of −49 mm measured) is gone.
    let raw = [
        ("HINF_MEAS_KC", 0.0),
        ("SMC_MEAS_KC", 0.0),
        ("SMC_VZ_TAU", 0.0),
        ("CTL_ANGLE_BOOST", 0.0),
    ];
    for seed in SEEDS {
        let (on, _) = fly(ControllerKind::SmdoHinf, -20.0, seed, &raw);
        let (off, _) = fly(
            ControllerKind::SmdoHinf,
            -20.0,
            seed,
            &[raw.as_slice(), &[("CTL_Z_CARRY", 0.0)]].concat(),
        );
        assert!(
            on.abs() + 0.01 < off.abs(),
            "seed {seed}: bias {:.1} mm with the carry, {:.1} mm without",
            on * 1e3,
            off * 1e3
        );
    }
}
