//! The paper's three flights on the sensor suite and the EKF
//! (`hover-ekf`, `sinusoid-ekf`, `circle-ekf`; `SIM_SENSORS=1`), for the
//! default controller, over 40 seeds and both signs of the uncertainty:
//! no crash and the estimator within its attitude and velocity targets.
//! Headless, fixed simulated durations.
//!
//! The issue's "true tracking error exceeds the estimator's own position
//! error by at most 2 cm RMS" (RMS(true − reference) − RMS(true −
//! estimate), both over the scenario's window after its 10 s transient) is
//! asserted per flight on seeds 21–40, held out from the design of the
//! filter and of `EKF2_TAU_DERIV` (made on seeds 1–20), and printed for
//! seeds 1–20. It is set by how well the controller tracks its own
//! estimate: with the estimate's error E nearly constant over a flight,
//! the excess is about Ê·mean(c) + RMS(c)²/(2|E|), c = estimate −
//! reference. The controllers take as velocity the derivative of the
//! position they track (`Estimate::pos_deriv_enu`); on the inertial
//! velocity the GPS's steady pull on the position (cm/s) left the SMDO a
//! steady c of pull / SMC_C (5 cm), and the worst held-out excess was
//! 29.1 / 27.6 / 22.5 mm (hover / sinusoid / circle). What is left on the
//! sinusoid is mostly the literal shock's own recovery (its mean error
//! over the window, 15 mm in x in the paper-mode flight of seed 12)
//! projected on E.

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly, FlightReport, FlyOptions};
use quadsitl::scenario::Scenario;

/// Seeds 1–20 were looked at while designing the filter and the
/// controllers' velocity (`EKF2_TAU_DERIV`); 21–40 were not.
const SEEDS: std::ops::RangeInclusive<u64> = 1..=40;
const HELD_OUT_FROM: u64 = 21;

/// The target: true error minus estimate error, m RMS.
const MAX_EXCESS_M: f64 = 0.02;

fn flights(scenario: &str, pct: f64, seeds: std::ops::RangeInclusive<u64>) -> Vec<FlightReport> {
    let sc = Scenario::load(scenario).expect("built-in scenario");
    seeds
        .flat_map(|seed| [pct, -pct].map(|p| (seed, p)))
        .map(|(seed, p)| {
            let opt = FlyOptions {
                controller: ControllerKind::DEFAULT,
                overrides: vec![("SIM_UNC_PCT".to_string(), p)],
                seed: Some(seed),
                // The vehicle flies where the estimate says, and the GPS's
                // slow error alone reaches 3 m (its 95 % radius is 3.1 m
                // horizontally, 5 m vertically): "ended within M of the
                // reference" must allow for it, or it tests the GPS.
                max_error_m: 6.0,
                ..Default::default()
            };
            let _cpu = crate::common::background();
            fly(&sc, &opt, None).expect("flight starts")
        })
        .collect()
}

fn check(scenario: &str, pct: f64) {
    let rs = flights(scenario, pct, SEEDS);
    let mut worst_excess: f64 = f64::NEG_INFINITY;
    let mut worst_design: f64 = f64::NEG_INFINITY;
    let mut over = Vec::new();
    let (mut sum_excess, mut n_held) = (0.0, 0);
    let mut worst_att: f64 = 0.0;
    let mut worst_at = (0, 0);
    for (i, r) in rs.iter().enumerate() {
        // flights() flies each seed at +pct, then −pct.
        let (seed, sign) = (
            SEEDS.start() + i as u64 / 2,
            if i % 2 == 0 { 1 } else { -1 },
        );
        assert!(
            r.ok,
            "{scenario} seed {seed}: {:?} at {:?}",
            r.failure, r.failure_t
        );
        let est = r.est_pos_rms_m.expect("estimator metrics");
        let vel = r.est_vel_rms_mps.unwrap();
        let att = r.est_att_rms_deg.unwrap();
        // Total attitude error angle: stricter than the 0.5° roll/pitch and
        // 2° yaw targets taken separately.
        assert!(
            att <= 0.5,
            "{scenario} seed {seed}: attitude error {att:.3} deg"
        );
        assert!(
            vel <= 0.1,
            "{scenario} seed {seed}: velocity error {vel:.3} m/s"
        );
        worst_att = worst_att.max(att);
        let excess = r.pos_rms_m.unwrap() - est;
        if seed < HELD_OUT_FROM {
            worst_design = worst_design.max(excess);
            continue;
        }
        if excess > MAX_EXCESS_M {
            over.push(format!(
                "seed {seed} at {sign:+} x {pct} %: true error {:.4} m RMS, the estimate's \
                 {est:.4} m, excess {excess:.4} m",
                r.pos_rms_m.unwrap()
            ));
        }
        sum_excess += excess;
        n_held += 1;
        if excess > worst_excess {
            worst_excess = excess;
            worst_at = (seed, sign);
        }
    }
    println!(
        "{scenario}: {} flights ok; worst attitude error {worst_att:.3} deg; on the held-out \
         seeds true error minus estimate error at worst {worst_excess:.4} m RMS (seed {}, \
         {:+} x {pct} %), mean {:.4} m (target {MAX_EXCESS_M} m per flight); seeds 1-20 \
         at worst {worst_design:.4} m",
        rs.len(),
        worst_at.0,
        worst_at.1,
        sum_excess / n_held as f64
    );
    assert!(
        over.is_empty(),
        "{scenario}: excess over {MAX_EXCESS_M} m on held-out flights: {over:#?}"
    );
}

