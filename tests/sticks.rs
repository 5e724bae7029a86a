//! Stick flying, offboard attitude and follow-me on the real plant (the
//! whole `flight::Vehicle`, default controller and the baselines): a 10 m
//! square flown on sticks alone comes back to its start, RC loss triggers
//! `NAV_RCL_ACT`, Altitude mode holds the height while the sticks tilt, an
//! attitude setpoint is flown by the attitude law, body rates turn the
//! vehicle, and Follow Me keeps station behind a moving target (to the
//! decimetre on the paper's measurement, in its own frame with the EKF).

use crate::common;

use common::vehicle::{airborne, fly, ready, texts};
use nalgebra::Vector3;
use quadsitl::control::ControllerKind;
use quadsitl::flight::source::{AttSetpoint, OffboardSource, Setpoint};
use quadsitl::flight::sticks::Sticks;
use quadsitl::flight::{Command, FlightMode, Source, Vehicle};
use quadsitl::model::{VehicleParams, G};
use quadsitl::msg::QuadState;
use quadsitl::params::Params;

fn stick(v: &mut Vehicle, s: Sticks) {
    v.command(Command::Sticks(s), true).unwrap();
}

#[test]
fn a_square_on_sticks_comes_back_to_its_start() {
    let mut p = Params::default();
    // The stick logic to the decimetre: the paper's measurement (the GPS's
    // metre of wander over the 40 s flight is the estimator's tests' job).
    p.set("SIM_SENSORS", 0.0).unwrap();
    // Full stick = 2 m/s, so 5 s of full stick is 10 m.
    p.set("MPC_VEL_MANUAL", 2.0).unwrap();
    for kind in [ControllerKind::SmdoHinf, ControllerKind::Pid] {
        let mut v = airborne(kind, p.clone(), 5.0);
        stick(&mut v, Sticks::CENTRED);
        v.command(Command::SetMode(FlightMode::Position), true)
            .unwrap();
        fly(&mut v, 2.0, |v, _| stick(v, Sticks::CENTRED));
        let start = v.truth().pos_enu;
        let legs = [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0)];
        let mut corners = Vec::new();
        for (pitch, roll) in legs {
            let s = Sticks {
                pitch,
                roll,
                ..Sticks::CENTRED
            };
            fly(&mut v, 5.0, |v, _| stick(v, s));
            fly(&mut v, 4.0, |v, _| stick(v, Sticks::CENTRED));
            corners.push(v.truth().pos_enu - start);
        }
        // Facing east (yaw 0): forward is east, right is south.
        let c1 = corners[0];
        assert!(
            (c1.x - 10.0).abs() < 1.5 && c1.y.abs() < 0.3,
            "{kind}: {c1}"
        );
        let c2 = corners[1];
        assert!((c2.y + 10.0).abs() < 1.5, "{kind}: {c2}");
        let back = (v.truth().pos_enu - start).norm();
        assert!(back < 0.5, "{kind}: back within {back:.3} m");
        assert_eq!(v.status().mode, FlightMode::Position);
    }
}

#[test]
fn rc_loss_in_position_mode_returns_and_altitude_mode_holds_height() {
    let mut v = airborne(ControllerKind::DEFAULT, Params::default(), 5.0);
    stick(&mut v, Sticks::CENTRED);
    v.command(Command::SetMode(FlightMode::Altitude), true)
        .unwrap();
    let z0 = v.truth().pos_enu.z;
    let tilt = Sticks {
        pitch: 0.5,
        ..Sticks::CENTRED
    };
    fly(&mut v, 3.0, |v, _| stick(v, tilt));
    let s = v.truth();
    assert!(s.vel_enu.x > 1.0, "pitch stick accelerates forward: {s:?}");
    assert!((s.pos_enu.z - z0).abs() < 0.3, "height held: {s:?}");
    // Centred sticks: level, the vehicle coasts (no position hold).
    fly(&mut v, 1.0, |v, _| stick(v, Sticks::CENTRED));
    assert!(v.truth().vel_enu.x > 0.5, "{:?}", v.truth());
    assert_eq!(v.status().mode, FlightMode::Altitude);
    // Sticks fall silent: after COM_RC_LOSS_T (0.5 s), NAV_RCL_ACT 2 = Return.
    fly(&mut v, 0.4, |_, _| {});
    assert_eq!(v.status().mode, FlightMode::Altitude);
    fly(&mut v, 0.3, |_, _| {});
    assert_eq!(v.status().mode, FlightMode::Rtl);
    let texts = texts(&mut v);
    assert!(
        texts
            .iter()
            .any(|t| t == "Failsafe: manual control lost, Return"),
        "{texts:?}"
    );
}

