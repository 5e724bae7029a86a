//! Closed-loop flights of the PX4-style PID baseline on the paper's
//! scenarios (headless, fixed sim duration; never timed on the wall clock).

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly, FlightReport, FlyOptions};
use quadsitl::scenario::Scenario;

fn fly_pid(name: &str) -> FlightReport {
    let sc = Scenario::load(name).unwrap();
    let opt = FlyOptions {
        controller: ControllerKind::Pid,
        ..Default::default()
    };
    fly(&sc, &opt, None).unwrap()
}

#[test]
fn pid_hover_settles_within_5_cm_of_the_set_point() {
    let r = fly_pid("hover");
    assert!(r.ok, "{:?}", r.failure);
    // After the 10 s transient the whole flight stays within 5 cm of (0, 1, 2).
    assert!(r.pos_max_m.unwrap() < 0.05, "max error {:?}", r.pos_max_m);
    assert!(r.settle_s.unwrap() < 10.0, "settling {:?}", r.settle_s);
}

#[test]
fn pid_flies_the_sinusoid_without_shock() {
    let r = fly_pid("sinusoid-noshock");
    assert!(r.ok, "{:?}", r.failure);
    assert!(r.pos_max_m.unwrap() < 0.1, "{:?}", r.pos_max_m);
}

#[test]
fn pid_flies_the_noisy_circle() {
    let r = fly_pid("circle");
    assert!(r.ok, "{:?}", r.failure);
    assert!(r.pos_max_m.unwrap() < 0.2, "{:?}", r.pos_max_m);
}
