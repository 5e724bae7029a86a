//! Follow target (PX4's AUTO.FOLLOW_TARGET, MAVSDK's `follow_me`): the
//! vehicle keeps station at `FLW_TGT_DST` m from the target (FOLLOW_TARGET
//! samples), at `FLW_TGT_FA` degrees from the target's course (0 in front,
//! clockwise positive, 180 behind), `FLW_TGT_HT` m above home
//! (`FLW_TGT_ALT_M` 0 and 1: the ground is flat) or above the target
//! (`FLW_TGT_ALT_M` 2, never lower than [`MIN_ALT`] above home), facing it.
//! The target estimate is the last sample moved on with its velocity and
//! low-passed with a time constant `FLW_TGT_RS` × [`RS_TAU`] (PX4: lower is
//! more responsive); the course is the target's velocity direction while it
//! moves faster than [`COURSE_MIN_SPEED`], else the bearing from the vehicle
//! to the target when first seen. The station point goes to the trajectory
//! generator with the target's velocity fed forward, which flies it at up
//! to `FLW_TGT_MAX_VEL` (capped at `MPC_XY_VEL_MAX`). No sample for [`LOST_S`]: hold where the vehicle is.
//! Physics rate, sim time in s, world ENU, SI units.

use nalgebra::Vector3;

use super::{hold, Behaviour};
use crate::flight::commander::{Commander, Inputs, Severity};
use crate::params::Params;

pub(super) const BEHAVIOUR: Behaviour = Behaviour {
    enter,
    step,
    landing: |_| false,
};

/// Time constant of the target filter at `FLW_TGT_RS` = 1, s.
pub const RS_TAU: f64 = 10.0;
/// The course follows the target's velocity above this speed, m/s.
pub const COURSE_MIN_SPEED: f64 = 0.5;
/// Lowest station height above home, m (PX4's minimum safety altitude).
pub const MIN_ALT: f64 = 1.0;
/// A target silent for this long is lost, s.
pub const LOST_S: f64 = 3.0;

/// The followed target and the FLW_TGT_* settings.
#[derive(Debug, Clone)]
pub struct FollowTarget {
    height: f64,
    dist: f64,
    /// Follow angle, rad, clockwise from the target's course.
    angle: f64,
    rs: f64,
    alt_mode: u8,
    pub(crate) max_vel: f64,
    /// Last sample: position, velocity, sim time.
    last: Option<(Vector3<f64>, Option<Vector3<f64>>, f64)>,
    /// Filtered target position.
    est: Option<Vector3<f64>>,
    course: Option<f64>,
    lost: bool,
}

impl FollowTarget {
    pub fn new(p: &Params) -> Self {
        let mut f = Self {
            height: 0.0,
            dist: 0.0,
            angle: 0.0,
            rs: 0.0,
            alt_mode: 0,
            max_vel: 0.0,
            last: None,
            est: None,
            course: None,
            lost: false,
        };
        f.apply_params(p);
        f
    }

    pub fn apply_params(&mut self, p: &Params) {
        self.height = p.get("FLW_TGT_HT");
        self.dist = p.get("FLW_TGT_DST");
        self.angle = p.get("FLW_TGT_FA").to_radians();
        self.rs = p.get("FLW_TGT_RS");
        self.alt_mode = p.get("FLW_TGT_ALT_M") as u8;
        self.max_vel = p.get("FLW_TGT_MAX_VEL");
    }

    /// A FOLLOW_TARGET sample at sim time `t` (ENU, m, m/s).
    pub fn set(&mut self, pos: Vector3<f64>, vel: Option<Vector3<f64>>, t: f64) {
        if !pos.iter().all(|x| x.is_finite()) {
            return;
        }
        let vel = vel.filter(|v| v.iter().all(|x| x.is_finite()));
        self.last = Some((pos, vel, t));
    }

    /// The target estimate at `t` after a step of `dt`: `None` without a
    /// recent sample.
    fn estimate(&mut self, t: f64, dt: f64) -> Option<Vector3<f64>> {
        let (p, v, at) = self.last.filter(|(_, _, at)| t - at <= LOST_S)?;
        let now = p + v.unwrap_or_else(Vector3::zeros) * (t - at).max(0.0);
        let tau = self.rs * RS_TAU;
        let est = match self.est {
            Some(e) if tau > dt => e + (now - e) * (dt / tau),
            _ => now,
        };
        self.est = Some(est);
        Some(est)
    }

