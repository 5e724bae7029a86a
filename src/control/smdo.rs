//! Sliding-mode translational controller driven by a sliding-mode
//! disturbance observer (paper §3.1–3.2 after Besnard, Shtessel & Landrum
//! 2012; the clean law is CONTROL.md §3). Per world axis (ENU), with the
//! virtual control u an acceleration (gravity excluded) and e = r − p:
//!
//! ```text
//! σ  = ė + c e                         (SMC_C)
//! Ψ0 = r̈ + c ė − f̂(v),  f̂(v) = −(K_t/m̂) v (nominal drag)
//! u  = Ψ0 + v̂ + K0 σ                   (SMC_K0)
//! s  = σ + z,   ż = (u_applied − Ψ0) − v_sw,   z(0) = −σ(0)
//! v_sw = (ρ + L) sign(s)               (SMC_RHO, SMC_L_XY, SMC_L_Z)
//! v̂  = v_sw / (τ s + 1)²               (SMC_TAU, exact two-stage discretisation)
//! ```
//!
//! On s = 0 the equivalent value of v_sw is ΔΨ = −d, so v̂ is the disturbance
//! estimate with the sign of the e = r − p convention (it is what
//! `ControlOutput::dist_est` carries, m/s²).
//!
//! Rule 1 of CONTROL.md §3: the observer integrates the acceleration the
//! allocated thrust produces along the *measured* attitude, u_applied =
//! (U1_alloc/m̂) R(η_meas) e3 − g e3, never the commanded u, so attitude lag
//! and saturation are not "estimated" as a disturbance (which made the
//! prototype diverge in 2 s) and the observer is its own anti-windup. The
//! observer must run at ≥ 500 Hz (Δt ≪ τ, rule 3); it runs at the control
//! rate.

use nalgebra::Vector3;

use crate::math::filters::LowPass2;
use crate::model::VehicleParams;
use crate::msg::{QuadState, Reference};
use crate::params::Params;

/// The SMDO and its sliding-mode control law, three axes.
#[derive(Debug, Clone)]
pub struct Smdo {
    c: f64,
    k0: f64,
    /// ρ + L per axis, m/s².
    gain_sw: Vector3<f64>,
    /// K_t/m̂ per axis, 1/s.
    drag_per_mass: Vector3<f64>,
    filt: [LowPass2; 3],
    z: Vector3<f64>,
    /// Last σ, Ψ0 and v_sw (the observer update needs them).
    sigma: Vector3<f64>,
    psi0: Vector3<f64>,
    v_sw: Vector3<f64>,
    dt: f64,
}

impl Smdo {
    pub fn new(p: &Params, v: &VehicleParams, dt: f64) -> Self {
        let rho = p.get("SMC_RHO");
        let tau = p.get("SMC_TAU");
        Self {
            c: p.get("SMC_C"),
            k0: p.get("SMC_K0"),
            gain_sw: Vector3::new(
                rho + p.get("SMC_L_XY"),
                rho + p.get("SMC_L_XY"),
                rho + p.get("SMC_L_Z"),
            ),
            drag_per_mass: v.drag / v.mass,
            filt: [LowPass2::new(tau, dt); 3],
            z: Vector3::zeros(),
            sigma: Vector3::zeros(),
            psi0: Vector3::zeros(),
            v_sw: Vector3::zeros(),
            dt,
        }
    }

    fn sliding(&self, m: &QuadState, r: &Reference) -> (Vector3<f64>, Vector3<f64>) {
        let e = r.pos_enu - m.pos_enu;
        let ed = r.vel_enu - m.vel_enu;
        let sigma = ed + e * self.c;
        let psi0 = r.acc_enu + ed * self.c + self.drag_per_mass.component_mul(&m.vel_enu);
        (sigma, psi0)
    }

    /// Starts with s(0) = 0 and no disturbance estimate.
    pub fn reset(&mut self, m: &QuadState, r: &Reference) {
        let (sigma, _) = self.sliding(m, r);
        self.z = -sigma;
        for f in &mut self.filt {
            f.reset(0.0);
        }
        self.v_sw = Vector3::zeros();
    }

    /// Disturbance estimate v̂ (≈ −d), m/s².
    pub fn estimate(&self) -> Vector3<f64> {
        Vector3::new(
            self.filt[0].value(),
            self.filt[1].value(),
            self.filt[2].value(),
        )
    }

    /// The control u = Ψ0 + v̂ + K0 σ (world ENU, m/s², gravity excluded);
    /// call [`Smdo::observe`] with the applied acceleration afterwards.
    pub fn control(&mut self, m: &QuadState, r: &Reference) -> Vector3<f64> {
        let (sigma, psi0) = self.sliding(m, r);
        let s = sigma + self.z;
        for k in 0..3 {
            // sign(0) = 0: s(0) = 0 exactly at reset.
            let sg = if s[k] > 0.0 {
                1.0
            } else if s[k] < 0.0 {
                -1.0
            } else {
                0.0
            };
            self.v_sw[k] = self.gain_sw[k] * sg;
            self.filt[k].update(self.v_sw[k]);
        }
        self.sigma = sigma;
        self.psi0 = psi0;
        psi0 + self.estimate() + sigma * self.k0
    }

    /// Advances z with the acceleration actually applied this tick.
    pub fn observe(&mut self, u_applied: &Vector3<f64>) {
        let zd = (u_applied - self.psi0) - self.v_sw;
        if zd.iter().all(|x| x.is_finite()) {
            self.z += zd * self.dt;
        }
    }

    /// Last sliding variable σ.
    pub fn sigma(&self) -> Vector3<f64> {
        self.sigma
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn estimate_converges_to_a_constant_disturbance() {
        // Given a point mass p̈ = u_applied + d with d = (0.8, −1.5, 3.0) m/s²
        // and the SMDO law closing the loop at 1 kHz (u_applied = u), when it
        // holds the origin, then v̂ → −d within 0.5 s.
        let p = Params::default();
        let v = VehicleParams::nominal(&p);
        let dt = 0.001;
        let mut smdo = Smdo::new(&p, &v, dt);
        let d = Vector3::new(0.8, -1.5, 3.0);
        let r = Reference::hold(Vector3::zeros(), 0.0);
        let mut m = QuadState::default();
        smdo.reset(&m, &r);
        let mut worst_after = 0.0f64;
        for k in 0..1000 {
            let u = smdo.control(&m, &r);
            smdo.observe(&u);
            let acc = u + d;
            m.pos_enu += m.vel_enu * dt + acc * (0.5 * dt * dt);
            m.vel_enu += acc * dt;
            if k as f64 * dt >= 0.5 {
                worst_after = worst_after.max((smdo.estimate() + d).norm());
            }
        }
        // The chattering of v_sw leaves a ripple of (ρ+L)·Δt/τ-order after the
        // second-order filter; 5 % of |d| is the convergence band.
        assert!(worst_after < 0.05 * d.norm(), "|v̂ + d| = {worst_after}");
        assert!(m.pos_enu.norm() < 0.05, "{:?}", m.pos_enu);
    }

    #[test]
    fn sliding_variable_starts_at_zero() {
        let p = Params::default();
        let v = VehicleParams::nominal(&p);
        let mut smdo = Smdo::new(&p, &v, 0.001);
        let r = Reference::hold(Vector3::new(1.0, 2.0, 3.0), 0.0);
        let m = QuadState::default();
        smdo.reset(&m, &r);
        let u = smdo.control(&m, &r);
        assert_eq!(smdo.estimate(), Vector3::zeros());
        assert!((u - smdo.sigma() * 15.0).norm() < 1e-12);
    }
}
