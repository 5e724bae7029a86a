//! Taylor-series solution of the HJI equation (CONTROL.md §5.2, after Huang
//! & Lin 1995; the paper's §3.4):
//!
//! ```text
//! V_x f + ½ h1ᵀh1 + ½ V_x G0 V_xᵀ = 0,   f = A x + f⁽²⁾(x),   G0 constant,   h1 = C1 x
//! V = ½ xᵀPx + V⁽³⁾ + V⁽⁴⁾
//! degree 3:  ∇V⁽³⁾ · A_cl x = −xᵀP f⁽²⁾
//! degree 4:  ∇V⁽⁴⁾ · A_cl x = −[∇V⁽³⁾ · f⁽²⁾ + ½ ∇V⁽³⁾ G0 ∇V⁽³⁾ᵀ]
//! u = −R⁻¹ g2ᵀ (Px + ∇V⁽³⁾ᵀ + ∇V⁽⁴⁾ᵀ)          (g2 constant: degrees 1, 2, 3 in x)
//! ```
//!
//! with A_cl = A + G0 P from [`super::riccati`]. Each homological operator
//! L_m: V ↦ ∇V · A_cl x is a square matrix on the monomials of degree m
//! (165 for n = 9, m = 3; 495 for m = 4) whose eigenvalues are sums of m
//! eigenvalues of A_cl, hence invertible when A_cl is Hurwitz; it is solved
//! by dense LU once, at construction.
//!
//! The resulting control law is then flattened into a short list of sparse
//! monomial terms ([`PolyLaw`]), so that evaluating it in the 1 kHz loop is
//! a few dozen multiply-adds with no allocation.

use std::collections::{BTreeMap, HashMap};

use nalgebra::{DMatrix, DVector};

/// Number of state variables of the attitude error system.
pub const NX: usize = 9;
/// Exponent vector of a monomial x^α.
pub type Expo = [u8; NX];

/// A sparse polynomial in the NX state variables.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Poly {
    pub terms: BTreeMap<Expo, f64>,
}

fn unit(i: usize) -> Expo {
    let mut e = [0u8; NX];
    e[i] = 1;
    e
}

impl Poly {
    /// The linear form Σ row_i x_i.
    pub fn linear(row: &[f64]) -> Self {
        let mut p = Poly::default();
        for (i, c) in row.iter().enumerate() {
            p.add_term(unit(i), *c);
        }
        p
    }

    /// c · x_i x_j.
    pub fn bilinear(c: f64, i: usize, j: usize) -> Self {
        let mut e = [0u8; NX];
        e[i] += 1;
        e[j] += 1;
        let mut p = Poly::default();
        p.add_term(e, c);
        p
    }

    pub fn add_term(&mut self, e: Expo, c: f64) {
        if c != 0.0 {
            *self.terms.entry(e).or_insert(0.0) += c;
        }
    }

    /// self += k · other.
    pub fn add_scaled(&mut self, other: &Poly, k: f64) {
        for (e, c) in &other.terms {
            self.add_term(*e, k * c);
        }
    }

    pub fn mul(&self, other: &Poly) -> Poly {
        let mut out = Poly::default();
        for (ea, ca) in &self.terms {
            for (eb, cb) in &other.terms {
                let mut e = *ea;
                for i in 0..NX {
                    e[i] += eb[i];
                }
                out.add_term(e, ca * cb);
            }
        }
        out
    }

    /// ∂/∂x_i.
    pub fn deriv(&self, i: usize) -> Poly {
        let mut out = Poly::default();
        for (e, c) in &self.terms {
            if e[i] > 0 {
                let mut d = *e;
                d[i] -= 1;
                out.add_term(d, c * e[i] as f64);
            }
        }
        out
    }

    pub fn grad(&self) -> Vec<Poly> {
        (0..NX).map(|i| self.deriv(i)).collect()
    }

