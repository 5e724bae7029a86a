//! The sensor suite and the estimator inside the loop (`SIM_SENSORS=1`):
//! every physics step the sensor models sample the true state at their own
//! rates (IMU, GPS, barometer, magnetometer; `crate::sensors`), the EKF
//! (`crate::estimator`) fuses what arrived, and at control ticks the
//! controllers read the estimate (position, velocity, attitude, bias-
//! corrected body rate) instead of the truth. Sim time in µs, world ENU,
//! body FLU, SI units.

use nalgebra::{UnitQuaternion, Vector3};

use crate::estimator::{EkfConfig, Estimate, Estimator, Status, TestRatios};
use crate::msg::QuadState;
use crate::params::Params;
use crate::sensors::baro::BaroSample;
use crate::sensors::fault::SensorFault;
use crate::sensors::gps::GpsSample;
use crate::sensors::imu::{ImuSample, ImuTruth};
use crate::sensors::mag::MagSample;
use crate::sensors::suite::{SensorSuite, SuiteConfig, SuiteFaults};

/// Sensors, estimator and the newest sample of each sensor (telemetry
/// streams the raw sensors: HIGHRES_IMU, GPS_RAW_INT, SCALED_PRESSURE).
#[derive(Debug, Clone)]
pub struct Nav {
    pub suite: SensorSuite,
    pub est: Estimator,
    pub imu: Option<ImuSample>,
    pub gps: Option<GpsSample>,
    pub baro: Option<BaroSample>,
    pub mag: Option<MagSample>,
    /// The status after the last fusion: the commander, the pre-arm check
    /// and the published status each read it every step.
    status: Status,
    /// Filter horizon (µs) that `status` was computed at (None: not aligned).
    status_horizon_us: Option<u64>,
}

/// The estimator's configuration from the parameter table.
fn ekf_config(p: &Params) -> EkfConfig {
    EkfConfig {
        gps_p_gate: p.get("EKF2_GPS_P_GATE"),
        gps_v_gate: p.get("EKF2_GPS_V_GATE"),
        baro_gate: p.get("EKF2_BARO_GATE"),
        mag_gate: p.get("EKF2_MAG_GATE"),
        tau_vel_s: p.get("EKF2_TAU_VEL"),
        tau_pos_s: p.get("EKF2_TAU_POS"),
        tau_pos_deriv_s: p.get("EKF2_TAU_DERIV"),
        ..EkfConfig::default()
    }
}

/// The sensor faults the parameters ask for (`SIM_*_FAIL`).
fn suite_faults(p: &Params) -> SuiteFaults {
    SuiteFaults {
        gyro: SensorFault::from_param(p.get("SIM_GYRO_FAIL")),
        accel: SensorFault::from_param(p.get("SIM_ACC_FAIL")),
        baro: SensorFault::from_param(p.get("SIM_BARO_FAIL")),
        mag: SensorFault::from_param(p.get("SIM_MAG_FAIL")),
    }
}

impl Nav {
    pub fn new(p: &Params) -> Self {
        let mut suite = SensorSuite::new(&SuiteConfig::default(), p.get("SIM_SEED") as u64);
        suite.gps.set_off(p.get("SIM_GPS_OFF") != 0.0);
        suite.set_faults(suite_faults(p));
        Self {
            suite,
            est: Estimator::new(ekf_config(p)),
            imu: None,
            gps: None,
            baro: None,
            mag: None,
            status: Status::default(),
            status_horizon_us: None,
        }
    }

    /// Re-reads the fault switches (live PARAM_SET). The gates are read at
    /// start-up: the filter is built with them.
    pub fn apply_params(&mut self, p: &Params) {
        self.suite.gps.set_off(p.get("SIM_GPS_OFF") != 0.0);
        self.suite.set_faults(suite_faults(p));
    }

