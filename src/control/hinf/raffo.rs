//! Closed-form nonlinear H∞ law for Lagrangian systems (CONTROL.md §5.4,
//! after Raffo, Ortega & Rubio 2010, the paper's reference \[5\]), the
//! alternative to the Taylor series (`HINF_METHOD = 1`).
//!
//! Per axis, with q̃ = η − η_f, z = [ω1 q̃̇; ω2 q̃; ω3 ∫q̃; ω_u u] and the
//! storage function V = ½yᵀMy + ½ξᵀYξ, y = q̃̇ + a q̃ + b∫q̃, which solves the
//! HJI equation exactly:
//!
//! ```text
//! a = √(ω2² + 2ω1ω3)/ω1,   b = ω3/ω1,   K = (ω1/ω_u)/√(1 − ω_u²/γ²)   (γ > ω_u)
//! τ = M(q̈_r − a q̃̇ − b q̃) + C(q, q̇)(q̇_r − a q̃ − b∫q̃) − K y
//! ```
//!
//! With M = J (nominal, diagonal) and C = 0, as prototyped: the closed loop
//! is M ẏ = −K y + d and q̃ follows s² + a s + b. Units: torque N·m, angles
//! rad; evaluated every control tick.

/// Gains of one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RaffoAxis {
    /// Damping of the error polynomial s² + a s + b, 1/s.
    pub a: f64,
    /// Stiffness of the error polynomial, 1/s².
    pub b: f64,
    /// Gain on y, N·m·s/rad.
    pub k: f64,
}

impl RaffoAxis {
    /// Gains from the weights; `Err` when the HJI has no such solution.
    pub fn new(w1: f64, w2: f64, w3: f64, wu: f64, gamma: f64) -> Result<Self, String> {
        if !(w1 > 0.0 && w3 > 0.0 && w2 >= 0.0 && wu > 0.0) {
            return Err(format!(
                "closed-form H-infinity: weights must satisfy w1 > 0, w3 > 0, w2 >= 0, wu > 0 \
                 (got {w1}, {w2}, {w3}, {wu})"
            ));
        }
        if gamma <= wu {
            return Err(format!(
                "closed-form H-infinity: gamma = {gamma} must exceed the control weight \
                 wu = {wu} (the law must cancel the disturbance: ||z|| >= wu ||w||)"
            ));
        }
        let a = (w2 * w2 + 2.0 * w1 * w3).sqrt() / w1;
        let b = w3 / w1;
        let k = (w1 / wu) / (1.0 - wu * wu / (gamma * gamma)).sqrt();
        // Y = ω1²[[a, b], [b, ab]] > 0 needs a > 1; otherwise V is not a
        // storage function.
        if a <= 1.0 {
            return Err(format!(
                "closed-form H-infinity: a = {a:.3} <= 1 makes the storage function indefinite"
            ));
        }
        Ok(Self { a, b, k })
    }

    /// Torque for inertia `m`, errors (∫q̃, q̃, q̃̇) and reference acceleration.
    #[inline]
    pub fn torque(&self, m: f64, e_int: f64, e: f64, e_dot: f64, qdd_ref: f64) -> f64 {
        let y = e_dot + self.a * e + self.b * e_int;
        m * (qdd_ref - self.a * e_dot - self.b * e) - self.k * y
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn prototype_gains_are_reproduced() {
        // CONTROL.md §5.4: roll/pitch a = 14, b = 50, K = 0.225.
        let g = RaffoAxis::new(1.0, 9.8, 50.0, 5.13, 10.26).unwrap();
        assert!((g.a - 14.0).abs() < 2e-3, "{}", g.a);
        assert!((g.b - 50.0).abs() < 1e-12);
        assert!((g.k - 0.225).abs() < 1e-3, "{}", g.k);
    }

    #[test]
    fn gamma_below_the_control_weight_is_refused() {
        assert!(RaffoAxis::new(1.0, 9.8, 50.0, 5.13, 5.0).is_err());
    }
}
