//! atan2 for the estimator's 1 kHz quaternion → Euler conversion: about a
//! third of libm's instructions (libm's `atan2` measured about 135 per call
//! in callgrind, `quadsitl bench --scenario circle-ekf`, where the output
//! predictor's attitude is turned into Euler angles after every IMU sample).
//!
//! Method: fold the arguments to t = min/max of |y|, |x| in [0, 1]; pick the
//! nearest of c_j = tan(jπ/12), j = 0..3 (breakpoints tan((2j−1)π/24)) and
//! use atan t = atan c_j + atan u, u = (t − c_j)/(1 + t c_j), |u| ≤
//! tan(π/24) = 0.1317; atan u by its Taylor series through u¹⁷/17 (the
//! first dropped term, u¹⁹/19, is below 8e-18 of u: under a tenth of an
//! ulp); then unfold with π/2 − · and π − · (two-part constants for atan c_j,
//! π/2 and π, so each unfolding rounds once). Measured against libm over
//! 2·10⁶ argument pairs in tests: within 2 ulp.
//!
//! Also the inversion's pitch command (`control::inversion`, every control
//! tick). Not a replacement for libm where results must stay bit-identical:
//! the estimator's attitude carries noise of 10⁻³ rad and the pitch command
//! passes a 2nd-order filter, so a difference of an ulp there is irrelevant
//! (the golden hover stays within its 1e-4 tolerances). Non-finite
//! arguments and (0, 0) go to libm, so the edge cases are libm's.

/// atan c_j (high part, low part) for c_j = tan(jπ/12) rounded to f64;
/// the parts are atan of the rounded c_j, so no error comes from rounding c.
const ATAN_C: [(f64, f64, f64); 4] = [
    (0.0, 0.0, 0.0),
    (
        0.267_949_192_431_122_7,
        0.261_799_387_799_149_4,
        1.875_249_911_417_4e-17,
    ),
    (
        0.577_350_269_189_625_7,
        0.523_598_775_598_298_8,
        3.233_050_358_544_384_5e-17,
    ),
    (1.0, std::f64::consts::FRAC_PI_4, 3.061_616_997_868_383e-17),
];
/// tan((2j−1)π/24), j = 1, 2, 3: where the nearest c_j changes.
const BREAK: [f64; 3] = [
    0.131_652_497_587_395_86,
    0.414_213_562_373_095_03,
    0.767_326_987_978_960_4,
];
const PIO2_HI: f64 = std::f64::consts::FRAC_PI_2;
const PIO2_LO: f64 = 6.123_233_995_736_766e-17;
const PI_HI: f64 = std::f64::consts::PI;
const PI_LO: f64 = 1.224_646_799_147_353_2e-16;

/// atan u for |u| ≤ 0.1317, as (u, tail) with atan u = u + tail.
#[inline(always)]
fn kernel(u: f64) -> (f64, f64) {
    let z = u * u;
    let p = -1.0 / 15.0 + z * (1.0 / 17.0);
    let p = 1.0 / 13.0 + z * p;
    let p = -1.0 / 11.0 + z * p;
    let p = 1.0 / 9.0 + z * p;
    let p = -1.0 / 7.0 + z * p;
    let p = 1.0 / 5.0 + z * p;
    let p = -1.0 / 3.0 + z * p;
    (u, u * z * p)
}

/// atan(y / x) in the quadrant of (x, y), radians in [−π, π].
#[inline(always)]
pub fn atan2(y: f64, x: f64) -> f64 {
    if !super::all_finite([x, y]) || (x == 0.0 && y == 0.0) {
        return y.atan2(x);
    }
    let (ax, ay) = (x.abs(), y.abs());
    let swap = ay > ax;
    let t = if swap { ax / ay } else { ay / ax };
    let j = (t > BREAK[0]) as usize + (t > BREAK[1]) as usize + (t > BREAK[2]) as usize;
    let (c, hi, lo) = ATAN_C[j];
    let (u, tail) = if j == 0 {
        kernel(t)
    } else {
        kernel((t - c) / (1.0 + t * c))
    };
    // r = atan t as hi + (lo + u + tail), summed small to large.
    let lo = lo + tail + u;
    // |y| ≤ x (the usual case of every caller) needs no unfolding: one
    // test, where LLVM turned the two unfoldings into blends that ran on
    // every call.
    let r = if !swap && x >= 0.0 {
        hi + lo
    } else {
        unfold(hi, lo, swap, x < 0.0)
    };
    if y.is_sign_negative() {
        -r
    } else {
        r
    }
}

