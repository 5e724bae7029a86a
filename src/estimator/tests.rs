//! Unit tests of the estimator: Euler convention, static alignment at
//! several attitudes, GPS outlier rejection, status flags.

use super::*;
use crate::math::rot_zyx;
use crate::sensors::baro::{Baro, BaroConfig};
use crate::sensors::gps::{Gps, GpsConfig};
use crate::sensors::imu::{Imu, ImuTruth};
use crate::sensors::mag::{Mag, MagConfig};

/// The sensors of a vehicle at rest with attitude `euler` at 5 m.
struct Rig {
    imu: Imu,
    gps: Gps,
    baro: Baro,
    mag: Mag,
    truth: QuadState,
    imu_truth: ImuTruth,
}

impl Rig {
    fn at_rest(euler: Vector3<f64>, seed: u64) -> Self {
        let truth = QuadState {
            pos_enu: Vector3::new(2.0, -1.0, 5.0),
            euler,
            ..Default::default()
        };
        let up = Vector3::new(0.0, 0.0, crate::model::G);
        Self {
            imu: Imu::new(ImuConfig::default(), seed),
            gps: Gps::new(GpsConfig::default(), seed),
            baro: Baro::new(BaroConfig::default(), seed),
            mag: Mag::new(MagConfig::default(), seed),
            imu_truth: ImuTruth {
                omega_flu: Vector3::zeros(),
                specific_force_flu: rot_zyx(&euler).transpose() * up,
            },
            truth,
        }
    }

    /// Runs the sensors into `est` from `k0` for `n` 1 kHz steps; `tweak`
    /// may alter each GPS fix before the estimator sees it.
    fn run(&mut self, est: &mut Estimator, k0: u64, n: u64, tweak: &mut dyn FnMut(&mut GpsSample)) {
        for k in k0..k0 + n {
            let t = k * 1000;
            if let Some(mut g) = self.gps.sample(t, &self.truth) {
                tweak(&mut g);
                est.push_gps(&g);
            }
            if let Some(b) = self.baro.sample(t, &self.truth) {
                est.push_baro(&b);
            }
            if let Some(m) = self.mag.sample(t, &self.truth) {
                est.push_mag(&m);
            }
            if let Some(s) = self.imu.sample(t, &self.imu_truth) {
                est.push_imu(&s);
            }
        }
    }
}

fn att_error_deg(est: &Estimate, euler: &Vector3<f64>) -> Vector3<f64> {
    let q_true = UnitQuaternion::from_euler_angles(euler.x, euler.y, euler.z);
    (q_true * est.q_enu_flu.inverse())
        .scaled_axis()
        .map(f64::to_degrees)
}

#[test]
fn quaternion_euler_convention_matches_the_plant() {
    let e = Vector3::new(0.3, -0.4, 1.2);
    let q = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
    assert!((q.to_rotation_matrix().into_inner() - rot_zyx(&e)).amax() < 1e-12);
    let (r, p, y) = q.euler_angles();
    assert!((Vector3::new(r, p, y) - e).amax() < 1e-12);
    for e in [
        e,
        Vector3::new(-2.5, 1.2, -3.0),
        Vector3::new(0.0, -1.5, 0.4),
    ] {
        let q = UnitQuaternion::from_euler_angles(e.x, e.y, e.z);
        let (r, p, y) = euler_zyx(&q);
        assert!((Vector3::new(r, p, y) - e).amax() < 1e-9, "{e}");
    }
}

