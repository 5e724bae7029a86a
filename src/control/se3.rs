//! Geometric SE(3) tracking controller, the baseline most quadrotor
//! simulators ship (Lee, Leok & McClamroch, CDC 2010, arXiv:1003.2005, in
//! the form of RotorPy's `SE3Control`; CONTROL.md §7). Written from the
//! equations, not from RotorPy's code.
//!
//! ```text
//! F_des = m̂ (−k_p e_x − k_d e_v − k_i ∫e_x + ẍ_d + g e3)   e_x = p − p_d, e_v = v − v_d
//! b3_d = F_des/‖F_des‖,  b2_d = b3_d × b1_c/‖·‖,  b1_d = b2_d × b3_d,  b1_c = (cψ_d, sψ_d, 0)
//! U1 = F_des · R e3
//! e_R = ½ (R_dᵀR − RᵀR_d)^∨,   e_ω = ω − (0, 0, ψ̇_d)
//! M = Ĵ(−k_R e_R − k_ω e_ω) + ω × Ĵω
//! ```
//!
//! RotorPy's gains are per unit mass and per unit inertia, so they transfer
//! to OS4 through m̂ and Ĵ: k_p = (6.5, 6.5, 15) 1/s², k_d = (4, 4, 9) 1/s,
//! k_R = 310 1/s², k_ω = 57 1/s (attitude ω_n ≈ 17.6 rad/s).
//!
//! Integral action (issue 11; Lee's 2010 paper has none, the later
//! formulations and PX4's position loop carry one): k_i = `SE3_KI_XY`,
//! `SE3_KI_Z` (1/s³) on ∫e_x, its contribution clamped to `SE3_INT_LIM`
//! m/s² per axis and frozen on the ticks the allocator saturates, so a mass
//! mismatch no longer leaves a steady 130–260 mm offset. With k_i = 0 the
//! law is the published one. Routh on s³ + k_d s² + k_p s + k_i needs
//! k_i < k_p k_d (26 and 135 1/s³); the defaults (3, 10) keep the integral
//! pole slow (≈ 0.5 and 0.7 rad/s) below the PD pair.
//!
//! For a fair comparison F_des/m̂ passes through the shared [`Inversion`]
//! limits (tilt ≤ `CTL_TILT_MAX`, thrust limits) and the torque through the
//! shared [`Mixer`]. Runs at the control rate.

use nalgebra::{Matrix3, Vector3};

use super::inversion::Inversion;
use super::mixer::Mixer;
use super::{ControlInput, Controller};
use crate::math::atan::atan2;
use crate::math::rotation::rot_from_trig;
use crate::math::{rot_zyx, trig, EulerTrig};
use crate::model::VehicleParams;
use crate::msg::{ControlOutput, QuadState, Reference, Wrench};
use crate::params::Params;

/// RotorPy `SE3Control` position gains per unit mass, 1/s².
const KP_POS: [f64; 3] = [6.5, 6.5, 15.0];
/// RotorPy velocity gains per unit mass, 1/s.
const KD_POS: [f64; 3] = [4.0, 4.0, 9.0];
/// RotorPy attitude gain per unit inertia, 1/s².
const KP_ATT: f64 = 310.0;
/// RotorPy body-rate gain per unit inertia, 1/s.
const KD_ATT: f64 = 57.0;

/// The geometric controller.
#[derive(Debug, Clone)]
pub struct Se3Controller {
    inertia: Vector3<f64>,
    inv: Inversion,
    mixer: Mixer,
    mass: f64,
    /// k_i per axis, 1/s³.
    ki: Vector3<f64>,
    /// Limit of |k_i ∫e_x| per axis, m/s².
    int_lim: f64,
    /// ∫e_x, m·s.
    e_int: Vector3<f64>,
    /// The last tick saturated (freezes the integrator).
    saturated: bool,
    dt: f64,
}

impl Se3Controller {
    pub fn new(p: &Params, dt: f64) -> Self {
        let v = VehicleParams::nominal(p);
        let mixer = Mixer::new(&v);
        let (kxy, kz) = (p.get("SE3_KI_XY"), p.get("SE3_KI_Z"));
        Self {
            inertia: v.inertia,
            inv: Inversion::new(p, v.mass, mixer.thrust_max()),
            mixer,
            mass: v.mass,
            ki: Vector3::new(kxy, kxy, kz),
            int_lim: p.get("SE3_INT_LIM"),
            e_int: Vector3::zeros(),
            saturated: false,
            dt,
        }
    }

    /// The integral term −k_i ∫e_x after this tick's update, m/s².
    fn integral(&mut self, ex: &Vector3<f64>) -> Vector3<f64> {
        if !self.saturated {
            self.e_int += ex * self.dt;
        }
        for k in 0..3 {
            if self.ki[k] > 0.0 {
                let lim = self.int_lim / self.ki[k];
                self.e_int[k] = self.e_int[k].clamp(-lim, lim);
            } else {
                self.e_int[k] = 0.0;
            }
        }
        -self.ki.component_mul(&self.e_int)
    }
}

fn vee(m: &Matrix3<f64>) -> Vector3<f64> {
    Vector3::new(m[(2, 1)], m[(0, 2)], m[(1, 0)])
}

