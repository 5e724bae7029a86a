//! Shipped missions flown headless with the same executor as the daemon:
//! each completes, the paper's circle is tracked within 10 cm, and the
//! `.plan` and `.waypoints` copies of a mission are the same mission.
//!
//! The controller is a parameter of every helper (`pid` here; the default
//! may become `smdo-hinf`), so the same checks run for any `ControllerKind`.

use std::path::{Path, PathBuf};

use quadsitl::control::ControllerKind;
use quadsitl::flight::Vehicle;
use quadsitl::fly::{fly_mission, FlightReport, FlyOptions, MissionObserver, MISSION_TIME_LIMIT_S};
use quadsitl::mission::{Action, Mission, MissionFile};
use quadsitl::msg::Reference;

const MISSIONS: [&str; 3] = ["circle", "hover", "survey"];

fn path(name: &str, ext: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("missions")
        .join(format!("{name}.{ext}"))
}

fn load(name: &str, ext: &str) -> (MissionFile, Mission) {
    let p = path(name, ext);
    let f = MissionFile::load(&p).unwrap_or_else(|e| panic!("{e}"));
    let m = f
        .validate(&p.display().to_string())
        .unwrap_or_else(|e| panic!("{e}"));
    (f, m)
}

fn fly(name: &str, ext: &str, kind: ControllerKind, obs: Option<MissionObserver>) -> FlightReport {
    let (_, m) = load(name, ext);
    // The paper's measurement: these are centimetre checks of the flight
    // stack's paths, which the GPS's metre-level error would hide.
    let opt = FlyOptions {
        controller: kind,
        overrides: vec![("SIM_SENSORS".into(), 0.0)],
        ..Default::default()
    };
    fly_mission(
        &format!("{name}.{ext}"),
        &m,
        &opt,
        MISSION_TIME_LIMIT_S,
        None,
        obs,
    )
    .unwrap()
}

fn every_mission_completes(kind: ControllerKind) {
    let p = quadsitl::params::Params::default();
    // The vector bounds of the component limits (horizontal and vertical
    // limits can act at once), per physics step.
    let v_max = p.get("MPC_XY_VEL_MAX").hypot(p.get("MPC_Z_VEL_MAX_UP"));
    let a_max = p.get("MPC_ACC_HOR").hypot(p.get("MPC_ACC_VERT"));
    for name in MISSIONS {
        let mut prev: Option<Reference> = None;
        let mut worst = (0.0f64, 0.0f64);
        let mut obs = |v: &Vehicle, r: &Reference| {
            if let Some(q) = prev {
                worst.0 = worst.0.max((r.pos_enu - q.pos_enu).norm() / v.sim().dt);
                worst.1 = worst.1.max((r.vel_enu - q.vel_enu).norm() / v.sim().dt);
            }
            prev = Some(*r);
        };
        let r = fly(name, "plan", kind, Some(&mut obs));
        // The reference the controller flew never jumped.
        assert!(worst.0 <= v_max * 1.01, "{name}: speed {}", worst.0);
        assert!(worst.1 <= a_max * 1.01, "{name}: acceleration {}", worst.1);
        assert!(r.ok, "{name}: {:?} at {:?}", r.failure, r.failure_t);
        assert!(r.sim_s < MISSION_TIME_LIMIT_S);
        // Tracking is sane everywhere (the survey's 4 m/s legs lag most).
        assert!(r.pos_max_m.unwrap() < 1.0, "{name}: {}", r.summary());
    }
}

#[test]
fn every_shipped_mission_flies_to_completion_with_pid() {
    every_mission_completes(ControllerKind::Pid);
}

fn circle_track(kind: ControllerKind) -> (f64, f64, usize) {
    let mut worst: f64 = 0.0;
    let mut n = 0usize;
    let mut max_speed: f64 = 0.0;
    let mut obs = |v: &Vehicle, r: &Reference| {
        if let Some((_, c)) = v.commander.mission().and_then(|m| m.exec.circle()) {
            let p = v.truth().pos_enu;
            let radial = (p.xy() - c.centre.xy()).norm() - c.radius;
            let e = (radial * radial + (p.z - c.centre.z).powi(2)).sqrt();
            assert!((c.radius - 4.0).abs() < 1e-9 && (c.centre.z - 5.0).abs() < 1e-3);
            worst = worst.max(e);
            max_speed = max_speed.max(r.vel_enu.norm());
            n += 1;
        }
    };
    let r = fly("circle", "plan", kind, Some(&mut obs));
    assert!(r.ok, "{:?}", r.failure);
    assert!((max_speed - 0.4).abs() < 1e-6, "mission speed {max_speed}");
    assert_eq!(r.circle_max_m, Some(worst));
    (worst, r.circle_rms_m.unwrap(), n)
}