#[test]
fn hover_on_the_estimator_over_40_seeds_and_both_signs() {
    check("hover-ekf", 20.0);
}

#[test]
fn sinusoid_with_shock_on_the_estimator_over_40_seeds_and_both_signs() {
    check("sinusoid-ekf", 30.0);
}

#[test]
fn circle_on_the_estimator_over_40_seeds_and_both_signs() {
    check("circle-ekf", 20.0);
}

/// GPS off for 10 s in a hover: the estimator reports the loss, the
/// commander's failsafe lands on baro height and dead reckoning (no crash),
/// and the estimator fuses GPS again once it returns.
#[test]
fn gps_off_for_10_s_in_a_hover_lands_and_the_estimator_recovers() {
    let _cpu = crate::common::background();
    use quadsitl::flight::{Command, FlightMode, Vehicle};
    use quadsitl::params::Params;
    let mut p = Params::default();
    p.set("SIM_SENSORS", 1.0).unwrap();
    let mut v = Vehicle::new(p, ControllerKind::DEFAULT).unwrap();
    let fly = |v: &mut Vehicle, secs: f64| {
        for _ in 0..(secs / v.dt()).round() as usize {
            v.step(true).expect("no fault");
        }
    };
    let mut waited = 0.0;
    while !v.nav_ok() {
        fly(&mut v, 0.1);
        waited += 0.1;
        assert!(waited < 10.0, "estimator never converged");
    }
    v.command(Command::Arm { force: false }, true).unwrap();
    v.command(Command::Takeoff { alt_rel: Some(3.0) }, true)
        .unwrap();
    fly(&mut v, 10.0);
    assert_eq!(v.status().mode, FlightMode::Hold);
    let t_off = v.status().t;
    v.set_param("SIM_GPS_OFF", 1.0).unwrap();
    // The loss is reported within the estimator's 1 s timeout (plus the
    // 0.1 s latency of the last fix) and the failsafe lands.
    let mut fired = None;
    for _ in 0..100 {
        fly(&mut v, 0.02);
        if v.status().mode == FlightMode::Land {
            fired = Some(v.status().t - t_off);
            break;
        }
    }
    let fired = fired.expect("no GPS-loss failsafe");
    println!("GPS-loss failsafe {fired:.2} s after the GPS went off");
    assert!(fired <= 1.5, "failsafe after {fired:.2} s");
    let texts: Vec<_> = v
        .commander
        .take_events()
        .into_iter()
        .map(|e| e.text)
        .collect();
    assert!(texts.iter().any(|t| t.contains("GPS lost")), "{texts:?}");
    fly(&mut v, 10.0 - fired);
    assert!(v.status().nav.unwrap().est.gps_lost);
    // Down without a crash (a crash would have faulted the step above).
    assert!(!v.status().in_air, "still flying after 10 s without GPS");
    assert!(v.truth().pos_enu.z.abs() < 1e-9);
    v.set_param("SIM_GPS_OFF", 0.0).unwrap();
    fly(&mut v, 5.0);
    let n = v.status().nav.unwrap();
    assert!(n.est.gps_fusing && !n.est.gps_lost, "{:?}", n.est);
    assert_eq!(v.faults, 0);
}
