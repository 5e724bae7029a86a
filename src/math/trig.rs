//! sin and cos together, for the 1 kHz loop: about 30 instructions instead
//! of libm's 90–130 (callgrind, `quadsitl bench`), which the plant, the
//! controllers and the scenario references call several times per physics
//! step.
//!
//! Method: Cody–Waite reduction by π/2 (fdlibm's two-part constant, the
//! first part with 33 significant bits so that k·P1 is exact for
//! |k| < 2²⁰), then the Taylor series of sin and cos on |r| ≤ π/4 + ε
//! through r¹⁷/17! and r¹⁶/16! (the first dropped terms are below 1.2e-19
//! and 2e-18 relative: under half an ulp), evaluated by Horner in r².
//! Measured against libm over 2·10⁶ arguments in tests: at most 2 ulp apart
//! (below 10⁻³ in magnitude: 4.4e-19 absolute; libm itself is within about
//! 1 ulp of the true value). Beyond
//! |x| = [`REDUCE_MAX`] (never in flight: angles are wrapped, reference
//! phases are ω·t) it calls libm.
//!
//! Not fast-math: every operation is IEEE round-to-nearest in a fixed order,
//! so results are the same bits on every platform with f64 and FMA-free
//! code generation, and deterministic run to run.

/// Largest |x| reduced here; beyond, libm (k·P1 stays exact up to 2²⁰·π/2).
pub const REDUCE_MAX: f64 = 1.0e5;

/// 1.5·2⁵²: x + this − this rounds x to an integer (ties to even) for
/// |x| < 2⁵¹, in the current (round-to-nearest) mode.
const ROUND_MAGIC: f64 = 6_755_399_441_055_744.0;

/// π/2 to 33 significant bits (fdlibm's `pio2_1`, 1.57079632673412561417).
const PIO2_1: f64 = f64::from_bits(0x3FF9_21FB_5440_0000);
/// π/2 − PIO2_1 (fdlibm's `pio2_1t`, 6.07710050650619224932e-11).
const PIO2_1T: f64 = f64::from_bits(0x3DD0_B461_1A62_6331);

// 1/n! for the odd (sin) and even (cos) terms.
const S3: f64 = -1.0 / 6.0;
const S5: f64 = 1.0 / 120.0;
const S7: f64 = -1.0 / 5040.0;
const S9: f64 = 1.0 / 362_880.0;
const S11: f64 = -1.0 / 39_916_800.0;
const S13: f64 = 1.0 / 6_227_020_800.0;
const S15: f64 = -1.0 / 1_307_674_368_000.0;
const S17: f64 = 1.0 / 355_687_428_096_000.0;
const C2: f64 = -0.5;
const C4: f64 = 1.0 / 24.0;
const C6: f64 = -1.0 / 720.0;
const C8: f64 = 1.0 / 40_320.0;
const C10: f64 = -1.0 / 3_628_800.0;
const C12: f64 = 1.0 / 479_001_600.0;
const C14: f64 = -1.0 / 87_178_291_200.0;
const C16: f64 = 1.0 / 20_922_789_888_000.0;

/// sin and cos of `r`, |r| ≤ π/4 + 1e-9.
#[inline(always)]
fn kernel(r: f64) -> (f64, f64) {
    let z = r * r;
    let sp = S15 + z * S17;
    let sp = S13 + z * sp;
    let sp = S11 + z * sp;
    let sp = S9 + z * sp;
    let sp = S7 + z * sp;
    let sp = S5 + z * sp;
    let sp = S3 + z * sp;
    let cp = C14 + z * C16;
    let cp = C12 + z * cp;
    let cp = C10 + z * cp;
    let cp = C8 + z * cp;
    let cp = C6 + z * cp;
    let cp = C4 + z * cp;
    let cp = C2 + z * cp;
    (r + r * z * sp, 1.0 + z * cp)
}

