//! Return to launch (AUTO.RTL): climb to `RTL_RETURN_ALT` above home (or
//! stay higher), fly home at the cruise speed, then land there as Land does.
//! Physics rate, world ENU, m.

use nalgebra::{Vector2, Vector3};

use super::{land, Behaviour};
use crate::flight::commander::{Commander, Inputs, RtlPhase, Severity};
use crate::msg::Reference;

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    enter,
    step,
    landing: |c| c.rtl == RtlPhase::Descend,
};

fn enter(c: &mut Commander) {
    let sp = c.gen.stop_point();
    let z = sp.z.max(c.home.z + c.cfg.rtl_alt);
    c.gen.set_target(Vector3::new(sp.x, sp.y, z));
}

fn step(c: &mut Commander, inp: &Inputs, dt: f64) -> Option<Reference> {
    match c.rtl {
        RtlPhase::Climb => {
            let r = c.gen.step(dt);
            if c.gen.settled(0.2) {
                c.rtl = RtlPhase::Return;
                let z = c.gen.target().z;
                c.gen.set_target(Vector3::new(c.home.x, c.home.y, z));
            }
            Some(r)
        }
        RtlPhase::Return => {
            let r = c.gen.step(dt);
            let e = c.gen.pos() - c.gen.target();
            if (e.x * e.x + e.y * e.y).sqrt() < c.cfg.acc_rad && c.gen.vel().norm() < 0.2 {
                c.rtl = RtlPhase::Descend;
                c.apply_limits();
                c.gen
                    .set_target_descend(Vector2::new(c.home.x, c.home.y), -c.cfg.land_speed);
                c.event(Severity::Info, "RTL: landing at home");
            }
            Some(r)
        }
        RtlPhase::Descend => land::descend(c, inp, dt),
    }
}
