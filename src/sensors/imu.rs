//! 3-axis gyroscope and accelerometer (one IMU chip), sampled at its own
//! rate on the simulation clock.
//!
//! Each axis reads truth + constant turn-on bias + random-walk bias + white
//! noise. The white noise of density N (unit/√Hz) sampled at f_s has the
//! standard deviation N √f_s per sample; the bias walks with density K
//! (unit/s/√Hz, i.e. unit/√s), so over T it spreads by K √T.
//!
//! **Sign convention.** The accelerometer measures *specific force*
//! f = Rᵀ (a − g) in body FLU, with g = (0, 0, −9.81) m/s² in world ENU. At
//! rest and level it therefore reads **f = (0, 0, +9.81)**: +g along body z
//! (up), the reaction of the ground or of the thrust; in free fall it reads 0.
//!
//! Rates: gyro rad/s, accelerometer m/s², time µs.

use nalgebra::Vector3;
use rand::rngs::SmallRng;

use super::noise::{gauss3, sensor_rng, RandomWalk3, SampleClock, STREAM_IMU};

/// Interval of the bias random-walk updates, s.
const BIAS_WALK_STEP_S: f64 = 0.01;

/// What the IMU would read if it were perfect; computed by the caller from
/// the plant (ω from the state, f from the force sum divided by the mass).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuTruth {
    /// Body angular rate, FLU, rad/s.
    pub omega_flu: Vector3<f64>,
    /// Specific force (non-gravitational acceleration), body FLU, m/s²;
    /// (0, 0, +9.81) at rest and level.
    pub specific_force_flu: Vector3<f64>,
}

/// One IMU sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuSample {
    /// Time of the sample, µs.
    pub t_us: u64,
    /// Time since the previous sample (the integration interval), s.
    pub dt: f64,
    /// Measured angular rate, FLU, rad/s.
    pub gyro_flu: Vector3<f64>,
    /// Measured specific force, FLU, m/s².
    pub accel_flu: Vector3<f64>,
}

/// IMU model parameters. Defaults: TDK InvenSense ICM-42688-P (the IMU of
/// Pixhawk 6C/6X and many current PX4 boards), datasheet DS-000347.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImuConfig {
    /// Output rate, Hz. PX4 runs the rate loop on 1 kHz IMU data (IMU_GYRO_RATEMAX default).
    pub rate_hz: f64,
    /// Gyro white noise density, rad/s/√Hz. ICM-42688-P Table 1 (gyroscope
    /// specifications), "rate noise spectral density": 0.0028 °/s/√Hz.
    pub gyro_noise_density: f64,
    /// Gyro bias random walk, rad/s/√s. Not a datasheet figure (TDK gives no
    /// bias instability for this part): 4e-5 rad/s/√s, i.e. 0.14 °/s/√h,
    /// typical of consumer MEMS gyros of this class.
    pub gyro_bias_walk: f64,
    /// Gyro constant turn-on bias, 1σ per axis, rad/s. ICM-42688-P Table 1,
    /// "initial ZRO tolerance": ±0.5 °/s (taken as 1σ).
    pub gyro_turn_on_bias: f64,
    /// Accelerometer white noise density, m/s²/√Hz. ICM-42688-P Table 2
    /// (accelerometer specifications), "noise spectral density": 70 µg/√Hz.
    pub accel_noise_density: f64,
    /// Accelerometer bias random walk, m/s²/√s. Not a datasheet figure:
    /// 1e-4 m/s²/√s (≈ 10 µg/√s), consumer-MEMS class.
    pub accel_bias_walk: f64,
    /// Accelerometer constant turn-on bias, 1σ per axis, m/s². The raw
    /// ICM-42688-P Table 2 "initial tolerance" of ±20 mg is removed by PX4's
    /// accelerometer calibration; what remains is its temperature drift,
    /// Table 2 "zero-g level change vs temperature" ±0.15 mg/°C over ~10 °C:
    /// 1.5 mg = 0.015 m/s².
    pub accel_turn_on_bias: f64,
}

impl Default for ImuConfig {
    fn default() -> Self {
        Self {
            rate_hz: 1000.0,
            gyro_noise_density: 0.0028_f64.to_radians(),
            gyro_bias_walk: 4e-5,
            gyro_turn_on_bias: 0.5_f64.to_radians(),
            accel_noise_density: 70e-6 * 9.80665,
            accel_bias_walk: 1e-4,
            accel_turn_on_bias: 0.015,
        }
    }
}

