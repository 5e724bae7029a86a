//! A circle flown with exact velocity and acceleration feed-forward: the
//! paper's circle (x = 4 cos 0.1t, y = 4 sin 0.1t at 5 m) as a reusable
//! manoeuvre for NAV_LOITER_TURNS and the daemon's DO_ORBIT.
//!
//! The circle starts at rest on the circle at `start_angle` and the angular
//! rate ramps from 0 to ω₀ = speed / radius with a quintic
//! ([`super::profile::smootherstep`]), so the vehicle leaves the entry point
//! tangentially and position, velocity and acceleration stay continuous.
//! It then holds ω₀ and ramps down symmetrically so that the total swept
//! angle is `total_angle` (or it runs until [`Circle::request_stop`]).
//!
//! Frame: local ENU, angles measured counter-clockwise from east (seen from
//! above). MAVLink's "clockwise" (NAV_LOITER_TURNS p3 > 0, DO_ORBIT p1 > 0)
//! is a decreasing ENU angle.

use std::f64::consts::{FRAC_PI_2, PI};

use nalgebra::Vector3;

use super::profile::{smootherstep, smootherstep_integral, SMOOTHERSTEP_MAX_SLOPE};
use crate::math::wrap_pi;
use crate::msg::Reference;

/// Shortest rate ramp, s: a gentle entry even at walking speeds.
pub const MIN_RAMP_S: f64 = 1.0;
/// Share of the horizontal acceleration limit given to the tangential
/// ramp; the rest stays for the centripetal part.
const TANGENTIAL_SHARE: f64 = 0.5;

/// How the heading behaves on the circle (MAVLink ORBIT_YAW_BEHAVIOUR 0, 1
/// and 3; 2 "uncontrolled" and 4 "RC" map to `Hold`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum CircleYaw {
    /// Keep this ENU yaw, rad.
    Hold(f64),
    /// Nose to the centre.
    FaceCentre,
    /// Nose along the direction of travel.
    Tangent,
}

/// What a circle is asked to be.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircleSpec {
    /// Centre, ENU, m; `z` is the altitude of the circle.
    pub centre: Vector3<f64>,
    /// m (> 0).
    pub radius: f64,
    /// Tangential cruise speed, m/s.
    pub speed: f64,
    /// Seen from above.
    pub clockwise: bool,
    /// Swept angle, rad; `None` until stopped.
    pub total_angle: Option<f64>,
    /// ENU angle of the start point around the centre, rad.
    pub start_angle: f64,
    pub yaw: CircleYaw,
}

/// A planned circle.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Circle {
    /// Centre, ENU, m; `z` is the altitude of the circle.
    pub centre: Vector3<f64>,
    pub radius: f64,
    /// Seen from above.
    pub clockwise: bool,
    /// ENU angle of the start point around the centre, rad.
    pub start_angle: f64,
    pub yaw: CircleYaw,
    /// Cruise angular rate, rad/s (> 0).
    omega0: f64,
    /// Ramp duration, s.
    t_ramp: f64,
    /// Cruise duration, s (infinite until a stop is requested).
    t_cruise: f64,
}

impl Circle {
    /// Plans a circle. `spec.speed` is the tangential cruise speed
    /// (capped so that the centripetal acceleration stays within half of
    /// `a_max`), `spec.total_angle` the swept angle in rad (`None`: until
    /// [`Self::request_stop`]).
    pub fn new(spec: CircleSpec, a_max: f64) -> Self {
        let CircleSpec {
            centre,
            radius,
            speed,
            clockwise,
            total_angle,
            start_angle,
            yaw,
        } = spec;
        let radius = if radius.is_finite() {
            radius.max(0.01)
        } else {
            1.0
        };
        let a_max = if a_max.is_finite() && a_max > 0.0 {
            a_max
        } else {
            1.0
        };
        let speed = if speed.is_finite() && speed > 0.0 {
            speed
        } else {
            0.5
        };
        let speed = speed.min((a_max * (1.0 - TANGENTIAL_SHARE) * radius).sqrt());
        let mut omega0 = speed / radius;
        // Ramp long enough that the tangential acceleration r·ω̇ stays within
        // its share: peak ω̇ = ω₀·(15/8)/T.
        let k = SMOOTHERSTEP_MAX_SLOPE * radius / (a_max * TANGENTIAL_SHARE);
        let mut t_ramp = (k * omega0).max(MIN_RAMP_S);
        let t_cruise = match total_angle {
            None => f64::INFINITY,
            Some(theta) => {
                let theta = if theta.is_finite() { theta.abs() } else { 0.0 };
                // Two half ramps sweep ω₀·T together.
                if omega0 * t_ramp > theta {
                    let w = (theta / k).sqrt();
                    if k * w >= MIN_RAMP_S {
                        omega0 = w;
                        t_ramp = k * w;
                    } else {
                        t_ramp = MIN_RAMP_S;
                        omega0 = theta / t_ramp;
                    }
                    0.0
                } else {
                    theta / omega0 - t_ramp
                }
            }
        };
        Self {
            centre,
            radius,
            clockwise,
            start_angle,
            yaw,
            omega0: omega0.max(1e-9),
            t_ramp,
            t_cruise,
        }
    }

