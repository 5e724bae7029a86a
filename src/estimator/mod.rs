//! State estimator: an error-state EKF (see [`ekf`]) over position,
//! velocity, attitude, gyro bias and accelerometer bias, in the style of
//! PX4's EKF2.
//!
//! * **Rates.** IMU samples (1 kHz) are summed into delta angle / delta
//!   velocity over [`EkfConfig::ekf_rate_hz`] (100 Hz); the filter predicts
//!   once per such interval.
//! * **Delayed horizon.** The filter runs `gps_delay_s` behind the newest IMU
//!   sample, so a GPS fix (delivered late by the receiver) is fused at its time
//!   of validity; baro and magnetometer samples wait in short buffers until the
//!   horizon reaches them.
//! * **Output predictor.** Every IMU sample also advances an output state
//!   (q, v, p) at the current time with the bias-corrected IMU; each filter
//!   step compares the filter with the output state stored for the same time
//!   and pulls the output towards it with time constants `tau_*` (a
//!   complementary filter), so controllers get a smooth current-time
//!   estimate without the filter's steps (time constants: see
//!   [`EkfConfig::tau_pos_s`]).
//! * **Fusion.** GPS horizontal position and 3D velocity, baro height and
//!   magnetometer heading, each gated: a measurement whose test ratio
//!   y²/(gate² S) exceeds 1 is rejected (`EKF2_GPS_P_GATE`, `EKF2_GPS_V_GATE`,
//!   `EKF2_BARO_GATE`, `EKF2_MAG_GATE`, in standard deviations).
//! * **Alignment.** Roll and pitch from the mean specific force, yaw from the
//!   tilt-compensated magnetometer, gyro bias from the mean rate, over
//!   `align_time_s` at rest (restarted by any sample that shows motion; at
//!   least one magnetometer sample is needed).
//! * **GPS start / loss.** The first usable fix, or the first after
//!   `gps_reset_timeout_s` without an accepted fix, resets horizontal
//!   position and velocity to it; without accepted fixes for
//!   `gps_timeout_s` after one was fused the status reports GPS lost (never
//!   before the first fix, as PX4) and the filter coasts on IMU + baro.
//!
//! Frames and units: world ENU, body FLU, SI, radians, time µs. The baro is
//! taken as height above home (its offset zeroed at boot, as PX4 does).

pub mod ekf;

use std::collections::VecDeque;

use nalgebra::{Matrix3, UnitQuaternion, Vector3};

use crate::math::atan::Anchored;
use crate::msg::QuadState;
use crate::sensors::baro::{BaroConfig, BaroSample};
use crate::sensors::gps::{FixType, GpsConfig, GpsSample};
use crate::sensors::imu::{ImuConfig, ImuSample};
use crate::sensors::mag::{home_field_enu, MagSample};
use crate::sensors::suite::Readings;

use ekf::{gravity_enu, Cov, Ekf, NavState, ProcessNoise, IBA, IBG, IP, ITH, IV};

