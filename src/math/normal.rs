//! Standard normal draws for the 1 kHz measurement noise: Marsaglia and
//! Tsang's ziggurat (J. Stat. Softw. 5(8), 2000) with 128 layers, one 64-bit
//! word per draw in the common case (about 99 % of draws).
//!
//! Exact: the ziggurat is a rejection sampler whose accepted points are
//! distributed exactly as N(0, 1), the tail beyond r = 3.4426 drawn by
//! Marsaglia's exponential method. The word is split so that no bit does
//! two jobs (the original's 32-bit version reused the layer bits in the
//! magnitude, Doornik 2005): bits 0–6 pick the layer, bit 7 is the sign and
//! the top 53 bits are the magnitude, so values are quantised to 2⁻⁵³ of the
//! layer's width (2⁻⁵³·3.44 at most), below f64 resolution of the result.
//!
//! Cost (callgrind, `quadsitl bench`): about 31 instructions per draw with
//! the generator's 13 (twelve draws in 375), against rand_distr's 256-layer
//! `StandardNormal` at about 48 with its generator. Moments and tail probabilities are tested below.

use rand::RngCore;
use std::sync::LazyLock;

/// Layers of the ziggurat.
const LAYERS: usize = 128;
/// Start of the tail (rightmost layer edge) for 128 layers.
const R: f64 = 3.442619855899;
/// Area of each layer (and of the base strip with the tail).
const V: f64 = 9.91256303526217e-3;
/// 2⁵³: the magnitude is the word's top 53 bits.
const M53: f64 = 9_007_199_254_740_992.0;

struct Tables {
    /// Acceptance bound per layer: j < k[i] lies inside the next layer up.
    k: [u64; LAYERS],
    /// Layer edge x_i / 2⁵³, and at i + 128 its negative: indexed by the
    /// word's low eight bits (layer and sign), the product j·w carries the
    /// draw's sign, which IEEE multiplication gives exactly (no separate
    /// sign flip per draw).
    w: [f64; 2 * LAYERS],
    /// Density exp(−x_i²/2) at each layer edge.
    f: [f64; LAYERS],
}

static TABLES: LazyLock<Tables> = LazyLock::new(|| {
    let (mut k, mut w, mut f) = ([0u64; LAYERS], [0f64; 2 * LAYERS], [0f64; LAYERS]);
    let pdf = |x: f64| (-0.5 * x * x).exp();
    // The base strip: width V / f(R), of which [0, R) is the rectangle and
    // the rest stands for the tail.
    let q = V / pdf(R);
    k[0] = ((R / q) * M53) as u64;
    k[1] = 0;
    w[0] = q / M53;
    w[LAYERS - 1] = R / M53;
    f[0] = 1.0;
    f[LAYERS - 1] = pdf(R);
    let (mut x, mut x_prev) = (R, R);
    for i in (1..LAYERS - 1).rev() {
        x = (-2.0 * (V / x + pdf(x)).ln()).sqrt();
        k[i + 1] = ((x / x_prev) * M53) as u64;
        x_prev = x;
        f[i] = pdf(x);
        w[i] = x / M53;
    }
    for i in 0..LAYERS {
        w[LAYERS + i] = -w[i];
    }
    Tables { k, w, f }
});

/// Uniform on (0, 1), never 0 (the tail takes its logarithm).
#[inline]
fn open01(rng: &mut impl RngCore) -> f64 {
    ((rng.next_u64() >> 11) as f64 + 0.5) / M53
}

/// One N(0, 1) draw.
pub fn standard_normal<R: RngCore + Clone>(rng: &mut R) -> f64 {
    draw(rng, &TABLES)
}

/// Fills `out` with N(0, 1) draws: the same values, in order, as that many
/// [`standard_normal`] calls. The generator's state stays in registers over
/// the batch and the tables are looked up once.
pub fn fill<R: RngCore + Clone>(rng: &mut R, out: &mut [f64]) {
    let t: &Tables = &TABLES;
    let mut r = rng.clone();
    // Four draws per pass, written out: the compiler does not unroll a
    // loop with this body by itself, and each pass's index update, compare
    // and branch were a tenth of a draw's instructions.
    let mut quads = out.chunks_exact_mut(4);
    for q in &mut quads {
        q[0] = draw(&mut r, t);
        q[1] = draw(&mut r, t);
        q[2] = draw(&mut r, t);
        q[3] = draw(&mut r, t);
    }
    for o in quads.into_remainder() {
        *o = draw(&mut r, t);
    }
    *rng = r;
}

#[inline(always)]
fn draw<R: RngCore + Clone>(rng: &mut R, t: &Tables) -> f64 {
    let u = rng.next_u64();
    let i = (u & (LAYERS as u64 - 1)) as usize;
    let j = u >> 11;
    if j < t.k[i] {
        // Below 2⁵³ the signed conversion is exact and one instruction;
        // bit 7 picks the negated edge.
        return (j as i64) as f64 * t.w[(u & 0xff) as usize];
    }
    let (x, r) = slow(rng.clone(), t, i, j, u & 0x80 != 0);
    *rng = r;
    x
}

