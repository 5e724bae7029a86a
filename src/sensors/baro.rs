//! Barometric altimeter: pressure altitude = true height + slow drift
//! (first-order Gauss–Markov, the temperature and airflow drift of a real
//! baro in flight) + white noise, at its own rate. Also reports the static
//! pressure of that altitude in the ISA standard atmosphere.
//!
//! Units: m (height above home, world z up), Pa, µs.

use nalgebra::Vector3;
use rand::rngs::SmallRng;
use rand_distr::{Distribution, StandardNormal};

use super::noise::{sensor_rng, GaussMarkov3, SampleClock, STREAM_BARO};
use crate::msg::QuadState;

/// One barometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroSample {
    pub t_us: u64,
    /// Pressure altitude above home, m.
    pub alt_m: f64,
    /// Static pressure (ISA at home altitude + `alt_m`), Pa.
    pub pressure_pa: f64,
}

/// Barometer parameters. Defaults: TE Connectivity MS5611-01BA03 (Pixhawk
/// 1/2/4/6C/6X), datasheet DA5611-01BA03.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BaroConfig {
    /// Output rate, Hz. MS5611 Table "Operating range, performance"
    /// conversion time 9.04 ms at OSR 4096; PX4's driver alternates
    /// temperature and pressure, so pressure comes at about 50 Hz.
    pub rate_hz: f64,
    /// White altitude noise, 1σ, m. MS5611 Table "Pressure output
    /// characteristics", resolution RMS 0.012 mbar at OSR 4096; at sea level
    /// 1 mbar ≈ 8.3 m, so 0.10 m.
    pub noise_m: f64,
    /// Drift, stationary 1σ, m. Not a datasheet figure (the MS5611's
    /// ±1.5 mbar absolute error is a constant offset, removed at home): 0.5 m
    /// for temperature and prop-wash drift in flight.
    pub drift_sigma_m: f64,
    /// Drift correlation time, s (modelling choice, slow against a flight phase).
    pub drift_tau_s: f64,
    /// Home altitude AMSL for the pressure output, m.
    pub home_amsl_m: f64,
}

impl Default for BaroConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            noise_m: 0.10,
            drift_sigma_m: 0.5,
            drift_tau_s: 300.0,
            home_amsl_m: 0.0,
        }
    }
}

/// ISA static pressure at `amsl_m` (troposphere), Pa.
pub fn isa_pressure_pa(amsl_m: f64) -> f64 {
    101_325.0 * (1.0 - 2.255_77e-5 * amsl_m).powf(5.255_88)
}

/// Seeded barometer model.
#[derive(Debug, Clone)]
pub struct Baro {
    cfg: BaroConfig,
    clock: SampleClock,
    rng: SmallRng,
    drift: GaussMarkov3,
}

impl Baro {
    pub fn new(cfg: BaroConfig, seed: u64) -> Self {
        let mut rng = sensor_rng(seed, STREAM_BARO);
        let drift = GaussMarkov3::new(
            &mut rng,
            Vector3::new(0.0, 0.0, cfg.drift_sigma_m),
            cfg.drift_tau_s,
        );
        Self {
            clock: SampleClock::new(cfg.rate_hz),
            rng,
            drift,
            cfg,
        }
    }

    /// Sets the home altitude AMSL, m (the daemon's `--home`): the pressure
    /// reported is the ISA pressure there plus the height above it.
    pub fn set_home_amsl(&mut self, amsl_m: f64) {
        self.cfg.home_amsl_m = amsl_m;
    }

    pub fn config(&self) -> &BaroConfig {
        &self.cfg
    }

    /// Current drift (truth, for tests and logs), m.
    pub fn drift(&self) -> f64 {
        self.drift.value.z
    }

    pub fn sample(&mut self, t_us: u64, truth: &QuadState) -> Option<BaroSample> {
        if !self.clock.due(t_us) {
            return None;
        }
        self.drift.step(&mut self.rng, self.clock.period_s());
        let n: f64 = StandardNormal.sample(&mut self.rng);
        let alt = truth.pos_enu.z + self.drift.value.z + self.cfg.noise_m * n;
        Some(BaroSample {
            t_us,
            alt_m: alt,
            pressure_pa: isa_pressure_pa(self.cfg.home_amsl_m + alt),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_and_drift_statistics() {
        // Given a long run without drift: the white noise has σ = noise_m.
        let cfg = BaroConfig {
            drift_sigma_m: 0.0,
            ..Default::default()
        };
        let mut b = Baro::new(cfg, 3);
        let truth = QuadState {
            pos_enu: Vector3::new(0.0, 0.0, 5.0),
            ..Default::default()
        };
        let n = 50_000u64;
        let e: Vec<f64> = (0..n)
            .map(|k| b.sample(k * 20_000, &truth).expect("50 Hz").alt_m - 5.0)
            .collect();
        let mean = e.iter().sum::<f64>() / n as f64;
        let var = e.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / n as f64;
        assert!(mean.abs() < 5.0 * 0.1 / (n as f64).sqrt(), "{mean}");
        assert!((var.sqrt() / 0.1 - 1.0).abs() < 0.02, "{var}");

        // And with drift on, over 100 correlation times the total variance
        // is noise² + drift² (effective samples ~50: 40 %).
        let cfg = BaroConfig::default();
        let mut b = Baro::new(cfg, 4);
        let steps = (100.0 * cfg.drift_tau_s * cfg.rate_hz) as u64;
        let mut s2 = 0.0;
        for k in 0..steps {
            let a = b.sample(k * 20_000, &truth).expect("50 Hz").alt_m - 5.0;
            s2 += a * a;
        }
        let expect = cfg.noise_m.powi(2) + cfg.drift_sigma_m.powi(2);
        assert!(((s2 / steps as f64) / expect - 1.0).abs() < 0.4);
    }

    #[test]
    fn isa_pressure_at_sea_level_and_one_km() {
        assert!((isa_pressure_pa(0.0) - 101_325.0).abs() < 1e-6);
        assert!((isa_pressure_pa(1000.0) - 89_874.6).abs() < 5.0);
    }
}