/// Estimator parameters (PX4 EKF2 names where one exists). Process noise
/// defaults come from the default sensor models ([`ImuConfig`], and the
/// Gauss–Markov drifts of [`GpsConfig`] and [`BaroConfig`]); measurement
/// noises are the sensor figures with margin. Not yet rows of the parameter
/// table.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EkfConfig {
    /// Filter prediction rate, Hz (EKF2 runs at about 100 Hz).
    pub ekf_rate_hz: f64,
    /// Gyro noise density, rad/s/√Hz (EKF2_GYR_NOISE plays this role).
    pub gyro_noise: f64,
    /// Accelerometer noise density, m/s²/√Hz (EKF2_ACC_NOISE).
    pub accel_noise: f64,
    /// Gyro bias random walk, rad/s/√s (EKF2_GYR_B_NOISE): three times the
    /// sensor's, so a bias step (a fault) is learned in seconds, not minutes.
    pub gyro_bias_noise: f64,
    /// Accelerometer bias random walk, m/s²/√s (EKF2_ACC_B_NOISE).
    pub accel_bias_noise: f64,
    /// Horizontal position random walk, m/√s. 0 by default: the GPS's slow
    /// error is a state of its own (`gps_bias_*`), so the position moves
    /// only with the velocity. No EKF2 counterpart.
    pub pos_drift_h: f64,
    /// Vertical position random walk, m/√s: the baro drift rate, likewise.
    pub pos_drift_v: f64,
    /// GPS horizontal position noise, 1σ, m (EKF2_GPS_P_NOISE; the white
    /// part of the GPS error, the slow part being `gps_bias_*`).
    pub gps_pos_noise: f64,
    /// The GPS's slow horizontal error, modelled as a first-order
    /// Gauss–Markov state per axis: stationary 1σ (m) and correlation time
    /// (s). Without it the filter reads the slow error's wander
    /// (≈ 5 cm/s) as position fixes to average, and pulls the position
    /// (and so the vehicle) along with it for tens of seconds after every
    /// GPS (re)start. No EKF2 counterpart (EKF2 inflates its GPS noise
    /// instead).
    pub gps_bias_sigma: f64,
    pub gps_bias_tau_s: f64,
    pub gps_bias_smooth_s: f64,
    /// GPS velocity noise, 1σ, m/s (EKF2_GPS_V_NOISE).
    pub gps_vel_noise: f64,
    /// Baro height noise, 1σ, m (EKF2_BARO_NOISE).
    pub baro_noise: f64,
    /// Magnetic heading noise, 1σ, rad (EKF2_HEAD_NOISE).
    pub mag_heading_noise: f64,
    /// Gates, standard deviations (EKF2_GPS_P_GATE, EKF2_GPS_V_GATE,
    /// EKF2_BARO_GATE, EKF2_MAG_GATE; PX4 defaults 5, 5, 5, 3).
    pub gps_p_gate: f64,
    pub gps_v_gate: f64,
    pub baro_gate: f64,
    pub mag_gate: f64,
    /// GPS time of validity before delivery, s (EKF2_GPS_DELAY); also the
    /// filter's delayed-horizon lag.
    pub gps_delay_s: f64,
    /// Minimum satellites to use a fix (EKF2_REQ_NSATS).
    pub gps_min_sats: u8,
    /// No accepted fix for this long → GPS lost, s.
    pub gps_timeout_s: f64,
    /// No accepted fix for this long → the next fix resets position and
    /// velocity, s.
    pub gps_reset_timeout_s: f64,
    /// Baro / mag samples older than this → not fusing, s.
    pub sensor_timeout_s: f64,
    /// Static alignment time, s.
    pub align_time_s: f64,
    /// The alignment restarts when a sample shows motion: a rate above
    /// `align_max_rate` (rad/s) or a specific force further than
    /// `align_max_accel_err` (m/s²) from g. Defaults: 10× the noise and
    /// turn-on bias of the default IMU.
    pub align_max_rate: f64,
    pub align_max_accel_err: f64,
    /// Earth field at home, world ENU, µT (only its direction is used).
    pub earth_field_enu: Vector3<f64>,
    /// Initial 1σ uncertainties: velocity (m/s), gyro bias (rad/s),
    /// accelerometer bias (m/s²), horizontal position before GPS (m).
    pub init_vel_sigma: f64,
    pub init_gyro_bias_sigma: f64,
    pub init_accel_bias_sigma: f64,
    pub init_pos_sigma: f64,
    /// Output predictor time constants, s (EKF2_TAU_VEL, EKF2_TAU_POS; the
    /// attitude one has no EKF2 parameter). PX4's 0.25 s by default. A
    /// reset of the filter (GPS start) moves the output at once; the time
    /// constants only smooth the filter's fusion steps. (A long position
    /// one no longer helps the tracking: the GPS's slow error, which the
    /// filter used to follow, is now a state of its own.)
    pub tau_att_s: f64,
    pub tau_vel_s: f64,
    pub tau_pos_s: f64,
    /// Time constant of the low pass on the output's position correction
    /// rate that makes [`Estimate::pos_deriv_enu`], s (`EKF2_TAU_DERIV`; 0:
    /// off, the inertial velocity).
    pub tau_pos_deriv_s: f64,
}

impl Default for EkfConfig {
    fn default() -> Self {
        let imu = ImuConfig::default();
        let gps = GpsConfig::default();
        let baro = BaroConfig::default();
        let gm_rate = |sigma: f64, tau: f64| sigma * (2.0 / tau).sqrt();
        Self {
            ekf_rate_hz: 100.0,
            pos_drift_h: 0.0,
            // The receiver's slow error: σ √(1 − white share), a τ
            // Gauss–Markov process behind a τ_s lag.
            gps_bias_sigma: gps.pos_sigma_h * (1.0 - gps.pos_white_share).sqrt(),
            gps_bias_tau_s: gps.pos_tau_s,
            gps_bias_smooth_s: gps.pos_smooth_s,
            pos_drift_v: gm_rate(baro.drift_sigma_m, baro.drift_tau_s),
            gyro_noise: imu.gyro_noise_density,
            accel_noise: imu.accel_noise_density,
            gyro_bias_noise: 3.0 * imu.gyro_bias_walk,
            accel_bias_noise: imu.accel_bias_walk,
            // The sensors' own figures: a margin on them overstates the
            // filter's uncertainty (mean NEES 2-3.7 of 6 with 0.5 m, 0.07 m/s
            // and a 0.03 m/s² initial accelerometer bias).
            gps_pos_noise: gps.pos_sigma_h * gps.pos_white_share.sqrt(),
            gps_vel_noise: gps.vel_sigma,
            baro_noise: 0.6,
            mag_heading_noise: 0.03,
            gps_p_gate: 5.0,
            gps_v_gate: 5.0,
            baro_gate: 5.0,
            mag_gate: 3.0,
            gps_delay_s: 0.11,
            gps_min_sats: 6,
            gps_timeout_s: 1.0,
            gps_reset_timeout_s: 5.0,
            sensor_timeout_s: 0.5,
            align_time_s: 1.0,
            align_max_rate: 0.1,
            align_max_accel_err: 0.5,
            earth_field_enu: home_field_enu(),
            init_vel_sigma: 0.5,
            init_gyro_bias_sigma: 2e-3,
            // The levelled tilt and the accelerometer bias share this
            // prior (see the alignment): the turn-on bias's own σ.
            init_accel_bias_sigma: imu.accel_turn_on_bias,
            init_pos_sigma: 10.0,
            tau_att_s: 0.25,
            tau_vel_s: 0.25,
            tau_pos_s: 0.25,
            tau_pos_deriv_s: 1.0,
        }
    }
}

