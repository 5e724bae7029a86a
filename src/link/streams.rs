//! Telemetry streams: which messages go out, how often, and how each one is
//! built from the vehicle. Schedules run on a stream clock the link chooses
//! ([`super::StreamClock`]): simulation time by default, as PX4 SITL's in
//! lockstep, so a client at `--speed 20` gets the same samples per simulated
//! second as at `--speed 1`; the wall clock at `--speed max` or with
//! `--stream-clock wall`. Contents are the latest simulation state (measured
//! state, as an autopilot's estimator would report it).
//!
//! Default rates (Hz; PX4 NORMAL profile, position and attitude raised as PX4
//! SITL does): HEARTBEAT 1 (on the wall clock, [`WALL_RATES`]; its rate can be set too), SYS_STATUS 1, EXTENDED_SYS_STATE 1, ATTITUDE 20,
//! ATTITUDE_QUATERNION 10, LOCAL_POSITION_NED 10, GLOBAL_POSITION_INT 10,
//! GPS_RAW_INT 5, VFR_HUD 4, HOME_POSITION 0.5 (QGC never asks for it),
//! BATTERY_STATUS 0.5, ACTUATOR_OUTPUT_STATUS 10 (rotor speeds in rad/s),
//! SERVO_OUTPUT_RAW off, POSITION_TARGET_LOCAL_NED 10, MISSION_CURRENT 1,
//! CURRENT_MODE 0.5, DEBUG_VECT "DIST_EST" 10 (the SMDO disturbance
//! estimate), ORBIT_EXECUTION_STATUS 2 (while in Orbit; QGC takes a 3 s
//! silence as the end of the orbit); with the sensor suite (`SIM_SENSORS=1`)
//! HIGHRES_IMU 10, SCALED_PRESSURE 1 and ESTIMATOR_STATUS 1 from the raw
//! sensors and the EKF, and GPS_RAW_INT from the GPS model.
//! SET_MESSAGE_INTERVAL changes any of them (0 µs = default, −1 = off): every
//! message [`build`] makes is in the table (a test checks it);
//! REQUEST_MESSAGE sends any of them once.

use std::time::Duration;

use mavlink::dialects::common::*;
use mavlink::MessageData;

use super::{identity, Link};
use crate::flight::status::BatteryStatus;
use crate::flight::{BatteryLevel, FlightMode, LandedState, VehicleStatus};
use crate::frames::{
    enu_to_ned, euler_enu_to_ned, flu_to_frd, quat_ned_frd, rates_flu_to_frd, yaw_enu_to_ned,
    yaw_rate_enu_to_ned, Geo,
};

/// Streams on the wall clock at every speed (PX4 SITL's heartbeat is wall
/// time too: a GCS's link-loss timer runs in its own seconds), Hz.
pub const WALL_RATES: &[(u32, f64)] = &[(HEARTBEAT_DATA::ID, 1.0)];

/// Message ids of the streamable messages on the stream clock with their
/// default rates, Hz.
pub const DEFAULT_RATES: &[(u32, f64)] = &[
    (SYS_STATUS_DATA::ID, 1.0),
    (EXTENDED_SYS_STATE_DATA::ID, 1.0),
    (ATTITUDE_DATA::ID, 20.0),
    (ATTITUDE_QUATERNION_DATA::ID, 10.0),
    (LOCAL_POSITION_NED_DATA::ID, 10.0),
    (GLOBAL_POSITION_INT_DATA::ID, 10.0),
    (GPS_RAW_INT_DATA::ID, 5.0),
    (VFR_HUD_DATA::ID, 4.0),
    (HOME_POSITION_DATA::ID, 0.5),
    (BATTERY_STATUS_DATA::ID, 0.5),
    (ACTUATOR_OUTPUT_STATUS_DATA::ID, 10.0),
    (SERVO_OUTPUT_RAW_DATA::ID, 0.0),
    (POSITION_TARGET_LOCAL_NED_DATA::ID, 10.0),
    (MISSION_CURRENT_DATA::ID, 1.0),
    (CURRENT_MODE_DATA::ID, 0.5),
    (DEBUG_VECT_DATA::ID, 10.0),            // "DIST_EST"
    (ORBIT_EXECUTION_STATUS_DATA::ID, 2.0), // only while orbiting
    // The sensor suite and the estimator (SIM_SENSORS=1 only).
    (HIGHRES_IMU_DATA::ID, 10.0),
    (SCALED_PRESSURE_DATA::ID, 1.0),
    (ESTIMATOR_STATUS_DATA::ID, 1.0),
];