    pub fn eval(&self, x: &[f64]) -> f64 {
        self.terms
            .iter()
            .map(|(e, c)| {
                e.iter()
                    .zip(x)
                    .fold(*c, |acc, (k, xi)| acc * xi.powi(*k as i32))
            })
            .sum()
    }

    /// Drops coefficients below `rel` times the largest one (round-off of
    /// the LU solve where the exact coefficient is zero by structure).
    pub fn prune(&mut self, rel: f64) {
        let max = self.terms.values().fold(0.0f64, |a, c| a.max(c.abs()));
        self.terms.retain(|_, c| c.abs() > rel * max);
    }
}

/// All exponent vectors of total degree m, in a fixed order.
pub fn monomials(m: u8) -> Vec<Expo> {
    fn rec(i: usize, left: u8, cur: &mut Expo, out: &mut Vec<Expo>) {
        if i == NX - 1 {
            cur[i] = left;
            out.push(*cur);
            return;
        }
        for k in (0..=left).rev() {
            cur[i] = k;
            rec(i + 1, left - k, cur, out);
        }
        cur[i] = 0;
    }
    let mut out = Vec::new();
    rec(0, m, &mut [0u8; NX], &mut out);
    out
}

/// Solves ∇V · (A_cl x) = rhs for the homogeneous V of degree m.
pub fn solve_homological(a_cl: &DMatrix<f64>, rhs: &Poly, m: u8) -> Result<Poly, String> {
    let basis = monomials(m);
    let index: HashMap<Expo, usize> = basis.iter().enumerate().map(|(k, e)| (*e, k)).collect();
    let nb = basis.len();
    let mut l = DMatrix::<f64>::zeros(nb, nb);
    for (col, alpha) in basis.iter().enumerate() {
        for j in 0..NX {
            if alpha[j] == 0 {
                continue;
            }
            for k in 0..NX {
                let a = a_cl[(j, k)];
                if a == 0.0 {
                    continue;
                }
                let mut beta = *alpha;
                beta[j] -= 1;
                beta[k] += 1;
                l[(index[&beta], col)] += alpha[j] as f64 * a;
            }
        }
    }
    let mut b = DVector::<f64>::zeros(nb);
    for (e, c) in &rhs.terms {
        let k = index
            .get(e)
            .ok_or_else(|| format!("Taylor: right-hand side is not homogeneous of degree {m}"))?;
        b[*k] = *c;
    }
    let sol = l
        .lu()
        .solve(&b)
        .ok_or_else(|| format!("Taylor: L_{m} is singular (resonant A_cl eigenvalues)"))?;
    if !sol.iter().all(|x| x.is_finite()) {
        return Err(format!("Taylor: L_{m} solution is not finite"));
    }
    let mut v = Poly::default();
    for (k, e) in basis.iter().enumerate() {
        v.add_term(*e, sol[k]);
    }
    // The smallest structural coefficients are ~5e-6 of the largest; LU
    // round-off where the exact value is zero is ~1e-12 of it.
    v.prune(1e-9);
    Ok(v)
}

/// Σ_i ∇p_i · q_i for polynomial vectors.
fn dot(a: &[Poly], b: &[Poly]) -> Poly {
    let mut out = Poly::default();
    for (x, y) in a.iter().zip(b) {
        if !x.terms.is_empty() && !y.terms.is_empty() {
            out.add_scaled(&x.mul(y), 1.0);
        }
    }
    out
}

/// Σ_ij G_ij a_i a_j.
fn quad_form(g: &DMatrix<f64>, a: &[Poly]) -> Poly {
    let mut out = Poly::default();
    for i in 0..NX {
        for j in 0..NX {
            let gij = g[(i, j)];
            if gij != 0.0 && !a[i].terms.is_empty() && !a[j].terms.is_empty() {
                out.add_scaled(&a[i].mul(&a[j]), gij);
            }
        }
    }
    out
}

