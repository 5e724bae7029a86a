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
//! v_sw = (ρ + L) sw(s)                 (SMC_RHO, SMC_L_XY, SMC_L_Z)
//! v̂  = v_sw / (τ s + 1)²               (SMC_TAU, exact two-stage discretisation)
//! ```
//!
//! The switching function sw is `SMC_SW`: 0 is the paper's sign(s); 1 (the
//! default) the boundary layer sat(s/φ), φ = `SMC_PHI` m/s. At 1 kHz the
//! discrete sign() cannot hold s = 0: it locks into multi-tick switching
//! runs that the 10 ms filter passes into u, a self-sustained 16–22 rad/s
//! rotor limit cycle in hover (issue 11). Inside the layer ṡ = −d − (ρ+L)s/φ
//! is a first-order loop of bandwidth (ρ+L)/φ (10 rad/s horizontal, 18 rad/s
//! vertical with the default φ = 0.5 m/s), whose equivalent control is
//! reached continuously; outside it the law is the sign() law and keeps its
//! reaching condition for |d| < ρ + L. The width was chosen by measurement
//! (docs/results.md): narrower layers (0.05 m/s) let more of the velocity
//! noise through as chatter, wider ones (1 m/s) slow the estimate with
//! little gain.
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

/// The switching function of the observer (`SMC_SW`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Switching {
    /// sign(s), the paper's (sign(0) = 0).
    Sign,
    /// sat(s/φ), φ in m/s.
    BoundaryLayer { phi: f64 },
}

impl Switching {
    pub fn from_params(p: &Params) -> Self {
        match p.get("SMC_SW") as i64 {
            0 => Switching::Sign,
            _ => Switching::BoundaryLayer {
                phi: p.get("SMC_PHI"),
            },
        }
    }

    /// sw(s) in [−1, 1].
    #[inline]
    pub fn eval(self, s: f64) -> f64 {
        match self {
            Switching::Sign => {
                if s > 0.0 {
                    1.0
                } else if s < 0.0 {
                    -1.0
                } else {
                    0.0
                }
            }
            Switching::BoundaryLayer { phi } => (s / phi).clamp(-1.0, 1.0),
        }
    }
}

/// The SMDO and its sliding-mode control law, three axes.
#[derive(Debug, Clone)]
pub struct Smdo {
    switching: Switching,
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
            switching: Switching::from_params(p),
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

    fn sliding(
        &self,
        pos: &Vector3<f64>,
        vel: &Vector3<f64>,
        r: &Reference,
    ) -> (Vector3<f64>, Vector3<f64>) {
        let e = r.pos_enu - pos;
        let ed = r.vel_enu - vel;
        let sigma = ed + e * self.c;
        let psi0 = r.acc_enu + ed * self.c + self.drag_per_mass.component_mul(vel);
        (sigma, psi0)
    }

    /// Starts with s(0) = 0 and no disturbance estimate.
    pub fn reset(&mut self, m: &QuadState, r: &Reference) {
        let (sigma, _) = self.sliding(&m.pos_enu, &m.vel_enu, r);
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
        self.control_pv(&m.pos_enu, &m.vel_enu, r)
    }

    /// [`Smdo::control`] on a position and velocity alone (the law reads no
    /// other state; spares the caller a filtered copy of the whole state).
    // Inlined into the 1 kHz tick: spares the call and the result's trip
    // through memory.
    #[inline(always)]
    pub fn control_pv(
        &mut self,
        pos: &Vector3<f64>,
        vel: &Vector3<f64>,
        r: &Reference,
    ) -> Vector3<f64> {
        let (sigma, psi0) = self.sliding(pos, vel, r);
        if r.follow_xy {
            // Nothing to observe horizontally (the reference is the vehicle):
            // hold s = 0 there with no estimate, so u is the feed-forward.
            for k in 0..2 {
                self.z[k] = -sigma[k];
                self.filt[k].reset(0.0);
            }
        }
        let s = sigma + self.z;
        // sw(0) = 0: s(0) = 0 exactly at reset. The law is matched once,
        // not per axis.
        let sw = match self.switching {
            Switching::Sign => s.map(|sk| Switching::Sign.eval(sk)),
            bl @ Switching::BoundaryLayer { .. } => s.map(|sk| bl.eval(sk)),
        };
        for k in 0..3 {
            self.v_sw[k] = self.gain_sw[k] * sw[k];
            self.filt[k].update(self.v_sw[k]);
        }
        self.sigma = sigma;
        self.psi0 = psi0;
        psi0 + self.estimate() + sigma * self.k0
    }