#[test]
fn static_alignment_at_several_attitudes() {
    for (i, deg) in [
        [0.0, 0.0, 0.0],
        [10.0, -5.0, 90.0],
        [-20.0, 15.0, -135.0],
        [5.0, 25.0, 179.0],
    ]
    .iter()
    .enumerate()
    {
        // Given a vehicle at rest at this attitude.
        let euler = Vector3::new(deg[0], deg[1], deg[2]).map(f64::to_radians);
        let mut rig = Rig::at_rest(euler, 40 + i as u64);
        let mut est = Estimator::new(EkfConfig::default());
        // When the alignment time has passed (plus one sample).
        rig.run(&mut est, 0, 1002, &mut |_| {});
        let e = est.estimate().expect("aligned after align_time_s");
        assert!(est.status().tilt_aligned && est.status().yaw_aligned);
        // Then the tilt is right to the accelerometer bias (1.5 mg ≈ 0.09°,
        // 4σ with margin) and the heading to the tilt coupling of the field.
        let err = att_error_deg(&e, &euler);
        assert!(
            err.x.abs() < 0.4 && err.y.abs() < 0.4,
            "{deg:?}: tilt error {err}"
        );
        assert!(err.z.abs() < 1.0, "{deg:?}: heading error {err}");
        // And the gyro bias is taken from the mean rate.
        let bg_err = (e.gyro_bias - rig.imu.gyro_bias()).amax();
        assert!(bg_err < 3e-4, "gyro bias error {bg_err}");
        // And the filter's tilt variance covers the error it made.
        assert!(e.att_var.x.sqrt().to_degrees() > 0.02);
    }
}

#[test]
fn no_estimate_before_alignment() {
    let mut rig = Rig::at_rest(Vector3::zeros(), 1);
    let mut est = Estimator::new(EkfConfig::default());
    rig.run(&mut est, 0, 500, &mut |_| {});
    assert!(est.estimate().is_none());
    assert_eq!(est.status(), Status::default());
}

#[test]
fn alignment_waits_for_rest() {
    // Given a vehicle turning at 0.5 rad/s for the first 2 s, then at rest.
    let mut rig = Rig::at_rest(Vector3::new(0.1, 0.0, 0.5), 2);
    let mut est = Estimator::new(EkfConfig::default());
    rig.imu_truth.omega_flu = Vector3::new(0.0, 0.0, 0.5);
    rig.run(&mut est, 0, 2000, &mut |_| {});
    // Then it has not aligned while moving.
    assert!(est.estimate().is_none());
    // And aligns one alignment time after coming to rest.
    rig.imu_truth.omega_flu = Vector3::zeros();
    rig.run(&mut est, 2000, 990, &mut |_| {});
    assert!(est.estimate().is_none());
    rig.run(&mut est, 2990, 20, &mut |_| {});
    assert!(est.estimate().is_some());
}

#[test]
fn gate_rejects_an_injected_gps_outlier() {
    // Given an aligned estimator at rest fusing GPS for 20 s.
    let mut rig = Rig::at_rest(Vector3::new(0.05, -0.03, 0.7), 7);
    let mut est = Estimator::new(EkfConfig::default());
    rig.run(&mut est, 0, 20_000, &mut |_| {});
    let before = est.estimate().expect("aligned");
    assert!(est.status().gps_fusing);
    assert!(est.test_ratios().gps_pos_h < 1.0);
    assert_eq!(est.rejections(), Rejections::default());
    // When one fix is 30 m off in east and north.
    let mut injected = false;
    rig.run(&mut est, 20_000, 1000, &mut |g| {
        if !injected {
            g.pos_enu += Vector3::new(30.0, -30.0, 0.0);
            injected = true;
        }
    });
    assert!(injected);
    let after = est.estimate().expect("aligned");
    // Then exactly that fix was rejected, the estimate did not move towards
    // it, and GPS is still fusing.
    assert_eq!(est.rejections().gps_pos_h, 1);
    assert_eq!(est.rejections().gps_vel, 0);
    let moved = (after.pos_enu - before.pos_enu).xy().norm();
    assert!(moved < 0.5, "moved {moved} m");
    assert!(est.status().gps_fusing);
    // And a fix 30 m off would have a test ratio ≫ 1 against this covariance.
    let (_, p, _) = est.filter().expect("aligned");
    let s = p[(IP, IP)] + est.config().gps_pos_noise.powi(2);
    assert!(30.0_f64.powi(2) / (25.0 * s) > 10.0);
}

