//! The H∞ algebraic Riccati equation (CONTROL.md §5.2 step 1, the degree-2
//! part of the HJI equation):
//!
//! ```text
//! Aᵀ P + P A + Q + P G0 P = 0,   G0 = g1 g1ᵀ/γ² − g2 R⁻¹ g2ᵀ,   Q = C1ᵀ C1
//! ```
//!
//! solved by the matrix-sign function of the Hamiltonian
//! H = [[A, G0], [−Q, −Aᵀ]]: with the determinant scaling c = |det Z|^(−1/2n)
//! the iteration Z ← ½(cZ + (cZ)⁻¹) converges quadratically to sign(H), whose
//! −1 eigenspace is the stable invariant subspace span[I; P]. P then follows
//! from the least-squares problem [W12; W22 + I] P = −[W11 + I; W21] (QR).
//! Only LU and QR are used, so no LAPACK is needed.
//!
//! The solution is accepted only if it is the *stabilising* one: relative
//! residual ≤ 1e-9, A_cl = A + G0 P Hurwitz and P ≥ 0. Otherwise the design
//! is refused with a message (γ too small is the usual cause). Runs once, at
//! construction.

use nalgebra::DMatrix;

/// Relative residual accepted for the Riccati solution.
pub const RESIDUAL_TOL: f64 = 1e-9;
/// Relative 1-norm change that ends the sign iteration.
const SIGN_TOL: f64 = 1e-12;
const SIGN_MAX_ITER: usize = 100;

/// A verified stabilising solution.
#[derive(Debug, Clone)]
pub struct AreSolution {
    /// P = Pᵀ ≥ 0.
    pub p: DMatrix<f64>,
    /// A + G0 P (Hurwitz).
    pub a_cl: DMatrix<f64>,
    /// ‖AᵀP + PA + Q + PG0P‖_F / (‖AᵀP‖_F + ‖PA‖_F + ‖Q‖_F + ‖PG0P‖_F).
    pub residual: f64,
    /// Largest real part of the eigenvalues of A_cl (< 0).
    pub max_real_eig: f64,
}

fn norm1(m: &DMatrix<f64>) -> f64 {
    m.column_iter()
        .map(|c| c.iter().map(|x| x.abs()).sum::<f64>())
        .fold(0.0, f64::max)
}

/// Relative residual of P in the ARE (see [`AreSolution::residual`]).
pub fn are_residual(
    a: &DMatrix<f64>,
    g0: &DMatrix<f64>,
    q: &DMatrix<f64>,
    p: &DMatrix<f64>,
) -> f64 {
    let atp = a.transpose() * p;
    let pa = p * a;
    let pgp = p * g0 * p;
    let r = &atp + &pa + q + &pgp;
    let scale = atp.norm() + pa.norm() + q.norm() + pgp.norm();
    if scale > 0.0 {
        r.norm() / scale
    } else {
        r.norm()
    }
}

/// Largest real part of the eigenvalues of a square matrix.
pub fn max_real_eigenvalue(m: &DMatrix<f64>) -> f64 {
    m.complex_eigenvalues()
        .iter()
        .map(|z| z.re)
        .fold(f64::NEG_INFINITY, f64::max)
}

