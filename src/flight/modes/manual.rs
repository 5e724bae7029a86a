//! Position (POSCTL) and Altitude (ALTCTL): the stick-driven modes. With
//! live sticks they fly [`crate::flight::sticks::Manual`]'s reference; in
//! Position mode without sticks the vehicle holds as in Hold (a goto still
//! retargets it). On the ground, a vehicle descending on the sticks counts
//! as landed (motors off, auto-disarm timer); throttle above centre lifts
//! it off again. Physics rate, world ENU, SI units.

use super::{hold, Behaviour};
use crate::flight::commander::{Commander, Inputs};

pub(super) const POSITION: Behaviour = Behaviour {
    enter,
    step: position,
    landing: |_| false,
};

pub(super) const ALTITUDE: Behaviour = Behaviour {
    enter,
    step: altitude,
    landing: |_| false,
};

fn enter(c: &mut Commander) {
    // Start from the vehicle, and keep the hold point ready for when the
    // sticks are not there.
    c.manual.restart();
    (hold::BEHAVIOUR.enter)(c);
}

fn position(c: &mut Commander, inp: &Inputs, dt: f64) {
    let Some(s) = c.manual.live(inp.t) else {
        c.manual.restart();
        return (hold::BEHAVIOUR.step)(c, inp, dt);
    };
    if landed(c, inp) {
        return;
    }
    let r = c.manual.position(Some(s), inp.state, dt);
    // The generator follows, so that a later Hold starts from here.
    c.gen.reset(r.pos_enu, r.vel_enu, r.yaw);
    c.last_ref = Some(r);
}

fn altitude(c: &mut Commander, inp: &Inputs, dt: f64) {
    if landed(c, inp) {
        return;
    }
    let s = c.manual.live(inp.t);
    let r = c.manual.altitude(s, inp.state, dt);
    c.gen.reset(r.pos_enu, r.vel_enu, r.yaw);
    c.last_ref = Some(r);
}

/// On the ground the sticks fly nothing until they ask for a climb (the
/// commander's lift-off); the land detector decides the touchdown
/// ([`Commander::touch_down`] keeps the manual mode).
fn landed(c: &mut Commander, _inp: &Inputs) -> bool {
    !c.in_air
}
