//! Issue 11: no rotor limit cycle on any path into hover. The paper's
//! sign() observer settled into a self-sustained 16–22 rad/s peak-to-peak
//! rotor oscillation in a hover reached through the trajectory generator;
//! the default boundary-layer law and the filtered feed-forward must hold
//! every rotor within 2 rad/s peak-to-peak once the hover has settled
//! (no noise), whichever way the hover was reached: the scenario's step,
//! the trajectory generator (Takeoff), a mission (.waypoints and .plan) and
//! an offboard position setpoint.

use nalgebra::Vector3;

use quadsitl::control::ControllerKind;
use quadsitl::flight::source::{OffboardSource, Setpoint};
use quadsitl::flight::{Command, FlightMode, Source, Vehicle};
use quadsitl::fly::{fly_mission, fly_recorded, FlyOptions, MISSION_TIME_LIMIT_S};
use quadsitl::mission::MissionFile;
use quadsitl::msg::{QuadState, Reference};
use quadsitl::params::Params;
use quadsitl::scenario::Scenario;

/// Target of issue 11, rad/s.
const PP_MAX: f64 = 2.0;
/// The hover counts as settled this long after the reference stopped, s.
const SETTLE_S: f64 = 5.0;

/// Largest rotor peak-to-peak over the stretches where the reference has
/// been still (no velocity, in the air) for more than [`SETTLE_S`].
#[derive(Default)]
struct StillPp {
    since: Option<f64>,
    lo: [f64; 4],
    hi: [f64; 4],
    seen: u64,
    /// Settled samples over every stretch.
    total: u64,
    worst: f64,
}

impl StillPp {
    fn sample(&mut self, t: f64, r: &Reference, w: &[f64; 4]) {
        let still = r.vel_enu.norm() < 1e-9 && r.acc_enu.norm() < 1e-9 && r.pos_enu.z > 0.5;
        if !still {
            self.flush();
            self.since = None;
            return;
        }
        let t0 = *self.since.get_or_insert(t);
        if t - t0 < SETTLE_S {
            return;
        }
        if self.seen == 0 {
            self.lo = *w;
            self.hi = *w;
        }
        for ((lo, hi), x) in self.lo.iter_mut().zip(&mut self.hi).zip(w) {
            *lo = lo.min(*x);
            *hi = hi.max(*x);
        }
        self.seen += 1;
        self.total += 1;
    }

    fn flush(&mut self) {
        if self.seen > 0 {
            for k in 0..4 {
                self.worst = self.worst.max(self.hi[k] - self.lo[k]);
            }
        }
        self.seen = 0;
    }

    /// (worst peak-to-peak, settled samples measured).
    fn finish(mut self) -> (f64, u64) {
        self.flush();
        (self.worst, self.total)
    }
}

fn mission_pp(file: &str) -> (f64, u64) {
    let path = format!("{}/missions/{file}", env!("CARGO_MANIFEST_DIR"));
    let m = MissionFile::load(std::path::Path::new(&path))
        .and_then(|f| f.validate(file))
        .unwrap();
    let mut pp = StillPp::default();
    let mut obs = |v: &Vehicle, r: &Reference| pp.sample(v.sim().time(), r, &v.sim().out.rotor_cmd);
    // The law's own limit cycle, on the paper's measurement: the sensor
    // suite's noise (the daemon's default) would add rotor jitter of its own.
    let opt = FlyOptions {
        overrides: vec![("SIM_SENSORS".into(), 0.0)],
        ..Default::default()
    };
    let rep = fly_mission(file, &m, &opt, MISSION_TIME_LIMIT_S, None, Some(&mut obs)).unwrap();
    assert!(rep.ok, "{file}: {:?}", rep.failure);
    pp.finish()
}

#[test]
fn the_scenario_step_settles_without_a_limit_cycle() {
    // The hover scenario's reference is still from t = 0; measure after 10 s.
    let sc = Scenario::load("hover").unwrap();
    let mut rows = Vec::new();
    let r = fly_recorded(&sc, &FlyOptions::default(), None, Some(&mut rows)).unwrap();
    assert!(r.ok);
    let header: Vec<&str> = quadsitl::sim::record::CSV_HEADER.split(',').collect();
    let col = |n: &str| header.iter().position(|h| *h == n).unwrap();
    let (t, w1) = (col("t"), col("w1"));
    let late: Vec<_> = rows.iter().filter(|row| row[t] >= 10.0).collect();
    assert!(late.len() > 100);
    for k in 0..4 {
        let (lo, hi) = late.iter().fold((f64::MAX, f64::MIN), |(lo, hi), row| {
            (lo.min(row[w1 + k]), hi.max(row[w1 + k]))
        });
        assert!(
            hi - lo <= PP_MAX,
            "rotor {}: {:.3} rad/s p-p",
            k + 1,
            hi - lo
        );
    }
}

