//! Issue 13 target: every failsafe fires within 0.5 s (sim time) of its
//! condition, says so (the STATUSTEXT the link sends) and shows in the
//! flight record (the `failsafe` column of its row). On the real plant
//! (`flight::Vehicle`), one test per failsafe: GCS link loss, offboard
//! loss, RC loss, battery, geofence, GPS loss. The condition is what the
//! autopilot can know: the daemon's link verdict, the last setpoint or
//! stick sample plus its timeout, the power module's reading, the measured
//! position outside the fence, the estimator's GPS loss.

use crate::common;

use common::vehicle::{airborne, fly, offboard, ready, texts};
use nalgebra::Vector3;
use quadsitl::control::ControllerKind;
use quadsitl::flight::commander::GPS_REGAIN_S;
use quadsitl::flight::failsafe::Trigger;
use quadsitl::flight::source::Setpoint;
use quadsitl::flight::sticks::Sticks;
use quadsitl::flight::{Command, FlightMode, Vehicle};
use quadsitl::params::Params;
use quadsitl::sim::record::FAILSAFE_COLUMN;

/// Latency bound of the target, s of sim time.
const MAX_LATENCY_S: f64 = 0.5;

fn params(sets: &[(&str, f64)]) -> Params {
    // The paper's measurement unless a test needs the estimator.
    let mut p = Params::default();
    p.set("SIM_SENSORS", 0.0).unwrap();
    for (n, v) in sets {
        p.set(n, *v).unwrap();
    }
    p
}

/// Steps until `trigger` is the failsafe in control (at most `limit_s`),
/// calling `each` before every step (`link_ok` its answer); returns the sim
/// time it fired and the texts produced up to then.
fn until_fired(
    v: &mut Vehicle,
    trigger: Trigger,
    limit_s: f64,
    mut each: impl FnMut(&mut Vehicle) -> bool,
) -> (f64, Vec<String>) {
    let mut texts = Vec::new();
    for _ in 0..(limit_s / v.dt()).round() as usize {
        let link_ok = each(v);
        v.step(link_ok).expect("no fault");
        texts.extend(v.commander.take_events().into_iter().map(|e| e.text));
        if v.commander.failsafe().map(|f| f.0) == Some(trigger) {
            return (v.status().t, texts);
        }
    }
    panic!("{trigger:?} never fired within {limit_s} s: {texts:?}");
}

/// The failsafe fired `dt` after its condition, its row says so and
/// `want` was said.
fn check(v: &Vehicle, trigger: Trigger, dt: f64, texts: &[String], want: &str) {
    assert!(
        (0.0..=MAX_LATENCY_S).contains(&dt),
        "{trigger:?}: fired {dt:.3} s after its condition"
    );
    let row = v.record_row();
    assert_eq!(
        row[FAILSAFE_COLUMN],
        trigger.code() as f64,
        "{trigger:?} row"
    );
    assert!(texts.iter().any(|t| t == want), "{want}: {texts:?}");
    println!(
        "{trigger:?}: {dt:.3} s after its condition (fired at t = {:.3} s)",
        v.status().t
    );
}

#[test]
fn gcs_link_loss_fires_the_step_the_link_is_judged_lost() {
    let mut v = airborne(
        ControllerKind::DEFAULT,
        params(&[("NAV_DLL_ACT", 3.0)]),
        3.0,
    );
    let t0 = v.status().t;
    let (t, texts) = until_fired(&mut v, Trigger::GcsLink, 1.0, |_| false);
    check(
        &v,
        Trigger::GcsLink,
        t - t0,
        &texts,
        "Failsafe: GCS link lost, Land",
    );
    assert_eq!(v.commander.mode(), FlightMode::Land);
}

#[test]
fn offboard_loss_fires_com_of_loss_t_after_the_last_setpoint() {
    let mut v = airborne(
        ControllerKind::DEFAULT,
        params(&[("COM_OBL_RC_ACT", 4.0)]),
        3.0,
    );
    let sp = Setpoint {
        pos: Some(Vector3::new(1.0, 0.0, 3.0)),
        ..Default::default()
    };
    offboard(&mut v, sp);
    let mut last = 0.0;
    fly(&mut v, 2.0, |v, _| {
        last = v.status().t;
        if let Some(o) = v.commander.offboard_mut() {
            o.set(sp);
        }
    });
    let cond = last + v.params().get("COM_OF_LOSS_T");
    let (t, texts) = until_fired(&mut v, Trigger::Offboard, 2.0, |_| true);
    check(
        &v,
        Trigger::Offboard,
        t - cond,
        &texts,
        "Failsafe: Offboard setpoints lost, Land",
    );
}