/// Seeded IMU model.
#[derive(Debug, Clone)]
pub struct Imu {
    cfg: ImuConfig,
    clock: SampleClock,
    rng: SmallRng,
    gyro_const: Vector3<f64>,
    accel_const: Vector3<f64>,
    gyro_walk: RandomWalk3,
    accel_walk: RandomWalk3,
    /// Fault: added to the gyro bias from the moment it is set.
    gyro_step: Vector3<f64>,
    /// Time not yet applied to the bias walks, s.
    walk_dt: f64,
    last_us: Option<u64>,
    /// The sample interval the white-noise σ were computed for, and the
    /// gyro and accelerometer σ per sample (N √(1/dt)): the interval is the
    /// same at every sample of a steady loop, so the square roots are not.
    sigma_dt: f64,
    sigma: (f64, f64),
}

impl Imu {
    pub fn new(cfg: ImuConfig, seed: u64) -> Self {
        let mut rng = sensor_rng(seed, STREAM_IMU);
        let gyro_const = gauss3(&mut rng) * cfg.gyro_turn_on_bias;
        let accel_const = gauss3(&mut rng) * cfg.accel_turn_on_bias;
        Self {
            clock: SampleClock::new(cfg.rate_hz),
            rng,
            gyro_const,
            accel_const,
            gyro_walk: RandomWalk3 {
                value: Vector3::zeros(),
                sigma: cfg.gyro_bias_walk,
            },
            accel_walk: RandomWalk3 {
                value: Vector3::zeros(),
                sigma: cfg.accel_bias_walk,
            },
            gyro_step: Vector3::zeros(),
            walk_dt: 0.0,
            last_us: None,
            sigma_dt: 0.0,
            sigma: (0.0, 0.0),
            cfg,
        }
    }

    pub fn config(&self) -> &ImuConfig {
        &self.cfg
    }

    /// Fault injection: a step of `delta` (rad/s) in the gyro bias.
    pub fn add_gyro_bias_step(&mut self, delta: Vector3<f64>) {
        self.gyro_step += delta;
    }

