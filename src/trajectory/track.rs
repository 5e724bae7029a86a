//! The re-targetable motion of the trajectory generator: the [`Tracker`]
//! turns a target position (which may jump, and may arrive while the
//! vehicle moves) into a reference with continuous position, velocity and
//! acceleration, so the SMDO gets the ẍ_c it needs and the controller never
//! sees a step. The commander's own modes (Hold, goto, Takeoff, Land, RTL)
//! fly it; the from-rest manoeuvres of missions and orbits are in the parent
//! module. Both take the same [`Limits`] from the `MPC_*` parameters.
//!
//! A jerk-limited reference model, stepped at the physics rate (1 kHz):
//!
//! ```text
//! v_d = dir(e) · min(v_max, √(2 a_brk |e|), k_p |e|)      braking curve
//! a_d = sat(k_v (v_d − v), a_max)
//! j   = sat(k_a (a_d − a), j_max)                          a is integrated from j
//! ```
//!
//! Horizontal (2-D, limits MPC_XY_VEL_MAX / MPC_ACC_HOR) and vertical
//! (MPC_Z_VEL_MAX_UP/DN, MPC_ACC_VERT) are separate channels. Because the
//! model carries its own (p, v, a) it can be re-targeted at any time, also
//! from a moving state: the new target only changes `e`. Yaw gets a
//! rate- and acceleration-limited first-order model. World ENU, SI units.

use nalgebra::{Vector2, Vector3};

use super::Limits;
use crate::math::wrap_pi;
use crate::msg::Reference;

/// Position-loop gain near the target, 1/s (overdamped with the loops below).
const K_P: f64 = 1.0;
/// Velocity-loop gain, 1/s.
const K_V: f64 = 3.0;
/// Acceleration-loop gain, 1/s (a follows a_d with ~0.1 s lag).
const K_A: f64 = 10.0;
/// Fraction of the acceleration limit used on the braking curve: the rest is
/// margin for the jerk-limited onset of braking, so the stop does not overshoot.
const BRAKE_FRAC: f64 = 0.5;
/// Yaw-loop gain, 1/s.
const K_YAW: f64 = 1.5;
/// Yaw acceleration limit, rad/s².
const YAW_ACC: f64 = 1.5;

/// The reference model's state and target.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tracker {
    pos: Vector3<f64>,
    vel: Vector3<f64>,
    acc: Vector3<f64>,
    yaw: f64,
    yaw_rate: f64,
    target: Vector3<f64>,
    target_yaw: f64,
    /// A vertical velocity command instead of a vertical target (Land).
    vz_cmd: Option<f64>,
    /// Horizontal velocity of a moving target (Follow Me), m/s: fed
    /// forward, so a target moving steadily is tracked without lag.
    target_vel: Vector2<f64>,
    pub limits: Limits,
}

impl Tracker {
    /// A generator at rest at `pos` facing `yaw`, targeting where it is.
    pub fn new(pos: Vector3<f64>, yaw: f64, limits: Limits) -> Self {
        Self {
            pos,
            vel: Vector3::zeros(),
            acc: Vector3::zeros(),
            yaw,
            yaw_rate: 0.0,
            target: pos,
            target_yaw: yaw,
            vz_cmd: None,
            target_vel: Vector2::zeros(),
            limits,
        }
    }

    /// Restarts from a measured state (e.g. at takeoff): position and velocity
    /// from the vehicle, zero acceleration.
    pub fn reset(&mut self, pos: Vector3<f64>, vel: Vector3<f64>, yaw: f64) {
        self.pos = pos;
        self.vel = vel;
        self.acc = Vector3::zeros();
        self.yaw = yaw;
        self.yaw_rate = 0.0;
        self.target = pos;
        self.target_yaw = yaw;
        self.vz_cmd = None;
        self.target_vel = Vector2::zeros();
    }

    /// New target; the generator flies there from wherever it is.
    pub fn set_target(&mut self, target: Vector3<f64>) {
        self.target = target;
        self.vz_cmd = None;
        self.target_vel = Vector2::zeros();
    }

    /// A target moving horizontally at `vel` (m/s): the generator flies to
    /// it and then along with it (the velocity fed forward, the sum within
    /// the speed limit).
    pub fn set_target_moving(&mut self, target: Vector3<f64>, vel: Vector2<f64>) {
        self.set_target(target);
        if vel.iter().all(|x| x.is_finite()) {
            self.target_vel = vel;
        }
    }

