//! Issue 13 geofence target, headless on the real plant (flight::Vehicle,
//! default sensors and estimator): 20 seeded random flights that try to
//! leave an inclusion fence, enter an exclusion zone or climb over
//! GF_MAX_VER_DIST (an offboard velocity stream, a goto across an exclusion
//! zone, a mission loaded before the fence that crosses it) never take the
//! vehicle (true position) more than NAV_ACC_RAD + 1 m outside the allowed
//! area, and each is stopped by the breach action with a STATUSTEXT. Plus:
//! a goto outside the fence is refused, and RTL lands at the nearest rally
//! point.

use crate::common;

use common::vehicle::{self, texts};
use nalgebra::{Vector2, Vector3};
use quadsitl::control::ControllerKind;
use quadsitl::flight::source::{OffboardSource, Setpoint};
use quadsitl::flight::{Command, FlightMode, Source, Vehicle};
use quadsitl::math::geo::Geodetic;
use quadsitl::mission::fence::{Fence, Shape, Zone};
use quadsitl::mission::{Action, Mission, Step};
use quadsitl::params::Params;
use rand::rngs::SmallRng;
use rand::{Rng, SeedableRng};

/// The offboard client keeps streaming its setpoint at 20 Hz, as MAVSDK
/// does (PX4 and the commander drop offboard after `COM_OF_LOSS_T` of
/// silence).
fn restream(v: &mut Vehicle, k: usize) {
    if k.is_multiple_of(50) {
        if let Some(o) = v.commander.offboard_mut() {
            let sp = o.setpoint();
            o.set(sp);
        }
    }
}

fn fly(v: &mut Vehicle, secs: f64, worst: &mut f64, fence: &Fence) {
    for k in 0..(secs / v.dt()).round() as usize {
        restream(v, k);
        v.step(true).expect("no fault");
        let d = fence.distance_outside(v.truth().pos_enu, Vector3::zeros());
        *worst = worst.max(d);
    }
}

/// The STATUSTEXTs the commander produced since the last call.
/// Distance from the true position to the nearest fence boundary, m.
fn to_boundary(v: &Vehicle, fence: &Fence) -> f64 {
    let p = v.truth().pos_enu;
    let zones = fence
        .zones
        .iter()
        .map(|z| z.shape.boundary_distance(p.xy()));
    let top = (fence.max_ver_m > 0.0).then(|| (fence.max_ver_m - p.z).abs());
    zones.chain(top).fold(f64::INFINITY, f64::min)
}

/// Steps a disarmed vehicle until the estimator (if any) has converged.
fn converged(p: Params) -> Vehicle {
    vehicle::ready(ControllerKind::DEFAULT, p)
}

/// Hovering at 5 m in Hold.
fn airborne(p: Params) -> Vehicle {
    vehicle::airborne(ControllerKind::DEFAULT, p, 5.0)
}

/// A convex polygon of `n` vertices at radius `r` (±20 %) around `c`.
fn polygon(rng: &mut SmallRng, c: Vector2<f64>, r: f64, n: usize) -> Shape {
    let v = (0..n)
        .map(|k| {
            let a = k as f64 * std::f64::consts::TAU / n as f64;
            let rr = r * rng.random_range(0.9..1.1);
            c + Vector2::new(rr * a.cos(), rr * a.sin())
        })
        .collect();
    Shape::Polygon(v)
}

#[derive(Debug, Clone, Copy)]
enum Try {
    Offboard,
    Goto,
    Mission,
    Climb,
}

/// A mission from the fence tests' home: take off to 5 m, fly to `wp`
/// (ENU, m), then `rest`.
fn takeoff_then(wp: Vector3<f64>, rest: &[Action]) -> Mission {
    let first = [
        Action::Takeoff {
            alt_m: Some(5.0),
            yaw: None,
        },
        Action::Waypoint {
            pos: wp,
            hold_s: 0.0,
            accept_radius_m: None,
            yaw: None,
        },
    ];
    Mission {
        home: Geodetic::new(47.397742, 8.545594, 488.0),
        steps: first
            .iter()
            .chain(rest)
            .enumerate()
            .map(|(seq, a)| Step {
                seq: seq as u16,
                autocontinue: true,
                action: *a,
            })
            .collect(),
    }
}