    /// Where to be and which way to face (ENU yaw) at `t`, for a vehicle at
    /// `pos` with home at `home`.
    fn station(
        &mut self,
        t: f64,
        dt: f64,
        pos: &Vector3<f64>,
        home: &Vector3<f64>,
    ) -> Option<(Vector3<f64>, Vector3<f64>, f64)> {
        let tgt = self.estimate(t, dt)?;
        let vel = self
            .last
            .and_then(|(_, v, _)| v)
            .unwrap_or_else(Vector3::zeros);
        if vel.xy().norm() > COURSE_MIN_SPEED {
            self.course = Some(vel.y.atan2(vel.x));
        }
        let to_tgt = tgt - pos;
        let course = *self.course.get_or_insert(to_tgt.y.atan2(to_tgt.x));
        // Clockwise from the course is negative in ENU.
        let dir = course - self.angle;
        let mut p = tgt + Vector3::new(dir.cos(), dir.sin(), 0.0) * self.dist;
        p.z = match self.alt_mode {
            2 => (tgt.z + self.height).max(home.z + MIN_ALT),
            _ => home.z + self.height,
        };
        let face = tgt - p;
        let yaw = if face.xy().norm() > 0.1 {
            face.y.atan2(face.x)
        } else {
            course
        };
        Some((p, vel, yaw))
    }
}

fn enter(c: &mut Commander) {
    (hold::BEHAVIOUR.enter)(c);
    c.follow.est = None;
    c.follow.course = None;
    c.follow.lost = false;
    c.goto_speed = Some(c.follow.max_vel);
    c.apply_limits();
}

fn step(c: &mut Commander, inp: &Inputs, dt: f64) {
    let home = c.home;
    match c.follow.station(inp.t, dt, &inp.state.pos_enu, &home) {
        Some((p, vel, yaw)) => {
            if c.follow.lost {
                c.follow.lost = false;
                c.event(Severity::Info, "Follow target: target acquired");
            }
            c.gen.set_target_moving(p, vel.xy());
            c.gen.set_target_yaw(yaw);
        }
        None if c.follow.last.is_some() && !c.follow.lost => {
            c.follow.lost = true;
            c.follow.est = None;
            c.event(Severity::Warning, "Follow target: target lost, holding");
            let sp = c.gen.stop_point();
            c.gen.set_target(sp);
        }
        None => {}
    }
    c.last_ref = Some(c.gen.step(dt));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn station_is_behind_the_moving_target_at_height_and_faces_it() {
        let mut f = FollowTarget::new(&Params::default());
        f.rs = 0.0;
        let home = Vector3::zeros();
        // Target moving north at 2 m/s; default angle 180: behind = south.
        f.set(
            Vector3::new(10.0, 0.0, 0.0),
            Some(Vector3::new(0.0, 2.0, 0.0)),
            0.0,
        );
        let (p, _, yaw) = f
            .station(0.0, 0.001, &Vector3::new(0.0, 0.0, 5.0), &home)
            .unwrap();
        let want = Vector3::new(10.0, -f.dist, f.height);
        assert!((p - want).norm() < 1e-9, "{p}");
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-9);
        // One second later the estimate has moved on with the velocity.
        let (p, _, _) = f.station(1.0, 0.001, &p, &home).unwrap();
        assert!((p.y - (2.0 - f.dist)).abs() < 1e-9, "{p}");
        // Silent past LOST_S: no station.
        assert!(f.station(1.0 + LOST_S + 0.1, 0.001, &p, &home).is_none());
    }

    #[test]
    fn target_altitude_mode_never_goes_below_the_safety_height() {
        let mut p = Params::default();
        p.set("FLW_TGT_ALT_M", 2.0).unwrap();
        let mut f = FollowTarget::new(&p);
        f.set(Vector3::new(0.0, 0.0, -8.0), None, 0.0);
        let (s, _, _) = f
            .station(0.0, 0.001, &Vector3::new(-5.0, 0.0, 3.0), &Vector3::zeros())
            .unwrap();
        assert!((s.z - MIN_ALT).abs() < 1e-9, "{s}");
        // Stationary target first seen east of the vehicle: behind it is west.
        assert!((s.x - (-f.dist)).abs() < 1e-9, "{s}");
    }
}