#[test]
fn circle_mission_stays_within_10_cm_of_the_4_m_circle() {
    let (worst, rms, n) = circle_track(ControllerKind::Pid);
    // One turn at 0.4 m/s is 63 s of cruise plus the ramps, at 1 kHz.
    assert!(n > 60_000, "{n} samples on the circle");
    assert!(
        worst < 0.10,
        "max distance from the circle {worst:.3} m (rms {rms:.4})"
    );
}

#[test]
fn plan_and_waypoints_are_the_same_mission() {
    for name in MISSIONS {
        let (pf, pm) = load(name, "plan");
        let (wf, wm) = load(name, "waypoints");
        assert_eq!(pf.home, wf.home, "{name}");
        // NaN != NaN, so compare the printed form.
        assert_eq!(
            format!("{:?}", pf.items),
            format!("{:?}", wf.items),
            "{name}"
        );
        assert_eq!(format!("{pm:?}"), format!("{wm:?}"), "{name}");
    }
}

#[test]
fn shipped_files_round_trip_through_both_writers() {
    use quadsitl::mission::FileFormat;
    for name in MISSIONS {
        let (f, _) = load(name, "plan");
        for fmt in [FileFormat::Plan, FileFormat::Wpl] {
            let back = MissionFile::parse(&f.to_text(fmt), fmt, "written").unwrap();
            assert_eq!(format!("{f:?}"), format!("{back:?}"), "{name} {fmt:?}");
        }
    }
}

#[test]
fn shipped_missions_are_what_the_readme_says() {
    // The circle: takeoff, speed 0.4 m/s, one counter-clockwise 4 m turn
    // around home at 5 m, RTL.
    let (_, m) = load("circle", "plan");
    assert!(
        matches!(m.steps[0].action, Action::Takeoff { alt_m: Some(a), .. } if (a - 5.0).abs() < 1e-3)
    );
    assert!(
        matches!(m.steps[1].action, Action::ChangeSpeed { speed_m_s, .. } if (speed_m_s - 0.4).abs() < 1e-6)
    );
    let Action::LoiterTurns {
        centre,
        radius_m,
        clockwise,
        turns,
    } = m.steps[2].action
    else {
        panic!("{:?}", m.steps[2])
    };
    assert!(centre.xy.unwrap().norm() < 1e-6 && (centre.z - 5.0).abs() < 1e-3);
    assert_eq!((radius_m, clockwise, turns), (4.0, false, 1.0));
    assert_eq!(m.steps[3].action, Action::ReturnToLaunch);

    // The hover point: (0, 1, 2) m ENU with yaw π/4, held 20 s, then land.
    let (_, m) = load("hover", "plan");
    let Action::Waypoint {
        pos, hold_s, yaw, ..
    } = m.steps[1].action
    else {
        panic!()
    };
    assert!(
        (pos - nalgebra::Vector3::new(0.0, 1.0, 2.0)).norm() < 0.01,
        "{pos}"
    );
    assert_eq!(hold_s, 20.0);
    assert!((yaw.unwrap() - std::f64::consts::FRAC_PI_4).abs() < 1e-6);
    assert!(matches!(m.steps[2].action, Action::Land { .. }));

    // The survey: four corners and a speed change.
    let (_, m) = load("survey", "plan");
    let corners = m
        .steps
        .iter()
        .filter(|s| matches!(s.action, Action::Waypoint { .. }))
        .count();
    assert_eq!(corners, 4);
    assert!(m
        .steps
        .iter()
        .any(|s| matches!(s.action, Action::ChangeSpeed { .. })));
}

#[test]
fn hover_mission_holds_the_paper_set_point() {
    // While holding at the waypoint the vehicle sits at (0, 1, 2) with
    // heading π/4, as in the paper's hover test.
    let mut samples = Vec::new();
    let mut obs = |v: &Vehicle, _: &Reference| {
        let seq = v.commander.mission().map(|m| m.exec.current_seq());
        let t = v.sim().time();
        if seq == Some(1) && t > 15.0 && t < 25.0 {
            samples.push((v.truth().pos_enu, v.truth().euler.z));
        }
    };
    let r = fly("hover", "waypoints", ControllerKind::Pid, Some(&mut obs));
    assert!(r.ok);
    assert!(!samples.is_empty());
    for (p, yaw) in samples {
        assert!(
            (p - nalgebra::Vector3::new(0.0, 1.0005, 2.0)).norm() < 0.02,
            "{p}"
        );
        assert!((yaw - std::f64::consts::FRAC_PI_4).abs() < 0.01);
    }
}

