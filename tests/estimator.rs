//! End-to-end test of the sensor models and the EKF on an analytic flight:
//! the paper's circle (missions/circle.toml: radius 4 m at 5 m, 0.1 rad/s)
//! with tilt and heading wobble, default sensors, and GPS off for 10 s.
//! Checks the targets of the estimator issue: roll/pitch RMS ≤ 0.5°, yaw
//! ≤ 2°, velocity ≤ 0.1 m/s, horizontal position no worse than the GPS's own
//! error, NEES inside its 95 % χ² bound ≥ 85 % of the time, GPS loss
//! reported and recovered.

use nalgebra::{UnitQuaternion, Vector3};

use quadsitl::estimator::{EkfConfig, Estimate, Estimator, Rejections};
use quadsitl::math::wrap_pi;
use quadsitl::msg::QuadState;
use quadsitl::sensors::suite::{SensorSuite, SuiteConfig};
use quadsitl::sensors::synthetic::CircleFlight;

/// χ²(6) 95 % quantile (NEES over velocity and attitude).
const CHI2_6_95: f64 = 12.592;

#[derive(Default)]
struct Rms {
    sum: f64,
    n: f64,
}

impl Rms {
    fn add(&mut self, x: f64) {
        self.sum += x * x;
        self.n += 1.0;
    }
    fn get(&self) -> f64 {
        (self.sum / self.n).sqrt()
    }
}

#[test]
fn circle_with_gps_outage_meets_the_targets() {
    for seed in [2024, 7, 99, 12345] {
        fly_circle(seed, &CircleFlight::paper(), &EkfConfig::default());
    }
}

#[test]
fn fast_circle_meets_the_targets() {
    // The same at 0.5 rad/s (2 m/s, 1 m/s² centripetal).
    for seed in [3, 4] {
        fly_circle(seed, &fast_circle(), &EkfConfig::default());
    }
}

fn fast_circle() -> CircleFlight {
    CircleFlight {
        omega: 0.5,
        ..CircleFlight::paper()
    }
}

#[test]
fn gps_latency_is_compensated() {
    // Given the fast circle, where 110 ms of GPS latency is 0.11 m/s of
    // velocity lag (twice the GPS's velocity noise).
    let flight = fast_circle();
    let vel_rms = |cfg: &EkfConfig| {
        let mut sensors = SensorSuite::new(&SuiteConfig::default(), 8);
        let mut est = Estimator::new(*cfg);
        let mut vel = Rms::default();
        for k in 0..40_000u64 {
            let t = k as f64 * 1e-3;
            let (truth, imu_truth) = flight.at(t);
            est.update(&sensors.sample(k * 1000, &truth, &imu_truth));
            if t > 12.0 {
                let e = est.estimate().expect("aligned");
                vel.add((e.vel_enu - truth.vel_enu).norm());
            }
        }
        vel.get()
    };
    let matched = vel_rms(&EkfConfig::default());
    // When the filter assumes the fixes have no latency.
    let unmatched = vel_rms(&EkfConfig {
        gps_delay_s: 0.0,
        ..Default::default()
    });
    println!("velocity RMS: delayed horizon {matched:.4} m/s, no delay {unmatched:.4} m/s");
    // Then fusing at the time of validity is clearly better.
    assert!(matched < 0.7 * unmatched);
}

