//! MANUAL_CONTROL (QGC's virtual joystick, a joystick through QGC, MAVSDK's
//! `manual_control` plugin) and FOLLOW_TARGET (MAVSDK's `follow_me`, QGC's
//! follow-me): each sample goes to the commander as it arrives, stamped with
//! sim time there; the stick-driven modes and the RC-loss failsafe
//! (`COM_RC_LOSS_T`) judge their age, as does Follow Me (its target-lost
//! timeout). FOLLOW_TARGET positions are WGS-84 with AMSL altitude, its
//! velocity NED (used when finite); a target more than 10 km from home is
//! ignored.

use mavlink::dialects::common::{FOLLOW_TARGET_DATA, MANUAL_CONTROL_DATA};
use nalgebra::Vector3;

use super::{Ctx, Link, Sender};
use crate::flight::sticks::Sticks;
use crate::flight::Command;
use crate::frames::{ned_to_enu, Geo};

/// Farthest followed target accepted, m from home.
const FOLLOW_MAX_M: f64 = 10_000.0;

pub fn handle_manual_control(
    _link: &mut Link,
    ctx: &mut Ctx,
    _s: &Sender,
    m: &MANUAL_CONTROL_DATA,
) {
    // Out-of-range axes are clamped; a sample marking an axis invalid is
    // not a stick position (and does not keep the sticks alive).
    let Some(s) = Sticks::from_mavlink(m.x, m.y, m.z, m.r) else {
        return;
    };
    // Storing a sample is never refused.
    let _ = ctx.vehicle.command(Command::Sticks(s), true);
}

pub fn handle_follow_target(link: &mut Link, ctx: &mut Ctx, _s: &Sender, m: &FOLLOW_TARGET_DATA) {
    let g = Geo {
        lat_deg: m.lat as f64 * 1e-7,
        lon_deg: m.lon as f64 * 1e-7,
        alt_m: m.alt as f64,
    };
    if !(g.lat_deg.abs() <= 90.0 && g.lon_deg.abs() <= 180.0 && g.alt_m.is_finite())
        || (m.lat == 0 && m.lon == 0)
    {
        return;
    }
    let pos = link.ltp.to_enu(&g);
    // A target across the country is a bad fix, not something to fly to
    // (the goto limit).
    if (pos - ctx.vehicle.status().home).norm() > FOLLOW_MAX_M {
        return;
    }
    let v = Vector3::new(m.vel[0] as f64, m.vel[1] as f64, m.vel[2] as f64);
    let vel = v.iter().all(|x| x.is_finite()).then(|| ned_to_enu(&v));
    let _ = ctx
        .vehicle
        .command(Command::FollowTarget { pos, vel }, true);
}
