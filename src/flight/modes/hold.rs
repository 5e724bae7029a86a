//! Hold (AUTO.LOITER) and Position (hold in place without sticks): brake to
//! the generator's stop point and stay there; a goto retargets the hold
//! point. Physics rate, world ENU, m.

use super::Behaviour;
use crate::flight::commander::{Commander, Inputs};

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    enter,
    step,
    landing: |_| false,
};

fn enter(c: &mut Commander) {
    let sp = c.gen.stop_point();
    c.gen.set_target(sp);
}

fn step(c: &mut Commander, _inp: &Inputs, dt: f64) {
    c.last_ref = Some(c.gen.step(dt));
}