fn fly_circle(seed: u64, flight: &CircleFlight, cfg: &EkfConfig) {
    let _cpu = crate::common::background();
    let flight = *flight;
    let mut sensors = SensorSuite::new(&SuiteConfig::default(), seed);
    let mut est = Estimator::new(*cfg);
    let (gps_off, gps_on, end) = (42.0, 52.0, 85.0);
    // Scored after the 10 s transient, outside the outage and the minute
    // after it (the GPS position reset and its settling).
    let scored = |t: f64| (12.0..gps_off).contains(&t) || t >= gps_on + 5.0;
    let (mut roll, mut pitch, mut yaw, mut vel) = (
        Rms::default(),
        Rms::default(),
        Rms::default(),
        Rms::default(),
    );
    let (mut pos_h, mut gps_h) = (Rms::default(), Rms::default());
    let (mut nees_in, mut nees_n, mut nees_sum) = (0u32, 0u32, 0.0);
    let mut last_horizon = 0;
    let mut max_outage_drift: f64 = 0.0;
    let mut outage_sigma: f64 = 0.0;
    let mut err_at_loss = None;
    let (mut lost_seen, mut lost_after_return) = (false, false);
    let steps = (end * 1000.0) as u64;
    for k in 0..steps {
        let t_us = k * 1000;
        let t = t_us as f64 * 1e-6;
        sensors.gps.set_off((gps_off..gps_on).contains(&t));
        let (truth, imu_truth) = flight.at(t);
        let r = sensors.sample(t_us, &truth, &imu_truth);
        if let Some(g) = &r.gps {
            if g.fix >= quadsitl::sensors::gps::FixType::Fix3d && scored(t) {
                // The fix's error at its time of validity.
                let latency = SuiteConfig::default().gps.latency_s;
                let t_valid = g.t_us as f64 * 1e-6 - latency;
                gps_h.add((g.pos_enu - flight.at(t_valid).0.pos_enu).xy().norm());
            }
        }
        est.update(&r);
        let Some(e) = est.estimate() else {
            assert!(t < 1.1, "not aligned at {t}");
            continue;
        };
        let st = est.status();
        let err_h = (e.pos_enu - truth.pos_enu).xy();
        if t >= gps_off && err_at_loss.is_none() {
            err_at_loss = Some(err_h);
        }
        if (gps_off + 1.5..gps_on).contains(&t) {
            lost_seen |= st.gps_lost && !st.gps_fusing;
            let drift = (err_h - err_at_loss.unwrap_or(err_h)).norm();
            max_outage_drift = max_outage_drift.max(drift);
            outage_sigma = (e.pos_var.x + e.pos_var.y).sqrt();
            assert!(st.baro_fusing && st.mag_fusing, "{t}: {st:?}");
        }
        if t > gps_on + 1.0 {
            lost_after_return |= st.gps_lost || !st.gps_fusing;
        }
        if scored(t) {
            roll.add(wrap_pi(e.euler.x - truth.euler.x).to_degrees());
            pitch.add(wrap_pi(e.euler.y - truth.euler.y).to_degrees());
            yaw.add(wrap_pi(e.euler.z - truth.euler.z).to_degrees());
            vel.add((e.vel_enu - truth.vel_enu).norm());
            pos_h.add((e.pos_enu - truth.pos_enu).xy().norm());
        }
        // NEES of the filter at its (delayed) horizon, once per filter step.
        let (x, p, t_h) = est.filter().expect("aligned");
        if t_h != last_horizon && t >= 12.0 {
            last_horizon = t_h;
            let (th, _) = flight.at(t_h as f64 * 1e-6);
            let q_true = UnitQuaternion::from_euler_angles(th.euler.x, th.euler.y, th.euler.z);
            let mut d = nalgebra::SVector::<f64, 6>::zeros();
            d.fixed_rows_mut::<3>(0).copy_from(&(th.vel_enu - x.vel));
            d.fixed_rows_mut::<3>(3)
                .copy_from(&(q_true * x.q.inverse()).scaled_axis());
            let s = p.fixed_view::<6, 6>(3, 3).into_owned();
            let inv = s.try_inverse().expect("covariance invertible");
            let nees = (d.transpose() * inv * d)[0];
            nees_n += 1;
            nees_sum += nees;
            if nees <= CHI2_6_95 {
                nees_in += 1;
            }
        }
    }
    let nees_frac = nees_in as f64 / nees_n as f64;
    let nees_mean = nees_sum / nees_n as f64;
    println!(
        "seed {seed}: roll {:.3}° pitch {:.3}° yaw {:.3}° vel {:.4} m/s pos_h {:.3} m (GPS {:.3} m) \
         NEES in bound {:.1} % (mean {:.2}) outage drift {:.2} m (σ {:.2} m), rejections {:?}",
        roll.get(),
        pitch.get(),
        yaw.get(),
        vel.get(),
        pos_h.get(),
        gps_h.get(),
        100.0 * nees_frac,
        nees_mean,
        max_outage_drift,
        outage_sigma,
        est.rejections()
    );
    assert!(roll.get() <= 0.5 && pitch.get() <= 0.5, "tilt RMS");
    assert!(yaw.get() <= 2.0, "yaw RMS");
    assert!(vel.get() <= 0.1, "velocity RMS");
    assert!(pos_h.get() <= gps_h.get(), "horizontal position RMS");
    assert!(nees_frac >= 0.85, "NEES consistency");
    // And the filter is not consistent merely by being pessimistic: the
    // mean NEES of a consistent filter is the dimension, 6; within a factor
    // of two either way (measured 4.1-7.3 on these six flights, from 2.1-3.8
    // before Q and R were set from the sensor figures).
    assert!(
        (3.0..=12.0).contains(&nees_mean),
        "mean NEES {nees_mean:.2}: covariance off by more than 2x"
    );
    assert!(lost_seen, "GPS loss not reported");
    assert!(!lost_after_return, "GPS not recovered");
    // Ten seconds on IMU + baro drift by less than the GPS's own 95 %
    // horizontal error radius (2.45 σ_h = 3.1 m), and within 3σ of what the
    // filter claims at the end of the outage.
    let r95 = 2.45 * SuiteConfig::default().gps.pos_sigma_h;
    assert!(max_outage_drift < r95, "outage drift {max_outage_drift}");
    assert!(
        max_outage_drift < 3.0 * outage_sigma,
        "drift {max_outage_drift} vs σ {outage_sigma}"
    );
}