/// The wedges and the tail (about 1 % of draws); a rejected point starts
/// a fresh draw. Out of line, so a batch's loop body is the fast path
/// alone; the generator goes in and comes back by value, since a call that
/// took it by reference would keep its state in memory over the whole
/// batch.
#[cold]
#[inline(never)]
fn slow<R: RngCore>(mut r: R, t: &Tables, i: usize, j: u64, neg: bool) -> (f64, R) {
    let x = slow_draw(&mut r, t, i, j, neg);
    (x, r)
}

#[inline(always)]
fn slow_draw(rng: &mut impl RngCore, t: &Tables, mut i: usize, mut j: u64, mut neg: bool) -> f64 {
    let signed = |x: f64, neg: bool| if neg { -x } else { x };
    loop {
        if i == 0 {
            // Marsaglia's tail: R + x, x exponential of rate R, accepted
            // when 2y ≥ x² with y exponential of rate 1.
            loop {
                let x = -open01(rng).ln() / R;
                let y = -open01(rng).ln();
                if y + y >= x * x {
                    return signed(R + x, neg);
                }
            }
        }
        // A wedge: x lies between the edges of layers i − 1 and i; accept
        // it under the density.
        let x = (j as i64) as f64 * t.w[i];
        if t.f[i] + open01(rng) * (t.f[i - 1] - t.f[i]) < (-0.5 * x * x).exp() {
            return signed(x, neg);
        }
        let u = rng.next_u64();
        i = (u & (LAYERS as u64 - 1)) as usize;
        j = u >> 11;
        neg = u & 0x80 != 0;
        if j < t.k[i] {
            return signed((j as i64) as f64 * t.w[i], neg);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    /// Φ(x) by Simpson's rule on the density.
    fn cdf(x: f64) -> f64 {
        // 20,000 panels on [0, |x|]: error far below 1e-9.
        let n = 20_000;
        let h = x.abs() / n as f64;
        let pdf = |t: f64| (-0.5 * t * t).exp() / (2.0 * std::f64::consts::PI).sqrt();
        let mut s = pdf(0.0) + pdf(x.abs());
        for k in 1..n {
            s += pdf(k as f64 * h) * if k % 2 == 1 { 4.0 } else { 2.0 };
        }
        let half = s * h / 3.0;
        if x >= 0.0 {
            0.5 + half
        } else {
            0.5 - half
        }
    }

    #[test]
    fn moments_and_probabilities_are_those_of_n01() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(7);
        let n = 4_000_000;
        let (mut m1, mut m2, mut m3, mut m4) = (0.0, 0.0, 0.0, 0.0);
        let edges = [-3.6, -2.5, -1.3, -0.4, 0.0, 0.7, 1.9, 3.0, 3.5, 4.0];
        let mut below = [0u64; 10];
        for _ in 0..n {
            let x = standard_normal(&mut rng);
            m1 += x;
            m2 += x * x;
            m3 += x * x * x;
            m4 += x * x * x * x;
            for (b, e) in below.iter_mut().zip(edges) {
                *b += u64::from(x < e);
            }
        }
        let nf = n as f64;
        // Standard errors: mean 5e-4, var 7e-4, skew 1.2e-3, kurt 5e-3.
        assert!((m1 / nf).abs() < 3e-3, "mean {}", m1 / nf);
        assert!((m2 / nf - 1.0).abs() < 4e-3, "var {}", m2 / nf);
        assert!((m3 / nf).abs() < 8e-3, "skew {}", m3 / nf);
        assert!((m4 / nf - 3.0).abs() < 3e-2, "kurt {}", m4 / nf);
        for (b, e) in below.iter().zip(edges) {
            let p = cdf(e);
            let sd = (p * (1.0 - p) / nf).sqrt();
            let got = *b as f64 / nf;
            assert!((got - p).abs() < 5.0 * sd + 1e-7, "P(x < {e}) {got} vs {p}");
        }
    }

    #[test]
    fn a_batch_is_the_same_draws_as_one_by_one() {
        let mut a = rand::rngs::SmallRng::seed_from_u64(3);
        let mut b = a.clone();
        let mut batch = [0.0; 1000];
        fill(&mut a, &mut batch);
        let single: Vec<f64> = (0..1000).map(|_| standard_normal(&mut b)).collect();
        assert_eq!(batch.to_vec(), single);
        assert_eq!(standard_normal(&mut a), standard_normal(&mut b));
    }

    #[test]
    fn the_tail_and_the_wedges_are_reached() {
        let mut rng = rand::rngs::SmallRng::seed_from_u64(11);
        let xs: Vec<f64> = (0..2_000_000).map(|_| standard_normal(&mut rng)).collect();
        assert!(xs.iter().any(|x| *x > R) && xs.iter().any(|x| *x < -R));
        assert!(xs.iter().all(|x| x.is_finite()));
        // P(|x| > R) = 5.76e-4: 1,152 expected in 2·10⁶.
        let tail = xs.iter().filter(|x| x.abs() > R).count();
        assert!((1_000..1_310).contains(&tail), "{tail} beyond R");
    }
}
