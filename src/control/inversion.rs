//! Thrust and attitude inversion (CONTROL.md §4, the paper's garbled
//! formulas corrected): a virtual acceleration u (world ENU, m/s², gravity
//! excluded) and the yaw ψ become the collective thrust U1 and the roll and
//! pitch references φ_c, θ_c, with the tilt and thrust limits applied.
//!
//! With a = u + g e3 and (U1/m) R e3 = a:
//! U1 = m‖a‖, φ_c = asin((a_x sψ − a_y cψ)/‖a‖), θ_c = atan2(a_x cψ + a_y sψ, a_z).
//! atan2 avoids the paper's singularity at ψ = ±90°. It is the crate's
//! [`crate::math::atan::atan2`] (within 2 ulp of libm, about two thirds of
//! its instructions; this runs every control tick); the asin stays libm's,
//! whose small-argument path (roll commands are small) costs about 25
//! instructions, less than any atan2-based form.
//!
//! [`Inversion::boost`] (`CTL_ANGLE_BOOST`, default on) recomputes U1 as
//! m a_z / (cos φ cos θ) of the *measured* attitude, so that the vertical
//! acceleration the SMDO's observer is fed, (U1/m) cos φ cos θ − g, equals
//! the commanded one. Why: the observer-based law settles where the mean of
//! u_cmd − u_applied is K0 σ, i.e. a steady error e_z = mean(u_cmd −
//! u_applied)/(c K0). Under attitude noise the commanded tilt jitters more
//! than the attitude can follow, m‖a‖ carries that jitter's energy, and the
//! vehicle realises it vertically: 2–5 cm above the reference at noise 0.01
//! (docs/results.md, issue 11 note B).

use nalgebra::Vector3;

use crate::math::bounds::{at_least, at_most};
use crate::model::G;
use crate::msg::AttitudeTarget;
use crate::params::Params;

/// Limits of the inversion (shared by every controller).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Inversion {
    /// Nominal mass m̂, kg.
    pub mass: f64,
    /// Maximum tilt of the thrust vector, rad.
    pub tilt_max: f64,
    /// tan(tilt_max), kept to spare a tan() per tick.
    tan_tilt_max: f64,
    /// Largest acceleration the thrust limit allows, thrust_max / mass, m/s².
    a_max: f64,
    /// a_max², kept to spare a multiply per tick.
    a_max2: f64,
    /// Minimum vertical acceleration incl. gravity, m/s².
    pub az_min: f64,
    /// Maximum collective thrust, N.
    pub thrust_max: f64,
    /// The rotors' full collective thrust, N (what a normalised thrust of
    /// 1 means).
    thrust_full: f64,
    /// cos(tilt_max): the boost's floor on cos φ cos θ.
    cos_tilt_max: f64,
}

/// Thrust and attitude references.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ThrustAttitude {
    /// Collective thrust U1, N.
    pub thrust: f64,
    /// Roll reference φ_c, rad.
    pub roll: f64,
    /// Pitch reference θ_c, rad.
    pub pitch: f64,
    /// The acceleration (incl. gravity) actually commanded after limits, m/s².
    pub acc: Vector3<f64>,
    /// True when a limit changed the demand.
    pub limited: bool,
}

impl Inversion {
    pub fn new(p: &Params, mass: f64, thrust_max: f64) -> Self {
        let a_max = thrust_max * p.get("CTL_THR_MAX") / mass;
        Self {
            mass,
            tilt_max: p.get("CTL_TILT_MAX").to_radians(),
            tan_tilt_max: p.get("CTL_TILT_MAX").to_radians().tan(),
            az_min: p.get("CTL_AZ_MIN") * G,
            thrust_max: thrust_max * p.get("CTL_THR_MAX"),
            thrust_full: thrust_max,
            a_max,
            a_max2: a_max * a_max,
            cos_tilt_max: p.get("CTL_TILT_MAX").to_radians().cos(),
        }
    }

    /// Angle boost: the collective that gives `ta`'s vertical acceleration
    /// along a measured attitude whose thrust axis has world-z component
    /// `cos_tilt` (= cos φ cos θ), floored at cos(tilt_max) so a tumble
    /// cannot ask for more than the tilt limit would, and capped at the
    /// thrust limit.
    pub fn boost(&self, ta: &ThrustAttitude, cos_tilt: f64) -> f64 {
        let c = if crate::math::all_finite([cos_tilt]) {
            at_least(cos_tilt, self.cos_tilt_max)
        } else {
            1.0
        };
        at_most(self.mass * ta.acc.z / c, self.thrust_max)
    }

    /// A direct attitude setpoint (offboard SET_ATTITUDE_TARGET) as the
    /// inversion's output, so that every controller hands it to its
    /// attitude law unchanged: the thrust is the normalised thrust times
    /// the rotors' full thrust (capped at `CTL_THR_MAX`), `acc` the
    /// acceleration it gives along the commanded attitude. Marked limited,
    /// so the translational integrators stay frozen meanwhile.
    pub fn from_attitude(&self, a: &AttitudeTarget) -> ThrustAttitude {
        let thrust = (a.thrust.clamp(0.0, 1.0) * self.thrust_full).min(self.thrust_max);
        let z = crate::math::thrust_axis(&a.euler);
        ThrustAttitude {
            thrust,
            roll: a.euler.x,
            pitch: a.euler.y,
            acc: z * (thrust / self.mass),
            limited: true,
        }
    }