/// [`atan2`]'s r = hi + lo moved to the octant of (x, y): π/2 − r when
/// |y| > |x|, then π − r when x < 0 (each on the two parts, so each
/// unfolding rounds once).
#[cold]
#[inline(never)]
fn unfold(mut hi: f64, mut lo: f64, swap: bool, x_negative: bool) -> f64 {
    if swap {
        hi = PIO2_HI - hi;
        lo = PIO2_LO - lo;
    }
    if x_negative {
        hi = PI_HI - hi;
        lo = PI_LO - lo;
    }
    hi + lo
}

/// Largest |t| for which [`atan_small`] is exact to rounding: the first
/// dropped term of its series, t⁹/9, is then below 1.2e-20 (2⁻⁶³/9), a
/// tenth of an ulp of t from |t| = 2⁻⁶⁰ up, and under 1e-20 absolute below.
pub const SMALL_T: f64 = 1.0 / 128.0;

/// atan t for |t| ≤ [`SMALL_T`]: t − t³/3 + t⁵/5 − t⁷/7 (four terms
/// instead of the general kernel's nine and no table or unfolding).
#[inline(always)]
pub fn atan_small(t: f64) -> f64 {
    let z = t * t;
    t - t * z * (1.0 / 3.0 - z * (1.0 / 5.0 - z * (1.0 / 7.0)))
}

/// atan2 of a pair that moves a little between calls (the Euler angles of
/// an attitude sampled at 1 kHz): the angle is the one of the last pair
/// evaluated in full (the anchor) plus the small angle between the anchor
/// and the new pair, atan2(y x₀ − x y₀, x x₀ + y y₀) = atan t by
/// [`atan_small`]. One division and a short series instead of
/// [`atan2`]'s two divisions, table and unfolding. Not a running sum: every
/// result is the anchor's angle plus one small step, so rounding does not
/// pile up from call to call. A full [`atan2`] (which becomes the new
/// anchor) is taken when the step from the anchor passes [`SMALL_T`]
/// (0.45°), when the pair points away from the anchor, for non-finite or
/// zero pairs (the ratio is then NaN or infinite) and when the sum would
/// leave [−π, π] (no wrapping to round).
#[derive(Debug, Clone, Copy)]
pub struct Anchored {
    x: f64,
    y: f64,
    angle: f64,
}

impl Default for Anchored {
    fn default() -> Self {
        Self::new()
    }
}

impl Anchored {
    /// No anchor yet: the first call evaluates in full.
    pub const fn new() -> Self {
        Self {
            x: f64::NAN,
            y: f64::NAN,
            angle: f64::NAN,
        }
    }

    /// atan2(y, x), radians in [−π, π] (within rounding of [`atan2`]).
    #[inline(always)]
    pub fn atan2(&mut self, y: f64, x: f64) -> f64 {
        let dot = x * self.x + y * self.y;
        let t = (y * self.x - x * self.y) / dot;
        // Written so that NaN (no anchor, a zero or non-finite pair) fails.
        if dot > 0.0 && t.abs() <= SMALL_T {
            let r = self.angle + atan_small(t);
            if r.abs() <= PI_HI {
                return r;
            }
        }
        let angle = atan2(y, x);
        *self = Self { x, y, angle };
        angle
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn ulps(a: f64, b: f64) -> u64 {
        if a == b {
            return 0;
        }
        if a.signum() != b.signum() {
            return u64::MAX;
        }
        (a.to_bits() as i64 - b.to_bits() as i64).unsigned_abs()
    }

    #[test]
    fn matches_libm_within_two_ulp() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(42);
        let mut worst = 0;
        for k in 0..2_000_000 {
            // Uniform pairs, and pairs spread over many magnitudes (the
            // quaternion arguments run from 1e-9 to 1).
            let (y, x) = if k % 2 == 0 {
                (rng.random_range(-1.0..1.0), rng.random_range(-1.0..1.0))
            } else {
                let e = |r: &mut rand::rngs::SmallRng| {
                    let s = if r.random_bool(0.5) { 1.0 } else { -1.0 };
                    s * 10f64.powf(r.random_range(-12.0..3.0))
                };
                (e(&mut rng), e(&mut rng))
            };
            let d = ulps(atan2(y, x), y.atan2(x));
            assert!(
                d <= 2,
                "atan2({y:e}, {x:e}): {} vs {}",
                atan2(y, x),
                y.atan2(x)
            );
            worst = worst.max(d);
        }
        assert!(worst >= 1, "not trivially libm");
    }

