//! Offboard: SET_POSITION_TARGET_LOCAL_NED / SET_POSITION_TARGET_GLOBAL_INT
//! honouring `type_mask` (position, velocity, acceleration feed-forward,
//! yaw, yaw rate), converted to ENU and handed to the commander's offboard
//! [`OffboardSource`], which smooths the 20 Hz samples into a continuous
//! reference. The first sample plugs the source in (so OFFBOARD can be
//! entered: MAVSDK sends a setpoint before `start()`); when no sample has
//! arrived for [`STREAM_TIMEOUT`] of wall time the source is removed and the
//! commander falls back to Hold. POSITION_TARGET_LOCAL_NED (streams) echoes
//! the reference the controller tracks.
//!
//! Frames: LOCAL_NED (1, origin home) and LOCAL_OFFSET_NED (7, offsets from
//! the current position); GLOBAL_INT (5, AMSL), GLOBAL_RELATIVE_ALT_INT (6)
//! and GLOBAL_TERRAIN_ALT_INT (11, taken as relative: the ground is flat).
//! A sample in another frame is dropped with one STATUSTEXT.
//!
//! SET_ATTITUDE_TARGET (PX4 semantics): the quaternion (NED/FRD) unless
//! ATTITUDE_IGNORE, else the body rates (FRD, rad/s); the thrust is the
//! normalised `thrust` (0..1), or −`thrust_body[2]` with THRUST_BODY_SET;
//! THROTTLE_IGNORE keeps the last attitude sample's thrust. It feeds the
//! same source and stream timeout as the position targets.

use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    AttitudeTargetTypemask, MavFrame, MavSeverity, PositionTargetTypemask,
    SET_ATTITUDE_TARGET_DATA, SET_POSITION_TARGET_GLOBAL_INT_DATA,
    SET_POSITION_TARGET_LOCAL_NED_DATA,
};
use nalgebra::Vector3;

use super::{Ctx, Link, Sender};
use crate::flight::source::{AttSetpoint, OffboardSource, Setpoint, Source, SourceKind};
use crate::frames::{
    euler_enu_from_quat_ned, ned_to_enu, rates_flu_to_frd, yaw_ned_to_enu, yaw_rate_ned_to_enu, Geo,
};

/// The stream counts as stopped after this much wall time without a sample.
pub const STREAM_TIMEOUT: Duration = Duration::from_millis(500);

/// Offboard state of the link.
#[derive(Debug, Default)]
pub struct OffboardLink {
    last_sample: Option<Instant>,
    /// A frame we refused was already reported.
    warned_frame: bool,
    /// Samples received.
    pub samples: u64,
}

impl OffboardLink {
    pub fn next_due(&self) -> Option<Instant> {
        self.last_sample.map(|t| t + STREAM_TIMEOUT)
    }
}

const fn ignore(m: PositionTargetTypemask, bits: PositionTargetTypemask) -> bool {
    m.bits() & bits.bits() == bits.bits()
}

