//! Return to launch (AUTO.RTL): climb to `RTL_RETURN_ALT` above home (or
//! stay higher), fly to the nearest of home and the rally points (PX4's
//! RTL_TYPE 0 with rally points, simplified: the nearest, horizontally) at
//! the cruise speed, then land there as Land does. Physics rate, world ENU, m.

use nalgebra::{Vector2, Vector3};

use super::{land, Behaviour};
use crate::flight::commander::{Commander, Inputs, RtlPhase, Severity};
use crate::mission::fence::rtl_destination;

/// Where this RTL lands (chosen on entry).
fn dest(c: &Commander) -> Vector3<f64> {
    c.geofence.rtl_dest.unwrap_or(c.home)
}

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    enter,
    step,
    landing: |c| c.rtl == RtlPhase::Descend,
};

fn enter(c: &mut Commander) {
    let sp = c.gen.stop_point();
    let (dest, _) = rtl_destination(sp, c.home, &c.geofence.rally);
    c.geofence.rtl_dest = Some(dest);
    let z = sp.z.max(c.home.z + c.cfg.rtl_alt);
    c.gen.set_target(Vector3::new(sp.x, sp.y, z));
}

fn step(c: &mut Commander, inp: &Inputs, dt: f64) {
    match c.rtl {
        RtlPhase::Climb => {
            c.last_ref = Some(c.gen.step(dt));
            if c.gen.settled(0.2) {
                c.rtl = RtlPhase::Return;
                let z = c.gen.target().z;
                let d = dest(c);
                c.gen.set_target(Vector3::new(d.x, d.y, z));
            }
        }
        RtlPhase::Return => {
            c.last_ref = Some(c.gen.step(dt));
            let e = c.gen.pos() - c.gen.target();
            if (e.x * e.x + e.y * e.y).sqrt() < c.cfg.acc_rad && c.gen.vel().norm() < 0.2 {
                c.rtl = RtlPhase::Descend;
                c.apply_limits();
                let d = dest(c);
                c.gen
                    .set_target_descend(Vector2::new(d.x, d.y), -c.cfg.land_speed);
                let (_, which) = rtl_destination(d, c.home, &c.geofence.rally);
                let text = match which {
                    Some(i) => format!("RTL: landing at rally point {i}"),
                    None => "RTL: landing at home".to_string(),
                };
                c.event(Severity::Info, text);
            }
        }
        RtlPhase::Descend => land::descend(c, inp, dt),
    }
}