    /// Horizontal target plus a constant vertical speed (m/s, up positive), as in Land.
    pub fn set_target_descend(&mut self, xy: Vector2<f64>, vz: f64) {
        self.target.x = xy.x;
        self.target.y = xy.y;
        self.vz_cmd = Some(vz);
        self.target_vel = Vector2::zeros();
    }

    pub fn set_target_yaw(&mut self, yaw: f64) {
        self.target_yaw = wrap_pi(yaw);
    }

    pub fn target(&self) -> Vector3<f64> {
        self.target
    }

    pub fn target_yaw(&self) -> f64 {
        self.target_yaw
    }

    pub fn pos(&self) -> Vector3<f64> {
        self.pos
    }

    pub fn vel(&self) -> Vector3<f64> {
        self.vel
    }

    /// Where the reference would come to rest if the target were its current
    /// position now (the Hold point of a moving vehicle).
    pub fn stop_point(&self) -> Vector3<f64> {
        let stop = |v: f64, a: f64| v * v.abs() / (2.0 * BRAKE_FRAC * a.max(1e-3));
        let vxy = Vector2::new(self.vel.x, self.vel.y);
        let sxy = if vxy.norm() > 1e-9 {
            vxy.normalize() * stop(vxy.norm(), self.limits.a_xy)
        } else {
            Vector2::zeros()
        };
        self.pos + Vector3::new(sxy.x, sxy.y, stop(self.vel.z, self.limits.a_z))
    }

    /// True when the reference has (nearly) reached the target and stopped.
    pub fn settled(&self, tol: f64) -> bool {
        (self.target - self.pos).norm() < tol && self.vel.norm() < 0.1
    }

    /// Advances the model by `dt` seconds and returns the reference.
    pub fn step(&mut self, dt: f64) -> Reference {
        let l = self.limits;
        // Horizontal channel, as a 2-D vector so diagonal moves keep the limits.
        let e = Vector2::new(self.target.x - self.pos.x, self.target.y - self.pos.y);
        let d = e.norm();
        let v_d = if d > 1e-9 {
            e / d
                * l.v_xy
                    .min((2.0 * BRAKE_FRAC * l.a_xy * d).sqrt())
                    .min(K_P * d)
        } else {
            Vector2::zeros()
        };
        let v_d = sat2(v_d + self.target_vel, l.v_xy);
        let vxy = Vector2::new(self.vel.x, self.vel.y);
        let a_d = sat2(K_V * (v_d - vxy), l.a_xy);
        let axy = Vector2::new(self.acc.x, self.acc.y);
        let j = sat2(K_A * (a_d - axy), l.jerk);

        // Vertical channel, asymmetric speed limits.
        let vz_d = match self.vz_cmd {
            Some(vz) => vz.clamp(-l.v_dn, l.v_up),
            None => {
                let ez = self.target.z - self.pos.z;
                let mag = (2.0 * BRAKE_FRAC * l.a_z * ez.abs())
                    .sqrt()
                    .min(K_P * ez.abs());
                let lim = if ez >= 0.0 { l.v_up } else { l.v_dn };
                ez.signum() * mag.min(lim)
            }
        };
        let az_d = (K_V * (vz_d - self.vel.z)).clamp(-l.a_z, l.a_z);
        let jz = (K_A * (az_d - self.acc.z)).clamp(-l.jerk, l.jerk);

        let jerk = Vector3::new(j.x, j.y, jz);
        // Exact integration of a constant jerk over dt keeps p, v, a consistent.
        self.pos += self.vel * dt + self.acc * (dt * dt / 2.0) + jerk * (dt * dt * dt / 6.0);
        self.vel += self.acc * dt + jerk * (dt * dt / 2.0);
        self.acc += jerk * dt;
        if self.vz_cmd.is_some() {
            // Land: the vertical target follows the reference so that a later
            // re-target does not fly back to a stale height.
            self.target.z = self.pos.z;
        }

        // Yaw: rate-limited, acceleration-limited.
        let ey = wrap_pi(self.target_yaw - self.yaw);
        let r_d = (K_YAW * ey).clamp(-l.yaw_rate, l.yaw_rate);
        let dr = (r_d - self.yaw_rate).clamp(-YAW_ACC * dt, YAW_ACC * dt);
        self.yaw_rate += dr;
        self.yaw = wrap_pi(self.yaw + self.yaw_rate * dt);

        self.reference()
    }

