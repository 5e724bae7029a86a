//! MAV_CMD_INJECT_FAILURE over loopback UDP, as PX4 SITL answers it:
//! refused while `SYS_FAILURE_EN` is 0, UNSUPPORTED with a reason for what
//! is not simulated, and an accepted GPS-off that the estimator notices and
//! the GPS-loss failsafe lands on; then a motor-off at the sim level.

use crate::common;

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
        (unit::BATTERY, kind::STUCK),
        (unit::GPS, 4),
        (unit::RC_SIGNAL, kind::WRONG),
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
    let text = v.inject_failure(unit::MOTOR, kind::OFF, 1).unwrap().text;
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

/// A daemon with failure injection enabled and `sets` applied, on the
/// paper's measurement (no estimator to wait for: these faults are not the
/// sensors'), and a client that sees it flying in Hold.
fn flying(sets: &[(&str, f64)]) -> (quadsitl::daemon::DaemonHandle, Client) {
    let mut p = paper();
    p.set("SYS_FAILURE_EN", 1.0).unwrap();
    for (n, v) in sets {
        p.set(n, *v).unwrap();
    }
    let (h, addr) = start_with(5.0, p);
    let mut c = Client::new(addr);
    c.heartbeat_of_vehicle();
    airborne(&h, &mut c, Duration::from_secs(6));
    (h, c)
}

fn battery_remaining(c: &mut Client) -> i8 {
    c.wait(Duration::from_secs(2), |m| match m {
        MavMessage::BATTERY_STATUS(b) => Some(b.battery_remaining),
        _ => None,
    })
    .expect("BATTERY_STATUS")
}

#[test]
fn a_battery_off_reads_empty_and_lands_a_wrong_one_reads_half() {
    let (h, mut c) = flying(&[("COM_LOW_BAT_ACT", 3.0)]);
    assert!(battery_remaining(&mut c) > 90);
    // Wrong: the power module reads half the charge (the pack is ~full).
    assert_eq!(
        inject(&mut c, unit::BATTERY, kind::WRONG, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    c.pump(Duration::from_millis(300));
    let r = battery_remaining(&mut c);
    assert!((45..=51).contains(&r), "wrong reads {r}%");
    assert_eq!(
        h.status().mode,
        Some(FlightMode::Hold),
        "50 % is no failsafe"
    );
    // Off: reads empty, and the emergency-battery failsafe lands.
    assert_eq!(
        inject(&mut c, unit::BATTERY, kind::OFF, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    assert!(wait_status(&h, &mut c, Duration::from_secs(1), |s| {
        s.mode == Some(FlightMode::Land)
    }));
    c.pump(Duration::from_millis(300));
    assert_eq!(battery_remaining(&mut c), 0);
    let texts = c.texts();
    for want in [
        "Failure injected: battery wrong",
        "Failure injected: battery off",
        "Failsafe: Emergency battery (0% left), Land",
    ] {
        assert!(texts.iter().any(|t| t == want), "{want}: {texts:?}");
    }
    // Back to ok: the true charge again.
    assert_eq!(
        inject(&mut c, unit::BATTERY, kind::OK, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    c.pump(Duration::from_millis(300));
    assert!(battery_remaining(&mut c) > 90);
    h.stop();
}

#[test]
fn an_rc_signal_off_makes_the_rc_loss_failsafe_return() {
    // COM_RC_LOSS_T 2 s of sim time (0.4 s of wall at 5x), not PX4's 0.5 s:
    // with 0.1 s of wall a client thread descheduled for two stick periods
    // (the suite runs many tests at once) lost RC before the injection.
    let (h, mut c) = flying(&[("COM_RC_LOSS_T", 2.0)]);
    let centred = MavMessage::MANUAL_CONTROL(MANUAL_CONTROL_DATA {
        x: 0,
        y: 0,
        z: 500,
        r: 0,
        buttons: 0,
        target: 1,
        ..Default::default()
    });
    // Sticks at 20 Hz for `secs` of wall time.
    let sticks = |c: &mut Client, secs: f64| {
        for _ in 0..(secs * 20.0) as usize {
            c.send(&centred);
            c.pump(Duration::from_millis(50));
        }
    };
    sticks(&mut c, 0.3);
    // Position mode (PX4 POSCTL, custom main mode 3), flown on the sticks.
    let a = c.command_long(
        MavCmd::MAV_CMD_DO_SET_MODE,
        [1.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0],
    );
    assert_eq!(a.result, MavResult::MAV_RESULT_ACCEPTED);
    sticks(&mut c, 0.5);
    assert_eq!(h.status().mode, Some(FlightMode::Position));
    assert_eq!(
        inject(&mut c, unit::RC_SIGNAL, kind::OFF, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    // The client keeps sending; the radio delivers none of it: RC loss
    // (COM_RC_LOSS_T, 0.4 s of wall) and NAV_RCL_ACT 2 returns.
    let mut returned = false;
    for _ in 0..40 {
        sticks(&mut c, 0.05);
        if h.status().mode == Some(FlightMode::Rtl) {
            returned = true;
            break;
        }
    }
    assert!(returned, "mode {:?}: {:?}", h.status().mode, c.texts());
    c.pump(Duration::from_millis(200));
    let texts = c.texts();
    for want in [
        "Failure injected: RC signal off",
        "Failsafe: manual control lost, Return",
    ] {
        assert!(texts.iter().any(|t| t == want), "{want}: {texts:?}");
    }
    h.stop();
}

#[test]
fn a_mavlink_signal_off_silences_the_link_and_the_link_loss_failsafe_lands() {
    let (h, mut c) = flying(&[("NAV_DLL_ACT", 3.0), ("COM_DL_LOSS_T", 1.0)]);
    let a = inject(&mut c, unit::MAVLINK_SIGNAL, kind::OFF, 0.0);
    assert_eq!(a, MavResult::MAV_RESULT_ACCEPTED, "the OFF is still ACKed");
    // Whatever was already on its way, then nothing, however the client
    // heartbeats and asks.
    c.pump(Duration::from_millis(100));
    let quiet = std::time::Instant::now();
    c.send(&command_long_msg(
        MavCmd::MAV_CMD_REQUEST_MESSAGE,
        [148.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        0,
    ));
    assert!(wait_status(&h, &mut c, Duration::from_secs(3), |s| {
        s.mode == Some(FlightMode::Land)
    }));
    let heard = c.arrivals(quiet, |_| true).len();
    assert_eq!(heard, 0, "the silenced link sent {heard} messages");
    // The way back: INJECT_FAILURE for the MAVLink signal is still heard.
    assert_eq!(
        inject(&mut c, unit::MAVLINK_SIGNAL, kind::OK, 0.0),
        MavResult::MAV_RESULT_ACCEPTED
    );
    c.pump(Duration::from_millis(1500));
    let texts = c.texts();
    assert!(
        texts.iter().any(|t| t == "GCS link regained"),
        "telemetry and texts again: {texts:?}"
    );
    assert!(!c
        .arrivals(quiet, |m| matches!(m, MavMessage::HEARTBEAT(_)))
        .is_empty());
    h.stop();
}
