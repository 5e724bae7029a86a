//! `ok` means it flew (SPEC §10): a failed motor that never lifts off, a
//! flip, and the control-effort metrics on flights whose answer is known.

use quadsitl::control::ControllerKind;
use quadsitl::fly::{fly, FlightReport, FlyOptions};
use quadsitl::scenario::Scenario;

fn run(scenario: &str, kind: ControllerKind, overrides: &[(&str, f64)]) -> FlightReport {
    let sc = Scenario::load(scenario).unwrap();
    let opt = FlyOptions {
        controller: kind,
        overrides: overrides.iter().map(|(n, v)| (n.to_string(), *v)).collect(),
        ..Default::default()
    };
    fly(&sc, &opt, None).unwrap()
}

#[test]
fn a_vehicle_that_never_leaves_the_ground_is_not_ok() {
    // Given motor 1 failed before take-off, the hover step cannot lift off:
    // the flight is not ok and says why, whatever the controller.
    for kind in ControllerKind::ALL {
        let r = run("hover", *kind, &[("SIM_MOT_FAIL", 1.0)]);
        assert!(!r.airborne, "{kind}: airborne with a failed motor");
        assert!(!r.ok, "{kind}: ok on the ground");
        let why = r.failure.unwrap_or_default();
        assert!(
            why.contains("never left the ground") || why.contains("crash"),
            "{kind}: {why}"
        );
    }
    let r = run("hover", ControllerKind::Pid, &[]);
    assert!(r.ok && r.airborne, "{:?}", r.failure);
}

#[test]
fn a_flip_is_a_failure() {
    // A shove of 5 N·m about x for 50 ms on a hovering vehicle turns it
    // over (the PID recovers upright and flies on): the report says flipped.
    let r = run(
        "hover",
        ControllerKind::Pid,
        &[
            ("SIM_SHOVE_T", 12.0),
            ("SIM_SHOVE_MX", 5.0),
            ("SIM_SHOVE_DUR", 0.05),
        ],
    );
    assert!(r.tilt_max_deg > 90.0, "tilt {}", r.tilt_max_deg);
    assert!(!r.ok);
    let why = r.failure.unwrap_or_default();
    assert!(why.contains("flipped"), "{why}");
}

#[test]
fn a_steady_hover_has_no_chatter_and_little_variation() {
    // PID holding the hover set point without noise: the rotor commands are
    // constant after the transient, so both effort metrics are near zero.
    let r = run("hover", ControllerKind::Pid, &[]);
    let hf = r.rotor_hf_rms_rad_s.unwrap();
    let tv = r.rotor_tv_rad_s2.unwrap();
    assert!(hf < 0.1, "hf rms {hf}");
    assert!(tv < 10.0, "total variation {tv}");
    // Noise makes the commands move: both metrics see it.
    let n = run("hover", ControllerKind::Pid, &[("SIM_NOISE_VAR", 0.001)]);
    assert!(n.rotor_hf_rms_rad_s.unwrap() > 10.0 * hf.max(1e-3));
    assert!(n.rotor_tv_rad_s2.unwrap() > 10.0 * tv.max(1e-3));
}