/// Name of the DEBUG_VECT carrying the SMDO disturbance estimate (NED, m/s²).
pub const DIST_EST_NAME: &str = "DIST_EST";

/// Slowest accepted stream interval, µs (one hour; anything longer is "off").
const MAX_INTERVAL_US: f32 = 3.6e9;

/// Fastest accepted stream interval (a 1 kHz stream would only flood the link).
const MIN_INTERVAL: Duration = Duration::from_millis(5);

#[derive(Debug, Clone, Copy)]
struct Stream {
    id: u32,
    default: Option<Duration>,
    interval: Option<Duration>,
    /// Next send time on the stream clock (time since its start).
    next: Duration,
}

/// Why an interval request was refused.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum IntervalError {
    #[error("message {0} is not streamed")]
    NotStreamable(u32),
    #[error("interval {0} us is invalid")]
    Invalid(f32),
}

fn period(hz: f64) -> Option<Duration> {
    (hz > 0.0).then(|| Duration::from_secs_f64(1.0 / hz))
}

/// The stream table (one for all peers). Times are on the stream clock.
#[derive(Debug, Clone)]
pub struct Streams {
    list: Vec<Stream>,
}

impl Default for Streams {
    fn default() -> Self {
        Self::new(Duration::ZERO)
    }
}

impl Streams {
    pub fn new(now: Duration) -> Self {
        Self::with_rates(DEFAULT_RATES, now)
    }

    /// A table of `rates` (id, Hz), all due at `now`.
    pub fn with_rates(rates: &[(u32, f64)], now: Duration) -> Self {
        Self {
            list: rates
                .iter()
                .map(|(id, hz)| Stream {
                    id: *id,
                    default: period(*hz),
                    interval: period(*hz),
                    next: now,
                })
                .collect(),
        }
    }

    pub fn is_streamable(id: u32) -> bool {
        DEFAULT_RATES
            .iter()
            .chain(WALL_RATES)
            .any(|(i, _)| *i == id)
    }

    /// MAV_CMD_SET_MESSAGE_INTERVAL semantics: µs > 0, 0 = default, −1 = off.
    pub fn set_interval(&mut self, id: u32, us: f32, now: Duration) -> Result<(), IntervalError> {
        let s = self
            .list
            .iter_mut()
            .find(|s| s.id == id)
            .ok_or(IntervalError::NotStreamable(id))?;
        s.interval = if us == 0.0 {
            s.default
        } else if us == -1.0 {
            None
        } else if us.is_finite() && us > 0.0 && us <= MAX_INTERVAL_US {
            Some(Duration::from_secs_f64(us as f64 * 1e-6).max(MIN_INTERVAL))
        } else {
            return Err(IntervalError::Invalid(us));
        };
        s.next = now;
        Ok(())
    }

    /// Current interval of `id` (`None` = off or unknown).
    pub fn interval(&self, id: u32) -> Option<Duration> {
        self.list
            .iter()
            .find(|s| s.id == id)
            .and_then(|s| s.interval)
    }

    /// Ids due at `now`; their next send time moves on by one interval
    /// (re-based when late, so a stall never causes a burst).
    pub fn due(&mut self, now: Duration) -> Vec<u32> {
        let mut ids = Vec::new();
        for s in self.list.iter_mut() {
            let Some(iv) = s.interval else { continue };
            if now >= s.next {
                ids.push(s.id);
                s.next += iv;
                if s.next <= now {
                    s.next = now + iv;
                }
            }
        }
        ids
    }