    /// The ENU angle of `p` around `centre`, or `fallback` when `p` is on
    /// the centre (the heading, so that a vehicle at the centre flies out
    /// ahead of itself: the paper's circle starts east of a vehicle facing
    /// east).
    pub fn angle_of(centre: &Vector3<f64>, p: &Vector3<f64>, fallback: f64) -> f64 {
        let d = p.xy() - centre.xy();
        if d.norm() < 0.01 {
            fallback
        } else {
            d.y.atan2(d.x)
        }
    }

    /// Cruise speed actually flown, m/s.
    pub fn speed(&self) -> f64 {
        self.omega0 * self.radius
    }

    /// Duration of the rate ramps, s.
    pub fn ramp_s(&self) -> f64 {
        self.t_ramp
    }

    /// Total duration, s (`None` for an orbit without end).
    pub fn duration(&self) -> Option<f64> {
        self.t_cruise
            .is_finite()
            .then_some(2.0 * self.t_ramp + self.t_cruise)
    }

    /// Ends an open orbit: the rate ramps down from `t` (or right after the
    /// entry ramp if `t` is earlier). Never lengthens a finite circle.
    pub fn request_stop(&mut self, t: f64) {
        let tc = (t - self.t_ramp).max(0.0);
        if tc < self.t_cruise {
            self.t_cruise = tc;
        }
    }

    /// Start point (ENU, m).
    pub fn start_point(&self) -> Vector3<f64> {
        self.point(self.start_angle)
    }

    fn point(&self, angle: f64) -> Vector3<f64> {
        let (s, c) = angle.sin_cos();
        self.centre + Vector3::new(self.radius * c, self.radius * s, 0.0)
    }

    /// Heading at the start (what the approach must turn to).
    pub fn start_yaw(&self) -> f64 {
        self.yaw_at(self.start_angle)
    }

    fn dir(&self) -> f64 {
        if self.clockwise {
            -1.0
        } else {
            1.0
        }
    }

    fn yaw_at(&self, angle: f64) -> f64 {
        match self.yaw {
            CircleYaw::Hold(y) => wrap_pi(y),
            CircleYaw::FaceCentre => wrap_pi(angle + PI),
            CircleYaw::Tangent => wrap_pi(angle + self.dir() * FRAC_PI_2),
        }
    }

    /// Swept angle (≥ 0), angular rate and angular acceleration at `t`.
    pub fn sweep(&self, t: f64) -> (f64, f64, f64) {
        let (w, tr, tc) = (self.omega0, self.t_ramp, self.t_cruise);
        if t <= 0.0 {
            return (0.0, 0.0, 0.0);
        }
        if t <= tr {
            let x = t / tr;
            let (s, ds, _) = smootherstep(x);
            return (w * tr * smootherstep_integral(x), w * s, w * ds / tr);
        }
        if t <= tr + tc {
            return (w * tr / 2.0 + w * (t - tr), w, 0.0);
        }
        let u = ((t - tr - tc) / tr).min(1.0);
        let (s, ds, _) = smootherstep(1.0 - u);
        (
            w * tr / 2.0 + w * tc + w * tr * (0.5 - smootherstep_integral(1.0 - u)),
            w * s,
            -w * ds / tr,
        )
    }

