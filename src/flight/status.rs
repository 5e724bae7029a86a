//! The vehicle's published status: one snapshot, stamped with sim time, that
//! [`super::Vehicle`] refreshes at the end of every physics step (and after
//! every command or parameter change it applies). Telemetry (the MAVLink
//! link) and the daemon's in-process `Status` read only this, never the
//! plant, sensors or controller behind it, the way a ground station only
//! sees what the autopilot publishes.
//!
//! Frames and units as in [`crate::msg`]: world ENU, body FLU, SI units;
//! conversion to NED/FRD is the reader's business ([`crate::frames`]).

use nalgebra::Vector3;

use super::{FlightMode, LandedState};
use crate::estimator;
use crate::mission::executor::MissionState;
use crate::msg::{QuadState, Reference};
use crate::sensors::baro::BaroSample;
use crate::sensors::gps::GpsSample;
use crate::sensors::imu::ImuSample;
use crate::sensors::mag::MagSample;

/// What the vehicle tells the outside world, as of sim time [`Self::t`].
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VehicleStatus {
    /// Sim time of the snapshot (start of the next step), s.
    pub t: f64,
    /// The same instant in whole µs (MAVLink `time_usec`, `time_boot_ms`).
    pub time_us: u64,
    /// Physics steps since start.
    pub steps: u64,
    /// Measured state: what the autopilot's estimator reports.
    pub measured: QuadState,
    /// True plant state, for in-process observers and tests only (never
    /// sent over the link).
    pub truth: QuadState,
    pub armed: bool,
    pub mode: FlightMode,
    pub in_air: bool,
    pub landed: LandedState,
    /// Home (ENU, m): where the vehicle was armed.
    pub home: Vector3<f64>,
    /// Where the setpoint generator is heading (ENU, m): the Hold point.
    pub target: Vector3<f64>,
    /// Reference of the last step (`None` while the motors are off).
    pub reference: Option<Reference>,
    /// A plant fault is latched (arming refused for a while).
    pub fault: bool,
    /// A link-loss failsafe has taken control.
    pub link_lost: bool,
    /// The failsafe in control and its action, if any.
    pub failsafe: Option<(super::failsafe::Trigger, super::failsafe::Action)>,
    /// Geofence breaches so far.
    pub fence_breaches: u32,
    /// SYS_STATUS PREARM_CHECK health: armed, or arming would be accepted now.
    pub prearm_check: bool,
    /// Collective thrust setpoint as a share of the rotors' maximum thrust
    /// (4 b Ω_max²), unclamped.
    pub throttle: f64,
    /// Rotor speeds applied in the last step (after limits and failures), rad/s.
    pub rotor_speed: [f64; 4],
    /// Rotor speed limit, rad/s (scale of the PWM outputs).
    pub rotor_max: f64,
    /// Disturbance estimate, world ENU, m/s² (zero without an observer).
    pub dist_est: Vector3<f64>,
    /// Plant faults since start.
    pub faults: u32,
    /// Mission progress (MISSION_CURRENT): current item, item count and
    /// state; `None` without a mission. An active mission is reported
    /// paused while another mode flies.
    pub mission: Option<(u16, u16, MissionState)>,
    /// The sensor suite and the estimator (`SIM_SENSORS=1`); `None` with the
    /// paper's measurement.
    pub nav: Option<NavStatus>,
    pub battery: BatteryStatus,
}

/// What the power module reports.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BatteryStatus {
    /// Terminal voltage, V, and current, A.
    pub voltage: f64,
    pub current: f64,
    /// Remaining charge, 0..1 (1 for the infinite battery).
    pub remaining: f64,
    /// Charge drawn since start, mAh.
    pub drawn_mah: f64,
    pub cells: u8,
    /// False for the paper's infinite battery.
    pub finite: bool,
    /// The failsafe level reached.
    pub level: super::BatteryLevel,
}

/// What the sensors last delivered and how the estimator is doing.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NavStatus {
    pub imu: Option<ImuSample>,
    pub gps: Option<GpsSample>,
    pub baro: Option<BaroSample>,
    pub mag: Option<MagSample>,
    pub est: estimator::Status,
    pub ratios: estimator::TestRatios,
    /// Position and velocity variances of the estimate, m², m²/s² (ENU).
    pub pos_var: Vector3<f64>,
    pub vel_var: Vector3<f64>,
    /// The GPS receiver is switched off (`SIM_GPS_OFF`).
    pub gps_off: bool,
}