/// The components of a sample that `type_mask` does not ignore (NED in).
fn components(
    mask: PositionTargetTypemask,
    pos: Option<Vector3<f64>>,
    vel: [f32; 3],
    acc: [f32; 3],
    yaw: f32,
    yaw_rate: f32,
) -> Setpoint {
    use PositionTargetTypemask as M;
    let v3 = |a: [f32; 3]| {
        let v = Vector3::new(a[0] as f64, a[1] as f64, a[2] as f64);
        v.iter().all(|x| x.is_finite()).then(|| ned_to_enu(&v))
    };
    let vel_ignored = ignore(mask, M::POSITION_TARGET_TYPEMASK_VX_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_VY_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_VZ_IGNORE);
    let acc_ignored = ignore(mask, M::POSITION_TARGET_TYPEMASK_AX_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_AY_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_AZ_IGNORE);
    // Force setpoints are not supported; FORCE_SET makes afx..afz forces.
    let force = ignore(mask, M::POSITION_TARGET_TYPEMASK_FORCE_SET);
    Setpoint {
        pos,
        vel: if vel_ignored { None } else { v3(vel) },
        acc: if acc_ignored || force { None } else { v3(acc) },
        yaw: (!ignore(mask, M::POSITION_TARGET_TYPEMASK_YAW_IGNORE) && yaw.is_finite())
            .then(|| yaw_ned_to_enu(yaw as f64)),
        yaw_rate: (!ignore(mask, M::POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
            && yaw_rate.is_finite())
        .then(|| yaw_rate_ned_to_enu(yaw_rate as f64)),
        att: None,
    }
}

fn pos_ignored(mask: PositionTargetTypemask) -> bool {
    use PositionTargetTypemask as M;
    ignore(mask, M::POSITION_TARGET_TYPEMASK_X_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_Y_IGNORE)
        && ignore(mask, M::POSITION_TARGET_TYPEMASK_Z_IGNORE)
}

pub fn handle_set_position_target_local_ned(
    link: &mut Link,
    ctx: &mut Ctx,
    _s: &Sender,
    m: &SET_POSITION_TARGET_LOCAL_NED_DATA,
) {
    let p = Vector3::new(m.x as f64, m.y as f64, m.z as f64);
    let pos = if pos_ignored(m.type_mask) || !p.iter().all(|x| x.is_finite()) {
        None
    } else {
        match m.coordinate_frame {
            MavFrame::MAV_FRAME_LOCAL_NED => Some(ned_to_enu(&p)),
            MavFrame::MAV_FRAME_LOCAL_OFFSET_NED => {
                Some(ctx.vehicle.status().measured.pos_enu + ned_to_enu(&p))
            }
            f => return bad_frame(link, ctx, f),
        }
    };
    let sp = components(
        m.type_mask,
        pos,
        [m.vx, m.vy, m.vz],
        [m.afx, m.afy, m.afz],
        m.yaw,
        m.yaw_rate,
    );
    accept(link, ctx, sp);
}

pub fn handle_set_position_target_global_int(
    link: &mut Link,
    ctx: &mut Ctx,
    _s: &Sender,
    m: &SET_POSITION_TARGET_GLOBAL_INT_DATA,
) {
    let relative = match m.coordinate_frame {
        MavFrame::MAV_FRAME_GLOBAL_INT | MavFrame::MAV_FRAME_GLOBAL => false,
        MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
        | MavFrame::MAV_FRAME_GLOBAL_RELATIVE_ALT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
        | MavFrame::MAV_FRAME_GLOBAL_TERRAIN_ALT => true,
        f => return bad_frame(link, ctx, f),
    };
    let pos = if pos_ignored(m.type_mask) || !m.alt.is_finite() {
        None
    } else {
        let home_amsl = link.ltp.origin.alt_m + ctx.vehicle.status().home.z;
        let g = Geo {
            lat_deg: m.lat_int as f64 * 1e-7,
            lon_deg: m.lon_int as f64 * 1e-7,
            alt_m: if relative {
                home_amsl + m.alt as f64
            } else {
                m.alt as f64
            },
        };
        if !g.is_valid() {
            return;
        }
        Some(link.ltp.to_enu(&g))
    };
    let sp = components(
        m.type_mask,
        pos,
        [m.vx, m.vy, m.vz],
        [m.afx, m.afy, m.afz],
        m.yaw,
        m.yaw_rate,
    );
    accept(link, ctx, sp);
}

pub fn handle_set_attitude_target(
    link: &mut Link,
    ctx: &mut Ctx,
    _s: &Sender,
    m: &SET_ATTITUDE_TARGET_DATA,
) {
    use AttitudeTargetTypemask as M;
    let mask = m.type_mask;
    let euler = if mask.contains(M::ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE) {
        None
    } else {
        match euler_enu_from_quat_ned(&m.q.map(f64::from)) {
            Some(e) => Some(e),
            // Not a rotation (zero or not finite): nothing to fly.
            None => return,
        }
    };
    // Ignored rate components are zero (PX4 holds them at zero too).
    let rate = |v: f32, bit: M| {
        if mask.contains(bit) || !v.is_finite() {
            0.0
        } else {
            v as f64
        }
    };
    let rates_frd = Vector3::new(
        rate(
            m.body_roll_rate,
            M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
        ),
        rate(
            m.body_pitch_rate,
            M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
        ),
        rate(
            m.body_yaw_rate,
            M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
        ),
    );
    let all_rates_ignored = mask.contains(
        M::ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE
            | M::ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE
            | M::ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
    );
    if euler.is_none() && all_rates_ignored {
        return;
    }
    let last_thrust = ctx
        .vehicle
        .commander
        .offboard_mut()
        .and_then(|s| s.setpoint().att)
        .map(|a| a.thrust);
    let thrust = if mask.contains(M::ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE) {
        match last_thrust {
            Some(t) => t,
            None => return,
        }
    } else if mask.contains(M::ATTITUDE_TARGET_TYPEMASK_THRUST_BODY_SET) {
        -m.thrust_body[2] as f64
    } else {
        m.thrust as f64
    };
    if !thrust.is_finite() {
        return;
    }
    let sp = Setpoint {
        att: Some(AttSetpoint {
            euler,
            // FRD → FLU is its own inverse.
            rates: rates_flu_to_frd(&rates_frd),
            thrust: thrust.clamp(0.0, 1.0),
        }),
        ..Default::default()
    };
    accept(link, ctx, sp);
}

fn bad_frame(link: &mut Link, ctx: &mut Ctx, f: MavFrame) {
    if !link.offboard.warned_frame {
        link.offboard.warned_frame = true;
        link.statustext(
            ctx,
            MavSeverity::MAV_SEVERITY_WARNING,
            &format!("Offboard setpoint ignored: frame {f:?} not supported"),
        );
    }
}

fn accept(link: &mut Link, ctx: &mut Ctx, sp: Setpoint) {
    if sp.is_empty() {
        return;
    }
    link.offboard.last_sample = Some(ctx.now);
    link.offboard.samples += 1;
    let c = &mut ctx.vehicle.commander;
    if let Some(src) = c.offboard_mut() {
        src.set(sp);
        return;
    }
    let mut src = OffboardSource::from_state();
    src.set(sp);
    ctx.vehicle.plug(Source::Offboard(src));
}

/// Drops the source when the stream stopped (the commander then holds).
pub fn tick(link: &mut Link, ctx: &mut Ctx) {
    if let Some(t) = link.offboard.last_sample {
        if ctx.now.duration_since(t) >= STREAM_TIMEOUT {
            link.offboard.last_sample = None;
            ctx.vehicle.unplug(SourceKind::Offboard);
        }
    }
}
