//! Touchdown with the default sensors and estimator (flight::Vehicle): the
//! ground levels the vehicle in one physics step, and the gyro must feel
//! that rotation. Without it the estimate kept the touchdown tilt (2–3°),
//! read gravity as horizontal acceleration, ran up to 2 m/s on the ground,
//! rejected GPS and reported the vehicle metres from where it stood (an
//! RTL to a rally point seen 4–5 m beyond it by the ground station).

use quadsitl::control::ControllerKind;
use quadsitl::flight::{Command, Vehicle};
use quadsitl::math::tilt;
use quadsitl::params::Params;

#[test]
fn the_estimate_stands_still_after_touchdown() {
    // Seed 2 touched down 3.6° tilted and ran the estimate to 2.05 m/s.
    for seed in [1.0, 2.0] {
        let mut p = Params::default();
        p.set("SIM_SEED", seed).unwrap();
        let mut v = Vehicle::new(p, ControllerKind::DEFAULT).unwrap();
        for _ in 0..60_000 {
            if v.nav_ok() {
                break;
            }
            v.step(true).unwrap();
        }
        assert!(v.nav_ok(), "the estimator converges on the ground");
        v.command(Command::Arm { force: false }, true).unwrap();
        v.command(Command::Takeoff { alt_rel: Some(4.0) }, true)
            .unwrap();
        let n = (10.0 / v.dt()).round() as usize;
        for _ in 0..n {
            v.step(true).unwrap();
        }
        v.command(Command::Land, true).unwrap();
        let mut touchdown = None;
        let (mut speed, mut tilt_after) = (0.0f64, 0.0f64);
        for k in 0..(25.0 / v.dt()).round() as usize {
            v.step(true).unwrap();
            if touchdown.is_none() && v.truth().pos_enu.z <= 0.0 {
                touchdown = Some(k);
            }
            let Some(td) = touchdown else { continue };
            speed = speed.max(v.measured().vel_enu.xy().norm());
            if k >= td + (0.2 / v.dt()).round() as usize {
                tilt_after = tilt_after.max(tilt(&v.measured().euler));
            }
        }
        assert!(touchdown.is_some(), "seed {seed}: never touched down");
        println!(
            "seed {seed}: after touchdown estimated speed ≤ {speed:.2} m/s, tilt ≤ {:.2}°",
            tilt_after.to_degrees()
        );
        assert!(
            speed < 0.3,
            "seed {seed}: estimated ground speed {speed:.2} m/s"
        );
        assert!(
            tilt_after.to_degrees() < 1.0,
            "seed {seed}: tilt {tilt_after}"
        );
    }
}