/// The estimate controllers, commander and telemetry use: the output
/// predictor at the newest IMU time.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Estimate {
    /// Time of the newest IMU sample, µs.
    pub t_us: u64,
    /// Position, world ENU, m.
    pub pos_enu: Vector3<f64>,
    /// Velocity, world ENU, m/s.
    pub vel_enu: Vector3<f64>,
    /// The derivative of `pos_enu`, world ENU, m/s: the velocity plus the
    /// rate at which the filter's corrections move the output position,
    /// low-passed (`tau_pos_deriv_s`, two stages). What the controllers take as
    /// velocity: the GPS fixes pull the position at a mean rate that the
    /// inertial velocity does not show (cm/s, for tens of seconds, as the
    /// filter splits the receiver's slow error between position and its
    /// own error state), and a position loop damped on a velocity that
    /// disagrees with its position settles off by rate × (damping /
    /// stiffness): σ = ė + c e = 0 leaves e = −rate / c, 5 cm at 6 cm/s
    /// for the SMDO. PX4's output predictor keeps a vertical position
    /// derivative for the same reason.
    pub pos_deriv_enu: Vector3<f64>,
    /// Attitude, body FLU → world ENU.
    pub q_enu_flu: UnitQuaternion<f64>,
    /// Euler angles ZYX (φ, θ, ψ), rad.
    pub euler: Vector3<f64>,
    /// Bias-corrected gyro, body FLU, rad/s.
    pub omega_flu: Vector3<f64>,
    /// Gyro bias, rad/s, and accelerometer bias, m/s² (body FLU).
    pub gyro_bias: Vector3<f64>,
    pub accel_bias: Vector3<f64>,
    /// Variances of position (m²), velocity (m²/s²) and attitude error about
    /// the world axes (rad²; z is heading), from the filter.
    pub pos_var: Vector3<f64>,
    pub vel_var: Vector3<f64>,
    pub att_var: Vector3<f64>,
}

impl Estimate {
    /// The estimate in the form the controllers take: the velocity is the
    /// position's derivative ([`Estimate::pos_deriv_enu`]).
    pub fn as_state(&self) -> QuadState {
        QuadState {
            pos_enu: self.pos_enu,
            vel_enu: self.pos_deriv_enu,
            euler: self.euler,
            omega_flu: self.omega_flu,
        }
    }
}

/// Status flags (for the commander's checks and ESTIMATOR_STATUS).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Status {
    pub tilt_aligned: bool,
    pub yaw_aligned: bool,
    pub gps_fusing: bool,
    /// Aligned and a fix fused since, but none accepted for `gps_timeout_s`.
    pub gps_lost: bool,
    pub baro_fusing: bool,
    pub mag_fusing: bool,
    /// Attitude and velocity variances below their converged thresholds.
    pub converged: bool,
}

/// Latest innovation test ratios y²/(gate² S) (> 1: rejected).
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct TestRatios {
    pub gps_vel: f64,
    pub gps_pos_h: f64,
    pub baro: f64,
    pub mag: f64,
}

/// Number of measurements each gate has rejected since start.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Rejections {
    pub gps_vel: u32,
    pub gps_pos_h: u32,
    pub baro: u32,
    pub mag: u32,
}

/// Output-predictor state at one time.
#[derive(Debug, Clone, Copy, PartialEq)]
struct OutState {
    q: UnitQuaternion<f64>,
    vel: Vector3<f64>,
    pos: Vector3<f64>,
}

/// All the corrections made to the output predictor since start, composed:
/// the rotations (applied from the left) and the velocity and position
/// steps. A stored output state plus the corrections made after it was
/// stored, `now ∘ then⁻¹`, is the state the correction of every stored
/// sample used to keep: one term per filter step instead of one per stored
/// sample (PX4's output predictor corrects its whole buffer).
#[derive(Debug, Clone, Copy)]
struct OutShift {
    q: UnitQuaternion<f64>,
    vel: Vector3<f64>,
    pos: Vector3<f64>,
}

/// One EKF interval of summed IMU data, with the output state at its end
/// and the output corrections made until then.
#[derive(Debug, Clone, Copy)]
struct Chunk {
    t_end_us: u64,
    dtheta: Vector3<f64>,
    dvel: Vector3<f64>,
    dt: f64,
    out: OutState,
    shift: OutShift,
}

#[derive(Debug, Clone, Copy, Default)]
struct Alignment {
    start_us: Option<u64>,
    acc: Vector3<f64>,
    gyro: Vector3<f64>,
    n_imu: u32,
    mag: Vector3<f64>,
    n_mag: u32,
    baro: f64,
    n_baro: u32,
}

