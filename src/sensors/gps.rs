//! GNSS receiver: position and velocity in the local ENU frame at 5 Hz,
//! each fix delivered `latency` after its time of validity, with a
//! Gauss–Markov position error (the slowly wandering multipath/ionosphere
//! error that makes up most of a receiver's CEP) plus white noise, white
//! velocity noise, fix type and satellite count.
//!
//! Fault `SIM_GPS_OFF`: [`Gps::set_off`] makes the receiver report
//! [`FixType::NoFix`] with no satellites (position and velocity then carry
//! no information, as a real receiver without a fix).
//!
//! Units: m, m/s, µs; world ENU with the origin at home.

use std::collections::VecDeque;

use nalgebra::Vector3;
use rand::rngs::SmallRng;

use super::noise::{gauss3, sensor_rng, GaussMarkov3, SampleClock, STREAM_GPS};
use crate::msg::QuadState;

/// Fix type, numbered as MAVLink's GPS_FIX_TYPE.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum FixType {
    NoFix = 1,
    Fix2d = 2,
    Fix3d = 3,
}

/// One fix as the receiver delivers it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsSample {
    /// Time the fix arrives (time of validity + latency), µs.
    pub t_us: u64,
    /// Position, world ENU, m.
    pub pos_enu: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel_enu: Vector3<f64>,
    pub fix: FixType,
    pub satellites: u8,
    /// Receiver's horizontal / vertical position accuracy (1σ), m.
    pub eph: f64,
    pub epv: f64,
    /// Receiver's speed accuracy (1σ), m/s.
    pub sacc: f64,
}

/// GPS model parameters. Defaults: u-blox NEO-M9N (Holybro M9N / CUAV
/// NEO 3 modules used with PX4), datasheet UBX-19014285.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GpsConfig {
    /// Navigation rate, Hz. NEO-M9N datasheet Table "Performance": up to
    /// 25 Hz with four constellations; PX4's u-blox driver asks for 5–10 Hz.
    pub rate_hz: f64,
    /// Latency from time of validity to delivery, s. Not a datasheet figure;
    /// PX4's EKF2_GPS_DELAY default, 110 ms.
    pub latency_s: f64,
    /// Horizontal position error, 1σ per axis, m. NEO-M9N Table
    /// "Performance", horizontal position accuracy 1.5 m CEP; CEP = 1.1774 σ
    /// for a circular normal, so σ = 1.27 m. Split between the Gauss–Markov
    /// part (σ_gm, below) and white noise: σ² = σ_gm² + σ_white².
    pub pos_sigma_h: f64,
    /// Vertical position error, 1σ, m. The datasheet gives none; GNSS
    /// vertical error is typically twice the horizontal one: 2.5 m.
    pub pos_sigma_v: f64,
    /// Share of the position error variance that is white (the rest is
    /// Gauss–Markov). 0.1: receivers smooth pseudoranges, so most of the
    /// error is slow.
    pub pos_white_share: f64,
    /// Gauss–Markov correlation time, s. Not a datasheet figure; 60 s, the
    /// order of satellite-geometry and multipath change.
    pub pos_tau_s: f64,
    /// Smoothing time of the slow error, s: the Gauss–Markov error is passed
    /// through a first-order lag, as a receiver's carrier-smoothed solution
    /// wanders smoothly rather than in the white steps of a first-order
    /// process (whose increments, σ√(2Δt/τ), would move the fix by 20 cm
    /// every second). Not a datasheet figure; 0 = no smoothing.
    pub pos_smooth_s: f64,
    /// Velocity noise, 1σ per axis, m/s. NEO-M9N Table "Performance",
    /// velocity accuracy 0.05 m/s.
    pub vel_sigma: f64,
    /// Satellites in use with a fix (typical open-sky count for four
    /// constellations).
    pub satellites: u8,
}

impl Default for GpsConfig {
    fn default() -> Self {
        Self {
            rate_hz: 5.0,
            latency_s: 0.11,
            pos_sigma_h: 1.5 / 1.1774,
            pos_sigma_v: 2.5,
            pos_white_share: 0.1,
            pos_tau_s: 60.0,
            pos_smooth_s: 10.0,
            vel_sigma: 0.05,
            satellites: 16,
        }
    }
}

/// Seeded GPS model.
#[derive(Debug, Clone)]
pub struct Gps {
    cfg: GpsConfig,
    clock: SampleClock,
    rng: SmallRng,
    gm: GaussMarkov3,
    /// The smoothed slow error, m (the part a fix carries).
    slow: Vector3<f64>,
    sigma_white: Vector3<f64>,
    latency_us: u64,
    /// Fixes taken but not yet delivered (bounded by latency / period + 1).
    pending: VecDeque<GpsSample>,
    off: bool,
}

impl Gps {
    pub fn new(cfg: GpsConfig, seed: u64) -> Self {
        let mut rng = sensor_rng(seed, STREAM_GPS);
        let total = Vector3::new(cfg.pos_sigma_h, cfg.pos_sigma_h, cfg.pos_sigma_v);
        let w = cfg.pos_white_share.clamp(0.0, 1.0);
        // A lag of time constant τ_s on a Gauss–Markov process of time
        // constant τ leaves the variance σ² τ / (τ + τ_s): the process is
        // scaled up so that the smoothed error keeps the datasheet σ.
        let ts = cfg.pos_smooth_s.max(0.0);
        let gain = ((cfg.pos_tau_s + ts) / cfg.pos_tau_s).sqrt();
        let gm = GaussMarkov3::new(&mut rng, total * ((1.0 - w).sqrt() * gain), cfg.pos_tau_s);
        // Start the lag on the stationary draw of the smoothed error.
        let slow = gm.value / gain;
        let latency_us = (cfg.latency_s * 1e6).round() as u64;
        let depth = (cfg.latency_s * cfg.rate_hz).ceil() as usize + 2;
        Self {
            clock: SampleClock::new(cfg.rate_hz),
            rng,
            gm,
            slow,
            sigma_white: total * w.sqrt(),
            latency_us,
            pending: VecDeque::with_capacity(depth),
            off: false,
            cfg,
        }
    }

