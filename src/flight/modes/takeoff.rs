//! Takeoff (AUTO.TAKEOFF): climb straight up to the takeoff height above
//! home, then Hold there. Physics rate, world ENU, m.

use super::{Behaviour, FlightMode};
use crate::flight::commander::{Commander, Inputs, Severity};

/// Takeoff is complete within this height of the target, m.
const TAKEOFF_TOL: f64 = 0.15;

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    // Entered through `Commander::start_takeoff`, which sets the target.
    enter: |_| {},
    step,
    landing: |_| false,
};

fn step(c: &mut Commander, inp: &Inputs, dt: f64) {
    c.last_ref = Some(c.gen.step(dt));
    if c.gen.settled(0.05) && (inp.state.pos_enu.z - c.takeoff_target.z).abs() < TAKEOFF_TOL {
        c.event(Severity::Info, "Takeoff complete");
        c.enter(FlightMode::Hold);
        // Hold at the takeoff altitude itself, not at the point where the
        // reference was declared close enough.
        c.gen.set_target(c.takeoff_target);
    }
}