    /// Earliest next send time of any active stream (`None`: all off).
    pub fn next_due(&self) -> Option<Duration> {
        self.list
            .iter()
            .filter(|s| s.interval.is_some())
            .map(|s| s.next)
            .min()
    }
}

fn time_boot_ms(v: &VehicleStatus) -> u32 {
    (v.time_us / 1000) as u32
}

/// Sensors every SYS_STATUS reports as present, enabled and healthy.
fn sensors() -> MavSysStatusSensor {
    MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_GYRO
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_ACCEL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ANGULAR_RATE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_YAW_POSITION
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_Z_ALTITUDE_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
        | MavSysStatusSensor::MAV_SYS_STATUS_AHRS
        | MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
}

/// Geodetic position and height above home of the measured state.
fn global(link: &Link, v: &VehicleStatus) -> (Geo, f64) {
    let m = &v.measured;
    let g = link.ltp.to_geo(&m.pos_enu);
    (g, m.pos_enu.z - v.home.z)
}

/// Temperature the simulated sensors report, c°C.
const SENSOR_TEMP_CDEG: i16 = 2500;

/// The SYS_STATUS sensors the estimator's state calls unhealthy: a GPS that
/// is off or not fused, a magnetometer or barometer not fused, an AHRS that
/// has not converged.
fn nav_unhealthy(v: &VehicleStatus) -> MavSysStatusSensor {
    let Some(n) = &v.nav else {
        return MavSysStatusSensor::empty();
    };
    let mut bad = MavSysStatusSensor::empty();
    if n.gps_off || !n.est.gps_fusing {
        bad |= MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_GPS;
    }
    if !n.est.mag_fusing {
        bad |= MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_3D_MAG;
    }
    if !n.est.baro_fusing {
        bad |= MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE;
    }
    if !n.est.converged {
        bad |= MavSysStatusSensor::MAV_SYS_STATUS_AHRS;
    }
    bad
}

/// The battery is unhealthy from the critical level on.
fn battery_unhealthy(v: &VehicleStatus) -> MavSysStatusSensor {
    if v.battery.level >= BatteryLevel::Critical {
        MavSysStatusSensor::MAV_SYS_STATUS_SENSOR_BATTERY
    } else {
        MavSysStatusSensor::empty()
    }
}

/// HIGHRES_IMU from the newest IMU, magnetometer and barometer samples
/// (body FRD; the accelerometer reads the specific force, −g on z at rest).
fn highres_imu(link: &Link, v: &VehicleStatus) -> Option<MavMessage> {
    let n = v.nav.as_ref()?;
    let imu = n.imu?;
    let a = flu_to_frd(&imu.accel_flu);
    let w = rates_flu_to_frd(&imu.gyro_flu);
    // µT → gauss.
    let m = n.mag.map_or(nalgebra::Vector3::zeros(), |m| {
        flu_to_frd(&m.field_flu) / 100.0
    });
    let (press, alt) = n.baro.map_or((0.0, 0.0), |b| {
        (b.pressure_pa / 100.0, b.alt_m + link.ltp.origin.alt_m)
    });
    Some(MavMessage::HIGHRES_IMU(HIGHRES_IMU_DATA {
        time_usec: imu.t_us,
        xacc: a.x as f32,
        yacc: a.y as f32,
        zacc: a.z as f32,
        xgyro: w.x as f32,
        ygyro: w.y as f32,
        zgyro: w.z as f32,
        xmag: m.x as f32,
        ymag: m.y as f32,
        zmag: m.z as f32,
        abs_pressure: press as f32,
        diff_pressure: 0.0,
        pressure_alt: alt as f32,
        temperature: SENSOR_TEMP_CDEG as f32 / 100.0,
        fields_updated: HighresImuUpdatedFlags::all(),
        id: 0,
    }))
}

/// GPS_RAW_INT.cog from a NED velocity: cdeg, UINT16_MAX when too slow to
/// have a course (below 0.2 m/s).
fn course_over_ground(vel_ned: &nalgebra::Vector3<f64>) -> u16 {
    if vel_ned.xy().norm() > 0.2 {
        cdeg_heading(vel_ned.y.atan2(vel_ned.x))
    } else {
        u16::MAX
    }
}

