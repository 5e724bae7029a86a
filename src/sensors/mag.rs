//! 3-axis magnetometer: the Earth field at home rotated into body FLU,
//! plus an optional hard-iron offset (body-fixed) and white noise, at its
//! own rate. Fault: [`Mag::set_disturbance`] adds a body-frame field (a
//! current loop or a steel structure near the sensor).
//!
//! Units: µT, µs. The field vector is in world ENU (north component positive,
//! up component negative in the northern hemisphere).

use nalgebra::Vector3;
use rand::rngs::SmallRng;

use super::noise::{gauss3, sensor_rng, SampleClock, STREAM_MAG};
use crate::math::rot_zyx;
use crate::msg::QuadState;

/// One magnetometer sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagSample {
    pub t_us: u64,
    /// Measured field, body FLU, µT.
    pub field_flu: Vector3<f64>,
}

/// Earth field from total intensity F (µT), declination D and inclination
/// I (rad, D east of north, I down positive), in world ENU.
pub fn earth_field_enu(intensity_ut: f64, declination: f64, inclination: f64) -> Vector3<f64> {
    let h = intensity_ut * inclination.cos();
    Vector3::new(
        h * declination.sin(),
        h * declination.cos(),
        -intensity_ut * inclination.sin(),
    )
}

/// The default home field: PX4's SITL home (47.3977° N, 8.5456° E,
/// Zürich), WMM2020 values for 2024: F = 48.3 µT, D = +3.1°, I = +63.4°.
pub fn home_field_enu() -> Vector3<f64> {
    earth_field_enu(48.3, 3.1_f64.to_radians(), 63.4_f64.to_radians())
}

/// Magnetometer parameters. Defaults: Honeywell HMC5883L (the magnetometer
/// of the 3DR/Pixhawk-era GPS masts; its successor in PX4 modules, Isentek
/// IST8310, is pin-compatible with a similar noise floor).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct MagConfig {
    /// Output rate, Hz. HMC5883L Table "Specifications", max. output rate
    /// 75 Hz in continuous mode; PX4 reads external mags at 50 Hz.
    pub rate_hz: f64,
    /// White noise, 1σ per axis, µT. HMC5883L Table "Specifications", noise
    /// floor 2 mG (1σ, gain 1090 LSB/G) = 0.2 µT.
    pub noise_ut: f64,
    /// Earth field at home, world ENU, µT.
    pub earth_field_enu: Vector3<f64>,
    /// Hard-iron offset, body FLU, µT (zero: a calibrated sensor).
    pub hard_iron_flu: Vector3<f64>,
}

impl Default for MagConfig {
    fn default() -> Self {
        Self {
            rate_hz: 50.0,
            noise_ut: 0.2,
            earth_field_enu: home_field_enu(),
            hard_iron_flu: Vector3::zeros(),
        }
    }
}

/// Seeded magnetometer model.
#[derive(Debug, Clone)]
pub struct Mag {
    cfg: MagConfig,
    clock: SampleClock,
    rng: SmallRng,
    disturbance_flu: Vector3<f64>,
}

impl Mag {
    pub fn new(cfg: MagConfig, seed: u64) -> Self {
        Self {
            clock: SampleClock::new(cfg.rate_hz),
            rng: sensor_rng(seed, STREAM_MAG),
            disturbance_flu: Vector3::zeros(),
            cfg,
        }
    }

    pub fn config(&self) -> &MagConfig {
        &self.cfg
    }

    /// Fault: an extra body-frame field (µT) until set back to zero.
    pub fn set_disturbance(&mut self, field_flu: Vector3<f64>) {
        self.disturbance_flu = field_flu;
    }

    pub fn sample(&mut self, t_us: u64, truth: &QuadState) -> Option<MagSample> {
        if !self.clock.due(t_us) {
            return None;
        }
        let r = rot_zyx(&truth.euler);
        let field = r.transpose() * self.cfg.earth_field_enu
            + self.cfg.hard_iron_flu
            + self.disturbance_flu
            + gauss3(&mut self.rng) * self.cfg.noise_ut;
        Some(MagSample {
            t_us,
            field_flu: field,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_rotated_earth_field_with_the_configured_noise() {
        // Given a vehicle yawed 90° (facing north) with a hard-iron offset.
        let cfg = MagConfig {
            hard_iron_flu: Vector3::new(1.0, -2.0, 0.5),
            ..Default::default()
        };
        let mut m = Mag::new(cfg, 8);
        let truth = QuadState {
            euler: Vector3::new(0.0, 0.0, std::f64::consts::FRAC_PI_2),
            ..Default::default()
        };
        let n = 40_000u64;
        let (mut mean, mut s2) = (Vector3::zeros(), 0.0);
        let expect = rot_zyx(&truth.euler).transpose() * cfg.earth_field_enu + cfg.hard_iron_flu;
        for k in 0..n {
            let f = m.sample(k * 20_000, &truth).expect("50 Hz").field_flu;
            mean += f / n as f64;
            s2 += (f - expect).norm_squared() / 3.0;
        }
        // Then body x (forward = north) sees the north component.
        assert!((expect.x - cfg.hard_iron_flu.x - cfg.earth_field_enu.y).abs() < 1e-9);
        assert!((mean - expect).amax() < 5.0 * 0.2 / (n as f64).sqrt());
        assert!(((s2 / n as f64).sqrt() / 0.2 - 1.0).abs() < 0.02);
    }

    #[test]
    fn disturbance_adds_in_body_frame() {
        let cfg = MagConfig {
            noise_ut: 0.0,
            ..Default::default()
        };
        let mut m = Mag::new(cfg, 1);
        let t = QuadState::default();
        let a = m.sample(0, &t).expect("sample").field_flu;
        m.set_disturbance(Vector3::new(0.0, 10.0, 0.0));
        let b = m.sample(20_000, &t).expect("sample").field_flu;
        assert!((b - a - Vector3::new(0.0, 10.0, 0.0)).norm() < 1e-12);
    }
}
