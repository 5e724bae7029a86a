//! Small numerical helpers shared by plant and controllers: ZYX Euler
//! kinematics (paper eq. 3–4), angle wrapping and discrete filters.

pub mod atan;
pub mod bounds;
pub mod filters;
pub mod geo;
pub mod normal;
pub mod rotation;
pub mod trig;

use nalgebra::{Matrix3, Vector3};

/// True when every `x` is finite. x·0 is 0 for a finite x and NaN for NaN
/// and ±∞, so the sum is 0 exactly when all are finite: one compare for the
/// whole set instead of one test per value (the hot paths' guards).
#[inline(always)]
pub fn all_finite<const N: usize>(xs: [f64; N]) -> bool {
    let mut zero = 0.0;
    for x in xs {
        zero += x * 0.0;
    }
    zero == 0.0
}

/// Wraps an angle to (−π, π].
pub fn wrap_pi(a: f64) -> f64 {
    // Most angles are already wrapped; skip the (slow) remainder for them
    // (one compare; ±π itself takes the remainder, which gives the same).
    if a.abs() < std::f64::consts::PI {
        return a;
    }
    let two_pi = std::f64::consts::TAU;
    let mut x = a % two_pi;
    if x <= -std::f64::consts::PI {
        x += two_pi;
    } else if x > std::f64::consts::PI {
        x -= two_pi;
    }
    x
}

/// Rotation body (FLU) → world (ENU) for ZYX Euler angles (φ, θ, ψ):
/// R = Rz(ψ) Ry(θ) Rx(φ), the paper's R_r.
/// (libm's sin/cos: the sensor models' callers keep their bits; the 1 kHz
/// controllers use [`rotation::rot_from_trig`] on an [`EulerTrig`].)
pub fn rot_zyx(euler: &Vector3<f64>) -> Matrix3<f64> {
    rotation::rot_from_trig(&EulerTrig::from_sin_cos(
        euler.x.sin_cos(),
        euler.y.sin_cos(),
        euler.z.sin_cos(),
    ))
}

/// Sines and cosines of the three Euler angles, computed once and shared by
/// the functions that need them (the plant's RK4 stages and the 1 kHz
/// controllers call several per step; sin_cos dominates their cost).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EulerTrig {
    pub sf: f64,
    pub cf: f64,
    pub st: f64,
    pub ct: f64,
    pub sp: f64,
    pub cp: f64,
}

impl EulerTrig {
    /// Roll and pitch in one pass of [`trig::sin_cos2`] (the same bits as
    /// a [`trig::sin_cos`] call each).
    #[inline]
    pub fn new(euler: &Vector3<f64>) -> Self {
        let ([sf, st], [cf, ct]) = trig::sin_cos2([euler.x, euler.y]);
        Self::from_sin_cos((sf, cf), (st, ct), trig::sin_cos(euler.z))
    }

    /// From (sin, cos) of roll, pitch and yaw computed elsewhere.
    #[inline]
    pub fn from_sin_cos((sf, cf): (f64, f64), (st, ct): (f64, f64), (sp, cp): (f64, f64)) -> Self {
        Self {
            sf,
            cf,
            st,
            ct,
            sp,
            cp,
        }
    }

    /// See [`thrust_axis`].
    #[inline]
    pub fn thrust_axis(&self) -> Vector3<f64> {
        let (sf, cf, st, ct, sp, cp) = (self.sf, self.cf, self.st, self.ct, self.sp, self.cp);
        Vector3::new(cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct)
    }

    /// See [`euler_rates`].
    #[inline]
    pub fn euler_rates(&self, omega: &Vector3<f64>) -> Vector3<f64> {
        euler_rates_from_trig((self.sf, self.cf), (self.st, self.ct), omega)
    }
}

/// [`euler_rates`] from (sin, cos) of roll and pitch (the rates do not
/// depend on yaw).
#[inline]
pub fn euler_rates_from_trig(
    (sf, cf): (f64, f64),
    (st, ct): (f64, f64),
    omega: &Vector3<f64>,
) -> Vector3<f64> {
    // One reciprocal instead of two divisions (this runs in every RK4 stage).
    let inv_ct = 1.0 / ct;
    let tt = st * inv_ct;
    Vector3::new(
        omega.x + sf * tt * omega.y + cf * tt * omega.z,
        cf * omega.y - sf * omega.z,
        (sf * omega.y + cf * omega.z) * inv_ct,
    )
}