/// Roll and pitch (ZYX) from a specific force at rest, body FLU:
/// f = g (−sθ, sφ cθ, cφ cθ).
pub fn tilt_from_accel(f: &Vector3<f64>) -> (f64, f64) {
    (f.y.atan2(f.z), (-f.x).atan2((f.y * f.y + f.z * f.z).sqrt()))
}

/// Yaw (ENU, from east) from a body field and roll/pitch, given the Earth
/// field: levels the field with the tilt and compares its horizontal angle
/// with the Earth field's.
pub fn yaw_from_mag(field_flu: &Vector3<f64>, roll: f64, pitch: f64, earth: &Vector3<f64>) -> f64 {
    let level = UnitQuaternion::from_euler_angles(roll, pitch, 0.0) * field_flu;
    crate::math::wrap_pi(earth.y.atan2(earth.x) - level.y.atan2(level.x))
}

/// ZYX Euler angles (φ, θ, ψ) of a body → world quaternion, from its
/// components directly (no rotation matrix: this runs at the IMU rate, so
/// it uses [`crate::math::atan::atan2`], a third of libm's cost). Pitch is
/// atan2(sin θ, cos θ) with cos θ = |(cos θ sin φ, cos θ cos φ)|, which,
/// unlike asin(sin θ), stays well conditioned near ±90°.
pub fn euler_zyx(q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
    use crate::math::atan::atan2;
    let (w, x, y, z) = (q.w, q.i, q.j, q.k);
    let (ct_sf, ct_cf) = (2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
    let roll = atan2(ct_sf, ct_cf);
    let st = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
    let pitch = atan2(st, (ct_sf * ct_sf + ct_cf * ct_cf).sqrt());
    let yaw = atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
    (roll, pitch, yaw)
}

/// [`euler_zyx`] for an attitude that moves a little between calls: the
/// output predictor's, after every IMU sample (1 kHz). The same arguments,
/// each angle by [`Anchored::atan2`] (the angle of the last full
/// evaluation plus a short series for the small step since; a full atan2
/// whenever the step passes 0.45°), so about a third of the instructions of
/// three full atan2 and the same angles to rounding (tested).
#[derive(Debug, Clone, Copy, Default)]
pub struct EulerZyxTrack {
    roll: Anchored,
    pitch: Anchored,
    yaw: Anchored,
}

impl EulerZyxTrack {
    /// (φ, θ, ψ) of `q`, as [`euler_zyx`].
    #[inline]
    pub fn angles(&mut self, q: &UnitQuaternion<f64>) -> (f64, f64, f64) {
        let (w, x, y, z) = (q.w, q.i, q.j, q.k);
        let (ct_sf, ct_cf) = (2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y));
        let roll = self.roll.atan2(ct_sf, ct_cf);
        let st = (2.0 * (w * y - z * x)).clamp(-1.0, 1.0);
        let pitch = self.pitch.atan2(st, (ct_sf * ct_sf + ct_cf * ct_cf).sqrt());
        let yaw = self
            .yaw
            .atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z));
        (roll, pitch, yaw)
    }
}

/// The estimator: alignment, delayed-horizon EKF, output predictor.
#[derive(Debug, Clone)]
pub struct Estimator {
    cfg: EkfConfig,
    ekf: Option<Ekf>,
    align: Alignment,
    ekf_period_s: f64,
    delay_us: u64,
    /// IMU sums of the interval being built.
    acc_dtheta: Vector3<f64>,
    acc_dvel: Vector3<f64>,
    acc_dt: f64,
    chunks: VecDeque<Chunk>,
    gps_buf: VecDeque<(u64, GpsSample)>,
    baro_buf: VecDeque<BaroSample>,
    mag_buf: VecDeque<MagSample>,
    out: OutState,
    /// Euler angles of `out.q`, updated with it (see [`EulerZyxTrack`]).
    euler: Vector3<f64>,
    euler_track: EulerZyxTrack,
    /// Corrections of `out` so far (see [`OutShift`]).
    shift: OutShift,
    omega: Vector3<f64>,
    now_us: u64,
    horizon_us: u64,
    last_gps_us: Option<u64>,
    last_baro_us: Option<u64>,
    last_mag_us: Option<u64>,
    ratios: TestRatios,
    rejected: Rejections,
    /// Low-passed rate of the position corrections of the output, m/s:
    /// the first stage and the second (the output).
    pos_corr_rate: [Vector3<f64>; 2],
}

/// Bounded push: drop the oldest rather than grow (no allocation after `new`).
fn push_bounded<T>(q: &mut VecDeque<T>, v: T) {
    if q.len() == q.capacity() {
        q.pop_front();
    }
    q.push_back(v);
}

