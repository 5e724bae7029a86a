//! Land (AUTO.LAND): descend at `MPC_LAND_SPEED` over the stop point until
//! the commander's land detector declares touchdown (motors off, the
//! auto-disarm timer). Physics rate, world ENU, m, m/s.

use nalgebra::Vector2;

use super::Behaviour;
use crate::flight::commander::{Commander, Inputs};

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    enter,
    step: descend,
    landing: |_| true,
};

fn enter(c: &mut Commander) {
    let sp = c.gen.stop_point();
    c.gen
        .set_target_descend(Vector2::new(sp.x, sp.y), -c.cfg.land_speed);
}

/// The descent shared with RTL's last phase; the reference keeps going
/// down through the ground, so the controller lowers the thrust once the
/// vehicle stands, which is what the land detector looks for.
pub(super) fn descend(c: &mut Commander, _inp: &Inputs, dt: f64) {
    c.last_ref = Some(c.gen.step(dt));
}