/// Scales the horizontal part of `v` down to a norm of at most `max`,
/// keeping its direction and `v.z` (PX4's horizontal speed and tilt limits).
#[inline]
pub fn limit_xy(v: &mut Vector3<f64>, max: f64) {
    let h = v.xy().norm();
    if h > max {
        let k = max / h;
        v.x *= k;
        v.y *= k;
    }
}

/// sin and cos of `a + d` from `(sin a, cos a)`. For |d| ≤ 0.05 rad (50 rad/s
/// over a 1 ms step) the Taylor series of sin d and cos d below are exact to
/// rounding (next terms d⁹/9! < 6e-18 and d¹⁰/10! < 3e-20); beyond, the
/// full evaluation. (A shorter series for small d measured more
/// instructions in the RK4 stages, its one hot caller: the branch costs more
/// than the two terms.)
#[inline(always)]
pub fn sin_cos_shifted((s, c): (f64, f64), a: f64, d: f64) -> (f64, f64) {
    if d.abs() > 0.05 {
        return trig::sin_cos(a + d);
    }
    // Multiplications by reciprocals: divisions would cost more than libm.
    const S3: f64 = 1.0 / 6.0;
    const S5: f64 = 1.0 / 20.0;
    const S7: f64 = 1.0 / 42.0;
    const C4: f64 = 1.0 / 12.0;
    const C6: f64 = 1.0 / 30.0;
    const C8: f64 = 1.0 / 56.0;
    let d2 = d * d;
    let sd = d * (1.0 - d2 * S3 * (1.0 - d2 * S5 * (1.0 - d2 * S7)));
    let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * C4 * (1.0 - d2 * C6 * (1.0 - d2 * C8)));
    (s * cd + c * sd, c * cd - s * sd)
}

/// Bound on the stage increments of [`sin_cos_shifted_small`]: the sum of
/// the three angles' |d| in one RK4 stage, rad.
pub const SHIFT_SMALL: f64 = 1e-3;

/// [`sin_cos_shifted`] for |d| ≤ [`SHIFT_SMALL`] (1 mrad: 2 rad/s over a
/// half step of 1 kHz physics, the common case by far): sin d to d³ and
/// cos d to d⁴, whose remainders d⁵/5! < 8.4e-18 and d⁶/6! < 1.4e-21 are
/// below the long series' own bound at 0.05 rad and below rounding of a
/// unit result. Eight operations fewer per angle than the long series; the
/// caller tests the bound once for all three angles of a stage, since a
/// branch per angle cost more than it saved.
#[inline(always)]
pub fn sin_cos_shifted_small((s, c): (f64, f64), d: f64) -> (f64, f64) {
    const S3: f64 = 1.0 / 6.0;
    const C4: f64 = 1.0 / 12.0;
    let d2 = d * d;
    let sd = d * (1.0 - d2 * S3);
    let cd = 1.0 - d2 * 0.5 * (1.0 - d2 * C4);
    (s * cd + c * sd, c * cd - s * sd)
}

/// Third column of R(η): the world direction of body z (thrust axis).
pub fn thrust_axis(euler: &Vector3<f64>) -> Vector3<f64> {
    EulerTrig::new(euler).thrust_axis()
}

/// Euler-angle rates from body rates: η̇ = W(η)⁻¹ ω, with
/// W = [[1,0,−sθ],[0,cφ,sφcθ],[0,−sφ,cφcθ]] (paper's R_t). Singular at θ = ±90°.
pub fn euler_rates(euler: &Vector3<f64>, omega: &Vector3<f64>) -> Vector3<f64> {
    EulerTrig::new(euler).euler_rates(omega)
}