#[test]
fn throttle_lifts_off_in_position_mode_and_low_throttle_lands() {
    let mut v = ready(ControllerKind::DEFAULT, Params::default());
    stick(&mut v, Sticks::CENTRED);
    v.command(Command::SetMode(FlightMode::Position), true)
        .unwrap();
    v.command(Command::Arm { force: false }, true).unwrap();
    fly(&mut v, 1.0, |v, _| stick(v, Sticks::CENTRED));
    assert!(!v.status().in_air, "centred throttle stays on the ground");
    let up = Sticks {
        throttle: 1.0,
        ..Sticks::CENTRED
    };
    fly(&mut v, 3.0, |v, _| stick(v, up));
    assert!(v.truth().pos_enu.z > 2.5, "{:?}", v.truth());
    let down = Sticks {
        throttle: 0.0,
        ..Sticks::CENTRED
    };
    let mut landed_after = None;
    for k in 0..80 {
        fly(&mut v, 0.1, |v, _| stick(v, down));
        if !v.status().in_air {
            landed_after = Some(k as f64 * 0.1);
            break;
        }
    }
    // From about 3.5 m at MPC_Z_VEL_MAX_DN (1 m/s).
    let t = landed_after.expect("landed on the sticks");
    assert!(t > 2.5 && t < 6.0, "landed after {t:.1} s");
    assert!(v.status().armed);
    assert_eq!(v.status().mode, FlightMode::Position);
    // COM_DISARM_LAND (2 s) later the vehicle disarms.
    fly(&mut v, 2.5, |v, _| stick(v, down));
    assert!(!v.status().armed);
}

fn attitude(v: &mut Vehicle, euler: Option<Vector3<f64>>, rates: Vector3<f64>, thrust: f64) {
    let sp = Setpoint {
        att: Some(AttSetpoint {
            euler,
            rates,
            thrust,
        }),
        ..Default::default()
    };
    match v.commander.offboard_mut() {
        Some(src) => src.set(sp),
        None => {
            let mut src = OffboardSource::from_state();
            src.set(sp);
            v.plug(Source::Offboard(src));
        }
    }
}

#[test]
fn offboard_attitude_reaches_every_attitude_law() {
    for kind in ControllerKind::ALL.iter().copied() {
        let p = Params::default();
        let mut v = airborne(kind, p.clone(), 10.0);
        fly(&mut v, 4.0, |_, _| {});
        // Hover thrust of the nominal model, as a share of the rotors' full thrust.
        let vp = VehicleParams::nominal(&p);
        let hover = vp.mass * G / (4.0 * vp.kt * vp.rotor_max * vp.rotor_max);
        attitude(&mut v, Some(Vector3::zeros()), Vector3::zeros(), hover);
        v.command(Command::SetMode(FlightMode::Offboard), true)
            .unwrap();
        let roll = 15f64.to_radians();
        // FLU roll + lifts the left side: facing east the thrust tilts
        // south (−y). Thrust for the height: hover / cos φ.
        let hold = hover / roll.cos();
        fly(&mut v, 1.5, |v, _| {
            attitude(
                v,
                Some(Vector3::new(roll, 0.0, 0.0)),
                Vector3::zeros(),
                hold,
            )
        });
        let s = *v.truth();
        assert!(
            (s.euler.x - roll).abs() < 2f64.to_radians(),
            "{kind}: roll {:.1} deg",
            s.euler.x.to_degrees()
        );
        assert!(s.vel_enu.y < -1.0, "{kind}: {s:?}");
        assert!(s.vel_enu.z.abs() < 1.0, "{kind}: height roughly held {s:?}");
        // Level again, then a body yaw rate of 30 deg/s: after the onset
        // the heading turns at that rate.
        let level = Some(Vector3::zeros());
        fly(&mut v, 2.0, |v, _| {
            attitude(v, level, Vector3::zeros(), hover)
        });
        let r = 30f64.to_radians();
        let rates = Vector3::new(0.0, 0.0, r);
        fly(&mut v, 4.0, |v, _| attitude(v, None, rates, hover));
        let yaw0 = v.truth().euler.z;
        fly(&mut v, 1.0, |v, _| attitude(v, None, rates, hover));
        let rate = quadsitl::math::wrap_pi(v.truth().euler.z - yaw0);
        assert!(
            (rate - r).abs() < 2f64.to_radians(),
            "{kind}: yaw rate {:.1} deg/s",
            rate.to_degrees()
        );
        assert!(
            v.truth().euler.xy().norm() < 2f64.to_radians(),
            "{kind}: level"
        );
    }
}