impl Controller for Se3Controller {
    fn name(&self) -> &'static str {
        "se3"
    }

    fn reset(&mut self, _meas: &QuadState, _reference: &Reference) {
        self.e_int = Vector3::zeros();
        self.saturated = false;
    }

    fn update(&mut self, input: &ControlInput) -> ControlOutput {
        let (m, r) = (input.meas, input.reference);
        let ex = m.pos_enu - r.pos_enu;
        let ev = m.vel_enu - r.vel_enu;
        let kp = Vector3::from(KP_POS);
        let kd = Vector3::from(KD_POS);
        let u = -kp.component_mul(&ex) - kd.component_mul(&ev) + self.integral(&ex) + r.acc_enu;
        // The crate's sin/cos and atan2 throughout (libm's cost about 100
        // instructions per call; this tick took five sin/cos and two atan2).
        let trig = EulerTrig::new(&m.euler);
        // The shared limits; the yaw argument only affects φ_c/θ_c, unused here.
        let ta = match &r.attitude {
            Some(a) => self.inv.from_attitude(a),
            None => self.inv.invert_sc(&u, trig.sp, trig.cp),
        };
        let b3d = ta.acc / ta.acc.norm();
        let (sy, cy) = trig::sin_cos(r.yaw);
        let b1c = Vector3::new(cy, sy, 0.0);
        let mut b2d = b3d.cross(&b1c);
        let n = b2d.norm();
        b2d = if n > 1e-9 { b2d / n } else { Vector3::y() };
        let b1d = b2d.cross(&b3d);
        let rot = rot_from_trig(&trig);
        let (rd, thrust) = match &r.attitude {
            // Offboard attitude: R_d is the setpoint, the thrust as asked.
            Some(a) => (rot_zyx(&a.euler), ta.thrust),
            None => (
                Matrix3::from_columns(&[b1d, b2d, b3d]),
                (self.mass * ta.acc).dot(&rot.column(2)).max(0.0),
            ),
        };

        let e_r = 0.5 * vee(&(rd.transpose() * rot - rot.transpose() * rd));
        let e_w = m.omega_flu - Vector3::new(0.0, 0.0, r.yaw_rate);
        let jw = self.inertia.component_mul(&m.omega_flu);
        let torque =
            self.inertia.component_mul(&(-KP_ATT * e_r - KD_ATT * e_w)) + m.omega_flu.cross(&jw);
        let wrench = Wrench {
            thrust,
            torque_flu: torque,
        };
        let alloc = self.mixer.allocate(&wrench);
        self.saturated = alloc.saturated;
        let att_ref = Vector3::new(
            atan2(rd[(2, 1)], rd[(2, 2)]),
            (-rd[(2, 0)]).clamp(-1.0, 1.0).asin(),
            atan2(rd[(1, 0)], rd[(0, 0)]),
        );
        ControlOutput {
            rotor_cmd: alloc.rotors,
            wrench_sp: wrench,
            att_ref,
            dist_est: Vector3::zeros(),
            saturated: alloc.saturated,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::G;

    #[test]
    fn hover_at_the_reference_needs_weight_and_no_torque() {
        // Given the vehicle level and at rest on its reference, the geometric
        // law asks for m̂ g and zero torque (e_R = e_Ω = 0).
        let p = Params::default();
        let mut c = Se3Controller::new(&p, 0.001);
        let r = Reference::hold(nalgebra::Vector3::new(1.0, 2.0, 3.0), 0.4);
        let m = QuadState {
            pos_enu: r.pos_enu,
            euler: Vector3::new(0.0, 0.0, 0.4),
            ..Default::default()
        };
        c.reset(&m, &r);
        let out = c.update(&ControlInput {
            t: 0.0,
            dt: 0.001,
            meas: &m,
            reference: &r,
        });
        assert!((out.wrench_sp.thrust - 0.65 * G).abs() < 1e-9);
        assert!(out.wrench_sp.torque_flu.norm() < 1e-12);
        assert!((out.att_ref - m.euler).norm() < 1e-12);
    }

    #[test]
    fn the_integrator_removes_a_steady_offset_and_is_bounded() {
        // Held 0.1 m below the reference for 10 s: the integral asks for
        // more acceleration than the PD alone, up to SE3_INT_LIM and no more.
        let p = Params::default();
        let mut c = Se3Controller::new(&p, 0.001);
        let r = Reference::hold(Vector3::new(0.0, 0.0, 3.0), 0.0);
        let m = QuadState {
            pos_enu: Vector3::new(0.0, 0.0, 2.9),
            ..Default::default()
        };
        c.reset(&m, &r);
        let step = |c: &mut Se3Controller| {
            c.update(&ControlInput {
                t: 0.0,
                dt: 0.001,
                meas: &m,
                reference: &r,
            })
            .wrench_sp
            .thrust
        };
        let first = step(&mut c);
        let mut last = first;
        for _ in 0..10_000 {
            last = step(&mut c);
        }
        let lim = p.get("SE3_INT_LIM");
        assert!(last > first, "{last} vs {first}");
        assert!(last - first <= 0.65 * lim + 1e-9, "{last} vs {first}");
        // k_i = 0 is the published law: no integral at all.
        let mut q = p.clone();
        q.set("SE3_KI_Z", 0.0).unwrap();
        let mut c0 = Se3Controller::new(&q, 0.001);
        let a = step(&mut c0);
        for _ in 0..1000 {
            step(&mut c0);
        }
        assert_eq!(step(&mut c0), a);
    }

    #[test]
    fn rolled_vehicle_gets_a_restoring_torque() {
        // Rolled +0.2 rad (left side up) with a level reference: τ_x < 0.
        let p = Params::default();
        let mut c = Se3Controller::new(&p, 0.001);
        let r = Reference::hold(Vector3::new(0.0, 0.0, 3.0), 0.0);
        let m = QuadState {
            pos_enu: r.pos_enu,
            euler: Vector3::new(0.2, 0.0, 0.0),
            ..Default::default()
        };
        let out = c.update(&ControlInput {
            t: 0.0,
            dt: 0.001,
            meas: &m,
            reference: &r,
        });
        let tau = out.wrench_sp.torque_flu;
        assert!(tau.x < 0.0 && tau.y.abs() < 1e-12, "{tau:?}");
    }
}