#[test]
fn cli_flies_a_mission_file_and_refuses_bad_ones() {
    let exe = env!("CARGO_BIN_EXE_quadsitl");
    let out = std::process::Command::new(exe)
        .args(["fly", "--json", "--controller", "pid"])
        .args(["--param", "SIM_SENSORS=0"])
        .arg(path("hover", "waypoints"))
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(v["scenario"], "hover.waypoints");
    assert_eq!(v["ok"], true);
    assert!(v["pos_rms_m"].as_f64().unwrap() < 0.05);

    let dir = std::env::temp_dir().join(format!("quadsitl-missions-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let bad = dir.join("bad.plan");
    let text = std::fs::read_to_string(path("circle", "plan"))
        .unwrap()
        .replacen("\"frame\": 3", "\"frame\": \"three\"", 1);
    std::fs::write(&bad, text).unwrap();
    let out = std::process::Command::new(exe)
        .arg("fly")
        .arg(&bad)
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("bad.plan") && err.contains("mission.items[0]") && err.contains("'frame'"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}

/// A `.plan` around `home`: takeoff to 5 m, a waypoint at `wp` (east,
/// north, m), RTL; an inclusion circle of `radius` m at home, an exclusion
/// circle of 5 m at (15, 0) if `exclusion`, and one rally point at (25, 5).
fn fenced_plan(dir: &Path, wp: (f64, f64), radius: f32, exclusion: bool) -> PathBuf {
    use quadsitl::math::geo::Geodetic;
    use quadsitl::mission::fence::{cmd as fcmd, kind};
    use quadsitl::mission::{cmd, frame, MissionItem};
    let home = Geodetic::new(47.397742, 8.545594, 488.0);
    let deg = |e: f64, n: f64| {
        let lat = home.lat_deg + n / 111_320.0;
        let lon = home.lon_deg + e / (111_320.0 * home.lat_deg.to_radians().cos());
        ((lat * 1e7).round() as i32, (lon * 1e7).round() as i32)
    };
    let at = |seq, command, (e, n): (f64, f64), z: f32| {
        let mut it = MissionItem::new(seq, frame::GLOBAL_RELATIVE_ALT, command);
        (it.x, it.y) = deg(e, n);
        it.z = z;
        it
    };
    let mut take = MissionItem::new(0, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_TAKEOFF);
    take.z = 5.0;
    let items = vec![
        take,
        at(1, cmd::NAV_WAYPOINT, wp, 5.0),
        MissionItem::new(2, frame::GLOBAL_RELATIVE_ALT, cmd::NAV_RETURN_TO_LAUNCH),
    ];
    let mut fence = vec![at(0, fcmd::FENCE_CIRCLE_INCLUSION, (0.0, 0.0), 0.0)];
    fence[0].param1 = radius;
    if exclusion {
        let mut x = at(1, fcmd::FENCE_CIRCLE_EXCLUSION, (15.0, 0.0), 0.0);
        x.param1 = 5.0;
        fence.push(x);
    }
    for f in &mut fence {
        f.mission_type = kind::FENCE;
    }
    let mut rally = at(0, fcmd::RALLY_POINT, (25.0, 5.0), 0.0);
    rally.mission_type = kind::RALLY;
    let mut f = MissionFile::new(home, items);
    f.fence = fence;
    f.rally = vec![rally];
    let p = dir.join(format!("fenced-{radius}-{exclusion}.plan"));
    f.save(&p).unwrap();
    p
}

#[test]
fn fly_plan_enforces_its_geofence_and_returns_to_its_rally_point() {
    let exe = env!("CARGO_BIN_EXE_quadsitl");
    let dir = std::env::temp_dir().join(format!("quadsitl-fenced-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let fly = |plan: &Path, csv: &Path| {
        std::process::Command::new(exe)
            .arg("fly")
            .arg(plan)
            .args(["--param", "SIM_SENSORS=0", "--csv"])
            .arg(csv)
            .output()
            .unwrap()
    };
    let last_xy = |csv: &Path| {
        let text = std::fs::read_to_string(csv).unwrap();
        let row: Vec<f64> = text
            .lines()
            .last()
            .unwrap()
            .split(',')
            .map(|x| x.parse().unwrap())
            .collect();
        (row[1], row[2])
    };
    // Inside the fence: the RTL item lands at the plan's rally point, not
    // at home.
    let csv = dir.join("inside.csv");
    let out = fly(&fenced_plan(&dir, (30.0, 0.0), 100.0, false), &csv);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let (x, y) = last_xy(&csv);
    assert!(
        (x - 25.0).hypot(y - 5.0) < 1.0,
        "landed at ({x:.2}, {y:.2})"
    );
    // A waypoint beyond the inclusion circle (20 m): the flight is refused
    // before it starts, naming the item, as an upload is.
    let out = fly(&fenced_plan(&dir, (30.0, 0.0), 20.0, false), &csv);
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("mission item 1") && err.contains("geofence"),
        "{err}"
    );
    // Through the exclusion circle at (15, 0): refused too.
    let out = fly(&fenced_plan(&dir, (30.0, 0.0), 100.0, true), &csv);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("mission item 1") && err.contains("exclusion"),
        "{err}"
    );
    std::fs::remove_dir_all(&dir).ok();
}
