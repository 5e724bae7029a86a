//! Bounds for the 1 kHz control tick without `f64::min`/`max`:
//! those follow IEEE minNum/maxNum (a NaN operand yields the other one),
//! which x86-64 without AVX-512 lowers to four or five instructions each
//! (min/max, an unordered compare and a blend); a plain compare-and-select
//! is one `minsd`/`maxsd`. The controllers bound a few values per tick
//! against limits fixed at construction.
//!
//! (`f64::clamp` is already two plain compares and stays.)
//!
//! Contract: the bound (`hi`, `lo`) is not NaN. Then the result is the
//! same as `f64::min`/`max` for every `x`, NaN included (a NaN `x` gives
//! the bound, as minNum/maxNum do), except that of two zeros of opposite
//! sign either may be returned, as `f64::min` and `max` also allow.

/// min(x, hi) for a non-NaN `hi`.
#[inline(always)]
pub fn at_most(x: f64, hi: f64) -> f64 {
    if x < hi {
        x
    } else {
        hi
    }
}

/// max(x, lo) for a non-NaN `lo`.
#[inline(always)]
pub fn at_least(x: f64, lo: f64) -> f64 {
    if x > lo {
        x
    } else {
        lo
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn same_as_std_min_max_nan_included() {
        let xs = [
            -3.5,
            -1.0,
            -0.25,
            0.0,
            0.7,
            1.0,
            2.0,
            f64::INFINITY,
            -f64::INFINITY,
        ];
        for &x in &xs {
            for &b in &[-1.0, 0.5, 1.0] {
                assert_eq!(at_most(x, b), x.min(b), "min({x}, {b})");
                assert_eq!(at_least(x, b), x.max(b), "max({x}, {b})");
            }
        }
        assert_eq!(at_most(f64::NAN, 2.0), 2.0f64.min(f64::NAN));
        assert_eq!(at_least(f64::NAN, 2.0), 2.0f64.max(f64::NAN));
    }
}