/// The degree-3 and degree-4 terms of V for a system with quadratic drift
/// f⁽²⁾, constant G0 and linear output.
#[derive(Debug, Clone)]
pub struct TaylorSeries {
    /// ½ xᵀPx as a polynomial.
    pub v2: Poly,
    pub v3: Poly,
    pub v4: Poly,
    /// Right-hand sides the series was solved for (kept for the tests).
    pub rhs3: Poly,
    pub rhs4: Poly,
}

impl TaylorSeries {
    pub fn solve(
        p: &DMatrix<f64>,
        a_cl: &DMatrix<f64>,
        g0: &DMatrix<f64>,
        f2: &[Poly],
    ) -> Result<Self, String> {
        let px: Vec<Poly> = (0..NX)
            .map(|i| Poly::linear(p.row(i).iter().copied().collect::<Vec<_>>().as_slice()))
            .collect();
        let mut v2 = Poly::default();
        for i in 0..NX {
            for j in 0..NX {
                v2.add_scaled(&Poly::bilinear(0.5 * p[(i, j)], i, j), 1.0);
            }
        }
        let mut rhs3 = Poly::default();
        rhs3.add_scaled(&dot(&px, f2), -1.0);
        let v3 = solve_homological(a_cl, &rhs3, 3)?;
        let g3 = v3.grad();
        let mut rhs4 = Poly::default();
        rhs4.add_scaled(&dot(&g3, f2), -1.0);
        rhs4.add_scaled(&quad_form(g0, &g3), -0.5);
        let v4 = solve_homological(a_cl, &rhs4, 4)?;
        Ok(Self {
            v2,
            v3,
            v4,
            rhs3,
            rhs4,
        })
    }

    /// V truncated at `order` (2, 3 or 4).
    pub fn value(&self, order: u8) -> Poly {
        let mut v = self.v2.clone();
        if order >= 3 {
            v.add_scaled(&self.v3, 1.0);
        }
        if order >= 4 {
            v.add_scaled(&self.v4, 1.0);
        }
        v
    }
}

/// One monomial term of a control output; index NX stands for the constant 1.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Term {
    pub out: u8,
    pub idx: [u8; 3],
    pub coef: f64,
}

/// Padded length of the evaluation vector [x; 1; 0…] (a power of two, so
/// masked indices need no bounds checks).
const XE: usize = 16;
/// Room for the distinct products x_i x_j (45 for NX = 9; a power of two).
const PAIRS: usize = 64;

/// u = −R⁻¹ g2ᵀ ∇V(x)ᵀ, flattened to sparse terms of degree ≤ 3.
///
/// Evaluation layout: the linear part as a dense 3 × NX matrix, the
/// quadratic and cubic terms as one structure-of-arrays list per output,
/// padded to a multiple of four and summed with four independent
/// accumulators (the sum is latency-bound otherwise).
#[derive(Debug, Clone, PartialEq)]
pub struct PolyLaw {
    /// Every term, for inspection and tests.
    pub terms: Vec<Term>,
    lin: [[f64; NX]; 3],
    /// Distinct products x_i x_j (i ≤ j < NX) the terms use.
    pairs: Vec<[u8; 2]>,
    coef: Vec<f64>,
    /// Per term: (index into `pairs`, index into [x; 1]); the term is
    /// coef · (x_i x_j) · x_l, with l = NX for the quadratic ones.
    idx: Vec<[u8; 2]>,
    range: [(usize, usize); 3],
}

