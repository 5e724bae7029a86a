//! All sensor models of one vehicle, seeded from one master seed (each
//! model its own stream), sampled together on the simulation clock. Each
//! call returns what each sensor produced at that time, if anything.

use super::baro::{Baro, BaroConfig, BaroSample};
use super::gps::{Gps, GpsConfig, GpsSample};
use super::imu::{Imu, ImuConfig, ImuSample, ImuTruth};
use super::mag::{Mag, MagConfig, MagSample};
use crate::msg::QuadState;

/// Configuration of the whole suite.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SuiteConfig {
    pub imu: ImuConfig,
    pub gps: GpsConfig,
    pub baro: BaroConfig,
    pub mag: MagConfig,
}

/// The samples produced at one time.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Readings {
    pub imu: Option<ImuSample>,
    pub gps: Option<GpsSample>,
    pub baro: Option<BaroSample>,
    pub mag: Option<MagSample>,
}

#[derive(Debug, Clone)]
pub struct SensorSuite {
    pub imu: Imu,
    pub gps: Gps,
    pub baro: Baro,
    pub mag: Mag,
}

impl SensorSuite {
    pub fn new(cfg: &SuiteConfig, seed: u64) -> Self {
        Self {
            imu: Imu::new(cfg.imu, seed),
            gps: Gps::new(cfg.gps, seed),
            baro: Baro::new(cfg.baro, seed),
            mag: Mag::new(cfg.mag, seed),
        }
    }

    /// Samples every sensor that is due at `t_us`.
    pub fn sample(&mut self, t_us: u64, truth: &QuadState, imu_truth: &ImuTruth) -> Readings {
        Readings {
            imu: self.imu.sample(t_us, imu_truth),
            gps: self.gps.sample(t_us, truth),
            baro: self.baro.sample(t_us, truth),
            mag: self.mag.sample(t_us, truth),
        }
    }
}