impl Estimator {
    pub fn new(cfg: EkfConfig) -> Self {
        let ekf_period_s = 1.0 / cfg.ekf_rate_hz;
        let delay_us = (cfg.gps_delay_s * 1e6).round() as u64;
        let depth = (cfg.gps_delay_s / ekf_period_s).ceil() as usize + 8;
        Self {
            ekf: None,
            align: Alignment::default(),
            ekf_period_s,
            delay_us,
            acc_dtheta: Vector3::zeros(),
            acc_dvel: Vector3::zeros(),
            acc_dt: 0.0,
            chunks: VecDeque::with_capacity(depth),
            gps_buf: VecDeque::with_capacity(8),
            baro_buf: VecDeque::with_capacity(depth * 2),
            mag_buf: VecDeque::with_capacity(depth * 2),
            out: OutState {
                q: UnitQuaternion::identity(),
                vel: Vector3::zeros(),
                pos: Vector3::zeros(),
            },
            euler: Vector3::zeros(),
            euler_track: EulerZyxTrack::default(),
            shift: OutShift {
                q: UnitQuaternion::identity(),
                vel: Vector3::zeros(),
                pos: Vector3::zeros(),
            },
            omega: Vector3::zeros(),
            now_us: 0,
            horizon_us: 0,
            last_gps_us: None,
            last_baro_us: None,
            last_mag_us: None,
            ratios: TestRatios::default(),
            rejected: Rejections::default(),
            pos_corr_rate: [Vector3::zeros(); 2],
            cfg,
        }
    }

    pub fn config(&self) -> &EkfConfig {
        &self.cfg
    }

    /// The filter (at the delayed horizon) once aligned: state, covariance
    /// and its time (µs). For consistency checks and logs.
    pub fn filter(&self) -> Option<(&NavState, &Cov, u64)> {
        self.ekf.as_ref().map(|e| (&e.x, &e.p, self.horizon_us))
    }

    pub fn test_ratios(&self) -> TestRatios {
        self.ratios
    }

    pub fn rejections(&self) -> Rejections {
        self.rejected
    }

    /// The current-time estimate (None until aligned).
    #[inline]
    pub fn estimate(&self) -> Option<Estimate> {
        let e = self.ekf.as_ref()?;
        // The nine variances wanted, not the whole diagonal (this runs after
        // every IMU sample).
        let var =
            |i0: usize| Vector3::new(e.p[(i0, i0)], e.p[(i0 + 1, i0 + 1)], e.p[(i0 + 2, i0 + 2)]);
        Some(Estimate {
            t_us: self.now_us,
            pos_enu: self.out.pos,
            vel_enu: self.out.vel,
            pos_deriv_enu: self.out.vel + self.pos_corr_rate[1],
            q_enu_flu: self.out.q,
            euler: self.euler,
            omega_flu: self.omega,
            gyro_bias: e.x.bg,
            accel_bias: e.x.ba,
            pos_var: var(IP),
            vel_var: var(IV),
            att_var: var(ITH),
        })
    }

    pub fn status(&self) -> Status {
        let Some(e) = self.ekf.as_ref() else {
            return Status::default();
        };
        let recent = |last: Option<u64>, timeout: f64| {
            last.is_some_and(|t| self.horizon_us.saturating_sub(t) as f64 * 1e-6 <= timeout)
        };
        let gps_fusing = recent(self.last_gps_us, self.cfg.gps_timeout_s);
        let d = e.p.diagonal();
        let tilt_var = d[ITH].max(d[ITH + 1]);
        let converged = tilt_var < 1.0_f64.to_radians().powi(2)
            && d[ITH + 2] < 3.0_f64.to_radians().powi(2)
            && d.fixed_rows::<3>(IV).max() < 0.25;
        Status {
            tilt_aligned: true,
            yaw_aligned: true,
            gps_fusing,
            // As PX4: no loss of a GPS never had. Between the alignment and
            // the first fix there is nothing to lose (clients attached at
            // start-up saw "GPS lost", then "GPS regained" 0.1 s later).
            gps_lost: self.last_gps_us.is_some() && !gps_fusing,
            baro_fusing: recent(self.last_baro_us, self.cfg.sensor_timeout_s),
            mag_fusing: recent(self.last_mag_us, self.cfg.sensor_timeout_s),
            converged,
        }
    }

    /// Feeds everything the sensors produced at one time (aiding sensors
    /// first, so a sample taken with the IMU sample is buffered before the
    /// filter steps that sample triggers).
    pub fn update(&mut self, r: &Readings) {
        if let Some(g) = &r.gps {
            self.push_gps(g);
        }
        if let Some(b) = &r.baro {
            self.push_baro(b);
        }
        if let Some(m) = &r.mag {
            self.push_mag(m);
        }
        if let Some(s) = &r.imu {
            self.push_imu(s);
        }
    }

    pub fn push_gps(&mut self, s: &GpsSample) {
        if self.ekf.is_some() {
            let t_meas = s.t_us.saturating_sub(self.delay_us);
            push_bounded(&mut self.gps_buf, (t_meas, *s));
        }
    }

    pub fn push_baro(&mut self, s: &BaroSample) {
        if self.ekf.is_some() {
            push_bounded(&mut self.baro_buf, *s);
        } else {
            self.align.baro += s.alt_m;
            self.align.n_baro += 1;
        }
    }

    pub fn push_mag(&mut self, s: &MagSample) {
        if self.ekf.is_some() {
            push_bounded(&mut self.mag_buf, *s);
        } else {
            self.align.mag += s.field_flu;
            self.align.n_mag += 1;
        }
    }