impl PolyLaw {
    /// Builds the law from V and the constant input matrix g2 (NX × 3),
    /// with the scalar control weight R = W².
    pub fn new(v: &Poly, g2: &DMatrix<f64>, r: f64) -> Result<Self, String> {
        if g2.ncols() != 3 || g2.nrows() != NX {
            return Err("Taylor: g2 must be NX x 3".into());
        }
        let grad = v.grad();
        let mut terms = Vec::new();
        for k in 0..3 {
            let mut uk = Poly::default();
            for (i, gi) in grad.iter().enumerate() {
                let b = g2[(i, k)];
                if b != 0.0 {
                    uk.add_scaled(gi, -b / r);
                }
            }
            for (e, c) in &uk.terms {
                let mut idx = [NX as u8; 3];
                let mut n = 0;
                for (i, &ei) in e.iter().enumerate() {
                    for _ in 0..ei {
                        if n == 3 {
                            return Err("Taylor: control law term above degree 3".into());
                        }
                        idx[n] = i as u8;
                        n += 1;
                    }
                }
                if n == 0 {
                    return Err("Taylor: control law has a constant term".into());
                }
                terms.push(Term {
                    out: k as u8,
                    idx,
                    coef: *c,
                });
            }
        }
        let mut lin = [[0.0; NX]; 3];
        let mut coef = Vec::new();
        let mut idx = Vec::new();
        let mut pairs: Vec<[u8; 2]> = Vec::new();
        let mut range = [(0, 0); 3];
        for (k, rk) in range.iter_mut().enumerate() {
            let start = coef.len();
            for t in terms.iter().filter(|t| t.out as usize == k) {
                if t.idx[1] as usize == NX {
                    lin[k][t.idx[0] as usize] += t.coef;
                } else {
                    let pair = [t.idx[0], t.idx[1]];
                    let p = match pairs.iter().position(|q| *q == pair) {
                        Some(p) => p,
                        None => {
                            pairs.push(pair);
                            pairs.len() - 1
                        }
                    };
                    coef.push(t.coef);
                    idx.push([p as u8, t.idx[2]]);
                }
            }
            while (coef.len() - start) % 4 != 0 {
                coef.push(0.0);
                idx.push([0, NX as u8]);
            }
            *rk = (start, coef.len());
        }
        if pairs.len() > PAIRS {
            return Err("Taylor: more distinct products than the evaluator holds".into());
        }
        Ok(Self {
            terms,
            lin,
            pairs,
            coef,
            idx,
            range,
        })
    }

    /// Evaluates the three outputs at `x` (no allocation).
    #[inline]
    pub fn eval(&self, x: &[f64; NX]) -> [f64; 3] {
        let mut xe = [0.0; XE];
        xe[..NX].copy_from_slice(x);
        xe[NX] = 1.0;
        let m = XE - 1;
        // Each product x_i x_j is shared by several terms and outputs.
        let mut q = [0.0; PAIRS];
        for (qk, p) in q.iter_mut().zip(&self.pairs) {
            *qk = xe[p[0] as usize & m] * xe[p[1] as usize & m];
        }
        let mut u = [0.0; 3];
        for (k, uk) in u.iter_mut().enumerate() {
            let mut acc = [0.0; 4];
            let (a, b) = self.range[k];
            for (c4, i4) in self.coef[a..b]
                .chunks_exact(4)
                .zip(self.idx[a..b].chunks_exact(4))
            {
                for j in 0..4 {
                    let ix = i4[j];
                    acc[j] += c4[j] * q[ix[0] as usize & (PAIRS - 1)] * xe[ix[1] as usize & m];
                }
            }
            let lin: f64 = self.lin[k].iter().zip(x).map(|(g, xi)| g * xi).sum();
            *uk = lin + (acc[0] + acc[1]) + (acc[2] + acc[3]);
        }
        u
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monomial_counts() {
        assert_eq!(monomials(3).len(), 165);
        assert_eq!(monomials(4).len(), 495);
        assert!(monomials(4)
            .iter()
            .all(|e| e.iter().map(|k| *k as u32).sum::<u32>() == 4));
    }

    #[test]
    fn poly_derivative_and_product() {
        // (x0 + 2 x1)(x0 x2) → ∂/∂x0 = 2 x0 x2 + 2 x1 x2.
        let a = Poly::linear(&[1.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0]);
        let b = Poly::bilinear(1.0, 0, 2);
        let d = a.mul(&b).deriv(0);
        let x = [0.3, -0.7, 1.1, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let exact = 2.0 * x[0] * x[2] + 2.0 * x[1] * x[2];
        assert!((d.eval(&x) - exact).abs() < 1e-14);
    }
}