#[test]
fn rc_loss_fires_com_rc_loss_t_after_the_last_stick_sample() {
    let mut v = airborne(ControllerKind::DEFAULT, params(&[]), 3.0);
    let stick = |v: &mut Vehicle| v.command(Command::Sticks(Sticks::CENTRED), true).unwrap();
    stick(&mut v);
    v.command(Command::SetMode(FlightMode::Position), true)
        .unwrap();
    let mut last = 0.0;
    fly(&mut v, 1.0, |v, _| {
        last = v.status().t;
        stick(v);
    });
    let cond = last + v.params().get("COM_RC_LOSS_T");
    let (t, texts) = until_fired(&mut v, Trigger::Rc, 2.0, |_| true);
    check(
        &v,
        Trigger::Rc,
        t - cond,
        &texts,
        "Failsafe: manual control lost, Return",
    );
}

#[test]
fn a_draining_battery_fires_the_step_its_reading_crosses_bat_crit_thr() {
    // A small pack, so that the hover drains it to critical in seconds.
    let p = params(&[("COM_LOW_BAT_ACT", 3.0), ("SIM_BAT_CAP_MAH", 60.0)]);
    let mut v = airborne(ControllerKind::DEFAULT, p, 3.0);
    let crit = v.params().get("BAT_CRIT_THR");
    let mut cond = None;
    let (t, texts) = until_fired(&mut v, Trigger::Battery, 600.0, |v| {
        if cond.is_none() && v.status().battery.remaining < crit {
            cond = Some(v.status().t);
        }
        true
    });
    let cond = cond.expect("the reading crossed BAT_CRIT_THR");
    let want = texts
        .iter()
        .find(|s| s.starts_with("Failsafe: Critical battery ("))
        .cloned()
        .unwrap_or_default();
    assert!(want.ends_with("% left), Return"), "{texts:?}");
    check(&v, Trigger::Battery, t - cond, &texts, &want);
}

/// East towards GF_MAX_HOR_DIST 10 m; returns the vehicle, the sim time the
/// measured position first was outside (if it was before the failsafe
/// fired), the fire time and the texts.
fn fence_run(predict: f64) -> (Vehicle, Option<f64>, f64, Vec<String>) {
    let p = params(&[("GF_MAX_HOR_DIST", 10.0), ("GF_PREDICT", predict)]);
    let mut v = airborne(ControllerKind::DEFAULT, p, 3.0);
    v.command(
        Command::Goto {
            pos: Some(Vector3::new(9.9, 0.0, 3.0)),
            yaw: None,
            speed: Some(5.0),
        },
        true,
    )
    .unwrap();
    // The goto itself is inside: the overshoot of a fast approach, or a
    // goto beyond, is what the fence catches. Push on: the generator's
    // target east of the limit as an offboard stream would.
    let sp = Setpoint {
        vel: Some(Vector3::new(4.0, 0.0, 0.0)),
        ..Default::default()
    };
    offboard(&mut v, sp);
    let mut crossed = None;
    let mut k = 0usize;
    let (t, texts) = until_fired(&mut v, Trigger::Geofence, 20.0, |v| {
        k += 1;
        if k.is_multiple_of(50) {
            if let Some(o) = v.commander.offboard_mut() {
                o.set(sp);
            }
        }
        if crossed.is_none() && v.status().measured.pos_enu.xy().norm() > 10.0 {
            crossed = Some(v.status().t);
        }
        true
    });
    (v, crossed, t, texts)
}

