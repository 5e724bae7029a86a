//! Measures the cost of the sensor models and the estimator per 1 kHz
//! physics step on the paper's circle (truth precomputed, so only the
//! sensors, the filter and the controllers' read of the estimate are
//! timed), and of one filter prediction and one scalar fusion.
//!
//! `cargo run --release --example estimator_cost`

use std::hint::black_box;
use std::time::Instant;

use nalgebra::{UnitQuaternion, Vector3};
use quadsitl::estimator::ekf::{Cov, Ekf, NavState, ProcessNoise};
use quadsitl::estimator::{EkfConfig, Estimator};
use quadsitl::sensors::suite::{SensorSuite, SuiteConfig};
use quadsitl::sensors::synthetic::CircleFlight;

fn per_step(steps: u64, t0: Instant) -> f64 {
    t0.elapsed().as_nanos() as f64 / steps as f64
}

fn filter_ops() {
    let x = NavState {
        pos: Vector3::zeros(),
        vel: Vector3::zeros(),
        q: UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3),
        bg: Vector3::zeros(),
        ba: Vector3::zeros(),
    };
    let noise = ProcessNoise {
        gyro: 1e-4,
        accel: 1e-3,
        gyro_bias: 1e-5,
        accel_bias: 1e-4,
        pos_h: 0.1,
        pos_v: 0.01,
        gps_bias_sigma: 1.2,
        gps_bias_tau_s: 60.0,
        gps_bias_smooth_s: 10.0,
    };
    let mut e = Ekf::new(x, Cov::identity() * 0.01, noise);
    let n = 200_000;
    let t0 = Instant::now();
    for _ in 0..n {
        let dth = Vector3::new(1e-3, 2e-3, 0.0);
        let dv = Vector3::new(0.0, 0.0, 0.0981);
        e.predict(black_box(&dth), black_box(&dv), 0.01);
        black_box(&e);
    }
    let predict = per_step(n, t0);
    let t0 = Instant::now();
    for i in 0..n {
        e.fuse((i % 3) as usize, black_box(0.01), 0.25);
        black_box(&e);
    }
    println!(
        "one prediction {predict:.0} ns, one scalar fusion {:.0} ns",
        per_step(n, t0)
    );
}

fn main() {
    filter_ops();
    let flight = CircleFlight::paper();
    let steps = 60_000u64;
    let truth: Vec<_> = (0..steps).map(|k| flight.at(k as f64 * 1e-3)).collect();
    for round in 0..5 {
        let seed = 1 + round;
        let mut sensors = SensorSuite::new(&SuiteConfig::default(), seed);
        let t0 = Instant::now();
        for (k, (x, imu)) in truth.iter().enumerate() {
            black_box(sensors.sample(k as u64 * 1000, x, imu));
        }
        let sensors_ns = per_step(steps, t0);

        let mut sensors = SensorSuite::new(&SuiteConfig::default(), seed);
        let mut est = Estimator::new(EkfConfig::default());
        let t0 = Instant::now();
        for (k, (x, imu)) in truth.iter().enumerate() {
            est.update(&sensors.sample(k as u64 * 1000, x, imu));
        }
        let update_ns = per_step(steps, t0);

        let mut sensors = SensorSuite::new(&SuiteConfig::default(), seed);
        let mut est = Estimator::new(EkfConfig::default());
        let t0 = Instant::now();
        for (k, (x, imu)) in truth.iter().enumerate() {
            est.update(&sensors.sample(k as u64 * 1000, x, imu));
            black_box(est.estimate());
        }
        let total_ns = per_step(steps, t0);
        println!(
            "per 1 kHz step: sensors {sensors_ns:.0} ns, + estimator {update_ns:.0} ns, \
             + estimate() read {total_ns:.0} ns"
        );
    }
}
