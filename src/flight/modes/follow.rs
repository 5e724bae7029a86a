//! The modes that follow a setpoint source (Mission, Offboard, Orbit,
//! Scenario): poll the source the mode table names, fly its reference, and
//! hand over to Land, RTL or Hold when the source says so. Physics rate,
//! world ENU, SI units.

use super::{Behaviour, FlightMode};
use crate::flight::commander::{Commander, Inputs};
use crate::flight::source::SourceTarget;

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    // The source makes its own reference; the generator is kept on it.
    enter: |_| {},
    step,
    landing: |_| false,
};

fn step(c: &mut Commander, inp: &Inputs, dt: f64) {
    let target = match c.mode.info().source {
        Some(k) => c.sources.target(k, inp.t, dt, inp.state),
        None => SourceTarget::Hold,
    };
    match target {
        SourceTarget::Reference(r) => {
            // Keep the generator on the reference so that a later hand-over
            // to Hold starts from where the vehicle is.
            c.gen.reset(r.pos_enu, r.vel_enu, r.yaw);
            c.last_ref = Some(*r);
        }
        SourceTarget::Land => {
            c.enter(FlightMode::Land);
            c.last_ref = Some(c.gen.step(dt));
        }
        SourceTarget::Rtl => {
            c.enter(FlightMode::Rtl);
            c.last_ref = Some(c.gen.step(dt));
        }
        SourceTarget::Hold => {
            c.enter(FlightMode::Hold);
            c.last_ref = Some(c.gen.step(dt));
        }
        // Motors off: the commander has set `last_ref` to `None`.
        SourceTarget::Landed => c.touch_down(inp),
    }
}