/// (sin x, cos x).
#[inline]
pub fn sin_cos(x: f64) -> (f64, f64) {
    let a = x.abs();
    if a <= std::f64::consts::FRAC_PI_4 {
        return kernel(x);
    }
    if a.is_nan() || a > REDUCE_MAX {
        // Also NaN and ±inf: libm's answer (NaN).
        return x.sin_cos();
    }
    // Nearest integer by adding and removing 1.5·2⁵² (exact for |q| < 2⁵¹,
    // here |q| < 6.4e4): two additions instead of a call to libm's `round`
    // (about 24 instructions; x86-64 without SSE4.1 has no rounding
    // instruction). Ties go to even instead of away from zero, where either
    // k leaves |r| = π/4, inside the kernel's range.
    let q = x * std::f64::consts::FRAC_2_PI;
    let k = (q + ROUND_MAGIC) - ROUND_MAGIC;
    let r = (x - k * PIO2_1) - k * PIO2_1T;
    let (s, c) = kernel(r);
    match (k as i64) & 3 {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// (sin, cos) of two angles at once (roll and pitch), the same bits as a
/// [`sin_cos`] call each. When both are within ±π/4 (flight attitudes, by
/// far the common case) the two kernels run side by side in straight-line
/// code, which the compiler keeps in registers and evaluates two lanes per
/// SSE2 instruction; through [`sin_cos`] each angle cost a call, and each
/// call pushed every live float of the controller's tick onto the stack.
#[inline(always)]
pub fn sin_cos2(x: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let pi4 = std::f64::consts::FRAC_PI_4;
    if !(x[0].abs() <= pi4 && x[1].abs() <= pi4) {
        return reduced2(x);
    }
    let (s0, c0) = kernel(x[0]);
    let (s1, c1) = kernel(x[1]);
    ([s0, s1], [c0, c1])
}

/// [`sin_cos2`] with an angle beyond ±π/4 (or NaN): one [`sin_cos`] each.
/// Out of line, so the usual path stays in registers.
#[cold]
#[inline(never)]
fn reduced2(x: [f64; 2]) -> ([f64; 2], [f64; 2]) {
    let ((s0, c0), (s1, c1)) = (sin_cos(x[0]), sin_cos(x[1]));
    ([s0, s1], [c0, c1])
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Distance in units in the last place (of the larger magnitude, so
    /// that results near zero are judged on an absolute scale of 1e-16).
    fn ulps(a: f64, b: f64) -> f64 {
        let scale = a.abs().max(b.abs()).max(1e-3);
        (a - b).abs() / (scale * f64::EPSILON)
    }

    #[test]
    fn within_two_ulp_of_libm() {
        let mut worst: f64 = 0.0;
        let mut check = |x: f64| {
            let (s, c) = sin_cos(x);
            let (sl, cl) = x.sin_cos();
            worst = worst.max(ulps(s, sl)).max(ulps(c, cl));
        };
        // Flight angles (dense), then reference phases out to 10^4 rad.
        for i in 0..1_000_000 {
            check(-4.0 + 8.0 * i as f64 / 1e6);
        }
        for i in 0..1_000_000 {
            check(1e4 * (i as f64 / 1e6) - 7.3e-3);
        }
        assert!(worst <= 2.0, "worst {worst} ulp");
    }

    #[test]
    fn exact_where_it_matters_and_libm_beyond() {
        assert_eq!(sin_cos(0.0), (0.0, 1.0));
        let big = 3.0e7;
        assert_eq!(sin_cos(big), big.sin_cos());
        assert!(sin_cos(f64::NAN).0.is_nan() && sin_cos(f64::INFINITY).1.is_nan());
        // Quadrant boundaries.
        for k in -8..=8 {
            let x = k as f64 * std::f64::consts::FRAC_PI_2;
            let (s, c) = sin_cos(x);
            let (sl, cl) = x.sin_cos();
            assert!((s - sl).abs() < 4e-16 && (c - cl).abs() < 4e-16, "{k}");
        }
    }

    #[test]
    fn lanes_are_the_scalar_bits() {
        let same = |x: [f64; 3]| {
            let (s01, c01) = sin_cos2([x[0], x[1]]);
            let (s12, c12) = sin_cos2([x[1], x[2]]);
            let (s, c) = ([s01[0], s01[1], s12[1]], [c01[0], c01[1], c12[1]]);
            assert_eq!(
                (s01[1].to_bits(), c01[1].to_bits()),
                (s12[0].to_bits(), c12[0].to_bits())
            );
            for i in 0..3 {
                let (ss, cs) = sin_cos(x[i]);
                assert_eq!(
                    (s[i].to_bits(), c[i].to_bits()),
                    (ss.to_bits(), cs.to_bits()),
                    "{}",
                    x[i]
                );
            }
        };
        for i in 0..400_000 {
            let t = i as f64;
            same([-4.0 + 8.0 * t / 4e5, 1e4 * (t / 4e5) - 7.3e-3, -2e-3 * t]);
        }
        let pi4 = std::f64::consts::FRAC_PI_4;
        for k in -8..=8 {
            let x = k as f64 * pi4;
            same([x, x.next_up(), x.next_down()]);
        }
        same([0.0, -0.0, 1e-300]);
        same([f64::NAN, 0.3, -2.0]);
        same([3.0e7, f64::INFINITY, -f64::INFINITY]);
        same([REDUCE_MAX, -REDUCE_MAX, REDUCE_MAX.next_up()]);
    }
}