    pub fn config(&self) -> &GpsConfig {
        &self.cfg
    }

    /// Fault `SIM_GPS_OFF`: no fix while set.
    pub fn set_off(&mut self, off: bool) {
        self.off = off;
    }

    /// True while switched off.
    pub fn is_off(&self) -> bool {
        self.off
    }

    /// The current Gauss–Markov position error (truth, for tests and logs), m.
    pub fn slow_error(&self) -> Vector3<f64> {
        self.slow
    }

    /// Takes a fix of `truth` when one is due at `t_us` and returns the fix
    /// whose latency has elapsed, if any.
    pub fn sample(&mut self, t_us: u64, truth: &QuadState) -> Option<GpsSample> {
        if self.clock.due(t_us) {
            let dt = self.clock.period_s();
            self.gm.step(&mut self.rng, dt);
            let ts = self.cfg.pos_smooth_s;
            self.slow = if ts > 0.0 {
                let a = (-dt / ts).exp();
                self.slow * a + self.gm.value * (1.0 - a)
            } else {
                self.gm.value
            };
            let pos_err = self.slow + gauss3(&mut self.rng).component_mul(&self.sigma_white);
            let vel_err = gauss3(&mut self.rng) * self.cfg.vel_sigma;
            let s = if self.off {
                GpsSample {
                    t_us: t_us + self.latency_us,
                    pos_enu: Vector3::zeros(),
                    vel_enu: Vector3::zeros(),
                    fix: FixType::NoFix,
                    satellites: 0,
                    eph: 99.0,
                    epv: 99.0,
                    sacc: 99.0,
                }
            } else {
                GpsSample {
                    t_us: t_us + self.latency_us,
                    pos_enu: truth.pos_enu + pos_err,
                    vel_enu: truth.vel_enu + vel_err,
                    fix: FixType::Fix3d,
                    satellites: self.cfg.satellites,
                    eph: self.cfg.pos_sigma_h,
                    epv: self.cfg.pos_sigma_v,
                    sacc: self.cfg.vel_sigma,
                }
            };
            if self.pending.len() == self.pending.capacity() {
                self.pending.pop_front();
            }
            self.pending.push_back(s);
        }
        match self.pending.front() {
            Some(s) if s.t_us <= t_us => self.pending.pop_front(),
            _ => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn hover() -> QuadState {
        QuadState {
            pos_enu: Vector3::new(3.0, -2.0, 5.0),
            vel_enu: Vector3::new(0.5, 0.0, -0.1),
            ..Default::default()
        }
    }

    #[test]
    fn fixes_arrive_at_the_rate_after_the_latency() {
        let mut gps = Gps::new(GpsConfig::default(), 1);
        let truth = hover();
        let got: Vec<u64> = (0..2000u64)
            .filter_map(|k| gps.sample(k * 1000, &truth).map(|s| s.t_us))
            .collect();
        assert_eq!(got[0], 110_000);
        assert!(got.windows(2).all(|w| w[1] - w[0] == 200_000));
        assert_eq!(got.len(), 10);
    }

    #[test]
    fn error_statistics_match_the_parameters() {
        // Given 20 000 s of fixes (333 correlation times).
        let cfg = GpsConfig::default();
        let mut gps = Gps::new(cfg, 4);
        let truth = hover();
        let (mut m, mut s2, mut v2, mut n) = (Vector3::zeros(), Vector3::zeros(), 0.0, 0.0);
        for k in 0..100_000u64 {
            if let Some(s) = gps.sample(k * 200_000, &truth) {
                let e = s.pos_enu - truth.pos_enu;
                m += e;
                s2 += e.component_mul(&e);
                v2 += (s.vel_enu - truth.vel_enu).norm_squared() / 3.0;
                n += 1.0;
            }
        }
        // Then the error is unbiased and has the datasheet σ (the effective
        // sample count is ~ T/(2τ) ≈ 170, so 20 % on σ² and 0.5 σ on the mean).
        let var = s2 / n;
        assert!((var.x / cfg.pos_sigma_h.powi(2) - 1.0).abs() < 0.2, "{var}");
        assert!((var.y / cfg.pos_sigma_h.powi(2) - 1.0).abs() < 0.2, "{var}");
        assert!((var.z / cfg.pos_sigma_v.powi(2) - 1.0).abs() < 0.2, "{var}");
        assert!(((m / n).x / cfg.pos_sigma_h).abs() < 0.5);
        assert!(((v2 / n).sqrt() / cfg.vel_sigma - 1.0).abs() < 0.02);
    }

    #[test]
    fn off_reports_no_fix() {
        let mut gps = Gps::new(GpsConfig::default(), 2);
        gps.set_off(true);
        let s = (0..500u64)
            .find_map(|k| gps.sample(k * 1000, &hover()))
            .expect("a sample");
        assert_eq!(s.fix, FixType::NoFix);
        assert_eq!(s.satellites, 0);
    }
}