    /// Advances z with the acceleration actually applied this tick.
    pub fn observe(&mut self, u_applied: &Vector3<f64>) {
        let zd = (u_applied - self.psi0) - self.v_sw;
        if crate::math::all_finite([zd.x, zd.y, zd.z]) {
            self.z += zd * self.dt;
        }
    }

    /// Last sliding variable σ.
    pub fn sigma(&self) -> Vector3<f64> {
        self.sigma
    }

    /// The dynamic state for the linearisation ([`crate::sim::analyze`]):
    /// z (3), then both filter stages per axis (6), world axes x, y, z.
    pub fn push_state(&self, out: &mut Vec<f64>) {
        out.extend(self.z.iter());
        for f in &self.filt {
            out.extend(f.state());
        }
    }

    /// Inverse of [`Smdo::push_state`]; returns the values used.
    pub fn set_state(&mut self, x: &[f64]) -> usize {
        self.z = Vector3::new(x[0], x[1], x[2]);
        for (k, f) in self.filt.iter_mut().enumerate() {
            f.set_state([x[3 + 2 * k], x[4 + 2 * k]]);
        }
        Self::STATE_AXES.len()
    }

    /// World axis (0 x, 1 y, 2 z) of each entry of [`Smdo::push_state`].
    pub const STATE_AXES: [usize; 9] = [0, 1, 2, 0, 0, 1, 1, 2, 2];
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A point mass p̈ = u_applied + d, d = (0.8, −1.5, 3.0) m/s², held at
    /// the origin by the SMDO law at 1 kHz (u_applied = u) with `SMC_SW` =
    /// `law` for 1 s. Returns the worst |v̂ + d| after 0.5 s, the largest
    /// tick-to-tick jump of v_sw over the same time, and the final position.
    fn hold_against_disturbance(law: f64) -> (f64, f64, Vector3<f64>, Vector3<f64>) {
        let mut p = Params::default();
        p.set("SMC_SW", law).unwrap();
        let v = VehicleParams::nominal(&p);
        let dt = 0.001;
        let mut smdo = Smdo::new(&p, &v, dt);
        let d = Vector3::new(0.8, -1.5, 3.0);
        let r = Reference::hold(Vector3::zeros(), 0.0);
        let mut m = QuadState::default();
        smdo.reset(&m, &r);
        let (mut worst, mut jump) = (0.0f64, 0.0f64);
        let mut last = Vector3::zeros();
        for k in 0..1000 {
            let u = smdo.control(&m, &r);
            smdo.observe(&u);
            let acc = u + d;
            m.pos_enu += m.vel_enu * dt + acc * (0.5 * dt * dt);
            m.vel_enu += acc * dt;
            if k as f64 * dt >= 0.5 {
                worst = worst.max((smdo.estimate() + d).norm());
                jump = jump.max((smdo.v_sw - last).amax());
            }
            last = smdo.v_sw;
        }
        (worst, jump, m.pos_enu, d)
    }

    #[test]
    fn estimate_converges_to_a_constant_disturbance() {
        // Both laws: v̂ → −d within 0.5 s. The chattering of sign() leaves a
        // ripple of (ρ+L)·Δt/τ-order after the second-order filter; 5 % of
        // |d| is the convergence band. Inside the boundary layer the
        // switching term is continuous: after convergence it moves by
        // little per tick, where sign() keeps jumping by up to 2(ρ+L).
        for (law, jump_max) in [(0.0, f64::INFINITY), (1.0, 0.05)] {
            let (worst, jump, pos, d) = hold_against_disturbance(law);
            assert!(worst < 0.05 * d.norm(), "law {law}: |v̂ + d| = {worst}");
            assert!(pos.norm() < 0.05, "law {law}: {pos:?}");
            assert!(
                jump <= jump_max,
                "law {law}: v_sw jumps {jump} m/s² per tick"
            );
        }
        let (_, sign_jump, _, _) = hold_against_disturbance(0.0);
        assert!(sign_jump > 1.0, "sign() stopped switching: {sign_jump}");
    }

    #[test]
    fn switching_functions() {
        assert_eq!(Switching::Sign.eval(1e-12), 1.0);
        assert_eq!(Switching::Sign.eval(0.0), 0.0);
        let bl = Switching::BoundaryLayer { phi: 0.5 };
        assert_eq!(bl.eval(0.25), 0.5);
        assert_eq!(bl.eval(-3.0), -1.0);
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