    #[test]
    fn axes_breakpoints_and_edges() {
        for &(y, x) in &[
            (0.0, 1.0),
            (1.0, 0.0),
            (0.0, -1.0),
            (-0.0, -1.0),
            (-1.0, 0.0),
            (1.0, 1.0),
            (-1.0, -1.0),
            (BREAK[0], 1.0),
            (BREAK[1], 1.0),
            (BREAK[2], 1.0),
            (1.0, BREAK[2]),
            (1e-300, 1.0),
            (1.0, 1e-300),
            (0.0, 0.0),
            (0.0, -0.0),
            (-0.0, -0.0),
            (f64::INFINITY, 1.0),
            (1.0, f64::NEG_INFINITY),
        ] {
            let (a, b) = (atan2(y, x), y.atan2(x));
            assert!(ulps(a, b) <= 2, "atan2({y}, {x}): {a} vs {b}");
        }
        assert!(atan2(f64::NAN, 1.0).is_nan());
    }

    #[test]
    fn small_series_is_atan_to_rounding() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        for k in 0..1_000_000 {
            let t = rng.random_range(-SMALL_T..SMALL_T) * 10f64.powi(-(k % 12));
            let (a, b) = (atan_small(t), t.atan());
            assert!(ulps(a.abs(), b.abs()) <= 1, "atan({t:e}): {a} vs {b}");
        }
    }

    #[test]
    fn anchored_follows_a_moving_pair() {
        // A pair turning by random steps of up to 0.02 rad (some beyond
        // the anchor's reach), its length changing, crossing ±π and
        // passing near the origin: within 1e-15 of the angle (4.5 ulp:
        // the anchor's own 2 and the step's rounding) plus 1e-17 (the
        // step's rounding, about 1e-16 of a step of up to 0.0078, is
        // absolute: it shows in ulps where the pair passes an axis).
        let mut rng = rand::rngs::SmallRng::seed_from_u64(11);
        let mut a = Anchored::new();
        let (mut phi, mut len) = (3.0_f64, 1.0_f64);
        let (mut anchored, mut worst) = (0, 0.0_f64);
        for k in 0..1_000_000 {
            phi += rng.random_range(-0.02..0.02) * if k % 1000 < 500 { 0.05 } else { 1.0 };
            phi = crate::math::wrap_pi(phi);
            len = (len * (1.0 + rng.random_range(-0.01..0.01))).clamp(1e-6, 10.0);
            let (s, c) = phi.sin_cos();
            let (y, x) = (len * s, len * c);
            let before = a.angle;
            let got = a.atan2(y, x);
            anchored += (a.angle == before) as u32;
            let want = y.atan2(x);
            let tol = 1e-15 * want.abs() + 1e-17;
            worst = worst.max((got - want).abs() / tol);
            assert!(
                (got - want).abs() <= tol,
                "{k}: atan2({y:e}, {x:e}): {got} vs {want}"
            );
        }
        eprintln!("anchored: worst {worst:.2} of the tolerance");
        assert!(anchored > 500_000, "the small path runs: {anchored}");
        // A zero pair and a reversed one go to atan2.
        assert_eq!(a.atan2(0.0, 0.0), 0.0);
        a.atan2(0.1, 1.0);
        assert_eq!(a.atan2(-0.1, -1.0), atan2(-0.1, -1.0));
        assert!(a.atan2(f64::NAN, 1.0).is_nan());
    }
}