    /// Feeds one IMU sample: alignment until done, then the output
    /// predictor, the interval sums and every filter step now due.
    pub fn push_imu(&mut self, s: &ImuSample) {
        self.now_us = s.t_us;
        if self.ekf.is_none() {
            self.accumulate_alignment(s);
            if self.ekf.is_some() {
                self.update_euler();
            }
            return;
        }
        let Some(ekf) = self.ekf.as_ref() else { return };
        let (bg, ba) = (ekf.x.bg, ekf.x.ba);
        let dt = s.dt;
        self.omega = s.gyro_flu - bg;

        // Output predictor: first-order quaternion step (exact to O(|ω dt|³),
        // 1e-9 rad at 1 kHz and 1 rad/s); the specific force is taken to the
        // mid-step attitude to first order before rotating with the old one.
        let wdt = self.omega * dt;
        let h = wdt * 0.5;
        let dq = UnitQuaternion::new_normalize(nalgebra::Quaternion::new(1.0, h.x, h.y, h.z));
        let f_dt = (s.accel_flu - ba) * dt;
        let dv_w = self.out.q * (f_dt + h.cross(&f_dt)) + gravity_enu() * dt;
        self.out.pos += (self.out.vel + dv_w * 0.5) * dt;
        self.out.vel += dv_w;
        self.out.q *= dq;

        // Interval sums: Δv rotated into the body frame at the interval start
        // (first order in the interval's rotation, ≤ 0.05 rad at 5 rad/s).
        let half = s.gyro_flu * (0.5 * dt);
        self.acc_dvel += (s.accel_flu + (self.acc_dtheta + half).cross(&s.accel_flu)) * dt;
        self.acc_dtheta += s.gyro_flu * dt;
        self.acc_dt += dt;
        if self.acc_dt >= self.ekf_period_s - 0.5 * dt {
            let c = Chunk {
                t_end_us: s.t_us,
                dtheta: self.acc_dtheta,
                dvel: self.acc_dvel,
                dt: self.acc_dt,
                out: self.out,
                shift: self.shift,
            };
            push_bounded(&mut self.chunks, c);
            self.acc_dtheta = Vector3::zeros();
            self.acc_dvel = Vector3::zeros();
            self.acc_dt = 0.0;
        }
        // Test the oldest interval's time in place: copying the whole chunk
        // (its output state included) out of the deque after every IMU
        // sample only to find it not yet due cost more than the test.
        while self
            .chunks
            .front()
            .is_some_and(|c| c.t_end_us + self.delay_us <= s.t_us)
        {
            if let Some(c) = self.chunks.pop_front() {
                self.filter_step(&c);
            }
        }
        self.update_euler();
    }

    /// The Euler angles of the output attitude, after every change of it
    /// (each IMU sample; the filter's corrections come within one): the
    /// controllers read them at every control tick.
    fn update_euler(&mut self) {
        let (r, p, y) = self.euler_track.angles(&self.out.q);
        self.euler = Vector3::new(r, p, y);
    }