    /// The reference at time `t` since the start of the circle.
    pub fn eval(&self, t: f64) -> Reference {
        let (phi, w, alpha) = self.sweep(t);
        let d = self.dir();
        let theta = self.start_angle + d * phi;
        let (s, c) = theta.sin_cos();
        let r = self.radius;
        let radial = Vector3::new(c, s, 0.0);
        let tangent = Vector3::new(-s, c, 0.0);
        let (wd, ad) = (d * w, d * alpha);
        Reference {
            pos_enu: self.centre + radial * r,
            vel_enu: tangent * (r * wd),
            acc_enu: tangent * (r * ad) - radial * (r * w * w),
            yaw: self.yaw_at(theta),
            yaw_rate: match self.yaw {
                CircleYaw::Hold(_) => 0.0,
                _ => wd,
            },
            attitude: None,
            follow_xy: false,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn paper() -> Circle {
        // 4 m at 5 m altitude, 0.4 m/s (0.1 rad/s), counter-clockwise, one turn.
        Circle::new(
            CircleSpec {
                centre: Vector3::new(0.0, 0.0, 5.0),
                radius: 4.0,
                speed: 0.4,
                clockwise: false,
                total_angle: Some(2.0 * PI),
                start_angle: 0.0,
                yaw: CircleYaw::Hold(0.1),
            },
            2.0,
        )
    }

    #[test]
    fn stays_on_the_circle_and_sweeps_the_total_angle() {
        let c = paper();
        let t_end = c.duration().unwrap();
        let n = 10_000;
        for k in 0..=n {
            let r = c.eval(t_end * k as f64 / n as f64);
            assert!((r.pos_enu.xy().norm() - 4.0).abs() < 1e-12);
            assert_eq!(r.pos_enu.z, 5.0);
        }
        let end = c.eval(t_end);
        assert!((end.pos_enu - c.start_point()).norm() < 1e-9);
        assert!(end.vel_enu.norm() < 1e-12 && end.acc_enu.norm() < 1e-12);
        assert!((c.sweep(t_end).0 - 2.0 * PI).abs() < 1e-9);
        // In the cruise it is the paper's x = 4 cos(0.1 t'), y = 4 sin(0.1 t').
        let mid = c.eval(t_end / 2.0);
        assert!((mid.vel_enu.norm() - 0.4).abs() < 1e-12);
        assert!((mid.acc_enu.norm() - 0.04).abs() < 1e-12);
    }

    #[test]
    fn enters_tangentially_from_rest() {
        let c = paper();
        let r0 = c.eval(0.0);
        assert!(r0.vel_enu.norm() == 0.0 && r0.acc_enu.norm() == 0.0);
        // Early velocity is along +y (CCW from the east point): tangential.
        let r = c.eval(0.2);
        assert!(r.vel_enu.y > 0.0 && r.vel_enu.x.abs() < 1e-3 * r.vel_enu.y.abs() + 1e-9);
    }

    #[test]
    fn derivatives_are_consistent() {
        for yaw in [
            CircleYaw::Hold(0.0),
            CircleYaw::FaceCentre,
            CircleYaw::Tangent,
        ] {
            for cw in [false, true] {
                let c = Circle::new(
                    CircleSpec {
                        centre: Vector3::new(1.0, 2.0, 3.0),
                        radius: 3.0,
                        speed: 1.5,
                        clockwise: cw,
                        total_angle: Some(7.0),
                        start_angle: 0.7,
                        yaw,
                    },
                    2.0,
                );
                let h = 1e-5;
                for t in [0.3, c.ramp_s() + 0.5, c.duration().unwrap() - 0.4] {
                    let (a, b, m) = (c.eval(t - h), c.eval(t + h), c.eval(t));
                    assert!(((b.pos_enu - a.pos_enu) / (2.0 * h) - m.vel_enu).norm() < 1e-6);
                    assert!(((b.vel_enu - a.vel_enu) / (2.0 * h) - m.acc_enu).norm() < 1e-6);
                    let dy = wrap_pi(b.yaw - a.yaw) / (2.0 * h);
                    assert!((dy - m.yaw_rate).abs() < 1e-6);
                }
            }
        }
    }

    #[test]
    fn clockwise_decreases_the_enu_angle() {
        let c = Circle::new(
            CircleSpec {
                centre: Vector3::zeros(),
                radius: 4.0,
                speed: 1.0,
                clockwise: true,
                total_angle: Some(1.0),
                start_angle: 0.0,
                yaw: CircleYaw::Tangent,
            },
            2.0,
        );
        let r = c.eval(c.ramp_s());
        // From the east point clockwise (seen from above) is towards south.
        assert!(r.pos_enu.y < 0.0 && r.vel_enu.y < 0.0);
        // Tangent yaw points along the velocity.
        assert!((wrap_pi(r.yaw - r.vel_enu.y.atan2(r.vel_enu.x))).abs() < 1e-9);
    }

    #[test]
    fn acceleration_stays_within_the_limit() {
        let c = Circle::new(
            CircleSpec {
                centre: Vector3::zeros(),
                radius: 2.0,
                speed: 10.0,
                clockwise: false,
                total_angle: Some(20.0),
                start_angle: 0.0,
                yaw: CircleYaw::Hold(0.0),
            },
            2.0,
        );
        let t_end = c.duration().unwrap();
        for k in 0..=2000 {
            let r = c.eval(t_end * k as f64 / 2000.0);
            assert!(r.acc_enu.norm() <= 2.0 + 1e-9, "{}", r.acc_enu.norm());
        }
    }

    #[test]
    fn short_arcs_and_open_orbits() {
        let c = Circle::new(
            CircleSpec {
                centre: Vector3::zeros(),
                radius: 4.0,
                speed: 2.0,
                clockwise: false,
                total_angle: Some(0.2),
                start_angle: 0.0,
                yaw: CircleYaw::Hold(0.0),
            },
            2.0,
        );
        assert!((c.sweep(c.duration().unwrap()).0 - 0.2).abs() < 1e-9);
        let mut o = Circle::new(
            CircleSpec {
                centre: Vector3::zeros(),
                radius: 4.0,
                speed: 2.0,
                clockwise: false,
                total_angle: None,
                start_angle: 0.0,
                yaw: CircleYaw::Hold(0.0),
            },
            2.0,
        );
        assert!(o.duration().is_none());
        o.request_stop(30.0);
        let d = o.duration().unwrap();
        assert!((d - (30.0 + o.ramp_s())).abs() < 1e-9);
        assert!(o.eval(d).vel_enu.norm() < 1e-12);
    }
}