/// The target's walk: north at 1.5 m/s from 10 m east of home.
const WALK: Vector3<f64> = Vector3::new(0.0, 1.5, 0.0);

/// Follow Me behind the walking target for 25 s (station 4 m behind, 8 m
/// up); returns the vehicle and the station point it should be at.
fn follow_the_walk(p: &mut Params) -> (Vehicle, Vector3<f64>) {
    p.set("FLW_TGT_DST", 4.0).unwrap();
    p.set("FLW_TGT_RS", 0.02).unwrap();
    let mut v = airborne(ControllerKind::DEFAULT, p.clone(), 8.0);
    v.command(Command::SetMode(FlightMode::FollowTarget), true)
        .unwrap();
    let t = 25.0;
    fly(&mut v, t, |v, t| {
        let pos = Vector3::new(10.0, 0.0, 0.0) + WALK * t;
        v.command(
            Command::FollowTarget {
                pos,
                vel: Some(WALK),
            },
            true,
        )
        .unwrap();
    });
    let target = Vector3::new(10.0, 0.0, 0.0) + WALK * t;
    (v, target + Vector3::new(0.0, -4.0, 8.0))
}

/// `s` keeps station at `want` within `pos_tol` m, moves with the target
/// within `vel_tol` m/s and faces it (north).
fn assert_on_station(s: &QuadState, want: Vector3<f64>, pos_tol: f64, vel_tol: f64) {
    let err = (s.pos_enu - want).norm();
    assert!(err < pos_tol, "station error {err:.2} m: {s:?}");
    assert!((s.vel_enu - WALK).norm() < vel_tol, "{s:?}");
    assert!(
        (s.euler.z - std::f64::consts::FRAC_PI_2).abs() < 0.1,
        "{s:?}"
    );
}

#[test]
fn follow_me_keeps_station_behind_a_moving_target() {
    // The mode's logic to the decimetre on the paper's measurement: with
    // the sensors the GPS's slow error (1.27 m 1σ per axis, 60 s
    // correlated) moves the true station by metres (seeds 1–10: 0.6–3.5 m)
    // and the hover by 0.1–0.3 m/s; the next test flies the same walk
    // with the estimator in the loop.
    let mut p = Params::default();
    p.set("SIM_SENSORS", 0.0).unwrap();
    let (mut v, want) = follow_the_walk(&mut p);
    assert_on_station(v.truth(), want, 1.0, 0.3);
    // The target falls silent: hold.
    fly(&mut v, 8.0, |_, _| {});
    assert!(v.truth().vel_enu.norm() < 0.1, "{:?}", v.truth());
    assert_eq!(v.status().mode, FlightMode::FollowTarget);
}

#[test]
fn follow_me_with_the_estimator_keeps_station_in_its_own_frame() {
    // Default sensors + EKF: the station is judged on the estimate the
    // autopilot flies (the truth is off by the GPS error, which the
    // estimator's tests bound). Seeds 1–10 measured: station 0.30–1.15 m,
    // velocity 0.03–0.29 m/s, hold drift 0.25–0.36 m.
    let (mut v, want) = follow_the_walk(&mut Params::default());
    assert_on_station(v.measured(), want, 1.5, 0.4);
    // Silent target: lost after 3 s, then the vehicle brakes and holds
    // (still following, it would move 6 m in the 4 s window).
    fly(&mut v, 4.0, |_, _| {});
    let hold = v.measured().pos_enu;
    let mut drift: f64 = 0.0;
    fly(&mut v, 4.0, |v, _| {
        drift = drift.max((v.measured().pos_enu - hold).norm());
    });
    assert!(drift < 0.5, "drift {drift:.2} m while holding");
    assert_eq!(v.status().mode, FlightMode::FollowTarget);
    let events = v.commander.take_events();
    assert!(
        events.iter().any(|e| e.text.contains("target lost")),
        "{events:?}"
    );
}