    /// The current reference without stepping.
    pub fn reference(&self) -> Reference {
        Reference {
            pos_enu: self.pos,
            vel_enu: self.vel,
            acc_enu: self.acc,
            yaw: self.yaw,
            yaw_rate: self.yaw_rate,
            attitude: None,
            follow_xy: false,
        }
    }
}

fn sat2(v: Vector2<f64>, max: f64) -> Vector2<f64> {
    let n = v.norm();
    if n > max {
        v * (max / n)
    } else {
        v
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const DT: f64 = 0.001;

    #[test]
    fn reaches_a_far_target_within_limits_and_smoothly() {
        // Given a generator at rest and a 20 m diagonal target, 5 m up
        let lim = Limits::default();
        let mut g = Tracker::new(Vector3::zeros(), 0.0, lim);
        g.set_target(Vector3::new(12.0, 16.0, 5.0));
        let mut prev = g.reference();
        // When stepped for 40 s
        for _ in 0..40_000 {
            let r = g.step(DT);
            // Then speed and acceleration respect the limits (small overshoot allowed)
            let vxy = (r.vel_enu.x.powi(2) + r.vel_enu.y.powi(2)).sqrt();
            assert!(vxy <= lim.v_xy * 1.02, "vxy {vxy}");
            assert!(r.vel_enu.z <= lim.v_up * 1.02 && r.vel_enu.z >= -lim.v_dn * 1.02);
            assert!(r.acc_enu.norm() <= (lim.a_xy.powi(2) + lim.a_z.powi(2)).sqrt() + 1e-6);
            // and nothing steps: acceleration changes by at most jerk·dt per axis
            let da = r.acc_enu - prev.acc_enu;
            assert!(da.amax() <= lim.jerk * DT * 1.0001, "acc step {da}");
            assert!((r.vel_enu - prev.vel_enu).amax() < 0.01);
            assert!((r.pos_enu - prev.pos_enu).amax() < 0.01);
            prev = r;
        }
        assert!(g.settled(0.01), "at {:?}", g.pos());
    }

    #[test]
    fn stop_does_not_overshoot_much() {
        let mut g = Tracker::new(Vector3::zeros(), 0.0, Limits::default());
        g.set_target(Vector3::new(10.0, 0.0, 0.0));
        let mut max_x: f64 = 0.0;
        for _ in 0..30_000 {
            max_x = max_x.max(g.step(DT).pos_enu.x);
        }
        assert!(max_x < 10.05, "overshoot to {max_x}");
    }

    #[test]
    fn retarget_from_a_moving_state_is_continuous() {
        // Given a reference cruising east
        let mut g = Tracker::new(Vector3::zeros(), 0.0, Limits::default());
        g.set_target(Vector3::new(100.0, 0.0, 0.0));
        for _ in 0..5_000 {
            g.step(DT);
        }
        let before = g.reference();
        assert!(before.vel_enu.x > 1.5);
        // When told to hold at its stop point
        g.set_target(g.stop_point());
        let after = g.step(DT);
        // Then velocity and acceleration are continuous and it comes to rest
        assert!((after.vel_enu - before.vel_enu).norm() < 0.01);
        assert!((after.acc_enu - before.acc_enu).norm() < 0.01);
        for _ in 0..20_000 {
            g.step(DT);
        }
        assert!(g.vel().norm() < 0.01);
        assert!((g.pos() - g.target()).norm() < 0.05);
    }

    #[test]
    fn descends_at_the_commanded_rate_and_yaw_is_rate_limited() {
        let lim = Limits::default();
        let mut g = Tracker::new(Vector3::new(0.0, 0.0, 10.0), 0.0, lim);
        g.set_target_descend(Vector2::zeros(), -0.5);
        g.set_target_yaw(3.0);
        for _ in 0..5_000 {
            let r = g.step(DT);
            assert!(r.yaw_rate.abs() <= lim.yaw_rate + 1e-9);
        }
        assert!((g.vel().z + 0.5).abs() < 1e-3);
        for _ in 0..10_000 {
            g.step(DT);
        }
        assert!((wrap_pi(g.reference().yaw - 3.0)).abs() < 0.01);
    }
}