/// Body rates from Euler-angle rates: ω = W(η) η̇.
pub fn body_rates(euler: &Vector3<f64>, euler_dot: &Vector3<f64>) -> Vector3<f64> {
    let (sf, cf) = euler.x.sin_cos();
    let (st, ct) = euler.y.sin_cos();
    Vector3::new(
        euler_dot.x - st * euler_dot.z,
        cf * euler_dot.y + sf * ct * euler_dot.z,
        -sf * euler_dot.y + cf * ct * euler_dot.z,
    )
}

/// Tilt of the body z axis from world up, rad.
pub fn tilt(euler: &Vector3<f64>) -> f64 {
    (euler.x.cos() * euler.y.cos()).clamp(-1.0, 1.0).acos()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn shifted_sin_cos_is_exact_to_rounding() {
        for k in 0..200 {
            let a = -3.0 + 0.03 * k as f64;
            for d in [
                -0.05, -0.013, -1e-3, -1e-4, 0.0, 2e-6, 9.9e-4, 0.021, 0.05, 0.3,
            ] {
                let (s, c) = sin_cos_shifted(a.sin_cos(), a, d);
                assert!((s - (a + d).sin()).abs() < 4e-16, "sin {a} {d}");
                assert!((c - (a + d).cos()).abs() < 4e-16, "cos {a} {d}");
            }
        }
    }

    #[test]
    fn short_shifted_sin_cos_is_exact_to_rounding_below_its_bound() {
        for k in 0..200 {
            let a = -3.0 + 0.03 * k as f64;
            for d in [
                -SHIFT_SMALL,
                -4e-4,
                -1e-5,
                0.0,
                3e-7,
                2e-4,
                7.7e-4,
                SHIFT_SMALL,
            ] {
                let (s, c) = sin_cos_shifted_small(a.sin_cos(), d);
                assert!((s - (a + d).sin()).abs() < 4e-16, "sin {a} {d}");
                assert!((c - (a + d).cos()).abs() < 4e-16, "cos {a} {d}");
                // And it agrees with the long series to about an ulp.
                let (sl, cl) = sin_cos_shifted(a.sin_cos(), a, d);
                assert!((s - sl).abs() <= 2.3e-16 && (c - cl).abs() <= 2.3e-16);
            }
        }
    }

    #[test]
    fn wrap_is_in_half_open_interval() {
        use std::f64::consts::PI;
        assert!((wrap_pi(3.0 * PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(-PI) - PI).abs() < 1e-12);
        assert!((wrap_pi(0.5) - 0.5).abs() < 1e-15);
        assert!((wrap_pi(-7.0) - (-7.0 + 2.0 * PI)).abs() < 1e-12);
    }

    #[test]
    fn rotation_is_orthonormal_and_matches_thrust_axis() {
        let e = Vector3::new(0.3, -0.4, 1.2);
        let r = rot_zyx(&e);
        assert!((r.transpose() * r - Matrix3::identity()).norm() < 1e-12);
        assert!((r.column(2) - thrust_axis(&e)).norm() < 1e-12);
    }

    #[test]
    fn euler_and_body_rates_are_inverse() {
        let e = Vector3::new(0.3, -0.4, 1.2);
        let w = Vector3::new(0.7, -1.1, 0.25);
        let back = body_rates(&e, &euler_rates(&e, &w));
        assert!((back - w).norm() < 1e-12);
    }

    #[test]
    fn shared_trig_gives_the_same_bits() {
        let e = Vector3::<f64>::new(0.3, -0.4, 1.2);
        let w = Vector3::new(0.7, -1.1, 0.25);
        let (sf, cf) = e.x.sin_cos();
        let (st, ct) = e.y.sin_cos();
        let (sp, cp) = e.z.sin_cos();
        let axis = Vector3::new(cf * st * cp + sf * sp, cf * st * sp - sf * cp, cf * ct);
        assert_eq!(thrust_axis(&e), axis);
        let tt = st / ct;
        let rates = Vector3::new(
            w.x + sf * tt * w.y + cf * tt * w.z,
            cf * w.y - sf * w.z,
            (sf * w.y + cf * w.z) / ct,
        );
        assert_eq!(euler_rates(&e, &w), rates);
    }
}