/// GPS_RAW_INT from the GPS model's newest fix.
fn gps_raw(
    link: &Link,
    v: &VehicleStatus,
    g: &crate::sensors::gps::GpsSample,
    off: bool,
) -> MavMessage {
    use crate::sensors::gps::FixType;
    let geo = link.ltp.to_geo(&g.pos_enu);
    let vel = enu_to_ned(&g.vel_enu);
    let gs = (vel.x * vel.x + vel.y * vel.y).sqrt();
    let fix = match g.fix {
        _ if off => GpsFixType::GPS_FIX_TYPE_NO_FIX,
        FixType::NoFix => GpsFixType::GPS_FIX_TYPE_NO_FIX,
        FixType::Fix2d => GpsFixType::GPS_FIX_TYPE_2D_FIX,
        FixType::Fix3d => GpsFixType::GPS_FIX_TYPE_3D_FIX,
    };
    let cm = |m: f64| (m * 100.0).round().clamp(0.0, 65_534.0) as u16;
    let mm = |m: f64| (m * 1000.0).round().clamp(0.0, u32::MAX as f64) as u32;
    MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
        time_usec: v.time_us,
        lat: deg_e7(geo.lat_deg),
        lon: deg_e7(geo.lon_deg),
        alt: (geo.alt_m * 1000.0).round() as i32,
        eph: cm(g.eph),
        epv: cm(g.epv),
        vel: cm(gs),
        cog: course_over_ground(&vel),
        fix_type: fix,
        satellites_visible: if off { 0 } else { g.satellites },
        alt_ellipsoid: (geo.alt_m * 1000.0).round() as i32,
        h_acc: mm(g.eph),
        v_acc: mm(g.epv),
        vel_acc: mm(g.sacc),
        hdg_acc: 0,
        yaw: 0,
    })
}

/// ESTIMATOR_STATUS: what the EKF fuses and its innovation test ratios.
fn estimator_status(v: &VehicleStatus) -> Option<MavMessage> {
    let n = v.nav.as_ref()?;
    let e = &n.est;
    let mut flags = EstimatorStatusFlags::empty();
    if e.converged {
        flags |= EstimatorStatusFlags::ESTIMATOR_ATTITUDE
            | EstimatorStatusFlags::ESTIMATOR_VELOCITY_VERT
            | EstimatorStatusFlags::ESTIMATOR_POS_VERT_ABS;
    }
    if e.converged && e.gps_fusing {
        flags |= EstimatorStatusFlags::ESTIMATOR_VELOCITY_HORIZ
            | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_REL
            | EstimatorStatusFlags::ESTIMATOR_POS_HORIZ_ABS
            | EstimatorStatusFlags::ESTIMATOR_PRED_POS_HORIZ_REL
            | EstimatorStatusFlags::ESTIMATOR_PRED_POS_HORIZ_ABS;
    }
    if e.gps_lost {
        flags |= EstimatorStatusFlags::ESTIMATOR_GPS_GLITCH;
    }
    let r = &n.ratios;
    Some(MavMessage::ESTIMATOR_STATUS(ESTIMATOR_STATUS_DATA {
        time_usec: v.time_us,
        vel_ratio: r.gps_vel as f32,
        pos_horiz_ratio: r.gps_pos_h as f32,
        pos_vert_ratio: r.baro as f32,
        mag_ratio: r.mag as f32,
        hagl_ratio: 0.0,
        tas_ratio: 0.0,
        pos_horiz_accuracy: (n.pos_var.x + n.pos_var.y).sqrt() as f32,
        pos_vert_accuracy: n.pos_var.z.sqrt() as f32,
        flags,
    }))
}

/// Remaining charge in percent for SYS_STATUS and BATTERY_STATUS.
fn battery_pct(b: &BatteryStatus) -> i8 {
    (b.remaining * 100.0).round().clamp(0.0, 100.0) as i8
}

fn deg_e7(d: f64) -> i32 {
    (d * 1e7).round() as i32
}