/// Flies the circle for `steps` ms with a fault schedule, calling `check`
/// with the time, estimate, truth and estimator after every step from `from_s`.
fn fly_with_fault(
    seed: u64,
    steps: u64,
    from_s: f64,
    fault: &mut dyn FnMut(u64, &mut SensorSuite),
    check: &mut dyn FnMut(f64, &Estimate, &QuadState, &Estimator),
) -> SensorSuite {
    let _cpu = crate::common::background();
    let flight = CircleFlight::paper();
    let mut sensors = SensorSuite::new(&SuiteConfig::default(), seed);
    let mut est = Estimator::new(EkfConfig::default());
    for k in 0..steps {
        let t_us = k * 1000;
        let t = t_us as f64 * 1e-6;
        fault(k, &mut sensors);
        let (truth, imu_truth) = flight.at(t);
        est.update(&sensors.sample(t_us, &truth, &imu_truth));
        if t >= from_s {
            let e = est.estimate().expect("aligned");
            check(t, &e, &truth, &est);
        }
    }
    sensors
}

fn tilt_and_yaw_err_deg(e: &Estimate, truth: &QuadState) -> (f64, f64) {
    let d = |a: f64, b: f64| wrap_pi(a - b).to_degrees().abs();
    let tilt = d(e.euler.x, truth.euler.x).max(d(e.euler.y, truth.euler.y));
    (tilt, d(e.euler.z, truth.euler.z))
}

#[test]
fn gyro_bias_step_is_absorbed() {
    // Given the circle flight, and at 30 s a gyro bias step of 0.3 °/s on
    // roll and yaw (the sensor fault).
    let step = Vector3::new(0.3, 0.0, -0.3).map(f64::to_radians);
    let (mut yaw_max, mut tilt_max, mut bias_err_end): (f64, f64, f64) = (0.0, 0.0, 0.0);
    let mut rejected = Rejections::default();
    let mut fault = |k: u64, s: &mut SensorSuite| {
        if k == 30_000 {
            s.imu.add_gyro_bias_step(step);
        }
    };
    let mut est_bias = Vector3::zeros();
    let sensors = fly_with_fault(5, 70_000, 30.0, &mut fault, &mut |_, e, truth, est| {
        let (tilt, yaw) = tilt_and_yaw_err_deg(e, truth);
        yaw_max = yaw_max.max(yaw);
        tilt_max = tilt_max.max(tilt);
        est_bias = e.gyro_bias;
        rejected = est.rejections();
    });
    bias_err_end = bias_err_end.max((est_bias - sensors.imu.gyro_bias()).amax().to_degrees());
    println!(
        "bias step: max yaw err {yaw_max:.2}°, max tilt err {tilt_max:.2}°, \
         bias err at end {bias_err_end:.3} °/s, {rejected:?}"
    );
    // Then the attitude error stays within a degree while the filter learns
    // the new bias, and 40 s later the bias is known to 0.05 °/s.
    assert!(yaw_max < 1.0 && tilt_max < 1.0);
    assert!(bias_err_end < 0.05);
}

#[test]
fn magnetometer_disturbance_is_gated_out() {
    // Given the circle flight, and from 30 s to 40 s a 15 µT field along
    // body x (facing east, so across the 21.6 µT northward horizontal field:
    // about 35° of heading if it were believed).
    let mut fault = |k: u64, s: &mut SensorSuite| match k {
        30_000 => s.mag.set_disturbance(Vector3::new(15.0, 0.0, 0.0)),
        40_000 => s.mag.set_disturbance(Vector3::zeros()),
        _ => {}
    };
    let (mut yaw_max, mut tilt_max): (f64, f64) = (0.0, 0.0);
    let (mut off_seen, mut back) = (false, false);
    let mut rejected = Rejections::default();
    fly_with_fault(6, 55_000, 30.0, &mut fault, &mut |t, e, truth, est| {
        let (tilt, yaw) = tilt_and_yaw_err_deg(e, truth);
        yaw_max = yaw_max.max(yaw);
        tilt_max = tilt_max.max(tilt);
        let st = est.status();
        if (31.0..40.0).contains(&t) {
            off_seen |= !st.mag_fusing;
        }
        back = st.mag_fusing;
        rejected = est.rejections();
    });
    println!("mag disturbance: max yaw err {yaw_max:.2}°, tilt {tilt_max:.2}°, {rejected:?}");
    // Then the heading gate rejects it, the status shows mag fusion stopped,
    // the heading holds on the gyro, and fusion resumes afterwards.
    assert!(rejected.mag > 100, "{rejected:?}");
    assert!(off_seen && back);
    assert!(yaw_max < 1.0 && tilt_max < 0.5);
}