#[test]
fn a_geofence_breach_fires_within_half_a_second_and_predicted_before_it() {
    let want = "Failsafe: fence breach: over GF_MAX_HOR_DIST 10 m, Hold";
    // On the position (GF_PREDICT 0): after the measured position crossed.
    let (v, crossed, t, texts) = fence_run(0.0);
    let crossed = crossed.expect("crossed before the failsafe");
    check(&v, Trigger::Geofence, t - crossed, &texts, want);
    assert_eq!(
        v.record_row()[FAILSAFE_COLUMN + 1],
        1.0,
        "one breach recorded"
    );
    assert_eq!(v.commander.mode(), FlightMode::Hold);
    // Predicted (GF_PREDICT 1, the default): before the position crosses.
    let (v, crossed, _, texts) = fence_run(1.0);
    assert_eq!(crossed, None, "fired before the vehicle crossed");
    assert!(texts.iter().any(|s| s == want), "{texts:?}");
    assert_eq!(
        v.record_row()[FAILSAFE_COLUMN],
        Trigger::Geofence.code() as f64
    );
}

#[test]
fn gps_loss_fires_the_step_the_estimator_reports_it() {
    let mut p = params(&[("SYS_FAILURE_EN", 1.0)]);
    p.set("SIM_SENSORS", 1.0).unwrap();
    let mut v = airborne(ControllerKind::DEFAULT, p, 3.0);
    v.set_param("SIM_GPS_OFF", 1.0).unwrap();
    let mut cond = None;
    let (t, texts) = until_fired(&mut v, Trigger::Gps, 5.0, |v| {
        let lost = v.status().nav.is_some_and(|n| n.est.gps_lost);
        if cond.is_none() && lost {
            cond = Some(v.status().t);
        }
        true
    });
    check(
        &v,
        Trigger::Gps,
        t - cond.expect("reported lost"),
        &texts,
        "Failsafe: GPS lost, Land",
    );
}

/// Texts that mention the GPS.
fn gps_texts(v: &mut Vehicle) -> Vec<String> {
    texts(v).into_iter().filter(|t| t.contains("GPS")).collect()
}

#[test]
fn the_first_fix_after_start_is_not_reported_as_a_loss() {
    // A client attached at start-up saw "GPS lost" then "GPS regained"
    // 0.1 s later: between the estimator's alignment and its first fix.
    let mut p = params(&[]);
    p.set("SIM_SENSORS", 1.0).unwrap();
    let mut v = ready(ControllerKind::DEFAULT, p);
    fly(&mut v, 5.0, |_, _| {});
    assert!(v.status().nav.unwrap().est.gps_fusing);
    assert_eq!(gps_texts(&mut v), Vec::<String>::new());
}

#[test]
fn a_flapping_gps_is_lost_once_and_regained_once() {
    let mut p = params(&[("SYS_FAILURE_EN", 1.0)]);
    p.set("SIM_SENSORS", 1.0).unwrap();
    let mut v = airborne(ControllerKind::DEFAULT, p, 3.0);
    texts(&mut v);
    // Off, then five times back for 0.25 s (a fix or two, each fusing for
    // the estimator's 1 s timeout) and off again for 1.5 s.
    v.set_param("SIM_GPS_OFF", 1.0).unwrap();
    fly(&mut v, 1.5, |_, _| {});
    let mut back = 0.0;
    for _ in 0..5 {
        v.set_param("SIM_GPS_OFF", 0.0).unwrap();
        fly(&mut v, 0.25, |_, _| {});
        v.set_param("SIM_GPS_OFF", 1.0).unwrap();
        fly(&mut v, 1.5, |v, _| {
            back += f64::from(u8::from(!v.status().nav.unwrap().est.gps_lost));
        });
    }
    assert!(back > 0.0, "the GPS never came back in between");
    let flapping = gps_texts(&mut v);
    assert_eq!(flapping, ["Failsafe: GPS lost, Land"], "{flapping:?}");
    // Back for good: regained once, GPS_REGAIN_S after the first fix.
    v.set_param("SIM_GPS_OFF", 0.0).unwrap();
    let mut regained = None;
    let t0 = v.status().t;
    for _ in 0..(4.0 / v.dt()) as usize {
        v.step(true).expect("no fault");
        if gps_texts(&mut v).iter().any(|t| t == "GPS regained") {
            assert!(regained.is_none(), "regained twice");
            regained = Some(v.status().t - t0);
        }
    }
    let dt = regained.expect("GPS regained never said");
    assert!(
        (GPS_REGAIN_S..GPS_REGAIN_S + 1.0).contains(&dt),
        "regained after {dt:.2} s"
    );
}