/// Solves the ARE and checks the solution; `Err` says why no stabilising
/// solution was found.
pub fn solve_are(
    a: &DMatrix<f64>,
    g0: &DMatrix<f64>,
    q: &DMatrix<f64>,
) -> Result<AreSolution, String> {
    let n = a.nrows();
    if a.ncols() != n || g0.shape() != (n, n) || q.shape() != (n, n) {
        return Err("Riccati: A, G0 and Q must be square of the same size".into());
    }
    let mut z = DMatrix::<f64>::zeros(2 * n, 2 * n);
    z.view_mut((0, 0), (n, n)).copy_from(a);
    z.view_mut((0, n), (n, n)).copy_from(g0);
    z.view_mut((n, 0), (n, n)).copy_from(&(-q));
    z.view_mut((n, n), (n, n)).copy_from(&(-a.transpose()));

    let mut converged = false;
    for _ in 0..SIGN_MAX_ITER {
        let lu = z.clone().lu();
        // log|det| from the LU diagonal: the determinant itself over- or
        // underflows for an 18×18 Hamiltonian with entries of 1e6.
        let log_det: f64 = lu.u().diagonal().iter().map(|d| d.abs().ln()).sum();
        if !log_det.is_finite() {
            return Err("Riccati: the Hamiltonian is singular (eigenvalue at 0): \
                        no stabilising solution"
                .into());
        }
        let c = (-log_det / (2 * n) as f64).exp();
        let inv = lu.try_inverse().ok_or_else(|| {
            "Riccati: the Hamiltonian became singular during the sign iteration: \
             it has eigenvalues on the imaginary axis (no stabilising solution)"
                .to_string()
        })?;
        let next = (&z * c + inv / c) * 0.5;
        let change = norm1(&(&next - &z)) / norm1(&z).max(f64::MIN_POSITIVE);
        z = next;
        if change < SIGN_TOL {
            converged = true;
            break;
        }
    }
    if !converged || !z.iter().all(|x| x.is_finite()) {
        return Err(
            "Riccati: the sign iteration did not converge: the Hamiltonian has \
                    eigenvalues on or near the imaginary axis (no stabilising solution; \
                    raise gamma)"
                .into(),
        );
    }

    let w11 = z.view((0, 0), (n, n));
    let w12 = z.view((0, n), (n, n));
    let w21 = z.view((n, 0), (n, n));
    let w22 = z.view((n, n), (n, n));
    let eye = DMatrix::<f64>::identity(n, n);
    let mut lhs = DMatrix::<f64>::zeros(2 * n, n);
    lhs.view_mut((0, 0), (n, n)).copy_from(&w12);
    lhs.view_mut((n, 0), (n, n)).copy_from(&(w22 + &eye));
    let mut rhs = DMatrix::<f64>::zeros(2 * n, n);
    rhs.view_mut((0, 0), (n, n)).copy_from(&(-(w11 + &eye)));
    rhs.view_mut((n, 0), (n, n)).copy_from(&(-w21));
    let qr = lhs.qr();
    let qtb = qr.q().transpose() * rhs;
    let p = qr
        .r()
        .solve_upper_triangular(&qtb)
        .ok_or_else(|| "Riccati: the stable subspace is not a graph [I; P]".to_string())?;
    let p = (&p + p.transpose()) * 0.5;

    let residual = are_residual(a, g0, q, &p);
    // Written so that a NaN residual is refused too.
    if residual.is_nan() || residual > RESIDUAL_TOL {
        return Err(format!(
            "Riccati: relative residual {residual:.2e} exceeds {RESIDUAL_TOL:.0e}"
        ));
    }
    let a_cl = a + g0 * &p;
    let max_real_eig = max_real_eigenvalue(&a_cl);
    if max_real_eig.is_nan() || max_real_eig >= 0.0 {
        return Err(format!(
            "Riccati: A + G0 P is not Hurwitz (max Re eig = {max_real_eig:.3e}): \
             not the stabilising solution"
        ));
    }
    let min_eig_p = p
        .clone()
        .symmetric_eigen()
        .eigenvalues
        .iter()
        .fold(f64::INFINITY, |a, b| a.min(*b));
    let p_scale = p.norm().max(1.0);
    if min_eig_p < -1e-9 * p_scale {
        return Err(format!(
            "Riccati: P is not positive semidefinite (min eig {min_eig_p:.3e}): \
             gamma is below the achievable bound"
        ));
    }
    Ok(AreSolution {
        p,
        a_cl,
        residual,
        max_real_eig,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn scalar_lqr_matches_closed_form() {
        // Given ẋ = a x + u with cost q x² + r u² (G0 = −1/r), P solves
        // 2aP + q − P²/r = 0: P = r(a + √(a² + q/r)).
        let (a, q, r) = (0.5, 2.0, 0.25);
        let s = solve_are(
            &DMatrix::from_element(1, 1, a),
            &DMatrix::from_element(1, 1, -1.0 / r),
            &DMatrix::from_element(1, 1, q),
        )
        .unwrap();
        let exact = r * (a + (a * a + q / r).sqrt());
        assert!((s.p[(0, 0)] - exact).abs() < 1e-12 * exact);
        assert!(s.residual <= RESIDUAL_TOL);
    }

    #[test]
    fn double_integrator_with_attenuation() {
        // ẍ = u + w, z = (x, 0), R = 1, γ = 2: G0 = (1/4 − 1) B Bᵀ.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, -0.75]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        let s = solve_are(&a, &g0, &q).unwrap();
        assert!(s.residual <= RESIDUAL_TOL, "{}", s.residual);
        assert!(s.max_real_eig < 0.0);
    }

    #[test]
    fn no_solution_is_refused() {
        // G0 ≥ 0 (γ below W): an undamped double integrator cannot be
        // stabilised by the worst-case disturbance.
        let a = DMatrix::from_row_slice(2, 2, &[0.0, 1.0, 0.0, 0.0]);
        let g0 = DMatrix::from_row_slice(2, 2, &[0.0, 0.0, 0.0, 0.75]);
        let q = DMatrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 0.0]);
        assert!(solve_are(&a, &g0, &q).is_err());
    }
}
