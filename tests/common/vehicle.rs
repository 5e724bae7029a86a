//! The in-process vehicle of the headless tests (`flight::Vehicle`, the
//! real plant, no link): stepping, waiting for the estimator, and getting
//! airborne, shared by the tests that fly one.

use quadsitl::control::ControllerKind;
use quadsitl::flight::source::{OffboardSource, Setpoint};
use quadsitl::flight::{Command, FlightMode, Source, Vehicle};
use quadsitl::params::Params;

/// Steps `v` for `secs` of sim time; `each` runs every 50 steps (20 Hz, as
/// clients send sticks and setpoints) with the time since the start, s.
pub fn fly(v: &mut Vehicle, secs: f64, mut each: impl FnMut(&mut Vehicle, f64)) {
    let _cpu = super::background();
    let n = (secs / v.dt()).round() as usize;
    for k in 0..n {
        if k % 50 == 0 {
            each(v, k as f64 * v.dt());
        }
        v.step(true).expect("no fault");
    }
}

/// A disarmed vehicle of controller `kind` on the ground whose estimator
/// (if any) has converged: the pre-arm check a ground station waits for.
pub fn ready(kind: ControllerKind, p: Params) -> Vehicle {
    let mut v = Vehicle::new(p, kind).unwrap();
    for _ in 0..60_000 {
        if v.nav_ok() {
            break;
        }
        v.step(true).expect("no fault");
    }
    assert!(v.nav_ok(), "the estimator converges on the ground");
    v
}

/// [`ready`], armed, told to take off to `alt` m and flown for 8 s (a
/// takeoff of up to about 6 m is over by then: Hold).
pub fn airborne(kind: ControllerKind, p: Params, alt: f64) -> Vehicle {
    let mut v = ready(kind, p);
    v.command(Command::Arm { force: false }, true).unwrap();
    v.command(Command::Takeoff { alt_rel: Some(alt) }, true)
        .unwrap();
    fly(&mut v, 8.0, |_, _| {});
    v
}

/// Plugs an offboard source holding `sp` and switches to Offboard, as a
/// client's first setpoints and DO_SET_MODE do.
pub fn offboard(v: &mut Vehicle, sp: Setpoint) {
    let mut src = OffboardSource::from_state();
    src.set(sp);
    v.plug(Source::Offboard(src));
    v.command(Command::SetMode(FlightMode::Offboard), true)
        .unwrap();
}

/// The commander's events since the last call, as the STATUSTEXTs they
/// become.
pub fn texts(v: &mut Vehicle) -> Vec<String> {
    v.commander
        .take_events()
        .into_iter()
        .map(|e| e.text)
        .collect()
}