#[test]
fn at_rest_the_filter_is_accurate_and_converges() {
    let euler = Vector3::new(0.1, 0.05, -2.0);
    let mut rig = Rig::at_rest(euler, 3);
    let mut est = Estimator::new(EkfConfig::default());
    rig.run(&mut est, 0, 30_000, &mut |_| {});
    let e = est.estimate().expect("aligned");
    let st = est.status();
    assert!(
        st.converged && st.gps_fusing && st.baro_fusing && st.mag_fusing,
        "{st:?}"
    );
    assert!(!st.gps_lost);
    let err = att_error_deg(&e, &euler);
    assert!(err.amax() < 0.5, "{err}");
    assert!(e.vel_enu.norm() < 0.05, "{}", e.vel_enu);
    assert!((e.omega_flu).amax() < 0.01);
    // Controllers see the estimate as a QuadState with the same numbers.
    let s = e.as_state();
    assert_eq!(s.pos_enu, e.pos_enu);
    assert_eq!(s.euler, e.euler);
}

#[test]
fn the_velocity_controllers_see_is_the_derivative_of_the_position() {
    // Given a vehicle at rest whose GPS fixes drift east at 5 cm/s (a
    // steady pull of the receiver's slow error), the filter moves the
    // output position at some of that rate while its inertial velocity
    // stays near 0; `pos_deriv_enu`, averaged, is the position's rate.
    let mut rig = Rig::at_rest(Vector3::zeros(), 3);
    let mut est = Estimator::new(EkfConfig::default());
    rig.run(&mut est, 0, 20_000, &mut |_| {});
    let t0_us = 20_000_000u64;
    let mut drift = |g: &mut GpsSample| {
        g.pos_enu.x += 0.05 * (g.t_us.saturating_sub(t0_us)) as f64 * 1e-6;
    };
    rig.run(&mut est, 20_000, 20_000, &mut drift);
    let start = est.estimate().unwrap();
    let (mut deriv, mut vel, n) = (0.0, 0.0, 1000);
    for k in 0..n {
        rig.run(&mut est, 40_000 + k * 10, 10, &mut drift);
        let e = est.estimate().unwrap();
        deriv += e.pos_deriv_enu.x / n as f64;
        vel += e.vel_enu.x / n as f64;
    }
    let end = est.estimate().unwrap();
    let rate = (end.pos_enu.x - start.pos_enu.x) / 10.0;
    assert!(
        (rate - vel).abs() > 0.01,
        "no pull to test: position rate {rate} m/s, velocity {vel} m/s"
    );
    assert!(
        (deriv - rate).abs() < 0.1 * (rate - vel).abs(),
        "position rate {rate} m/s, derivative {deriv} m/s, velocity {vel} m/s"
    );
}

#[test]
fn euler_track_is_euler_zyx_to_rounding() {
    use rand::{Rng, SeedableRng};
    // An attitude turning at up to 10 rad/s in 1 ms steps, with the odd
    // jump (a filter reset), through yaw ±π and near pitch ±90°.
    let mut rng = rand::rngs::SmallRng::seed_from_u64(3);
    let mut q = UnitQuaternion::from_euler_angles(0.1, -0.2, 3.1);
    let mut track = EulerZyxTrack::default();
    let mut worst = 0.0_f64;
    for k in 0..400_000 {
        let rate = if k % 4000 < 2000 { 0.2 } else { 10.0 };
        let w = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * rate
            * 1e-3;
        q = if k % 50_000 == 49_999 {
            UnitQuaternion::from_euler_angles(0.0, 1.57, rng.random_range(-3.0..3.0))
        } else {
            q * UnitQuaternion::from_scaled_axis(w)
        };
        let (r, p, y) = track.angles(&q);
        let (r0, p0, y0) = euler_zyx(&q);
        for (a, b) in [(r, r0), (p, p0), (y, y0)] {
            let d = (a - b).abs() / b.abs().max(1.0);
            worst = worst.max(d);
            assert!(d <= 1e-15, "{k}: {a} vs {b}");
        }
    }
    assert!(worst > 0.0, "not trivially the full evaluation");
}

#[test]
fn the_estimate_carries_the_euler_angles_of_its_attitude() {
    let euler = Vector3::new(0.1, -0.05, 2.0);
    let mut rig = Rig::at_rest(euler, 9);
    let mut est = Estimator::new(EkfConfig::default());
    rig.run(&mut est, 0, 3000, &mut |_| {});
    let e = est.estimate().expect("aligned");
    let (r, p, y) = euler_zyx(&e.q_enu_flu);
    assert!((e.euler - Vector3::new(r, p, y)).amax() < 1e-15);
}