    fn accumulate_alignment(&mut self, s: &ImuSample) {
        let moving = s.gyro_flu.norm() > self.cfg.align_max_rate
            || (s.accel_flu.norm() - crate::model::G).abs() > self.cfg.align_max_accel_err;
        if moving {
            self.align = Alignment::default();
            return;
        }
        let a = &mut self.align;
        let start = *a.start_us.get_or_insert(s.t_us);
        a.acc += s.accel_flu;
        a.gyro += s.gyro_flu;
        a.n_imu += 1;
        if (s.t_us - start) as f64 * 1e-6 < self.cfg.align_time_s || a.n_mag == 0 {
            return;
        }
        let n = a.n_imu as f64;
        let f = a.acc / n;
        let (roll, pitch) = tilt_from_accel(&f);
        let yaw = yaw_from_mag(
            &(a.mag / a.n_mag as f64),
            roll,
            pitch,
            &self.cfg.earth_field_enu,
        );
        let q = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
        let z = if a.n_baro > 0 {
            a.baro / a.n_baro as f64
        } else {
            0.0
        };
        let x = NavState {
            pos: Vector3::new(0.0, 0.0, z),
            vel: Vector3::zeros(),
            q,
            bg: a.gyro / n,
            ba: Vector3::zeros(),
        };
        let c = &self.cfg;
        let mut p = Cov::zeros();
        let sba = c.init_accel_bias_sigma;
        let pba = Matrix3::from_diagonal_element(sba * sba);
        // The tilt error of an accelerometer levelling is set by the
        // accelerometer bias: δθ × (g e₃) = R̂ δb_a, so δθ = M δb_a with
        // M = [[0,−1,0],[1,0,0],[0,0,0]] R̂ / g; P keeps that correlation.
        let m = Matrix3::new(0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
            * q.to_rotation_matrix().into_inner()
            / crate::model::G;
        let pth = m * pba * m.transpose();
        p.fixed_view_mut::<3, 3>(ITH, ITH).copy_from(&pth);
        p.fixed_view_mut::<3, 3>(ITH, IBA).copy_from(&(m * pba));
        p.fixed_view_mut::<3, 3>(IBA, ITH)
            .copy_from(&(pba * m.transpose()));
        p.fixed_view_mut::<3, 3>(IBA, IBA).copy_from(&pba);
        // Gyro noise over the averaging adds a little to the tilt and heading.
        let sg = c.gyro_noise.powi(2) / c.align_time_s;
        p[(ITH, ITH)] += sg;
        p[(ITH + 1, ITH + 1)] += sg;
        p[(ITH + 2, ITH + 2)] += c.mag_heading_noise.powi(2);
        for i in 0..2 {
            p[(IP + i, IP + i)] = c.init_pos_sigma.powi(2);
        }
        p[(IP + 2, IP + 2)] = c.baro_noise.powi(2);
        for i in 0..3 {
            p[(IV + i, IV + i)] = c.init_vel_sigma.powi(2);
            p[(IBG + i, IBG + i)] = c.init_gyro_bias_sigma.powi(2);
        }
        let noise = ProcessNoise {
            gyro: c.gyro_noise,
            accel: c.accel_noise,
            gyro_bias: c.gyro_bias_noise,
            accel_bias: c.accel_bias_noise,
            pos_h: c.pos_drift_h,
            pos_v: c.pos_drift_v,
            gps_bias_sigma: c.gps_bias_sigma,
            gps_bias_tau_s: c.gps_bias_tau_s,
            gps_bias_smooth_s: c.gps_bias_smooth_s,
        };
        self.ekf = Some(Ekf::new(x, p, noise));
        self.out = OutState {
            q,
            vel: x.vel,
            pos: x.pos,
        };
        self.horizon_us = s.t_us;
        self.omega = s.gyro_flu - x.bg;
    }

    /// One filter step at the delayed horizon: predict over the interval,
    /// fuse the measurements that fall in it, correct the output predictor.
    fn filter_step(&mut self, c: &Chunk) {
        let Some(ekf) = self.ekf.as_mut() else { return };
        ekf.predict(&c.dtheta, &c.dvel, c.dt);
        self.horizon_us = c.t_end_us;
        while let Some(b) = self.baro_buf.front().copied() {
            if b.t_us > c.t_end_us {
                break;
            }
            self.baro_buf.pop_front();
            self.fuse_baro(&b);
        }
        while let Some(m) = self.mag_buf.front().copied() {
            if m.t_us > c.t_end_us {
                break;
            }
            self.mag_buf.pop_front();
            self.fuse_mag(&m);
        }
        while let Some((t, g)) = self.gps_buf.front().copied() {
            if t > c.t_end_us {
                break;
            }
            self.gps_buf.pop_front();
            if let Some((dp, dv)) = self.fuse_gps(t, &g) {
                self.shift_output(&dp, &dv);
            }
        }
        self.correct_output(c);
    }

    fn fuse_baro(&mut self, b: &BaroSample) {
        let Some(e) = self.ekf.as_mut() else { return };
        let y = b.alt_m - e.x.pos.z;
        let g = e.fuse_gated(IP + 2, y, self.cfg.baro_noise.powi(2), self.cfg.baro_gate);
        self.ratios.baro = g.test_ratio;
        if g.accepted {
            self.last_baro_us = Some(self.horizon_us);
        } else {
            self.rejected.baro += 1;
        }
    }

    fn fuse_mag(&mut self, m: &MagSample) {
        let Some(e) = self.ekf.as_mut() else { return };
        // Heading: the angle between the Earth field's horizontal direction
        // and the measured field rotated to the world with the estimate,
        // y ≈ δθ_z − (m_z/h²)(m_x δθ_x + m_y δθ_y). The tilt terms are part of
        // the Jacobian: with the field's inclination (63° at home) a tilt
        // error moves the measured heading twice as much, and treating that
        // as white noise makes the heading overconfident.
        let mw = e.x.q * m.field_flu;
        let earth = &self.cfg.earth_field_enu;
        let y = crate::math::wrap_pi(earth.y.atan2(earth.x) - mw.y.atan2(mw.x));
        let h2 = earth.x * earth.x + earth.y * earth.y;
        let mut h = ekf::ErrVec::zeros();
        h[ITH] = -earth.z * earth.x / h2;
        h[ITH + 1] = -earth.z * earth.y / h2;
        h[ITH + 2] = 1.0;
        let r = self.cfg.mag_heading_noise.powi(2);
        let g = e.fuse_row_gated(&h, y, r, self.cfg.mag_gate);
        self.ratios.mag = g.test_ratio;
        if g.accepted {
            self.last_mag_us = Some(self.horizon_us);
        } else {
            self.rejected.mag += 1;
        }
    }

    /// Fuses one fix; returns the position and velocity step of a reset.
    fn fuse_gps(&mut self, t_meas: u64, s: &GpsSample) -> Option<(Vector3<f64>, Vector3<f64>)> {
        let cfg = self.cfg;
        if s.fix < FixType::Fix3d || s.satellites < cfg.gps_min_sats {
            return None;
        }
        let e = self.ekf.as_mut()?;
        let stale = self
            .last_gps_us
            .is_none_or(|t| t_meas.saturating_sub(t) as f64 * 1e-6 > cfg.gps_reset_timeout_s);
        let rp = cfg.gps_pos_noise.powi(2);
        let rv = cfg.gps_vel_noise.powi(2);
        if stale {
            // (Re)start of GPS aiding: take position and velocity from the fix.
            let dp = Vector3::new(s.pos_enu.x - e.x.pos.x, s.pos_enu.y - e.x.pos.y, 0.0);
            let dv = s.vel_enu - e.x.vel;
            e.x.vel = s.vel_enu;
            e.reset_block(IV, Vector3::repeat(rv));
            e.reset_horizontal_to_fix(&s.pos_enu.xy(), rp);
            self.last_gps_us = Some(t_meas);
            return Some((dp, dv));
        }
        let yv = s.vel_enu - e.x.vel;
        let vr = (0..3)
            .map(|i| e.test_ratio(IV + i, yv[i], rv, cfg.gps_v_gate))
            .fold(0.0, f64::max);
        self.ratios.gps_vel = vr;
        let mut accepted = false;
        if vr <= 1.0 {
            for i in 0..3 {
                let y = s.vel_enu[i] - e.x.vel[i];
                e.fuse(IV + i, y, rv);
            }
            accepted = true;
        } else {
            self.rejected.gps_vel += 1;
        }
        // A fix measures position plus the slow error: H = e_p + e_b.
        let h = |i: usize| {
            let mut h = ekf::ErrVec::zeros();
            h[IP + i] = 1.0;
            h[ekf::IGB + i] = 1.0;
            h
        };
        let yp = s.pos_enu.xy() - e.x.pos.xy() - e.gps_bias;
        let pr = (0..2)
            .map(|i| yp[i].powi(2) / (cfg.gps_p_gate.powi(2) * e.innovation_var_row(&h(i), rp)))
            .fold(0.0, f64::max);
        self.ratios.gps_pos_h = pr;
        if pr <= 1.0 {
            for i in 0..2 {
                let y = s.pos_enu[i] - e.x.pos[i] - e.gps_bias[i];
                e.fuse_row(&h(i), y, rp);
            }
            accepted = true;
        } else {
            self.rejected.gps_pos_h += 1;
        }
        if accepted {
            self.last_gps_us = Some(t_meas);
        }
        None
    }

    /// A reset of the filter's position / velocity moves the output
    /// predictor by the same step at once (as EKF2's output predictor
    /// does): left to the complementary correction, a metre-sized reset
    /// would reach the controllers over several `tau_pos_s`, as an error
    /// the filter no longer has.
    fn shift_output(&mut self, dp: &Vector3<f64>, dv: &Vector3<f64>) {
        self.out.pos += dp;
        self.out.vel += dv;
        self.shift.pos += dp;
        self.shift.vel += dv;
    }

    /// The output state stored with `c`, with the corrections made since.
    fn stored_output(&self, c: &Chunk) -> OutState {
        OutState {
            q: self.shift.q * c.shift.q.inverse() * c.out.q,
            vel: c.out.vel + (self.shift.vel - c.shift.vel),
            pos: c.out.pos + (self.shift.pos - c.shift.pos),
        }
    }

    /// Complementary correction of the output predictor towards the filter
    /// at the horizon: the current output moves, and the stored outputs
    /// still ahead of the horizon move with it through `shift` (so they
    /// stay comparable).
    fn correct_output(&mut self, c: &Chunk) {
        let Some(e) = self.ekf.as_ref() else { return };
        let then = self.stored_output(c);
        let dth = (e.x.q * then.q.inverse()).scaled_axis();
        let dv = e.x.vel - then.vel;
        let dp = e.x.pos - then.pos;
        let ka = (c.dt / self.cfg.tau_att_s).min(1.0);
        let kv = (c.dt / self.cfg.tau_vel_s).min(1.0);
        let kp = (c.dt / self.cfg.tau_pos_s).min(1.0);
        let rot = UnitQuaternion::from_scaled_axis(dth * ka);
        let (dv, dp) = (dv * kv, dp * kp);
        if self.cfg.tau_pos_deriv_s > 0.0 {
            // Two first-order stages of τ/2 (mean delay τ): the rate is a
            // sawtooth at the GPS rate (each fix's step, spread over
            // `tau_pos_s`), which one stage of 1 s let through at 3 % and
            // the controllers turned into rotor chatter (2.5×); two leave 0.4 %.
            let kd = (c.dt / (0.5 * self.cfg.tau_pos_deriv_s)).min(1.0);
            let [a, b] = &mut self.pos_corr_rate;
            *a += (dp / c.dt - *a) * kd;
            *b += (*a - *b) * kd;
        }
        self.out.q = rot * self.out.q;
        self.out.vel += dv;
        self.out.pos += dp;
        // Renormalised: the composition of every correction since start
        // would otherwise drift off the unit sphere by rounding.
        self.shift.q = UnitQuaternion::new_normalize((rot * self.shift.q).into_inner());
        self.shift.vel += dv;
        self.shift.pos += dp;
    }
}

#[cfg(test)]
mod tests;