fn cdeg_heading(yaw_ned: f64) -> u16 {
    let d = yaw_ned.to_degrees().rem_euclid(360.0);
    ((d * 100.0).round() as u32 % 36_000) as u16
}

fn cm_s(v: f64) -> i16 {
    (v * 100.0).round().clamp(i16::MIN as f64, i16::MAX as f64) as i16
}

/// Builds message `id` from the vehicle's published status; `None` if it is
/// not buildable (or, for POSITION_TARGET_LOCAL_NED, while there is no
/// setpoint).
pub fn build(link: &Link, v: &VehicleStatus, id: u32) -> Option<MavMessage> {
    let m = &v.measured;
    let t_ms = time_boot_ms(v);
    Some(match id {
        HEARTBEAT_DATA::ID => identity::heartbeat(link, v),
        HIGHRES_IMU_DATA::ID => highres_imu(link, v)?,
        SCALED_PRESSURE_DATA::ID => {
            let b = v.nav.as_ref()?.baro?;
            MavMessage::SCALED_PRESSURE(SCALED_PRESSURE_DATA {
                time_boot_ms: t_ms,
                press_abs: (b.pressure_pa / 100.0) as f32,
                press_diff: 0.0,
                temperature: SENSOR_TEMP_CDEG,
                temperature_press_diff: 0,
            })
        }
        ESTIMATOR_STATUS_DATA::ID => estimator_status(v)?,
        SYS_STATUS_DATA::ID => {
            // No fence: report "not breached" (the health bit) without
            // claiming one is present; MAVProxy announces a breach otherwise.
            let mut health = (sensors() & !nav_unhealthy(v) & !battery_unhealthy(v))
                | MavSysStatusSensor::MAV_SYS_STATUS_GEOFENCE;
            let present = sensors() | MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            if v.prearm_check {
                health |= MavSysStatusSensor::MAV_SYS_STATUS_PREARM_CHECK;
            }
            MavMessage::SYS_STATUS(SYS_STATUS_DATA {
                onboard_control_sensors_present: present,
                onboard_control_sensors_enabled: present,
                onboard_control_sensors_health: health,
                load: 0,
                voltage_battery: (v.battery.voltage * 1000.0).round().clamp(0.0, 65_534.0) as u16,
                current_battery: (v.battery.current * 100.0)
                    .round()
                    .clamp(-1.0, i16::MAX as f64) as i16,
                drop_rate_comm: 0,
                errors_comm: link.stats.bad_frames.min(u16::MAX as u64) as u16,
                errors_count1: link.stats.dropped_bytes.min(u16::MAX as u64) as u16,
                errors_count2: 0,
                errors_count3: 0,
                errors_count4: 0,
                battery_remaining: battery_pct(&v.battery),
                onboard_control_sensors_present_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_enabled_extended: MavSysStatusSensorExtended::empty(),
                onboard_control_sensors_health_extended: MavSysStatusSensorExtended::empty(),
            })
        }
        EXTENDED_SYS_STATE_DATA::ID => MavMessage::EXTENDED_SYS_STATE(EXTENDED_SYS_STATE_DATA {
            vtol_state: MavVtolState::MAV_VTOL_STATE_UNDEFINED,
            landed_state: match v.landed {
                LandedState::OnGround => MavLandedState::MAV_LANDED_STATE_ON_GROUND,
                LandedState::Takeoff => MavLandedState::MAV_LANDED_STATE_TAKEOFF,
                LandedState::InAir => MavLandedState::MAV_LANDED_STATE_IN_AIR,
                LandedState::Landing => MavLandedState::MAV_LANDED_STATE_LANDING,
            },
        }),
        ATTITUDE_DATA::ID => {
            let e = euler_enu_to_ned(&m.euler);
            let w = rates_flu_to_frd(&m.omega_flu);
            MavMessage::ATTITUDE(ATTITUDE_DATA {
                time_boot_ms: t_ms,
                roll: e.x as f32,
                pitch: e.y as f32,
                yaw: e.z as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
            })
        }
        ATTITUDE_QUATERNION_DATA::ID => {
            let q = quat_ned_frd(&m.euler);
            let w = rates_flu_to_frd(&m.omega_flu);
            MavMessage::ATTITUDE_QUATERNION(ATTITUDE_QUATERNION_DATA {
                time_boot_ms: t_ms,
                q1: q[0] as f32,
                q2: q[1] as f32,
                q3: q[2] as f32,
                q4: q[3] as f32,
                rollspeed: w.x as f32,
                pitchspeed: w.y as f32,
                yawspeed: w.z as f32,
                repr_offset_q: [0.0; 4],
            })
        }
        LOCAL_POSITION_NED_DATA::ID => {
            let p = enu_to_ned(&m.pos_enu);
            let vel = enu_to_ned(&m.vel_enu);
            MavMessage::LOCAL_POSITION_NED(LOCAL_POSITION_NED_DATA {
                time_boot_ms: t_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: vel.x as f32,
                vy: vel.y as f32,
                vz: vel.z as f32,
            })
        }
        GLOBAL_POSITION_INT_DATA::ID => {
            let (g, rel) = global(link, v);
            let vel = enu_to_ned(&m.vel_enu);
            MavMessage::GLOBAL_POSITION_INT(GLOBAL_POSITION_INT_DATA {
                time_boot_ms: t_ms,
                lat: deg_e7(g.lat_deg),
                lon: deg_e7(g.lon_deg),
                alt: (g.alt_m * 1000.0).round() as i32,
                relative_alt: (rel * 1000.0).round() as i32,
                vx: cm_s(vel.x),
                vy: cm_s(vel.y),
                vz: cm_s(vel.z),
                hdg: cdeg_heading(yaw_enu_to_ned(m.euler.z)),
            })
        }
        GPS_RAW_INT_DATA::ID => match v.nav.as_ref().and_then(|n| n.gps.map(|g| (n, g))) {
            Some((n, g)) => gps_raw(link, v, &g, n.gps_off),
            None => {
                let (g, _) = global(link, v);
                let vel = enu_to_ned(&m.vel_enu);
                let gs = (vel.x * vel.x + vel.y * vel.y).sqrt();
                MavMessage::GPS_RAW_INT(GPS_RAW_INT_DATA {
                    time_usec: v.time_us,
                    lat: deg_e7(g.lat_deg),
                    lon: deg_e7(g.lon_deg),
                    alt: (g.alt_m * 1000.0).round() as i32,
                    eph: 80,
                    epv: 120,
                    vel: (gs * 100.0).round().min(65_534.0) as u16,
                    cog: course_over_ground(&vel),
                    fix_type: GpsFixType::GPS_FIX_TYPE_3D_FIX,
                    satellites_visible: 14,
                    alt_ellipsoid: (g.alt_m * 1000.0).round() as i32,
                    h_acc: 500,
                    v_acc: 800,
                    vel_acc: 200,
                    hdg_acc: 0,
                    yaw: 0,
                })
            }
        },
        VFR_HUD_DATA::ID => {
            let (g, _) = global(link, v);
            let vel = enu_to_ned(&m.vel_enu);
            MavMessage::VFR_HUD(VFR_HUD_DATA {
                airspeed: (vel.x * vel.x + vel.y * vel.y).sqrt() as f32,
                groundspeed: (vel.x * vel.x + vel.y * vel.y).sqrt() as f32,
                alt: g.alt_m as f32,
                climb: (-vel.z) as f32,
                heading: (cdeg_heading(yaw_enu_to_ned(m.euler.z)) / 100) as i16,
                throttle: (v.throttle * 100.0).clamp(0.0, 100.0) as u16,
            })
        }
        HOME_POSITION_DATA::ID => {
            let h = v.home;
            let g = link.ltp.to_geo(&h);
            let n = enu_to_ned(&h);
            MavMessage::HOME_POSITION(HOME_POSITION_DATA {
                latitude: deg_e7(g.lat_deg),
                longitude: deg_e7(g.lon_deg),
                altitude: (g.alt_m * 1000.0).round() as i32,
                x: n.x as f32,
                y: n.y as f32,
                z: n.z as f32,
                q: [1.0, 0.0, 0.0, 0.0],
                approach_x: 0.0,
                approach_y: 0.0,
                approach_z: 0.0,
                time_usec: v.time_us,
            })
        }
        BATTERY_STATUS_DATA::ID => {
            let b = &v.battery;
            // Per-cell voltages, mV; unused cells UINT16_MAX.
            let mut cells = [u16::MAX; 10];
            let n = (b.cells as usize).clamp(1, cells.len());
            let cell_mv = (b.voltage * 1000.0 / n as f64).round().clamp(0.0, 65_534.0) as u16;
            cells[..n].fill(cell_mv);
            MavMessage::BATTERY_STATUS(BATTERY_STATUS_DATA {
                current_consumed: b.drawn_mah.round().min(i32::MAX as f64) as i32,
                energy_consumed: -1,
                temperature: i16::MAX,
                voltages: cells,
                current_battery: (b.current * 100.0).round().clamp(-1.0, i16::MAX as f64) as i16,
                id: 0,
                battery_function: MavBatteryFunction::MAV_BATTERY_FUNCTION_ALL,
                mavtype: MavBatteryType::MAV_BATTERY_TYPE_LIPO,
                battery_remaining: battery_pct(b),
                time_remaining: 0,
                charge_state: match b.level {
                    BatteryLevel::Ok => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_OK,
                    BatteryLevel::Low => MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_LOW,
                    BatteryLevel::Critical => {
                        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_CRITICAL
                    }
                    BatteryLevel::Emergency => {
                        MavBatteryChargeState::MAV_BATTERY_CHARGE_STATE_EMERGENCY
                    }
                },
                voltages_ext: [0; 4],
                mode: MavBatteryMode::MAV_BATTERY_MODE_UNKNOWN,
                fault_bitmask: MavBatteryFault::empty(),
            })
        }
        ACTUATOR_OUTPUT_STATUS_DATA::ID => {
            let mut act = [0.0f32; 32];
            for (k, w) in v.rotor_speed.iter().enumerate() {
                act[k] = *w as f32;
            }
            MavMessage::ACTUATOR_OUTPUT_STATUS(ACTUATOR_OUTPUT_STATUS_DATA {
                time_usec: v.time_us,
                active: 4,
                actuator: act,
            })
        }
        SERVO_OUTPUT_RAW_DATA::ID => {
            let max = v.rotor_max;
            let pwm = |k: usize| {
                let w = v.rotor_speed[k];
                (1000.0 + 1000.0 * (w / max).clamp(0.0, 1.0)).round() as u16
            };
            MavMessage::SERVO_OUTPUT_RAW(SERVO_OUTPUT_RAW_DATA {
                time_usec: v.time_us as u32,
                servo1_raw: pwm(0),
                servo2_raw: pwm(1),
                servo3_raw: pwm(2),
                servo4_raw: pwm(3),
                ..Default::default()
            })
        }
        POSITION_TARGET_LOCAL_NED_DATA::ID => {
            let r = v.reference?;
            let p = enu_to_ned(&r.pos_enu);
            let vel = enu_to_ned(&r.vel_enu);
            let a = enu_to_ned(&r.acc_enu);
            MavMessage::POSITION_TARGET_LOCAL_NED(POSITION_TARGET_LOCAL_NED_DATA {
                time_boot_ms: t_ms,
                x: p.x as f32,
                y: p.y as f32,
                z: p.z as f32,
                vx: vel.x as f32,
                vy: vel.y as f32,
                vz: vel.z as f32,
                afx: a.x as f32,
                afy: a.y as f32,
                afz: a.z as f32,
                yaw: yaw_enu_to_ned(r.yaw) as f32,
                yaw_rate: yaw_rate_enu_to_ned(r.yaw_rate) as f32,
                type_mask: PositionTargetTypemask::empty(),
                coordinate_frame: MavFrame::MAV_FRAME_LOCAL_NED,
            })
        }
        MISSION_CURRENT_DATA::ID => link.mission.mission_current(),
        ORBIT_EXECUTION_STATUS_DATA::ID => {
            let o = link.orbit?;
            if v.mode != FlightMode::Orbit {
                return None;
            }
            MavMessage::ORBIT_EXECUTION_STATUS(ORBIT_EXECUTION_STATUS_DATA {
                time_usec: v.time_us,
                radius: o.radius,
                frame: MavFrame::MAV_FRAME_GLOBAL,
                x: o.lat_e7,
                y: o.lon_e7,
                z: o.alt_amsl,
            })
        }
        CURRENT_MODE_DATA::ID => identity::current_mode(v),
        DEBUG_VECT_DATA::ID => {
            let d = enu_to_ned(&v.dist_est);
            MavMessage::DEBUG_VECT(DEBUG_VECT_DATA {
                time_usec: v.time_us,
                x: d.x as f32,
                y: d.y as f32,
                z: d.z as f32,
                name: DIST_EST_NAME.into(),
            })
        }
        _ => return None,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn intervals_follow_mavlink_semantics() {
        let t0 = Duration::from_secs(3);
        let mut s = Streams::new(t0);
        assert_eq!(
            s.interval(ATTITUDE_DATA::ID),
            Some(Duration::from_millis(50))
        );
        s.set_interval(ATTITUDE_DATA::ID, 1_000_000.0, t0).unwrap();
        assert_eq!(s.interval(ATTITUDE_DATA::ID), Some(Duration::from_secs(1)));
        s.set_interval(ATTITUDE_DATA::ID, -1.0, t0).unwrap();
        assert_eq!(s.interval(ATTITUDE_DATA::ID), None);
        s.set_interval(ATTITUDE_DATA::ID, 0.0, t0).unwrap();
        assert_eq!(
            s.interval(ATTITUDE_DATA::ID),
            Some(Duration::from_millis(50))
        );
        assert!(s.set_interval(9999, 0.0, t0).is_err());
        assert!(s.set_interval(ATTITUDE_DATA::ID, -7.0, t0).is_err());
        assert!(
            s.set_interval(ATTITUDE_DATA::ID, 3.0e38, t0).is_err(),
            "no Duration overflow"
        );
        // Due once, then not again until the interval passed.
        assert!(s.due(t0).contains(&ATTITUDE_DATA::ID));
        assert!(!s
            .due(t0 + Duration::from_millis(10))
            .contains(&ATTITUDE_DATA::ID));
        assert!(s
            .due(t0 + Duration::from_millis(51))
            .contains(&ATTITUDE_DATA::ID));
        let mut beat = Streams::with_rates(WALL_RATES, t0);
        beat.set_interval(HEARTBEAT_DATA::ID, 500_000.0, t0)
            .unwrap();
        assert_eq!(
            beat.interval(HEARTBEAT_DATA::ID),
            Some(Duration::from_millis(500))
        );
    }

    #[test]
    fn every_message_built_can_be_given_an_interval() {
        let now = std::time::Instant::now();
        let home = Geo {
            lat_deg: 47.397742,
            lon_deg: 8.545594,
            alt_m: 488.0,
        };
        let link = Link::new(
            super::super::Identity::new(1, super::super::Autopilot::Px4),
            home,
            now,
        );
        let mut v = crate::flight::Vehicle::new(
            crate::params::Params::default(),
            crate::control::ControllerKind::DEFAULT,
        )
        .unwrap();
        for _ in 0..300 {
            let _ = v.step(true);
        }
        let mut streams = Streams::new(Duration::ZERO);
        let mut beat = Streams::with_rates(WALL_RATES, Duration::ZERO);
        let mut built = 0;
        for id in 0..=u16::MAX as u32 {
            if build(&link, v.status(), id).is_some() {
                built += 1;
                assert!(
                    Streams::is_streamable(id),
                    "message {id} is built but not streamable"
                );
                let table = if WALL_RATES.iter().any(|(i, _)| *i == id) {
                    &mut beat
                } else {
                    &mut streams
                };
                table.set_interval(id, 200_000.0, Duration::ZERO).unwrap();
            }
        }
        assert!(built >= 15, "only {built} messages built");
    }
}