#[test]
fn missions_hover_without_a_limit_cycle() {
    for file in ["hover.waypoints", "hover.plan"] {
        let (pp, n) = mission_pp(file);
        eprintln!("{file}: {pp:.4} rad/s p-p over {n} settled samples");
        assert!(n > 1000, "{file}: only {n} settled samples");
        assert!(pp <= PP_MAX, "{file}: {pp:.3} rad/s p-p");
    }
}

#[test]
fn the_paper_sign_law_still_has_its_limit_cycle() {
    // The option kept for comparison: with the paper's sign() and the
    // unfiltered feed-forward the hover through the trajectory generator
    // oscillates, which is what the test above would catch.
    let path = format!("{}/missions/hover.waypoints", env!("CARGO_MANIFEST_DIR"));
    let m = MissionFile::load(std::path::Path::new(&path))
        .and_then(|f| f.validate("hover.waypoints"))
        .unwrap();
    let mut pp = StillPp::default();
    let mut obs = |v: &Vehicle, r: &Reference| pp.sample(v.sim().time(), r, &v.sim().out.rotor_cmd);
    let opt = FlyOptions {
        overrides: vec![
            ("SMC_SW".into(), 0.0),
            ("CTL_CF_FF_TAU".into(), 0.0),
            ("SIM_SENSORS".into(), 0.0),
        ],
        ..Default::default()
    };
    fly_mission("w", &m, &opt, MISSION_TIME_LIMIT_S, None, Some(&mut obs)).unwrap();
    let (pp, n) = pp.finish();
    eprintln!("sign() law: {pp:.3} rad/s p-p over {n} settled samples");
    assert!(n > 1000);
    assert!(pp > 5.0 * PP_MAX, "sign() law: only {pp:.3} rad/s p-p");
}

#[test]
fn takeoff_and_offboard_hover_without_a_limit_cycle() {
    // Takeoff (the trajectory generator) to 2.5 m, hold; then an offboard
    // position setpoint 1 m away, held.
    let mut p = Params::default();
    // The paper's measurement, as the missions above.
    p.set("SIM_SENSORS", 0.0).unwrap();
    let mut v = Vehicle::with_state(p, ControllerKind::DEFAULT, QuadState::default()).unwrap();
    v.command(Command::Arm { force: false }, true).unwrap();
    v.command(Command::Takeoff { alt_rel: Some(2.5) }, true)
        .unwrap();
    let mut pp = StillPp::default();
    let run = |v: &mut Vehicle, pp: &mut StillPp, secs: f64| {
        let mut r = Reference::hold(Vector3::zeros(), 0.0);
        for _ in 0..(secs / v.sim().dt) as u64 {
            r = v.step(true).unwrap().unwrap_or(r);
            pp.sample(v.sim().time(), &r, &v.sim().out.rotor_cmd);
        }
    };
    run(&mut v, &mut pp, 20.0);
    let (takeoff, n) = std::mem::take(&mut pp).finish();
    eprintln!("takeoff hold: {takeoff:.4} rad/s p-p over {n} settled samples");
    assert!(n > 1000, "takeoff: only {n} settled samples");
    assert!(takeoff <= PP_MAX, "takeoff hold: {takeoff:.3} rad/s p-p");
    let mut src = OffboardSource::from_state();
    src.set(Setpoint {
        pos: Some(Vector3::new(1.0, 0.0, 2.5)),
        yaw: Some(0.0),
        ..Default::default()
    });
    v.plug(Source::Offboard(src));
    v.command(Command::SetMode(FlightMode::Offboard), true)
        .unwrap();
    run(&mut v, &mut pp, 20.0);
    let (offboard, n) = pp.finish();
    eprintln!("offboard hold: {offboard:.4} rad/s p-p over {n} settled samples");
    assert!(n > 1000, "offboard: only {n} settled samples");
    assert!(offboard <= PP_MAX, "offboard hold: {offboard:.3} rad/s p-p");
    assert!((v.truth().pos_enu - Vector3::new(1.0, 0.0, 2.5)).norm() < 0.05);
}