    /// True gyro bias now (for logs and tests), rad/s.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.gyro_const + self.gyro_walk.value + self.gyro_step
    }

    /// True accelerometer bias now, m/s².
    pub fn accel_bias(&self) -> Vector3<f64> {
        self.accel_const + self.accel_walk.value
    }

    /// A sample when one is due at `t_us`.
    pub fn sample(&mut self, t_us: u64, truth: &ImuTruth) -> Option<ImuSample> {
        if !self.clock.due(t_us) {
            return None;
        }
        let dt = match self.last_us {
            Some(l) => (t_us - l) as f64 * 1e-6,
            None => self.clock.period_s(),
        };
        self.last_us = Some(t_us);
        // The biases walk in 10 ms steps (exact samples of the walk, held in
        // between): a tenth of the draws at 1 kHz, and far faster than any
        // bias dynamics an estimator resolves.
        self.walk_dt += dt;
        if self.walk_dt >= BIAS_WALK_STEP_S - 0.5 * dt {
            self.gyro_walk.step(&mut self.rng, self.walk_dt);
            self.accel_walk.step(&mut self.rng, self.walk_dt);
            self.walk_dt = 0.0;
        }
        if dt != self.sigma_dt {
            let root_rate = (1.0 / dt).sqrt();
            self.sigma_dt = dt;
            self.sigma = (
                self.cfg.gyro_noise_density * root_rate,
                self.cfg.accel_noise_density * root_rate,
            );
        }
        let (sg, sa) = self.sigma;
        let gyro = truth.omega_flu + self.gyro_bias() + gauss3(&mut self.rng) * sg;
        let accel = truth.specific_force_flu + self.accel_bias() + gauss3(&mut self.rng) * sa;
        Some(ImuSample {
            t_us,
            dt,
            gyro_flu: gyro,
            accel_flu: accel,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn at_rest() -> ImuTruth {
        ImuTruth {
            omega_flu: Vector3::zeros(),
            specific_force_flu: Vector3::new(0.0, 0.0, 9.81),
        }
    }

    #[test]
    fn white_noise_mean_and_variance_match_the_densities() {
        // Given an IMU with no bias walk, sampled for 100 s at rest.
        let cfg = ImuConfig {
            gyro_bias_walk: 0.0,
            accel_bias_walk: 0.0,
            ..Default::default()
        };
        let mut imu = Imu::new(cfg, 11);
        let truth = at_rest();
        let n = 100_000;
        let (mut gm, mut g2, mut am, mut a2) = (Vector3::zeros(), 0.0, Vector3::zeros(), 0.0);
        for k in 0..n {
            let s = imu.sample(k * 1000, &truth).expect("1 kHz sample");
            let g = s.gyro_flu - imu.gyro_bias();
            let a = s.accel_flu - imu.accel_bias() - truth.specific_force_flu;
            gm += g;
            am += a;
            g2 += g.norm_squared() / 3.0;
            a2 += a.norm_squared() / 3.0;
        }
        let nf = n as f64;
        let sg = cfg.gyro_noise_density * 1000f64.sqrt();
        let sa = cfg.accel_noise_density * 1000f64.sqrt();
        // Then the per-sample σ is N √f_s (2 % at 3e5 samples is > 10σ of the estimate).
        assert!(((g2 / nf).sqrt() / sg - 1.0).abs() < 0.02, "gyro σ");
        assert!(((a2 / nf).sqrt() / sa - 1.0).abs() < 0.02, "accel σ");
        // And the mean is the bias (5σ of the sample mean).
        assert!((gm / nf).amax() < 5.0 * sg / nf.sqrt());
        assert!((am / nf).amax() < 5.0 * sa / nf.sqrt());
    }

    #[test]
    fn accelerometer_reads_plus_g_up_at_rest() {
        let mut imu = Imu::new(ImuConfig::default(), 5);
        let mut mean = Vector3::zeros();
        for k in 0..1000 {
            mean += imu.sample(k * 1000, &at_rest()).expect("sample").accel_flu / 1000.0;
        }
        assert!((mean - Vector3::new(0.0, 0.0, 9.81)).amax() < 0.1, "{mean}");
    }

    #[test]
    fn bias_walks_with_the_configured_density() {
        // Given many 1 s bias increments of one long run.
        let cfg = ImuConfig::default();
        let mut imu = Imu::new(cfg, 21);
        let truth = at_rest();
        let (mut dg2, mut da2, mut m) = (0.0, 0.0, 0);
        let (mut g0, mut a0) = (imu.gyro_bias(), imu.accel_bias());
        for k in 1..=400_000u64 {
            imu.sample(k * 1000, &truth);
            if k % 1000 == 0 {
                dg2 += (imu.gyro_bias() - g0).norm_squared() / 3.0;
                da2 += (imu.accel_bias() - a0).norm_squared() / 3.0;
                g0 = imu.gyro_bias();
                a0 = imu.accel_bias();
                m += 1;
            }
        }
        // Then the increment variance over T = 1 s is K² T (1200 axis increments:
        // the estimate's relative σ is √(2/1200) = 4 %, so 15 % is 3.7σ).
        let mf = m as f64;
        assert!(((dg2 / mf) / cfg.gyro_bias_walk.powi(2) - 1.0).abs() < 0.15);
        assert!(((da2 / mf) / cfg.accel_bias_walk.powi(2) - 1.0).abs() < 0.15);
    }

    #[test]
    fn gyro_bias_step_shows_in_the_readings() {
        let cfg = ImuConfig {
            gyro_noise_density: 0.0,
            gyro_bias_walk: 0.0,
            ..Default::default()
        };
        let mut imu = Imu::new(cfg, 1);
        let before = imu.sample(0, &at_rest()).expect("sample").gyro_flu;
        imu.add_gyro_bias_step(Vector3::new(0.01, 0.0, -0.02));
        let after = imu.sample(1000, &at_rest()).expect("sample").gyro_flu;
        assert!((after - before - Vector3::new(0.01, 0.0, -0.02)).norm() < 1e-12);
    }

    #[test]
    fn same_seed_same_samples() {
        let mut a = Imu::new(ImuConfig::default(), 9);
        let mut b = Imu::new(ImuConfig::default(), 9);
        for k in 0..100 {
            assert_eq!(
                a.sample(k * 1000, &at_rest()),
                b.sample(k * 1000, &at_rest())
            );
        }
    }
}
