//! All sensor models of one vehicle, seeded from one master seed (each
//! model its own stream), sampled together on the simulation clock. Each
//! call returns what each sensor produced at that time, if anything, after
//! the injected faults ([`super::fault`]: gyro, accelerometer, barometer,
//! magnetometer off or stuck).

use super::baro::{Baro, BaroConfig, BaroSample};
use super::fault::{Faulty, SensorFault};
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
    gyro_fault: Faulty<ImuSample>,
    accel_fault: Faulty<ImuSample>,
    baro_fault: Faulty<BaroSample>,
    mag_fault: Faulty<MagSample>,
}

/// The injected faults of the suite's sensors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct SuiteFaults {
    pub gyro: SensorFault,
    pub accel: SensorFault,
    pub baro: SensorFault,
    pub mag: SensorFault,
}

impl SensorSuite {
    pub fn new(cfg: &SuiteConfig, seed: u64) -> Self {
        Self {
            imu: Imu::new(cfg.imu, seed),
            gps: Gps::new(cfg.gps, seed),
            baro: Baro::new(cfg.baro, seed),
            mag: Mag::new(cfg.mag, seed),
            gyro_fault: Faulty::default(),
            accel_fault: Faulty::default(),
            baro_fault: Faulty::default(),
            mag_fault: Faulty::default(),
        }
    }

    pub fn set_faults(&mut self, f: SuiteFaults) {
        self.gyro_fault.fault = f.gyro;
        self.accel_fault.fault = f.accel;
        self.baro_fault.fault = f.baro;
        self.mag_fault.fault = f.mag;
    }

    pub fn faults(&self) -> SuiteFaults {
        SuiteFaults {
            gyro: self.gyro_fault.fault,
            accel: self.accel_fault.fault,
            baro: self.baro_fault.fault,
            mag: self.mag_fault.fault,
        }
    }

    /// Samples every sensor that is due at `t_us`.
    pub fn sample(&mut self, t_us: u64, truth: &QuadState, imu_truth: &ImuTruth) -> Readings {
        let imu = self.imu.sample(t_us, imu_truth);
        let imu = if self.gyro_fault.fault == SensorFault::Ok
            && self.accel_fault.fault == SensorFault::Ok
        {
            // No IMU fault (every flight but a failure test): skip the
            // per-half merge below, a few dozen instructions per 1 kHz sample.
            if let Some(s) = &imu {
                self.gyro_fault.keep(s);
                self.accel_fault.keep(s);
            }
            imu
        } else {
            self.faulty_imu(imu)
        };
        Readings {
            imu,
            gps: self.gps.sample(t_us, truth),
            baro: self
                .baro_fault
                .apply(self.baro.sample(t_us, truth), |h, s| h.t_us = s.t_us),
            mag: self
                .mag_fault
                .apply(self.mag.sample(t_us, truth), |h, s| h.t_us = s.t_us),
        }
    }

    fn faulty_imu(&mut self, imu: Option<ImuSample>) -> Option<ImuSample> {
        // One IMU, two streams: a gyro or an accelerometer fault leaves the
        // other half of the sample alone (either off drops the sample).
        let gyro = self.gyro_fault.apply(imu, |h, s| {
            *h = ImuSample {
                gyro_flu: h.gyro_flu,
                ..*s
            }
        });
        let accel = self.accel_fault.apply(imu, |h, s| {
            *h = ImuSample {
                accel_flu: h.accel_flu,
                ..*s
            }
        });
        gyro.zip(accel).map(|(g, a)| ImuSample {
            accel_flu: a.accel_flu,
            ..g
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;

    #[test]
    fn a_stuck_gyro_holds_the_last_good_rate_and_the_accelerometer_goes_on() {
        // Given a suite sampled without faults, then with the gyro stuck.
        let mut suite = SensorSuite::new(&SuiteConfig::default(), 3);
        let state = QuadState::default();
        let truth = |k: u64| ImuTruth {
            omega_flu: Vector3::new(0.1 * k as f64, 0.0, 0.0),
            specific_force_flu: Vector3::new(0.0, 0.0, 9.81 + k as f64),
        };
        let mut last = None;
        for k in 0..5 {
            last = suite.sample(k * 1000, &state, &truth(k)).imu;
        }
        let good = last.expect("1 kHz samples");
        suite.set_faults(SuiteFaults {
            gyro: SensorFault::Stuck,
            ..Default::default()
        });
        let held = suite
            .sample(5000, &state, &truth(50))
            .imu
            .expect("a stuck gyro still delivers");
        // Then the gyro half is the last good one and the accelerometer moved on.
        assert_eq!(held.gyro_flu, good.gyro_flu);
        assert_eq!(held.t_us, 5000);
        assert!((held.accel_flu.z - (9.81 + 50.0)).abs() < 0.5);
        // And an accelerometer that is off drops the whole sample.
        suite.set_faults(SuiteFaults {
            accel: SensorFault::Off,
            ..Default::default()
        });
        assert!(suite.sample(6000, &state, &truth(6)).imu.is_none());
    }
}