    /// One physics step at sim time `t_us`: sample the sensors on the true
    /// state and fuse what arrived.
    pub fn step(&mut self, t_us: u64, truth: &QuadState, imu_truth: &ImuTruth) {
        let r = self.suite.sample(t_us, truth, imu_truth);
        if r.imu.is_none() && r.gps.is_none() && r.baro.is_none() && r.mag.is_none() {
            return;
        }
        self.est.update(&r);
        if let Some(s) = r.imu {
            self.imu = Some(s);
        }
        if let Some(s) = r.gps {
            self.gps = Some(s);
        }
        if let Some(s) = r.baro {
            self.baro = Some(s);
        }
        if let Some(s) = r.mag {
            self.mag = Some(s);
        }
        // The status is a function of the filter (its covariance, horizon
        // and fusion times), which moves only when a filter step runs (at
        // `EKF2` rate, 100 Hz) or the alignment completes: recomputing it
        // after every IMU sample cost about 100 instructions per step.
        let horizon = self.est.filter().map(|(_, _, t)| t);
        if horizon != self.status_horizon_us {
            self.status_horizon_us = horizon;
            self.status = self.est.status();
        }
    }

    /// The estimate, once the filter is aligned. Built at the read: the
    /// estimator keeps its Euler angles (converted once per IMU sample), so
    /// the estimate is field copies, and inlined a reader copies only the
    /// fields it uses (the controller's state, the metrics' errors) instead
    /// of every step storing all 33.
    #[inline]
    pub fn estimate(&self) -> Option<Estimate> {
        self.est.estimate()
    }

    pub fn status(&self) -> Status {
        self.status
    }

    pub fn test_ratios(&self) -> TestRatios {
        self.est.test_ratios()
    }
}

/// Angle (rad, in [0, π]) of the rotation between an estimated attitude and
/// the true ZYX Euler angles given by their (sin, cos) (the plant keeps
/// them): what nalgebra's
/// `q.angle_to(&UnitQuaternion::from_euler_angles(..))` gives, for the flight
/// metrics' estimator error at every physics step. With E = R̂ᵀ R the
/// angle is atan2(|vee(E − Eᵀ)|, tr E − 1) (both 2 sin and 2 cos of it, so
/// well conditioned at any angle); R is built from the cached (sin, cos),
/// with no trigonometry (the half-angle quaternion of the truth cost three
/// `sin_cos` calls per step).
pub fn attitude_error_rad(q_est: &UnitQuaternion<f64>, trig: &[(f64, f64); 3]) -> f64 {
    let [roll, pitch, yaw] = *trig;
    let r = crate::math::rotation::rot_from_trig(&crate::math::EulerTrig::from_sin_cos(
        roll, pitch, yaw,
    ));
    let re = q_est.to_rotation_matrix().into_inner();
    let e = |a: usize, b: usize| re.column(a).dot(&r.column(b));
    let vee = Vector3::new(e(2, 1) - e(1, 2), e(0, 2) - e(2, 0), e(1, 0) - e(0, 1));
    let (sin2, cos2) = (vee.norm(), e(0, 0) + e(1, 1) + e(2, 2) - 1.0);
    // A converged filter's error is about a milliradian: below 0.45° the
    // four-term series of atan(tan a) is exact to rounding and costs a
    // fifth of a full atan2 (written so that NaN takes the full one).
    use crate::math::atan::{atan2, atan_small, SMALL_T};
    if cos2 > 0.0 && sin2 <= SMALL_T * cos2 {
        atan_small(sin2 / cos2)
    } else {
        atan2(sin2, cos2)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    #[test]
    fn attitude_error_is_nalgebras_angle_to() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(5);
        let pi = std::f64::consts::PI;
        for k in 0..100_000 {
            let e = Vector3::new(
                rng.random_range(-pi..pi),
                rng.random_range(-1.5..1.5),
                rng.random_range(-pi..pi),
            );
            // Errors from 1e-9 rad (a converged filter) to anything.
            let scale = 10f64.powi(-(k % 10));
            let d = Vector3::new(
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
                rng.random_range(-1.0..1.0),
            ) * scale;
            let q_true = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
            let q_est = UnitQuaternion::from_scaled_axis(d) * q_true;
            let want = q_est.angle_to(&q_true);
            let trig = [e.x, e.y, e.z].map(crate::math::trig::sin_cos);
            let got = attitude_error_rad(&q_est, &trig);
            assert!(
                (got - want).abs() <= 1e-14 + 1e-12 * want,
                "{e} {d}: {got} vs {want}"
            );
        }
    }
}