    /// Inverts `u` (world ENU, m/s², without gravity) at measured yaw `yaw`.
    pub fn invert(&self, u: &Vector3<f64>, yaw: f64) -> ThrustAttitude {
        let (sp, cp) = yaw.sin_cos();
        self.invert_sc(u, sp, cp)
    }

    /// [`Inversion::invert`] with sin ψ and cos ψ already at hand (a caller
    /// that needs them anyway saves the trigonometry).
    // Every controller calls this once per tick: inlined, it spares the
    // call and the returned struct's copy (about 20 instructions).
    #[inline(always)]
    pub fn invert_sc(&self, u: &Vector3<f64>, sp: f64, cp: f64) -> ThrustAttitude {
        let mut a = u + Vector3::new(0.0, 0.0, G);
        if !crate::math::all_finite([a.x, a.y, a.z]) {
            a = Vector3::new(0.0, 0.0, G);
        }
        let mut limited = false;
        let a_max = self.a_max;
        if a.z < self.az_min {
            a.z = self.az_min;
            limited = true;
        }
        if a.z > a_max {
            a.z = a_max;
            limited = true;
        }
        // Vertical first (PX4's priority): the horizontal part gets what the
        // tilt limit and the thrust limit leave. Compared squared, so the
        // square roots are only taken when the limit bites.
        let h2 = a.x * a.x + a.y * a.y;
        let tilt_h = a.z * self.tan_tilt_max;
        let h_max2 = at_most(tilt_h * tilt_h, at_least(self.a_max2 - a.z * a.z, 0.0));
        if h2 > h_max2 {
            // Out of line: LLVM otherwise takes the division and the square
            // root on every tick and blends the result in.
            scale_horizontal(&mut a, (h_max2 / h2).sqrt());
            limited = true;
        }
        let n = a.norm();
        ThrustAttitude {
            thrust: self.mass * n,
            roll: ((a.x * sp - a.y * cp) / n).clamp(-1.0, 1.0).asin(),
            pitch: crate::math::atan::atan2(a.x * cp + a.y * sp, a.z),
            acc: a,
            limited,
        }
    }
}

/// The horizontal part of `a` scaled by `k` (the inversion's tilt and
/// thrust limits; rare).
#[cold]
#[inline(never)]
fn scale_horizontal(a: &mut Vector3<f64>, k: f64) {
    a.x *= k;
    a.y *= k;
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math::{thrust_axis, wrap_pi};

    #[test]
    fn inversion_reproduces_the_acceleration() {
        // For any yaw, the thrust along R(φ_c, θ_c, ψ) e3 gives back a.
        let p = Params::default();
        let inv = Inversion::new(&p, 0.65, 13.0);
        for k in 0..16 {
            let yaw = wrap_pi(k as f64 * 0.5);
            let u = Vector3::new(1.5, -2.0, 0.7);
            let ta = inv.invert(&u, yaw);
            assert!(!ta.limited);
            let f = thrust_axis(&Vector3::new(ta.roll, ta.pitch, yaw)) * ta.thrust / 0.65;
            assert!(
                (f - (u + Vector3::new(0.0, 0.0, G))).norm() < 1e-9,
                "yaw {yaw}"
            );
        }
    }

    #[test]
    fn tilt_and_thrust_are_limited() {
        let p = Params::default();
        let inv = Inversion::new(&p, 0.65, 13.0);
        let ta = inv.invert(&Vector3::new(50.0, 0.0, -20.0), 0.0);
        assert!(ta.limited);
        assert!((ta.acc.z - 0.5 * G).abs() < 1e-12);
        let tilt = (ta.acc.x.hypot(ta.acc.y)).atan2(ta.acc.z);
        assert!(tilt <= 35f64.to_radians() + 1e-9);
        let ta = inv.invert(&Vector3::new(0.0, 0.0, 100.0), 0.0);
        assert!(ta.thrust <= 13.0 * 0.95 + 1e-9);
    }

    #[test]
    fn boost_gives_the_commanded_vertical_along_the_measured_tilt() {
        // Given a commanded a and a measured attitude tilted by 20°, the
        // boosted U1 along that attitude gives exactly the commanded a_z;
        // a measured tumble is floored at the tilt limit, and the thrust
        // limit holds.
        let p = Params::default();
        let inv = Inversion::new(&p, 0.65, 13.0);
        let ta = inv.invert(&Vector3::new(0.5, -0.3, 0.2), 0.0);
        let c = 20f64.to_radians().cos();
        let u1 = inv.boost(&ta, c);
        assert!((u1 * c / 0.65 - ta.acc.z).abs() < 1e-12);
        let floor = inv.boost(&ta, 0.0);
        assert!((floor - 0.65 * ta.acc.z / 35f64.to_radians().cos()).abs() < 1e-9);
        let hi = inv.invert(&Vector3::new(0.0, 0.0, 8.0), 0.0);
        assert!(inv.boost(&hi, 0.6) <= 13.0 * 0.95 + 1e-12);
        assert!(inv.boost(&ta, f64::NAN).is_finite());
    }
}
