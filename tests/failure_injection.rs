//! MAV_CMD_INJECT_FAILURE over loopback UDP, as PX4 SITL answers it:
//! refused while `SYS_FAILURE_EN` is 0, UNSUPPORTED with a reason for what
//! is not simulated, and an accepted GPS-off that the estimator notices and
//! the GPS-loss failsafe lands on; then a motor-off at the sim level.

mod common;

use std::time::Duration;

use common::*;
use mavlink::dialects::common::*;
use quadsitl::control::ControllerKind;
use quadsitl::flight::{Command, FlightMode, Vehicle};
use quadsitl::params::Params;
use quadsitl::sim::failure::{kind, unit};

fn inject(c: &mut Client, unit: u32, kind: u32, instance: f32) -> MavResult {
    c.command_long(
        MavCmd::MAV_CMD_INJECT_FAILURE,
        [unit as f32, kind as f32, instance, 0.0, 0.0, 0.0, 0.0],
    )
    .result
}

fn set_int(c: &mut Client, name: &str, v: i32) {
    c.send(&MavMessage::PARAM_SET(PARAM_SET_DATA {
        param_value: f32::from_bits(v as u32),
        target_system: 1,
        target_component: 1,
        param_id: name.into(),
        param_type: MavParamType::MAV_PARAM_TYPE_INT32,
    }));
}

#[test]
fn injection_is_gated_unsupported_says_why_and_gps_off_lands() {
    let mut p = Params::default();
    p.set("SIM_SENSORS", 1.0).unwrap();
    let (h, addr) = start_with(5.0, p);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    // Given SYS_FAILURE_EN 0 (the default): denied, saying why.
    assert_eq!(
        inject(&mut c, unit::GPS, kind::OFF, 0.0),
        MavResult::MAV_RESULT_DENIED
    );
    c.pump(Duration::from_millis(100));
    assert!(
        c.texts().iter().any(|t| t.contains("SYS_FAILURE_EN is 0")),
        "{:?}",
        c.texts()
    );
    set_int(&mut c, "SYS_FAILURE_EN", 1);
    assert!(wait_status(&h, &mut c, Duration::from_secs(2), |_| true));
    c.pump(Duration::from_millis(200));
    // What is not simulated is UNSUPPORTED, with the reason.
    for (u, k) in [
        (unit::BATTERY, kind::OFF),
        (unit::GPS, 4),
        (unit::RC_SIGNAL, kind::OFF),
    ] {
        assert_eq!(inject(&mut c, u, k, 0.0), MavResult::MAV_RESULT_UNSUPPORTED);
    }
    c.pump(Duration::from_millis(100));
    assert!(
        c.texts()
            .iter()
            .any(|t| t.contains("GPS wrong not simulated")),
        "{:?}",
        c.texts()
    );
    // Fly: wait for the estimator, arm, take off.
    let mut armed = false;
    for _ in 0..50 {
        let a = c.command_long(
            MavCmd::MAV_CMD_COMPONENT_ARM_DISARM,
            [1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        );
        if a.result == MavResult::MAV_RESULT_ACCEPTED {
            armed = true;
            break;
        }
        c.pump(Duration::from_millis(200));
    }
    assert!(armed, "never armable: {:?}", c.texts());
    let a = c.command_long(MavCmd::MAV_CMD_NAV_TAKEOFF, [f32::NAN; 7]);
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    assert!(wait_status(&h, &mut c, Duration::from_secs(6), |s| {
        s.mode == Some(FlightMode::Hold) && s.in_air
    }));
    // When the GPS is switched off
    assert_eq!(
        inject(&mut c, unit::GPS, kind::OFF, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // Then the estimator loses it, the failsafe lands and the vehicle
    // disarms on the ground.
    assert!(wait_status(&h, &mut c, Duration::from_secs(3), |s| {
        s.mode == Some(FlightMode::Land)
    }));
    assert!(wait_status(&h, &mut c, Duration::from_secs(6), |s| !s.armed));
    c.pump(Duration::from_millis(200));
    let texts = c.texts();
    for want in [
        "Failure injected: GPS off",
        "Failsafe: GPS lost, Land",
        "Landed, disarmed",
    ] {
        assert!(texts.iter().any(|t| t == want), "{want}: {texts:?}");
    }
    h.stop();
}

#[test]
fn a_motor_off_in_flight_brings_the_vehicle_down() {
    let mut p = Params::default();
    // The paper's measurement: no sensor models, so (last check) their
    // faults are refused.
    p.set("SIM_SENSORS", 0.0).unwrap();
    p.set("SYS_FAILURE_EN", 1.0).unwrap();
    let mut v = Vehicle::new(p, ControllerKind::ALL[0]).unwrap();
    let fly = |v: &mut Vehicle, s: f64| {
        for _ in 0..(s / v.dt()) as usize {
            let _ = v.step(true);
        }
    };
    v.command(Command::Arm { force: false }, true).unwrap();
    v.command(Command::Takeoff { alt_rel: Some(4.0) }, true)
        .unwrap();
    fly(&mut v, 8.0);
    assert!(v.truth().pos_enu.z > 3.5);
    let text = v.inject_failure(unit::MOTOR, kind::OFF, 1).unwrap();
    assert_eq!(text, "Failure injected: motor 1 off");
    assert_eq!(v.params().get("SIM_MOT_EFF1"), 0.0);
    // A quadrotor cannot hold attitude on three rotors: it comes down.
    fly(&mut v, 3.0);
    assert!(!v.status().armed, "{:?}", v.truth().pos_enu);
    assert!(v.truth().pos_enu.z < 0.5);
    // Back to ok, and the sensor faults need the sensor models.
    v.inject_failure(unit::MOTOR, kind::OK, 0).unwrap();
    assert_eq!(v.params().get("SIM_MOT_EFF1"), 1.0);
    assert!(v.inject_failure(unit::BARO, kind::STUCK, 0).is_err());
}

#[test]
fn a_baro_off_delivers_nothing_and_a_mag_stuck_repeats_its_reading() {
    let mut p = Params::default();
    p.set("SIM_SENSORS", 1.0).unwrap();
    p.set("SYS_FAILURE_EN", 1.0).unwrap();
    let mut v = Vehicle::new(p, ControllerKind::ALL[0]).unwrap();
    let fly = |v: &mut Vehicle, s: f64| {
        for _ in 0..(s / v.dt()) as usize {
            let _ = v.step(true);
        }
    };
    fly(&mut v, 1.0);
    v.inject_failure(unit::BARO, kind::OFF, 0).unwrap();
    v.inject_failure(unit::MAG, kind::STUCK, 0).unwrap();
    let before = v.status().nav.unwrap();
    // A working magnetometer would differ sample to sample (its noise).
    fly(&mut v, 1.0);
    let after = v.status().nav.unwrap();
    let (b0, b1) = (before.baro.unwrap(), after.baro.unwrap());
    assert_eq!(b0.t_us, b1.t_us, "no barometer sample while off");
    let (m0, m1) = (before.mag.unwrap(), after.mag.unwrap());
    assert!(m1.t_us > m0.t_us, "a stuck magnetometer keeps its rate");
    assert_eq!(m0.field_flu, m1.field_flu, "and repeats its reading");
    v.inject_failure(unit::BARO, kind::OK, 0).unwrap();
    fly(&mut v, 0.2);
    assert!(v.status().nav.unwrap().baro.unwrap().t_us > b1.t_us);
}