#[test]
fn twenty_random_flights_never_end_up_beyond_nav_acc_rad_plus_1m_outside() {
    let mut worst_all: f64 = 0.0;
    let mut rows = Vec::new();
    for seed in 1..=20u64 {
        let mut rng = SmallRng::seed_from_u64(seed);
        let mut p = Params::default();
        // Half the flights with the sensor models and the estimator (the
        // daemon's default): the fence acts on the estimate, the distance
        // is measured on the truth.
        p.set("SIM_SENSORS", (seed % 2) as f64).unwrap();
        let kind = match seed % 4 {
            0 => Try::Offboard,
            1 => Try::Goto,
            2 => Try::Mission,
            _ => Try::Climb,
        };
        let action = [2.0, 2.0, 5.0, 3.0][rng.random_range(0..4)];
        let action = if matches!(kind, Try::Climb) && action == 3.0 {
            2.0
        } else {
            action
        };
        p.set("GF_ACTION", action).unwrap();
        let dir = rng.random_range(0.0..std::f64::consts::TAU);
        let u = Vector2::new(dir.cos(), dir.sin());
        let speed: f64 = rng.random_range(1.0..5.0);
        // Inclusion around home for offboard and missions; an exclusion
        // zone ahead for gotos (a goto outside an inclusion is refused);
        // the height limit for climbs.
        let mut zones = Vec::new();
        let inclusion = matches!(kind, Try::Offboard | Try::Mission) && seed % 3 != 0;
        let size: f64 = rng.random_range(12.0..30.0);
        let circle = rng.random_bool(0.5);
        if inclusion {
            let shape = if circle {
                Shape::Circle {
                    centre: Vector2::zeros(),
                    radius: size,
                }
            } else {
                let n = rng.random_range(3..8);
                polygon(&mut rng, Vector2::zeros(), size, n)
            };
            zones.push(Zone {
                shape,
                inclusion: true,
                seq: 0,
            });
        } else if !matches!(kind, Try::Climb) {
            let c = u * (size + 8.0);
            let r = rng.random_range(4.0..8.0);
            let shape = if circle {
                Shape::Circle {
                    centre: c,
                    radius: r,
                }
            } else {
                polygon(&mut rng, c, r, 4)
            };
            zones.push(Zone {
                shape,
                inclusion: false,
                seq: 0,
            });
        }
        let max_ver = rng.random_range(8.0..15.0);
        if matches!(kind, Try::Climb) {
            p.set("GF_MAX_VER_DIST", max_ver).unwrap();
        }
        let fence = Fence {
            zones: zones.clone(),
            max_hor_m: 0.0,
            max_ver_m: if matches!(kind, Try::Climb) {
                max_ver
            } else {
                0.0
            },
        };
        let far = u * 80.0;
        let mut worst = 0.0;
        let mut v = if matches!(kind, Try::Mission) {
            // The mission came first, the fence after (a fence upload under
            // a stored mission is accepted with a warning).
            let mut v = converged(p.clone());
            v.load_mission(takeoff_then(Vector3::new(far.x, far.y, 5.0), &[]));
            v.set_fence(zones);
            v.command(Command::SetMode(FlightMode::Mission), true)
                .unwrap();
            v.command(Command::Arm { force: false }, true).unwrap();
            v
        } else {
            let mut v = airborne(p.clone());
            v.set_fence(zones);
            v
        };
        match kind {
            Try::Offboard | Try::Climb => {
                let vel = if matches!(kind, Try::Climb) {
                    Vector3::new(0.0, 0.0, speed.min(2.5))
                } else {
                    Vector3::new(u.x * speed, u.y * speed, 0.0)
                };
                let mut src = OffboardSource::from_state();
                src.set(Setpoint {
                    vel: Some(vel),
                    ..Default::default()
                });
                v.plug(Source::Offboard(src));
                v.command(Command::SetMode(FlightMode::Offboard), true)
                    .unwrap();
            }
            Try::Goto => {
                v.command(
                    Command::Goto {
                        pos: Some(Vector3::new(far.x, far.y, 5.0)),
                        yaw: None,
                        speed: Some(speed),
                    },
                    true,
                )
                .expect("a goto to a target outside the exclusion zone is accepted");
            }
            Try::Mission => {}
        }
        // Until the breach action has stopped it, then a while longer.
        let mut closest = f64::INFINITY;
        for _ in 0..45 {
            fly(&mut v, 1.0, &mut worst, &fence);
            closest = closest.min(to_boundary(&v, &fence));
        }
        let end = fence.distance_outside(v.truth().pos_enu, Vector3::zeros());
        let texts = texts(&mut v);
        let breached = texts
            .iter()
            .any(|t| t.starts_with("Failsafe: fence breach"));
        rows.push(format!(
            "seed {seed:2} {kind:?} sensors {} action {action} speed {speed:.1}: worst {worst:.2} m outside, end {end:.2} m, closest to the boundary {closest:.2} m, mode {:?}",
            seed % 2,
            v.status().mode
        ));
        // The flight did go for the boundary (the fence, not something
        // else, stopped it).
        assert!(
            closest < 3.0,
            "seed {seed}: never near the fence\n{}",
            rows.join("\n")
        );
        assert!(breached, "seed {seed}: no breach reported: {texts:?}");
        assert!(v.commander.geofence.breaches >= 1);
        let limit = p.get("NAV_ACC_RAD") + 1.0;
        assert!(
            worst <= limit,
            "seed {seed} {kind:?}: {worst:.2} m outside (limit {limit:.2} m)\n{}",
            rows.join("\n")
        );
        worst_all = worst_all.max(worst);
    }
    println!("{}", rows.join("\n"));
    println!("worst over 20 flights: {worst_all:.2} m outside the allowed area");
}

#[test]
fn a_goto_outside_is_refused_and_rtl_lands_at_the_nearest_rally_point() {
    let mut p = Params::default();
    // Which rally point, to the half metre: the paper's measurement (on
    // the sensor suite the GPS's metre of error moves the touchdown too).
    p.set("SIM_SENSORS", 0.0).unwrap();
    p.set("RTL_RETURN_ALT", 6.0).unwrap();
    let mut v = airborne(p);
    v.set_fence(vec![Zone {
        shape: Shape::Circle {
            centre: Vector2::zeros(),
            radius: 40.0,
        },
        inclusion: true,
        seq: 0,
    }]);
    let e = v
        .command(
            Command::Goto {
                pos: Some(Vector3::new(60.0, 0.0, 5.0)),
                yaw: None,
                speed: None,
            },
            true,
        )
        .unwrap_err();
    assert!(e.text.contains("outside the geofence"), "{e}");
    v.set_rally(vec![
        Vector3::new(25.0, 5.0, 0.0),
        Vector3::new(-30.0, 0.0, 0.0),
    ]);
    v.command(
        Command::Goto {
            pos: Some(Vector3::new(20.0, 0.0, 5.0)),
            yaw: None,
            speed: None,
        },
        true,
    )
    .unwrap();
    let mut w = 0.0;
    let f = Fence::default();
    fly(&mut v, 15.0, &mut w, &f);
    v.command(Command::ReturnToLaunch, true).unwrap();
    for _ in 0..60 {
        fly(&mut v, 1.0, &mut w, &f);
        if !v.status().armed {
            break;
        }
    }
    let pos = v.truth().pos_enu;
    assert!(!v.status().armed, "landed and disarmed");
    assert!(
        (pos.xy() - Vector2::new(25.0, 5.0)).norm() < 0.5,
        "landed at {pos:?}"
    );
    let texts = texts(&mut v);
    assert!(
        texts.iter().any(|t| t == "RTL: landing at rally point 0"),
        "{texts:?}"
    );
}

/// Offboard east at 3 m/s under GF_MAX_HOR_DIST = 15 m with `action`;
/// returns the vehicle after `secs` and the STATUSTEXTs.
fn east_past_max_hor(action: f64, secs: f64) -> (Vehicle, Vec<String>) {
    let mut p = Params::default();
    p.set("GF_ACTION", action).unwrap();
    p.set("GF_MAX_HOR_DIST", 15.0).unwrap();
    let mut v = airborne(p);
    vehicle::offboard(
        &mut v,
        Setpoint {
            vel: Some(Vector3::new(3.0, 0.0, 0.0)),
            ..Default::default()
        },
    );
    for k in 0..(secs / v.dt()).round() as usize {
        restream(&mut v, k);
        // Terminate drops the vehicle: a crash on landing is expected.
        let _ = v.step(true);
    }
    let t = texts(&mut v);
    (v, t)
}

#[test]
fn warning_only_warns_once_and_terminate_cuts_the_motors() {
    let (v, t) = east_past_max_hor(1.0, 10.0);
    let warned: Vec<_> = t
        .iter()
        .filter(|t| t.starts_with("Geofence breach"))
        .collect();
    assert_eq!(warned.len(), 1, "{t:?}");
    assert!(warned[0].contains("GF_MAX_HOR_DIST 15 m"), "{t:?}");
    assert_eq!(
        v.status().mode,
        FlightMode::Offboard,
        "a warning does not stop it"
    );
    assert!(v.truth().pos_enu.x > 20.0);

    let (v, t) = east_past_max_hor(4.0, 6.0);
    assert!(
        t.iter()
            .any(|t| t == "Failsafe: fence breach: over GF_MAX_HOR_DIST 15 m, Terminate"),
        "{t:?}"
    );
    assert!(!v.status().armed, "flight termination disarms");
    assert!(v.truth().pos_enu.x < 15.0 + 1.3, "{:?}", v.truth().pos_enu);
}

#[test]
fn a_mission_rtl_item_lands_at_the_nearest_rally_point() {
    let mut p = Params::default();
    // Which rally point, to the half metre: the paper's measurement.
    p.set("SIM_SENSORS", 0.0).unwrap();
    p.set("RTL_RETURN_ALT", 6.0).unwrap();
    let mut v = converged(p);
    v.load_mission(takeoff_then(
        Vector3::new(30.0, 0.0, 5.0),
        &[Action::ReturnToLaunch],
    ));
    // Rally points after the mission, as a ground station uploads them:
    // home is 30 m from the last waypoint, rally point 1 about 7 m.
    v.set_rally(vec![
        Vector3::new(-30.0, 0.0, 0.0),
        Vector3::new(25.0, 5.0, 0.0),
    ]);
    v.command(Command::SetMode(FlightMode::Mission), true)
        .unwrap();
    v.command(Command::Arm { force: false }, true).unwrap();
    let (mut w, f) = (0.0, Fence::default());
    let mut flew = false;
    for _ in 0..90 {
        fly(&mut v, 1.0, &mut w, &f);
        flew |= v.status().in_air;
        if flew && !v.status().armed {
            break;
        }
    }
    let pos = v.truth().pos_enu;
    assert!(flew && !v.status().armed, "landed and disarmed");
    assert!(
        (pos.xy() - Vector2::new(25.0, 5.0)).norm() < 0.5,
        "landed at {pos:?}"
    );
}
